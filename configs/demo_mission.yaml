# A realistic demo: three legs with cylinders on them and a wall across the last leg,
# flown with the bearing-only law on a 30 fps camera-rate sensor and a 0.3 s roll lag.
scenario: demo_mission
description: >
  Survey-style mission over a small site: trees/poles (cylinders) on the first two legs
  and a building wall across the last one. Bearing-only sliding-mode guidance.
vehicle:
  airspeed_m_s: 15
  altitude_m: 40
  initial: {position_ne_m: [0, 0], heading_deg: 0}
autopilot:
  profile: ardupilot
  roll_limit_deg: 50
  roll_time_constant_s: 0.3
  roll_rate_limit_deg_s: 90
  guided_timeout_s: 3
  # To fly the roll response measured on ArduPlane in issue 7 (about 0.65 s late, 9.5 %
  # overshoot) instead of the 0.3 s first-order lag:
  # roll_response: second_order
  # roll_natural_frequency_rad_s: 1.85
  # roll_damping_ratio: 0.6
guidance:
  control_rate_hz: 50
  law: sliding
  k_per_s: 0.5
  beta0_rad_s: 0.5
  rho_hat_min_m: 5.0          # the closest edge range the guarantee must cover; 1 m (the paper's) makes (17) bang-bang at 30 Hz
  epsilon_cylinder_deg: 5
  epsilon_wall_deg: 25
  eta_d_cylinder_deg: 35
  eta_d_wall_deg: 30
sensor:
  kind: vision                # the camera and the OpenCV pipeline (sitl fly always uses them)
  fov_deg: 90
  detection_range_m: 90
  rate_hz: 30
camera:
  width_px: 640
  height_px: 480
  frame_rate_hz: 30
world:
  obstacles:
    - {type: cylinder, center_ne_m: [220, 4], radius_m: 18, height_m: 60}
    - {type: cylinder, center_ne_m: [450, -6], radius_m: 25, height_m: 70}
    - {type: cylinder, center_ne_m: [700, 240], radius_m: 20, height_m: 60}
    - {type: wall, points_ne_m: [[400, 620], [250, 380]], height_m: 80}
mission:
  waypoints_ne_m: [[700, 0], [700, 530], [0, 300]]
  waypoint_radius_m: 30
  end_action: orbit
sim:
  duration_s: 260
