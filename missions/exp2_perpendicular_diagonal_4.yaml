# Seed report, Experiment 2 (Figure 6): three UAVs on mutually perpendicular paths plus one
# flying a space diagonal; all four straight lines pass through the centre (0, 0, 2) at t = T/2.
name: exp2-perpendicular-diagonal-4
duration_s: 6.0
step_s: 0.1
avoidance:
  radius_m: 0.5
limits:
  position_min_m: [-4, -4, 0.3]
  position_max_m: [4, 4, 4.0]
  velocity_max_mps: 3.0
  acceleration_max_mps2: 5.0
  jerk_max_mps3: 40.0
vehicles:
  - id: uav_x
    start_m: [-2.4, 0, 2.0]
    goal_m: [2.4, 0, 2.0]
  - id: uav_y
    start_m: [0, -2.4, 2.0]
    goal_m: [0, 2.4, 2.0]
  - id: uav_z
    start_m: [0, 0, 0.8]
    goal_m: [0, 0, 3.2]
  - id: uav_diag       # (-1.6, 1.6, 1.2) -> (1.6, -1.6, 2.8): through the centre, climbing
    start_m: [-1.6, 1.6, 1.2]
    goal_m: [1.6, -1.6, 2.8]
