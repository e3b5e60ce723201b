"""The companion's I/O with the autopilot and the SITL's camera stream.

* :mod:`companion.link.base`: the one interface the app flies through
  (:class:`~companion.link.base.VehicleLink`) and the data it carries.
* :mod:`companion.link.telemetry`: what the vehicle reported, as the app reads it, built
  on :mod:`companion.link.history` (sample histories, interpolation at a frame's time)
  and :mod:`companion.link.freshness` (clock jumps, staleness, message rates).
* :mod:`companion.link.mavlink`: the pymavlink backend (ArduPlane GUIDED roll-only
  targets, PX4 OFFBOARD attitude + thrust).
* :mod:`companion.link.mavsdk_backend`: the MAVSDK backend (mavsdk 4.x native binding)
  for PX4 offboard.
* :mod:`companion.link.framing`: the SITL frame stream's wire format (pure).
* :mod:`companion.link.frame_stream`: the frame stream as a camera source.

Importing this package imports neither pymavlink nor mavsdk: each backend is imported
when it is chosen.
"""
