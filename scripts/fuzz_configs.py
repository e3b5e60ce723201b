#!/usr/bin/env python3
"""Fuzz the commands that read a mission file: no input may end in a Python traceback.

    .venv/bin/python scripts/fuzz_configs.py [--cases N] [--seed S] [--subprocess K]

Mutates the shipped configs (configs/*.yaml) and runs each mutated file through the three
commands that load one, ``sitl sim``, ``sitl serve`` and ``companion run``, and counts
how each run ended:

* ``error``: exit status 2 and every stderr line is ``error: <the file>: ...`` (a clear
  message naming the file: what a bad file must give);
* ``ran``: the file was valid and the command did its job (0), or ``companion run``
  found no vehicle (1, it is given none);
* ``traceback``: an exception escaped (the bug this script hunts), with its type;
* ``unclear``: exit status 2 but stderr is not one ``error: FILE: ...`` line per problem;
* ``killed``: out of memory (each run is limited to 4 GB of address space) or over 30 s.

Mutations, each on one random place of one config: a leaf replaced by a huge, tiny,
negative, NaN-string, wrong-type, 5000-digit or 1000-deep nested value; a key deleted; an
unknown key added; plus the cases issue 9 measured (start position 1e308, YAML nested 1000
deep in ``world`` and in ``description``, a 5000-digit seed, a 1e308 m sine wall, a hugely
negative cylinder centre) and oversize files. ``sim.duration_s`` is first set to 3 s (a
mutation may still change it) so that valid files fly briefly; ``sitl serve`` runs 0.5 s
of vehicle time, ``companion run`` waits 0.3 s for a vehicle that is not there.

Runs are forked from this process after the imports (fast); ``--subprocess K`` also runs
K of the cases through the real command line (``python -m sitl.cli ...``) and checks
that they end the same way.
"""

from __future__ import annotations

import argparse
import collections
import copy
import os
import random
import resource
import signal
import subprocess
import sys
import tempfile
import time
import traceback
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parent.parent
CONFIGS = sorted((ROOT / "configs").glob("*.yaml"))
RUN_TIMEOUT_S = 30.0
MEMORY_LIMIT_BYTES = 4 << 30
DEEP = 1000
RAW = "@@RAW@@"
"""Placeholder dumped in place of a value whose YAML text is written raw (deep nesting, long digits)."""

# Values a leaf is replaced by. Raw YAML text (RAW_VALUES) is spliced in after dumping.
VALUES: list[object] = [1e308, -1e308, 1e12, -1e12, 1e6, -1e6, 0, -1, 1e-300, "nan", ".nan", "1e400",
                        True, None, "text", [], {}, [1, 2, 3], {"a": 1}, 2**64, -(2**63)]
RAW_VALUES = ["[" * DEEP + "]" * DEEP, "{a: " * DEEP + "1" + "}" * DEEP, "9" * 5000, "-" + "7" * 5000,
              ".inf", "-.inf", ".nan"]


def leaves(node, path=()):
    """Every place in the parsed config: (path, value), containers included."""
    yield path, node
    if isinstance(node, dict):
        for k, v in node.items():
            yield from leaves(v, path + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from leaves(v, path + (i,))


def _parent(data, path):
    node = data
    for key in path[:-1]:
        node = node[key]
    return node


def _dump(data, raw: str | None) -> str:
    text = yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=1 << 20)
    return text if raw is None else text.replace(f"'{RAW}'", raw).replace(RAW, raw)


