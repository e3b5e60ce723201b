# A straight wall across the first leg, followed to its end (MAVLink tests).
scenario: mavlink_wall_crossing
description: >
  A 400 m straight wall at 45 deg crosses the leg to the waypoint; the aircraft follows
  it (bearing-only law (22)) to its end and goes on to the waypoint.
vehicle:
  airspeed_m_s: 15
  altitude_m: 50
  initial: {position_ne_m: [0, 0], heading_deg: 0}
autopilot:
  roll_limit_deg: 50
  roll_time_constant_s: 0.3
  roll_rate_limit_deg_s: 90
guidance:
  control_rate_hz: 100
  law: sliding
  epsilon_cylinder_deg: 5
  epsilon_wall_deg: 10
  eta_d_wall_deg: 30
sensor:
  fov_deg: 90
  detection_range_m: 100
world:
  obstacles:
    - {type: wall, points_ne_m: [[193.9, -106.1], [476.8, 176.8]], height_m: 120}
mission:
  waypoints_ne_m: [[800, 300]]
  waypoint_radius_m: 30
sim:
  duration_s: 120
