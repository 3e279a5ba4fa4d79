# Seed report, Experiment 3 (Figure 7): three UAVs fly towards one plane (their goals all lie
# in the vertical plane x = 2.5) from different starts, and a fourth flies along y across all
# three of their paths (through the middle of the group at x = 0, z = 2).
name: exp3-plane-crossing-4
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
  - id: uav1           # converge on the plane x = 2.5
    start_m: [-2.5, -1.5, 1.5]
    goal_m: [2.5, -0.8, 2.0]
  - id: uav2
    start_m: [-2.5, 0, 2.5]
    goal_m: [2.5, 0, 2.0]
  - id: uav3
    start_m: [-2.5, 1.5, 1.5]
    goal_m: [2.5, 0.8, 2.0]
  - id: uav_cross      # crosses all three paths, south -> north
    start_m: [0, -3, 2.0]
    goal_m: [0, 3, 2.0]
