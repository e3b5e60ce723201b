# Paper fig 5: a waypoint path with several cylinders across it; sliding-mode law.
scenario: paper_fig5_waypoints
description: >
  Three legs with four 20 m cylinders on or near the path. Every waypoint must be
  reached, without collision, rejoining the path after each obstacle.
vehicle:
  airspeed_m_s: 15            # paper: V = 15 m/s
  altitude_m: 50              # below the obstacles' 120 m tops, so they are all in play
  initial: {position_ne_m: [-100, 0], heading_deg: 0}
autopilot:
  roll_limit_deg: 50          # paper: open. As fig 4: 50 deg leaves margin over the 43 deg orbit roll
  roll_time_constant_s: 0.3   # paper: open (roll commanded directly). Typical small-airframe roll response
  roll_rate_limit_deg_s: 90   # paper: open. Typical small fixed wing
guidance:
  control_rate_hz: 100        # guidance at the bearing rate (the sliding law's boundary layer needs K T << epsilon)
  law: sliding                # the paper flew fig 5 with the sliding-mode law
  k_per_s: 0.5                # paper
  beta0_rad_s: 0.5            # paper
  rho_hat_min_m: 1.0          # paper
  epsilon_cylinder_deg: 5     # paper: open. Boundary layer of (17): wide enough that roll lag and sampling don't chatter
  epsilon_wall_deg: 25        # paper: open. (22)'s gain bound is ~2x (17)'s; 25 deg keeps it from chattering down to 30 Hz bearings
  eta_d_cylinder_deg: 35      # paper: open. As fig 4: orbit 24.4 m, edge 10 deg inside the half field of view
  eta_d_wall_deg: 30
sensor:
  kind: geometric
  fov_deg: 90                 # paper: open. A common wide-angle MAV camera; must exceed 2 |eta_d|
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
  duration_s: 300
