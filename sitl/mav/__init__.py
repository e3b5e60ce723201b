"""The simulated vehicle's MAVLink side (MAVLink 2, system 1, component 1).

=================  ==============================================================
module             job
=================  ==============================================================
``link``           one connection: open, receive (bad bytes counted), send
``endpoint``       the links, message -> service dispatch, sending, STATUSTEXT, tlog
``telemetry``      messages built from an autopilot snapshot; AUTOPILOT_VERSION
``streams``        per-link stream rates; SET/GET_MESSAGE_INTERVAL, REQUEST_MESSAGE,
                   REQUEST_DATA_STREAM
``commands``       COMMAND_LONG/INT by command id (handlers register), SET_MODE
``params``         PARAM_REQUEST_LIST / READ, PARAM_SET
``control``        SET_ATTITUDE_TARGET, TIMESYNC
``status``         what the autopilot is doing: NAV_CONTROLLER_OUTPUT, targets, RC_CHANNELS,
                   BATTERY_STATUS, the estimator's report
``rc``             RC_CHANNELS_OVERRIDE (the channels and mode switch: sitl.rc)
``mission``        the mission protocol (sitl.mission_protocol) on the links,
                   MISSION_CURRENT / MISSION_ITEM_REACHED, the guided commands
``signing``        MAVLink 2 signing (``--signing-key``, SETUP_SIGNING), refusals counted
=================  ==============================================================

To add a protocol (a mission protocol, message signing): write a service (``messages``
and ``handle(link, msg)``) in its own module here and
``endpoint.register(service)``; its commands go to ``endpoint.commands.register``.
The clock, lockstep and camera are not here: sitl.clock, sitl.camera_feed, and
sitl.vehicle puts them together.
"""
