# The default demo (`gs demo`): five vehicles on a pentagon of radius 3 m at z = 2 m, each
# flying to the diametrically opposite point of the circle. All five straight lines meet at
# the centre at t = T/2, so the planner must route them around each other.
# Vehicle i starts at angle 72*i degrees; its goal is at 72*i + 180 degrees.
# No `connection` is given: `gs demo` attaches the loopback simulator's ports itself.
name: demo-pentagon-5
duration_s: 8.0
step_s: 0.1            # K = 80 steps
avoidance:
  radius_m: 0.6
limits:
  position_min_m: [-5, -5, 0.5]
  position_max_m: [5, 5, 4.0]
  velocity_max_mps: 3.0
  acceleration_max_mps2: 5.0
  jerk_max_mps3: 40.0
origin: {lat_deg: 47.3977, lon_deg: 8.5456, alt_m: 488.0}   # ENU origin (PX4 SITL default home)
vehicles:
  - id: uav1           # 0 deg -> 180 deg
    start_m: [3.0, 0.0, 2.0]
    goal_m: [-3.0, 0.0, 2.0]
  - id: uav2           # 72 deg -> 252 deg
    start_m: [0.927051, 2.853170, 2.0]
    goal_m: [-0.927051, -2.853170, 2.0]
  - id: uav3           # 144 deg -> 324 deg
    start_m: [-2.427051, 1.763356, 2.0]
    goal_m: [2.427051, -1.763356, 2.0]
  - id: uav4           # 216 deg -> 36 deg
    start_m: [-2.427051, -1.763356, 2.0]
    goal_m: [2.427051, 1.763356, 2.0]
  - id: uav5           # 288 deg -> 108 deg
    start_m: [0.927051, -2.853170, 2.0]
    goal_m: [-0.927051, 2.853170, 2.0]
