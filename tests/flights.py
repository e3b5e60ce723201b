"""Flights that tests of several modules check, each flown once per test process.

A flight through the camera or over MAVLink takes seconds to minutes; where two modules
assert on the same one (same config, same sensor, same pace), they read it from here
instead of flying their own copy. Tests that read a flight of :func:`paper_flight` from
more than one module carry ``pytest.mark.shared_flight(name)`` so that pytest-xdist runs
them on one worker (tests/conftest.py); the session fixtures of tests/conftest.py are
grouped the same way by themselves.

The results are shared, so tests only read them. The tests' ``sitl fly`` flights go
through :func:`fly` (no plots unless asked for).
"""

from __future__ import annotations

import functools
from pathlib import Path

import yaml

from companion.config import load_config
from sitl import fly as sitl_fly
from sitl import sim

CONFIGS = Path(__file__).resolve().parent.parent / "configs"
FIG5 = CONFIGS / "paper_fig5_waypoints.yaml"
FLIGHT_TIMEOUT_S = 180.0
"""Wall-clock bound of one ``sitl fly`` flight: a hang, not a speed target."""
FIG5_FIRST_S = 20.0
"""The first seconds of fig 5 that the lockstep comparisons fly: the first cylinder (250 m
ahead, 100 m detection range, 15 m/s) is met at about 15 s, so they end into the first
avoidance."""


@functools.cache
def paper_flight(name: str, kind: str) -> sim.SimResult:
    """``configs/NAME.yaml`` flown in process (sitl.sim) with the ``kind`` sensor
    (geometric or vision) at the camera's frame rate, so that only the sensor differs
    between the two kinds (a vision sensor runs at the frame rate anyway)."""
    path = CONFIGS / f"{name}.yaml"
    base = load_config(path)
    return sim.run(load_config(path, {"sensor.kind": kind, "sensor.rate_hz": base.camera.frame_rate_hz}))


def fly(config_path: Path, out: Path, **options) -> dict:
    """sitl.fly.fly without trajectory.png and states.png unless ``plots=True``: only
    test_fly_missions' fig 5 reads them, and drawing them costs the test process 0.6-0.8 s
    of CPU a flight, whatever its length (measured: fig 5's 170 s 1.0-1.3 s with them,
    0.4-0.5 s without)."""
    return sitl_fly.fly(config_path, out, **({"plots": False} | options))


def fig5_first_seconds(path: Path, seconds: float = FIG5_FIRST_S) -> Path:
    """Write fig 5 cut to its first ``seconds`` to ``path``; returns it."""
    data = yaml.safe_load(FIG5.read_text())
    data["sim"]["duration_s"] = seconds
    path.write_text(yaml.safe_dump(data))
    return path


def fly_fig5_first_seconds(out: Path, **options) -> dict:
    """``sitl fly`` (lockstep) of :func:`fig5_first_seconds` into ``out``; ``options`` go
    to sitl.fly.fly (e.g. ``signing_key``)."""
    out.mkdir(parents=True, exist_ok=True)
    return fly(fig5_first_seconds(out.parent / f"{out.name}.yaml"), out, timeout_s=FLIGHT_TIMEOUT_S, **options)
