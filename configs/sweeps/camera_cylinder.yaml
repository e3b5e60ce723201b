# Single cylinders through the camera (issue 11): rendered frames and the OpenCV pipeline
# in process, bearing-only law. About 1-3 s an encounter on one core.
# `sitl sweep configs/sweeps/camera_cylinder.yaml --out out/sweep-camera`
name: camera_cylinder
base: ../paper_fig4_cylinder.yaml
encounters: 500
seed: 3
timeout_s: 600
chunk_size: 5
encounter:
  geometry: {choice: [head_on, offset]}
  radius_m: {uniform: [10, 40]}
  offset_ratio: {uniform: [-1.0, 1.0]}
  detection_range_ratio: {uniform: [0.5, 3.0]}
parameters:
  sensor.kind: vision
  vehicle.airspeed_m_s: {uniform: [10, 20]}
  guidance.eta_d_cylinder_deg: {uniform: [20, 35]}
  guidance.law: sliding
  guidance.control_rate_hz: 30
report:
  cells: [geometry]
  heatmap: [detection_range_ratio, radius_m]
