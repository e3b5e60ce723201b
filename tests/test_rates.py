"""companion.rates without sockets: the halving negotiation and the re-asking of a
stream that a ground station slowed down (the rules the README's "Can a ground station
share the link?" states)."""

from __future__ import annotations

import asyncio

import pytest

from companion.config import parse_config
from companion.link.base import AttitudeSample, LinkError, VehicleTelemetry
from companion.rates import RateKeeper


class Vehicle:
    """Accepts rates up to ``max_hz`` per message; records every request."""

    def __init__(self, max_hz: float) -> None:
        self.telemetry = VehicleTelemetry()
        self.max_hz = max_hz
        self.asked: list[tuple[str, float]] = []

    async def request_rate(self, name: str, rate_hz: float, timeout_s: float) -> str | None:
        self.asked.append((name, rate_hz))
        return None if rate_hz <= self.max_hz + 1e-9 else "DENIED"


def keeper(vehicle: Vehicle, **link) -> tuple[RateKeeper, list[str]]:
    said: list[str] = []
    cfg = parse_config({"scenario": "rates", "mission": {"waypoints_ne_m": [[100.0, 0.0]]}, "link": link})
    return RateKeeper(vehicle, cfg.link, said.append), said  # type: ignore[arg-type]


def test_a_refused_rate_is_halved_until_accepted_and_the_refusals_are_said():
    # GIVEN a vehicle that accepts at most 12 Hz, and a companion asking 40 Hz attitude that
    # can fly on attitude gaps of 250 ms (at least 2 / 0.25 s = 8 Hz)
    vehicle = Vehicle(max_hz=12.0)
    rates, said = keeper(vehicle, attitude_rate_hz=40, max_attitude_gap_ms=250, position_rate_hz=10,
                         airspeed_rate_hz=5)
    asyncio.run(rates.negotiate())
    # THEN ATTITUDE goes 40 -> 20 -> 10 Hz, the others are accepted as asked
    assert [hz for name, hz in vehicle.asked if name == "ATTITUDE"] == [40.0, 20.0, 10.0]
    assert rates.rates_hz == {"ATTITUDE": 10.0, "LOCAL_POSITION_NED": 10.0, "VFR_HUD": 5.0}
    assert said == ["link: ATTITUDE at 10 Hz accepted after refusals (40 Hz: DENIED; 20 Hz: DENIED)"]


def test_no_rate_down_to_the_least_usable_is_a_link_error_naming_the_bound():
    # GIVEN attitude gaps of at most 100 ms: the least usable attitude rate is 2 / 0.1 s = 20 Hz
    vehicle = Vehicle(max_hz=12.0)
    rates, _ = keeper(vehicle, attitude_rate_hz=80, max_attitude_gap_ms=100)
    with pytest.raises(LinkError, match="refused ATTITUDE at every rate from 80 down to 20 Hz"):
        asyncio.run(rates.negotiate())
    assert [hz for _, hz in vehicle.asked] == [80.0, 40.0, 20.0]


def test_a_stream_below_the_fraction_is_asked_again_at_most_every_retry_period():
    async def scenario() -> tuple[list[float], list[str]]:
        vehicle = Vehicle(max_hz=100.0)
        rates, said = keeper(vehicle, attitude_rate_hz=40, min_rate_fraction=0.5, rate_retry_s=1.0)
        tel = vehicle.telemetry
        tel.on_attitude(AttitudeSample(0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
        await rates.negotiate()
        vehicle.asked.clear()
        asked_at = []
        # WHEN ATTITUDE arrives at 4 Hz (a ground station's REQUEST_DATA_STREAM) for 3 s of vehicle time
        for k in range(1, 13):
            tel.on_attitude(AttitudeSample(0.25 * k, 0.0, 0.0, 0.0, 0.0, 0.0))
            n = len(vehicle.asked)
            await rates.check()
            if ("ATTITUDE", 40.0) in vehicle.asked[n:]:
                asked_at.append(tel.time_s)
        return asked_at, said

    asked_at, said = asyncio.run(scenario())
    # THEN it is asked again once per rate_retry_s of vehicle time (1 s), and said each time
    # (the other two streams never came here: they are asked again too)
    assert asked_at == [1.0, 2.0, 3.0]
    attitude = [text for text in said if "ATTITUDE" in text]
    assert len(attitude) == 3 and "ATTITUDE arrives at 4 Hz, below the 40 Hz the vehicle accepted" in attitude[0]
