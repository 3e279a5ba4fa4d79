# Seed report, section 6 (Figure 13): the failure case. No two straight-line baselines come
# within R of each other (two opposite lanes 4 m apart at z = 1.5, and a third vehicle crossing
# over both of them 2 m higher), so the straight lines are already safe and optimal. The seed's
# implementation returned odd, suboptimal paths here; a correct planner returns the straight
# lines (minimum acceleration effort, no separation constraint active).
name: non-intersecting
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
  - id: uav_south      # east-bound lane, y = -2
    start_m: [-3, -2, 1.5]
    goal_m: [3, -2, 1.5]
  - id: uav_north      # west-bound lane, y = +2
    start_m: [3, 2, 1.5]
    goal_m: [-3, 2, 1.5]
  - id: uav_high       # north-bound at z = 3.5, passes 2 m above both lanes
    start_m: [0.5, -3, 3.5]
    goal_m: [-0.5, 3, 3.5]
