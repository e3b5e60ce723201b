# Paper fig 4: a single cylindrical obstacle (R = 20 m). Both laws settle on the orbit
# R / cos(eta_d) (= R sqrt(1 + tan^2 eta_d), eq. below (18) and fig 3).
scenario: paper_fig4_cylinder
description: >
  Single 20 m cylinder. The only waypoint is the cylinder's centre, so the direction to
  the waypoint is never clear of the obstacle and the aircraft keeps avoiding: it settles
  on the orbit R / cos(eta_d), as in the paper's fig 4.
vehicle:
  airspeed_m_s: 15            # paper: V = 15 m/s
  altitude_m: 50              # below the obstacles' 120 m tops, so they are all in play
  initial: {position_ne_m: [-250, 0], heading_deg: 0}
autopilot:
  profile: ardupilot
  roll_limit_deg: 50          # paper: open. As fig 4: 50 deg leaves margin over the 43 deg orbit roll
  roll_time_constant_s: 0.3   # paper: open (roll commanded directly). Typical small-airframe roll response
  roll_rate_limit_deg_s: 90   # paper: open. Typical small fixed wing
guidance:
  control_rate_hz: 100        # guidance at the bearing rate (the sliding law's boundary layer needs K T << epsilon)
  law: sliding                # `sitl sim --law lyapunov` flies eq (14) instead
  k_per_s: 0.5                # paper: k = 0.5
  beta0_rad_s: 0.5            # paper: beta0 = 0.5
  rho_hat_min_m: 1.0          # paper: rho_hat_min = 1 m
  epsilon_cylinder_deg: 5     # paper: open. Boundary layer of (17): wide enough that roll lag and sampling don't chatter
  epsilon_wall_deg: 25        # paper: open. (22)'s gain bound is ~2x (17)'s; 25 deg keeps it from chattering down to 30 Hz bearings
  eta_d_cylinder_deg: 35      # paper: open. As fig 4: orbit 24.4 m, edge 10 deg inside the half field of view
  eta_d_wall_deg: 30
sensor:
  kind: geometric             # the paper's simulations used geometric bearings
  fov_deg: 90                 # paper: open. A common wide-angle MAV camera; must exceed 2 |eta_d|
  detection_range_m: 100      # paper: open. Well above the 27.3 m guarantee minimum (companion/envelope.py)
  rate_hz: 100                # paper: continuous time. 100 Hz bearings ~ continuous; vision runs use the 30 fps camera
world:
  obstacles:
    - {type: cylinder, center_ne_m: [0, 10], radius_m: 20, height_m: 120}# paper: R = 20 m
mission:
  waypoints_ne_m: [[0, 10]]
  waypoint_radius_m: 5        # the waypoint is inside the obstacle: never "reached"
sim:
  duration_s: 120
