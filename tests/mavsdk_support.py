"""MAVSDK (mavsdk 4.x) as a ground station against ``sitl serve``, shared by the MAVSDK tests.

MAVSDK keeps its own time, so these waits are bounded by :data:`mavlink_support.HANG_S`
only: they end on the event, or fail on a real hang.
"""

from __future__ import annotations

import asyncio

from mavsdk import ComponentType
from mavsdk.asyncio import Configuration, Mavsdk

from tests.mavlink_support import HANG_S


async def first(stream, where=lambda x: True, timeout_s: float = HANG_S):
    """The first item of a MAVSDK stream for which ``where`` holds."""
    async def scan():
        async for item in stream:
            if where(item):
                return item
    return await asyncio.wait_for(scan(), timeout_s)


async def connect(port: int):
    """(mavsdk, system): a ground-station MAVSDK listening on 127.0.0.1:port, and the SITL it found."""
    mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    await mavsdk.add_any_connection(f"udpin://127.0.0.1:{port}")
    system = await mavsdk.first_autopilot(timeout_s=HANG_S)
    assert system is not None, "MAVSDK did not find the SITL"
    return mavsdk, system
