# Paper fig 5: a waypoint path with several cylinders across it; sliding-mode law.
scenario: paper_fig5_waypoints
description: >
  Three legs with four 20 m cylinders on or near the path. Every waypoint must be
  reached, without collision, rejoining the path after each obstacle.
vehicle:
  airspeed_m_s: 15            # paper: V = 15 m/s
  altitude_m: 50
  initial: {position_ne_m: [-100, 0], heading_deg: 0}
autopilot:
  roll_limit_deg: 50          # as fig 4
  roll_time_constant_s: 0.3
  roll_rate_limit_deg_s: 90
guidance:
  law: sliding                # the paper flew fig 5 with the sliding-mode law
  k_per_s: 0.5                # paper
  beta0_rad_s: 0.5            # paper
  rho_hat_min_m: 1.0          # paper
  epsilon_cylinder_deg: 5      # paper: open. Boundary layer of (17): wide enough that roll lag and sampling don't chatter
  epsilon_wall_deg: 25         # paper: open. (22)'s gain bound is ~2x (17)'s; 25 deg keeps it from chattering down to 30 Hz bearings
  eta_d_cylinder_deg: 35      # as fig 4
  eta_d_wall_deg: 30
sensor:
  kind: geometric
  fov_deg: 90
  detection_range_m: 100
  rate_hz: 100                # paper: continuous time. 100 Hz bearings ~ continuous; vision runs use the 30 fps camera
world:
  obstacles:
    - {type: cylinder, center_ne_m: [250, 5], radius_m: 20, height_m: 120}
    - {type: cylinder, center_ne_m: [700, -8], radius_m: 20, height_m: 120}
    - {type: cylinder, center_ne_m: [900, 330], radius_m: 20, height_m: 120}
    - {type: cylinder, center_ne_m: [1300, 600], radius_m: 20, height_m: 120}
mission:
  waypoints_ne_m: [[900, 0], [900, 600], [1600, 600]]
  waypoint_radius_m: 30
sim:
  control_rate_hz: 100        # guidance at the bearing rate (the sliding law's boundary layer needs K T << epsilon)
  duration_s: 300
