# Seed report, Experiment 1 (Figure 5): three UAVs on mutually perpendicular paths.
# One flies along x, one along y, one along z; all three straight lines cross the centre
# point (0, 0, 2) at the same moment (t = T/2), so the straight-line plan collides.
name: exp1-perpendicular-3
duration_s: 6.0
step_s: 0.1            # K = 60 steps
avoidance:
  radius_m: 0.5
limits:
  position_min_m: [-4, -4, 0.3]
  position_max_m: [4, 4, 4.0]
  velocity_max_mps: 3.0
  acceleration_max_mps2: 5.0
  jerk_max_mps3: 40.0
vehicles:
  - id: uav_x          # west -> east through the centre
    start_m: [-2.4, 0, 2.0]
    goal_m: [2.4, 0, 2.0]
  - id: uav_y          # south -> north through the centre
    start_m: [0, -2.4, 2.0]
    goal_m: [0, 2.4, 2.0]
  - id: uav_z          # climbs straight up through the centre
    start_m: [0, 0, 0.8]
    goal_m: [0, 0, 3.2]
