# Seed report, section 5 (Figures 10-12): the radius-of-avoidance study. The same four-vehicle
# crossing is planned with R = 0.5, 1.5 and 2.5 m (radius_0.5/1.5/2.5.yaml differ only in
# avoidance.radius_m and name). Two X patterns cross at the centre; starts and goals are at
# least 3 m apart, so they are valid for every R in the study, and the box leaves room to
# spread out (also vertically) as R grows.
name: radius-0.5
duration_s: 8.0
step_s: 0.1
avoidance:
  radius_m: 0.5
limits:
  position_min_m: [-6, -6, 0.3]
  position_max_m: [6, 6, 5.0]
  velocity_max_mps: 3.0
  acceleration_max_mps2: 5.0
  jerk_max_mps3: 40.0
vehicles:
  - id: uav1
    start_m: [-4, -1.5, 2.0]
    goal_m: [4, 1.5, 2.0]
  - id: uav2
    start_m: [-4, 1.5, 2.0]
    goal_m: [4, -1.5, 2.0]
  - id: uav3
    start_m: [-1.5, -4, 2.0]
    goal_m: [1.5, 4, 2.0]
  - id: uav4
    start_m: [1.5, -4, 2.0]
    goal_m: [-1.5, 4, 2.0]
