# Issue 11's headline sweep: single cylinders, head-on and offset, geometric bearings.
# `sitl sweep configs/sweeps/single_cylinder.yaml --out out/sweep-cylinder`
name: single_cylinder
base: ../paper_fig4_cylinder.yaml   # its autopilot, guidance and sensor; world, mission and start are the encounter's
encounters: 10000
seed: 1
encounter:
  geometry: {choice: [head_on, offset]}
  radius_m: {uniform: [5, 40]}
  offset_ratio: {uniform: [-1.0, 1.0]}          # offset encounters: centre up to R beside the path
  detection_range_ratio: {uniform: [0.3, 3.0]}  # x the envelope's minimum for the encounter's R, V, roll
parameters:
  vehicle.airspeed_m_s: {uniform: [10, 25]}
  guidance.eta_d_cylinder_deg: {uniform: [20, 40]}
  guidance.law: {choice: [sliding, lyapunov]}
  sensor.rate_hz: 30          # a camera's rate (the base's 100 Hz is the paper's near-continuous bearings)
  guidance.control_rate_hz: 50
report:
  cells: [geometry, law]
  heatmap: [detection_range_ratio, radius_m]
