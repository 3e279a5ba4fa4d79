# A three-vehicle show for real SITL instances (docs/sitl.md): three vehicles take off from a
# line, fly three formations and land from the last, flat.
#   1. triangle: an equilateral triangle of side 3 m at 3 m (held 2 s);
#   2. column: the three stacked 1.5 m apart above the origin, assigned fixed (held 1 s);
#   3. swap: the start line reversed at 2 m: vehicle i takes the point opposite its start, so
#      the outer two cross (held 2 s).
# The origin is the PX4 SIH default home; start each SITL instance below its start point
# (docs/sitl.md prints the homes).
name: sitl-show-3
step_s: 0.1
avoidance:
  radius_m: 1.0
limits:
  position_min_m: [-5, -5, 0.5]
  position_max_m: [5, 5, 6.0]
  velocity_max_mps: 2.0
  acceleration_max_mps2: 2.0
  jerk_max_mps3: 20.0
origin: {lat_deg: 47.397742, lon_deg: 8.545594, alt_m: 488.0}
vehicles:
  - {id: uav1, start_m: [-2.0, -2.0, 1.5]}
  - {id: uav2, start_m: [0.0, -2.0, 1.5]}
  - {id: uav3, start_m: [2.0, -2.0, 1.5]}
formations:
  - name: triangle
    transition_s: 6.0
    hold_s: 2.0
    points_m:
      - [-1.5, -0.87, 3.0]
      - [1.5, -0.87, 3.0]
      - [0.0, 1.73, 3.0]
  - name: column
    transition_s: 6.0
    hold_s: 1.0
    assign: fixed
    points_m:
      - [0.0, 0.0, 1.5]
      - [0.0, 0.0, 3.0]
      - [0.0, 0.0, 4.5]
  - name: swap
    transition_s: 8.0
    hold_s: 2.0
    assign: fixed
    points_m:
      - [2.0, 0.0, 2.0]
      - [0.0, 0.0, 2.0]
      - [-2.0, 0.0, 2.0]
