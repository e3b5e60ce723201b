# Paper fig 6: a straight wall at psi_w = 60 deg. psi -> psi_w, eta_hat -> eta_d, and a
# steady standoff r_det sin(eta_d) (DESIGN.md's measurable virtual obstacle).
scenario: paper_fig6_straight_wall
description: >
  A long straight wall running at 60 deg crosses the initial track. The waypoint lies
  behind the wall, so the aircraft keeps following it: heading 60 deg, standoff
  r_det sin(eta_d) = 80 sin(30 deg) = 40 m.
vehicle:
  airspeed_m_s: 15            # paper: V = 15 m/s
  altitude_m: 50              # below the obstacles' 120 m tops, so they are all in play
  initial: {position_ne_m: [0, 0], heading_deg: 0}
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
  eta_d_wall_deg: 30          # paper: open. Standoff r_det sin(30 deg) = half the detection range
sensor:
  kind: geometric
  fov_deg: 90                 # paper: open. A common wide-angle MAV camera; must exceed 2 |eta_d|
  detection_range_m: 80       # paper: open. Above the 32.4 m wall guarantee minimum (companion/envelope.py)
  rate_hz: 100                # paper: continuous time. 100 Hz bearings ~ continuous; vision runs use the 30 fps camera
world:
  obstacles:
    # Through (150, 0) at 60 deg: from 600 m before that point to 2000 m after it.
    - {type: wall, points_ne_m: [[-150, -519.6], [1150, 1732.1]], height_m: 120}
mission:
  waypoints_ne_m: [[500, -100]]
sim:
  duration_s: 120
