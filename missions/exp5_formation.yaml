# Seed report, Experiment 5 (Figure 9): formation flight. Seven UAVs fly forward (+x) in a
# line abreast (1 m apart along y, z = 2) and arrive in a V (chevron) pointing forward, the
# lead at the apex, 0.9 m lateral and 0.8 m longitudinal spacing between neighbours. The
# outer vehicles also climb a little so the V is stepped in height.
name: exp5-formation-line-to-v
duration_s: 8.0
step_s: 0.1
avoidance:
  radius_m: 0.5
limits:
  position_min_m: [-4, -5, 0.3]
  position_max_m: [4, 5, 4.0]
  velocity_max_mps: 3.0
  acceleration_max_mps2: 5.0
  jerk_max_mps3: 40.0
vehicles:
  - id: lead
    start_m: [-2.5, 0, 2.0]
    goal_m: [2.5, 0, 2.0]
  - id: left1
    start_m: [-2.5, 1, 2.0]
    goal_m: [1.7, 0.9, 2.1]
  - id: right1
    start_m: [-2.5, -1, 2.0]
    goal_m: [1.7, -0.9, 2.1]
  - id: left2
    start_m: [-2.5, 2, 2.0]
    goal_m: [0.9, 1.8, 2.2]
  - id: right2
    start_m: [-2.5, -2, 2.0]
    goal_m: [0.9, -1.8, 2.2]
  - id: left3
    start_m: [-2.5, 3, 2.0]
    goal_m: [0.1, 2.7, 2.3]
  - id: right3
    start_m: [-2.5, -3, 2.0]
    goal_m: [0.1, -2.7, 2.3]