def targeted_cases() -> list[tuple[str, str, str]]:
    """The cases issue 9 measured, plus oversize files: (config name, what, YAML text)."""
    by_name = {p.name: yaml.safe_load(p.read_text()) for p in CONFIGS}
    out = []

    def case(name, what, mutate, raw=None):
        data = copy.deepcopy(by_name[name])
        data.setdefault("sim", {})["duration_s"] = 3
        mutate(data)
        out.append((name, what, _dump(data, raw)))

    case("paper_fig5_waypoints.yaml", "start position 1e308",
         lambda d: d["vehicle"]["initial"].__setitem__("position_ne_m", [1e308, 0]))
    case("paper_fig4_cylinder.yaml", "world nested 1000 deep", lambda d: d.__setitem__("world", RAW),
         raw="[" * DEEP + "]" * DEEP)
    case("demo_mission.yaml", "description nested 1000 deep", lambda d: d.__setitem__("description", RAW),
         raw="{a: " * DEEP + "1" + "}" * DEEP)
    case("paper_fig5_waypoints.yaml", "5000-digit seed", lambda d: d.setdefault("sensor", {}).__setitem__("seed", RAW),
         raw="1" * 5000)
    case("paper_fig7_sine_wall.yaml", "1e308 m sine wall",
         lambda d: d["world"]["obstacles"][0].__setitem__("length_m", 1e308))
    case("paper_fig4_cylinder.yaml", "cylinder centre -1e300",
         lambda d: d["world"]["obstacles"][0].__setitem__("center_ne_m", [-1e300, -1e300]))
    case("paper_fig7_sine_wall.yaml", "sine wall crinkled at 1 mm",
         lambda d: d["world"]["obstacles"][0].update(amplitude_m=1000.0, wavelength_m=0.001))
    case("paper_fig5_waypoints.yaml", "home at the pole", lambda d: d.__setitem__("home", {"lat_deg": 90.0}))
    case("paper_fig5_waypoints.yaml", "home 1e12 m above sea level",
         lambda d: d.__setitem__("home", {"alt_amsl_m": 1e12}))
    laughs = "anchors: [&a0 [1, 1, 1, 1, 1, 1, 1, 1], " + ", ".join(
        f"&a{i} [{', '.join([f'*a{i - 1}'] * 8)}]" for i in range(1, 12)) + "]\ndescription: *a11\n"
    case("paper_fig4_cylinder.yaml", "billion laughs (8^12 values through aliases)",
         lambda d: d.pop("description", None))
    out[-1] = (out[-1][0], out[-1][1], laughs + out[-1][2])
    case("paper_fig6_straight_wall.yaml", "20 MB of comments", lambda d: None)
    out[-1] = (out[-1][0], out[-1][1], out[-1][2] + ("# " + "x" * 98 + "\n") * 200_000)
    return out


def random_case(rng: random.Random) -> tuple[str, str, str]:
    path = rng.choice(CONFIGS)
    data = yaml.safe_load(path.read_text())
    data.setdefault("sim", {})["duration_s"] = 3
    places = [p for p, _ in leaves(data) if p]
    where = rng.choice(places)
    parent = _parent(data, where)
    key = where[-1]
    kind = rng.random()
    raw = None
    if kind < 0.6:
        value = rng.choice(VALUES)
        parent[key] = value
        what = f"{'.'.join(map(str, where))} = {value!r}"[:80]
    elif kind < 0.8:
        raw = rng.choice(RAW_VALUES)
        parent[key] = RAW
        what = f"{'.'.join(map(str, where))} = {raw[:12]}... ({len(raw)} chars)"
    elif kind < 0.9:
        del parent[key]
        what = f"delete {'.'.join(map(str, where))}"
    else:
        target = parent[key] if isinstance(parent[key], dict) else parent if isinstance(parent, dict) else data
        target["surprise_key"] = rng.choice(VALUES)
        what = f"add a key near {'.'.join(map(str, where))}"
    return path.name, what, _dump(data, raw)


def commands(path: Path, out: Path) -> dict[str, list[str]]:
    return {
        "sitl sim": ["sitl", "sim", str(path), "--out", str(out)],
        "sitl serve": ["sitl", "serve", str(path), "--mavlink", "udpin:127.0.0.1:0", "--camera-port", "0",
                       "--no-mjpeg", "--duration", "0.5", "--speedup", "50"],
        "companion run": ["companion", "run", str(path), "--connect", "udpout:127.0.0.1:9",
                          "--camera", "tcp://127.0.0.1:9", "--wait-vehicle", "0.3"],
    }


def _main_of(program: str):
    if program == "sitl":
        from sitl.cli import main
    else:
        from companion.cli import main
    return main


def run_forked(argv: list[str], log: Path) -> tuple[int | None, str]:
    """Run one command in a forked child (stdout/stderr to ``log``); (exit status or None if
    killed, stderr text). An escaping exception prints its traceback, as Python would."""
    main = _main_of(argv[0])
    pid = os.fork()
    if pid == 0:  # the child: never returns
        status = 1
        try:
            resource.setrlimit(resource.RLIMIT_AS, (MEMORY_LIMIT_BYTES, MEMORY_LIMIT_BYTES))
            fd = os.open(log, os.O_WRONLY | os.O_CREAT | os.O_TRUNC)
            os.dup2(fd, 1)
            os.dup2(fd, 2)
            sys.stdout = os.fdopen(1, "w", buffering=1)
            sys.stderr = os.fdopen(2, "w", buffering=1, errors="backslashreplace")
            try:
                status = main(argv[1:])
            except SystemExit as exc:
                status = exc.code if isinstance(exc.code, int) else 1
            except BaseException:  # noqa: BLE001 - the fuzz counts every traceback, whatever it is
                traceback.print_exc()
                status = 1
            sys.stdout.flush()
            sys.stderr.flush()
        finally:
            os._exit(status if isinstance(status, int) else 1)
    deadline = time.monotonic() + RUN_TIMEOUT_S
    while True:
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            break
        if time.monotonic() > deadline:
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
            return None, log.read_text(errors="replace")
        time.sleep(0.01)
    code = os.waitstatus_to_exitcode(status)
    return (code if code >= 0 else None), log.read_text(errors="replace")


