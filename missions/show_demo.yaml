# A small show for `gs demo missions/show_demo.yaml`: eight vehicles take off from a line, then
# fly three formations, held in turn, and land from the last:
#   1. cube: the corners of a 1.6 m cube centred at (0, 0, 2.5) (the shortest safe transition,
#      held 2 s);
#   2. wall: two rows of four in the vertical plane y = 1 (6 s, held 1 s), with a fixed
#      assignment: vehicle i takes point i, so paths cross and the planner routes them apart;
#   3. ring: an octagon of radius 2.5 m at z = 2.5 m (6 s, held 2 s). The show ends here, flat:
#      every vehicle lands in place, and none is above another (stacked formations cannot land).
# Free formations take the assignment with the least sum of squared distances (docs/planner.md).
# No `connection` is given: `gs demo` attaches the loopback simulator's ports itself.
name: show-demo-8
step_s: 0.1
avoidance:
  radius_m: 0.6
limits:
  position_min_m: [-6, -6, 0.5]
  position_max_m: [6, 6, 5.0]
  velocity_max_mps: 3.0
  acceleration_max_mps2: 4.0
  jerk_max_mps3: 40.0
origin: {lat_deg: 47.3977, lon_deg: 8.5456, alt_m: 488.0}   # ENU origin (PX4 SITL default home)
vehicles:                      # a line along x at y = -3, 1.2 m apart
  - {id: uav1, start_m: [-4.2, -3.0, 1.5]}
  - {id: uav2, start_m: [-3.0, -3.0, 1.5]}
  - {id: uav3, start_m: [-1.8, -3.0, 1.5]}
  - {id: uav4, start_m: [-0.6, -3.0, 1.5]}
  - {id: uav5, start_m: [0.6, -3.0, 1.5]}
  - {id: uav6, start_m: [1.8, -3.0, 1.5]}
  - {id: uav7, start_m: [3.0, -3.0, 1.5]}
  - {id: uav8, start_m: [4.2, -3.0, 1.5]}
formations:
  - name: cube                 # corners of a 1.6 m cube
    transition_s: auto
    hold_s: 2.0
    points_m:
      - [-0.8, -0.8, 1.7]
      - [0.8, -0.8, 1.7]
      - [0.8, 0.8, 1.7]
      - [-0.8, 0.8, 1.7]
      - [-0.8, -0.8, 3.3]
      - [0.8, -0.8, 3.3]
      - [0.8, 0.8, 3.3]
      - [-0.8, 0.8, 3.3]
  - name: wall                 # two rows of four in the plane y = 1, numbered east to west;
    transition_s: 6.0          # vehicle i takes point i, so their paths cross
    hold_s: 1.0
    assign: fixed
    points_m:
      - [1.8, 1.0, 1.8]
      - [0.6, 1.0, 1.8]
      - [-0.6, 1.0, 1.8]
      - [-1.8, 1.0, 1.8]
      - [1.8, 1.0, 3.0]
      - [0.6, 1.0, 3.0]
      - [-0.6, 1.0, 3.0]
      - [-1.8, 1.0, 3.0]
  - name: ring                 # octagon, radius 2.5 m: points at 45 deg steps
    transition_s: 6.0
    hold_s: 2.0
    points_m:
      - [2.5, 0.0, 2.5]
      - [1.767767, 1.767767, 2.5]
      - [0.0, 2.5, 2.5]
      - [-1.767767, 1.767767, 2.5]
      - [-2.5, 0.0, 2.5]
      - [-1.767767, -1.767767, 2.5]
      - [0.0, -2.5, 2.5]
      - [1.767767, -1.767767, 2.5]
