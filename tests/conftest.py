"""How the suite spreads over CPU cores (pytest-xdist, ``-n auto --dist loadgroup`` in
pyproject.toml): which tests must share a worker, and which start first.

* **Tests that share a flight share a worker.** A module- or session-scoped fixture of
  this suite (a flight flown once and checked from several sides) is computed once per
  worker that runs a test using it, so every test using it (the same parameter of it)
  goes to one worker: they are put in one ``xdist_group``. So are the tests marked
  ``shared_flight(name)``, which read the same cached flight (tests/flights.py) from
  different modules. Groups join transitively (a test using two shared flights ties
  both groups together).
* **The longest start first.** Each worker takes the next test (or group) in collection
  order; a long flight collected last would run alone at the end while the other core
  idles. :data:`LONGEST_FIRST` moves the modules that fly whole missions (measured with
  ``--durations``) to the front, longest first; the rest keep their order.

Without xdist (``-p no:xdist`` or ``-n 0``) the groups are inert and only the order changes.
"""

from __future__ import annotations

import inspect
from pathlib import Path

import pytest

TESTS = Path(__file__).resolve().parent

LONGEST_FIRST = (
    "test_vision_closed_loop.py",
    "test_fly_missions.py",
    "test_avoid_only.py",
    "test_faults.py",
    "test_sweep.py",
    "test_cylinder_fields.py",
    "test_vision_accuracy.py",
    "test_signing.py",
    "test_app.py",
    "test_wall_ends.py",
)
"""Modules whose tests run longest (whole flights: in process through the camera, or
sitl serve + companion run), longest first: they are collected first. (test_wall_ends,
three camera flights, last: collected in name order it would end the run.)"""

SHARED_SCOPES = ("class", "module", "package", "session")


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers", "shared_flight(name): reads a flight cached under this name (tests/flights.py) that tests "
                   "of other modules read too: all run on one xdist worker, so it is flown once")


def _shared_keys(item: pytest.Item) -> list[str]:
    """What ``item`` shares with other tests: this suite's fixtures above function scope
    (with the parameter it uses) and its shared_flight marks."""
    keys = [f"flight.{mark.args[0]}" for mark in item.iter_markers("shared_flight")]
    info = getattr(item, "_fixtureinfo", None)
    if info is None:
        return keys
    indices = getattr(getattr(item, "callspec", None), "indices", {})
    for name in info.names_closure:
        defs = info.name2fixturedefs.get(name)
        if not defs:
            continue
        fixturedef = defs[-1]
        if fixturedef.scope not in SHARED_SCOPES:
            continue
        try:
            source = Path(inspect.getfile(fixturedef.func)).resolve()
        except TypeError:
            continue
        if TESTS not in source.parents:
            continue  # pytest's own (tmp_path_factory, ...): nothing computed worth sharing
        where = "session" if fixturedef.scope == "session" else item.path.stem
        keys.append(f"{where}.{name}.{indices.get(name, 0)}")  # no "@" or "]": xdist splits node ids on them
    return keys


def _module_rank(item: pytest.Item) -> int:
    name = item.path.name
    return LONGEST_FIRST.index(name) if name in LONGEST_FIRST else len(LONGEST_FIRST)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    items.sort(key=_module_rank)  # stable: the order within a module is kept
    parent: dict[str, str] = {}

    def find(key: str) -> str:
        while parent.setdefault(key, key) != key:
            parent[key] = parent[parent[key]]
            key = parent[key]
        return key

    item_keys = [_shared_keys(item) for item in items]
    for keys in item_keys:
        for key in keys[1:]:
            parent[find(key)] = find(keys[0])
    for item, keys in zip(items, item_keys, strict=True):
        if keys:
            item.add_marker(pytest.mark.xdist_group(find(keys[0])))


@pytest.fixture(scope="session")
def fig5_first_seconds_flight(tmp_path_factory) -> tuple[Path, dict]:
    """(out, result): the first seconds of fig 5 (tests.flights.FIG5_FIRST_S) flown by
    ``sitl fly`` in lockstep, unsigned, with the pymavlink backend: the reference that the
    run-to-run and the signed-flight comparisons fly their second flight against."""
    from tests.flights import fly_fig5_first_seconds

    out = tmp_path_factory.mktemp("fig5_first_seconds") / "plain"
    return out, fly_fig5_first_seconds(out)
