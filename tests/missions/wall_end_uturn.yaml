# Issue 8 part 4: a U-turn round a wall's real end (tests/test_wall_ends.py).
scenario: wall_end_uturn
description: >
  A 400 m wall runs north along east = 0 and ends at (300, 0). The waypoint lies behind
  it: the aircraft meets the wall, follows it north with the wall on its right, rounds
  the end at the wall standoff r_det sin(eta_d) = 80 sin(30 deg) = 40 m, and turns back
  south to the waypoint.
vehicle:
  airspeed_m_s: 15
  altitude_m: 30
  initial: {position_ne_m: [0, -120], heading_deg: 60}
autopilot:
  roll_limit_deg: 50
  roll_time_constant_s: 0.3
  roll_rate_limit_deg_s: 90
guidance:
  control_rate_hz: 50
  law: sliding
  rho_hat_min_m: 5.0
  epsilon_cylinder_deg: 5
  epsilon_wall_deg: 25
  eta_d_cylinder_deg: 35
  eta_d_wall_deg: 30
sensor:
  kind: geometric
  fov_deg: 90
  detection_range_m: 80
  rate_hz: 30
world:
  obstacles:
    - {type: wall, points_ne_m: [[-100, 0], [300, 0]], height_m: 120}
mission:
  waypoints_ne_m: [[100, 400]]
  waypoint_radius_m: 30
sim:
  duration_s: 150