def run_subprocess(argv: list[str], log: Path) -> tuple[int | None, str]:
    module = "sitl.cli" if argv[0] == "sitl" else "companion.cli"
    env = dict(os.environ, MAVLINK20="1", PYTHONPATH=str(ROOT))
    try:
        proc = subprocess.run([sys.executable, "-m", module, *argv[1:]], capture_output=True, text=True,
                              env=env, timeout=RUN_TIMEOUT_S,
                              preexec_fn=lambda: resource.setrlimit(resource.RLIMIT_AS, (MEMORY_LIMIT_BYTES,) * 2))
    except subprocess.TimeoutExpired:
        return None, ""
    return (proc.returncode if proc.returncode >= 0 else None), proc.stdout + proc.stderr


def classify(command: str, code: int | None, output: str, path: Path) -> str:
    if code is None:
        return "killed"
    if "Traceback (most recent call last)" in output:
        last = [line for line in output.splitlines() if line and not line.startswith(" ")][-1]
        return "traceback " + last.split(":")[0]
    if code == 2:
        errors = [line for line in output.splitlines() if line.startswith("error: ")]
        named = errors and all(line.startswith(f"error: {path}: ") for line in errors)
        return "error" if named else "unclear"
    if code == 0 or (code == 1 and command == "companion run"):
        return "ran"
    return f"exit {code}"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", type=int, default=160, help="random mutated files (default 160)")
    ap.add_argument("--seed", type=int, default=9)
    ap.add_argument("--subprocess", type=int, default=0, metavar="K",
                    help="also run K cases through the real command line and compare")
    ap.add_argument("--verbose", action="store_true", help="print every run that is not 'error' or 'ran'")
    args = ap.parse_args()
    rng = random.Random(args.seed)
    cases = targeted_cases() + [random_case(rng) for _ in range(args.cases)]
    import companion.cli  # noqa: F401 - imported once, before the forks
    import sitl.cli  # noqa: F401

    counts: collections.Counter[str] = collections.Counter()
    bad: list[str] = []
    same = differ = 0
    wall0 = time.monotonic()
    with tempfile.TemporaryDirectory() as tmp:
        tmp_dir = Path(tmp)
        for i, (name, what, text) in enumerate(cases):
            path = tmp_dir / f"case{i:03d}.yaml"
            path.write_text(text)
            for command, argv in commands(path, tmp_dir / f"out{i:03d}").items():
                code, output = run_forked(argv, tmp_dir / "log.txt")
                outcome = classify(command, code, output, path)
                counts[outcome.split(" ")[0]] += 1
                if outcome not in ("error", "ran"):
                    counts[outcome] += 1 if " " in outcome else 0
                    bad.append(f"{command:13s} {name:28s} {what:60s} -> {outcome}")
                    if args.verbose:
                        print(bad[-1], "\n   ", "\n    ".join(output.strip().splitlines()[-3:]), flush=True)
                if i < args.subprocess:
                    code2, output2 = run_subprocess(argv, tmp_dir / "log2.txt")
                    if classify(command, code2, output2, path) == outcome:
                        same += 1
                    else:
                        differ += 1
                        print(f"fork/subprocess differ: {command} {what}: {outcome} vs "
                              f"{classify(command, code2, output2, path)}", flush=True)
    runs = sum(counts[k] for k in ("error", "ran", "traceback", "unclear", "killed")) + sum(
        n for k, n in counts.items() if k.startswith("exit"))
    print(f"{len(cases)} mutated files, {runs} command-line runs in {time.monotonic() - wall0:.0f} s")
    for key in ("error", "ran", "traceback", "unclear", "killed"):
        print(f"  {key:10s} {counts[key]}")
    for key, n in sorted(counts.items()):
        if " " in key or key.startswith("exit"):
            print(f"    {key}: {n}")
    if args.subprocess:
        print(f"  real command line agrees with the fork on {same} of {same + differ} runs")
    for line in bad[:60]:
        print("  " + line)
    return 0 if counts["error"] + counts["ran"] == runs else 1


if __name__ == "__main__":
    sys.exit(main())
