# Seed report, Experiment 4 (Figure 8): four UAVs whose starts and goals all lie in the
# horizontal plane z = 2, with crossing straight-line baselines (two X patterns, one along x
# and one along y, overlapping around the centre).
name: exp4-planar-crossing-4
duration_s: 6.0
step_s: 0.1
avoidance:
  radius_m: 0.5
limits:
  position_min_m: [-4.5, -4.5, 0.3]
  position_max_m: [4.5, 4.5, 4.0]
  velocity_max_mps: 3.0
  acceleration_max_mps2: 5.0
  jerk_max_mps3: 40.0
vehicles:
  - id: uav1
    start_m: [-3, -1, 2.0]
    goal_m: [3, 1, 2.0]
  - id: uav2
    start_m: [-3, 1, 2.0]
    goal_m: [3, -1, 2.0]
  - id: uav3
    start_m: [-1, -3, 2.0]
    goal_m: [1, 3, 2.0]
  - id: uav4
    start_m: [1, -3, 2.0]
    goal_m: [-1, 3, 2.0]
