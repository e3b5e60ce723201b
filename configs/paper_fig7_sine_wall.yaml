# Paper fig 7: a sinusoidal wall, followed at a safe distance.
scenario: paper_fig7_sine_wall
description: >
  A sinusoidal wall (amplitude 20 m, wavelength 300 m) along the north axis, 60 m to the
  west of the start. The waypoint is behind the wall, so the aircraft follows it.
vehicle:
  airspeed_m_s: 15            # paper: V = 15 m/s
  altitude_m: 50              # below the obstacles' 120 m tops, so they are all in play
  initial: {position_ne_m: [0, 0], heading_deg: -20}
autopilot:
  roll_limit_deg: 50          # paper: open. As fig 4: 50 deg leaves margin over the 43 deg orbit roll
  roll_time_constant_s: 0.3   # paper: open (roll commanded directly). Typical small-airframe roll response
  roll_rate_limit_deg_s: 90   # paper: open. Typical small fixed wing
guidance:
  control_rate_hz: 100        # guidance at the bearing rate (the sliding law's boundary layer needs K T << epsilon)
  law: sliding
  k_per_s: 0.5                # paper
  beta0_rad_s: 0.5            # paper
  rho_hat_min_m: 1.0          # paper
  epsilon_cylinder_deg: 5     # paper: open. Boundary layer of (17): wide enough that roll lag and sampling don't chatter
  epsilon_wall_deg: 25        # paper: open. (22)'s gain bound is ~2x (17)'s; 25 deg keeps it from chattering down to 30 Hz bearings
  eta_d_cylinder_deg: 35      # paper: open. As fig 4: orbit 24.4 m, edge 10 deg inside the half field of view
  eta_d_wall_deg: 30          # as fig 6
sensor:
  kind: geometric
  fov_deg: 90                 # paper: open. A common wide-angle MAV camera; must exceed 2 |eta_d|
  detection_range_m: 80       # as fig 6
  rate_hz: 100                # paper: continuous time. 100 Hz bearings ~ continuous; vision runs use the 30 fps camera
world:
  obstacles:
    - {type: sine_wall, start_ne_m: [-100, -60], direction_deg: 0, length_m: 2200,
       amplitude_m: 20, wavelength_m: 300, height_m: 120}
mission:
  waypoints_ne_m: [[2000, -300]]
sim:
  duration_s: 120
