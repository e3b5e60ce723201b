# Issue 8 part 4: an L-shaped wall, its concave corner, then its free end (tests/test_wall_ends.py).
scenario: wall_l_shape
description: >
  Face 1 runs north along east = 0 to the corner (300, 0); face 2 runs west from the
  corner to a free end at (300, -250). The aircraft starts inside the L and heads for a
  waypoint beyond face 1: it follows face 1 north with the wall on its right, follows
  the concave corner into face 2 (never crossing it), follows face 2 west, rounds its
  free end at the wall standoff r_det sin(eta_d) = 80 sin(30 deg) = 40 m and flies on.
vehicle:
  airspeed_m_s: 15
  altitude_m: 30
  initial: {position_ne_m: [0, -150], heading_deg: 45}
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
    - {type: wall, points_ne_m: [[-100, 0], [300, 0], [300, -250]], height_m: 120}
mission:
  waypoints_ne_m: [[500, 200]]
  waypoint_radius_m: 30
sim:
  duration_s: 200
