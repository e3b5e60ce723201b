"""The parameter protocol: PARAM_REQUEST_LIST, PARAM_REQUEST_READ, PARAM_SET.

Each is answered by PARAM_VALUE with the value in force, typed: MAV_PARAM_TYPE_REAL32, or
INT8/16/32 for an integer parameter (the system id), whose float field carries the value
cast (ArduPilot) or the integer's bytes (PX4, PARAM_ENCODE_BYTEWISE), as each autopilot
sends it; PARAM_SET is decoded the same way. The parameters and their limits are
sitl.parameters'; a refused PARAM_SET leaves the value unchanged, echoes it and says why in
a STATUSTEXT; an unknown name or index is a STATUSTEXT, not silence.
"""

from __future__ import annotations

import struct
from typing import TYPE_CHECKING

from sitl.mav.link import MAV, Link, addressed_to_us
from sitl.parameters import Param

if TYPE_CHECKING:
    from sitl.mav.endpoint import MavlinkEndpoint


_INT_TYPES = {8: MAV.MAV_PARAM_TYPE_INT8, 16: MAV.MAV_PARAM_TYPE_INT16, 32: MAV.MAV_PARAM_TYPE_INT32}


def encode_value(param: Param, bytewise: bool) -> tuple[float, int]:
    """(param_value, param_type) of a PARAM_VALUE for this parameter."""
    if not param.int_bits:
        return param.value, MAV.MAV_PARAM_TYPE_REAL32
    if bytewise:
        return struct.unpack("<f", struct.pack("<i", int(param.value)))[0], _INT_TYPES[param.int_bits]
    return float(int(param.value)), _INT_TYPES[param.int_bits]


def decode_value(param: Param, raw: float, bytewise: bool) -> float:
    """The value a PARAM_SET's float field stands for, for this parameter."""
    if param.int_bits and bytewise:
        return float(struct.unpack("<i", struct.pack("<f", raw))[0])
    return raw


def param_name(raw) -> str:
    """A param_id field (16 chars, NUL-padded, bytes or str) as a name."""
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return raw.split("\x00", 1)[0].strip()


class Params:
    messages = ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET")

    def __init__(self, endpoint: MavlinkEndpoint):
        self._endpoint = endpoint
        self._autopilot = endpoint.autopilot

    def handle(self, link: Link, msg) -> None:
        if not addressed_to_us(msg):
            return
        kind = msg.get_type()
        if kind == "PARAM_REQUEST_LIST":
            for i in range(len(self._autopilot.params)):
                self._value(link, i)
        elif kind == "PARAM_REQUEST_READ":
            self._read(link, msg)
        else:
            self._set(link, msg)

    def _value(self, link: Link, index: int) -> None:
        params = self._autopilot.params
        p = params.by_index(index)
        if p is not None:
            value, kind = encode_value(p, self._autopilot.profile.params_bytewise)
            self._endpoint.send(link, MAV.MAVLink_param_value_message(p.name.encode(), value, kind, len(params), index))

    def _read(self, link: Link, msg) -> None:
        params = self._autopilot.params
        if msg.param_index >= 0:
            if params.by_index(msg.param_index) is None:
                self._warn(f"PARAM_REQUEST_READ: no parameter index {msg.param_index}")
                return
            self._value(link, msg.param_index)
            return
        name = param_name(msg.param_id)
        if params.get(name) is None:
            self._warn(f"PARAM_REQUEST_READ: no parameter {name!r}")
            return
        self._value(link, params.index(name))

    def _set(self, link: Link, msg) -> None:
        name = param_name(msg.param_id)
        param = self._autopilot.params.get(name)
        if param is None:
            self._warn(f"PARAM_SET: no parameter {name!r}")
            return
        self._autopilot.set_param(name, decode_value(param, msg.param_value, self._autopilot.profile.params_bytewise))
        self._value(link, self._autopilot.params.index(name))

    def _warn(self, text: str) -> None:
        self._endpoint.statustext(MAV.MAV_SEVERITY_WARNING, text)
