# Walls at angles and wall ends (issue 11): a straight wall crossing the path at 20-160 deg,
# its near end from 150 m short of the path (a wall end passed on the left) to 150 m past it.
# `sitl sweep configs/sweeps/walls.yaml --out out/sweep-walls`
name: walls
base: ../paper_fig6_straight_wall.yaml
encounters: 1000
seed: 2
encounter:
  geometry: wall
  wall_angle_deg: {uniform: [20, 160]}
  wall_end_m: {uniform: [-150, 150]}
  wall_length_m: 300
  detection_range_ratio: {uniform: [0.5, 3.0]}  # x the envelope's head-on wall minimum r_t + V t_d
parameters:
  vehicle.airspeed_m_s: {uniform: [10, 20]}
  guidance.eta_d_wall_deg: {uniform: [20, 40]}
  guidance.law: {choice: [sliding, lyapunov]}
  sensor.rate_hz: 30
  guidance.control_rate_hz: 50
report:
  cells: [law]
  heatmap: [wall_angle_deg, wall_end_m]
