# Issue 8 part 4: a wall's real end met at 45 deg (tests/test_wall_ends.py).
scenario: wall_end_45
description: >
  A 300 m wall crosses the leg north at 45 deg and ends 30 m past it on the right, at
  (221.2, 21.2). The aircraft meets the end itself (its guided edge is the real end, not
  the virtual obstacle at r_det), rounds it at the wall standoff r_det sin(eta_d) =
  80 sin(30 deg) = 40 m and goes on north to the waypoint.
vehicle:
  airspeed_m_s: 15
  altitude_m: 30
  initial: {position_ne_m: [60, 0], heading_deg: 0}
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
    # Through (200, 0) at 45 deg: 300 m to the south-west, 30 m to the north-east.
    - {type: wall, points_ne_m: [[-12.1, -212.1], [221.2, 21.2]], height_m: 120}
mission:
  waypoints_ne_m: [[400, 0]]
  waypoint_radius_m: 30
sim:
  duration_s: 60
