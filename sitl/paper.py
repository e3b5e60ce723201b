"""`sitl paper`: the paper's four figures, both laws overlaid, and report.md.

Each of configs/paper_fig{4,5,6,7}_*.yaml is flown twice in process, with the
bearing-only sliding-mode law ((17)/(22)) and the range-and-bearing Lyapunov law
((14)/(19)), both on the geometric sensor as in the paper. The report compares what
was measured with what the paper (and DESIGN.md's wall model) predicts.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

from companion import guidance as gd
from companion.config import ConfigError, SineWall, load_config
from sitl import report, sim

FIGURES = {
    4: "paper_fig4_cylinder.yaml",
    5: "paper_fig5_waypoints.yaml",
    6: "paper_fig6_straight_wall.yaml",
    7: "paper_fig7_sine_wall.yaml",
}
LAWS = ("sliding", "lyapunov")


@dataclass(frozen=True)
class Check:
    figure: int
    law: str
    quantity: str
    measured: str
    predicted: str
    ok: bool


def sine_wall_bound_m(config) -> float:
    """Documented lower bound on the distance to a sine wall: see guidance.curved_wall_bound_m."""
    wall = next(ob for ob in config.world.obstacles if isinstance(ob, SineWall))
    return gd.curved_wall_bound_m(config.sensor.detection_range_m, config.guidance.eta_d_wall_rad,
                                  wall.min_curvature_radius_m)


def checks_for(figure: int, law: str, result: sim.SimResult, s: dict) -> list[Check]:
    steady = s["steady"] or {}
    c = [Check(figure, law, "collision", str(s["collided"]), "False", not s["collided"])]
    if figure == 4:
        measured = steady.get("orbit_radius_mean_m", math.nan)
        predicted = steady.get("orbit_radius_predicted_m", math.nan)
        c.append(Check(4, law, "orbit radius (m)", f"{measured:.2f}", f"R/cos(eta_d) = {predicted:.2f}",
                       abs(measured - predicted) <= 0.01 * predicted))
        err = steady.get("eta_hat_max_error_deg", math.nan)
        c.append(Check(4, law, "max abs(eta_hat - eta_d) (deg)", f"{err:.3f}", "< 1", err < 1.0))
    if figure == 5:
        c.append(Check(5, law, "waypoints reached", f"{s['waypoints_reached']}/{s['waypoints_total']}",
                       "all", s["waypoints_reached"] == s["waypoints_total"]))
    if figure == 6:
        err = steady.get("heading_error_deg", math.nan)
        c.append(Check(6, law, "psi - psi_w (deg)", f"{err:.3f}", "0 (within 1)", abs(err) <= 1.0))
        e = steady.get("eta_hat_max_error_deg", math.nan)
        c.append(Check(6, law, "max abs(eta_hat - eta_d) (deg)", f"{e:.3f}", "< 1", e < 1.0))
        m, p = steady.get("standoff_mean_m", math.nan), steady.get("standoff_predicted_m", math.nan)
        c.append(Check(6, law, "standoff (m)", f"{m:.2f}", f"r_det sin(eta_d) = {p:.2f} (2 %)",
                       abs(m - p) <= 0.02 * p))
    if figure in (4, 5, 6, 7):
        c.append(Check(figure, law, "min clearance (m)", f"{s['min_clearance_m']:.2f}", "> 0",
                       s["min_clearance_m"] > 0))
    if figure == 7:
        bound = sine_wall_bound_m(result.config)
        c.append(Check(7, law, "min clearance vs curved-wall bound (m)", f"{s['min_clearance_m']:.2f}",
                       f">= {bound:.2f}", s["min_clearance_m"] >= bound))
    return c


def reproduce(configs_dir: Path, out_dir: Path) -> list[Check]:
    out_dir.mkdir(parents=True, exist_ok=True)
    checks: list[Check] = []
    for figure, name in FIGURES.items():
        path = configs_dir / name
        if not path.exists():
            raise ConfigError(f"{path}: no such file (sitl paper needs the paper configs; see --configs)")
        results = []
        for law in LAWS:
            config = load_config(path, {"guidance.law": law, "sensor.kind": "geometric"})
            result = sim.run(config)
            s = report.write_outputs(result, out_dir / f"fig{figure}_{law}")
            results.append(result)
            checks += checks_for(figure, law, result, s)
        title = f"fig {figure}: {results[0].config.scenario}"
        report.plot_trajectory(results, list(LAWS), out_dir / f"fig{figure}_trajectory.png", title)
        report.plot_states(results, list(LAWS), out_dir / f"fig{figure}_states.png", title)
    write_report(checks, out_dir / "report.md")
    (out_dir / "checks.json").write_text(json.dumps([c.__dict__ for c in checks], indent=2) + "\n")
    return checks


def write_report(checks: list[Check], path: Path) -> None:
    lines = [
        "# Paper reproduction: measured against predicted",
        "",
        "Sharma, Saunders & Beard, figs 4-7, each flown with the bearing-only sliding-mode law",
        "and the range-and-bearing Lyapunov law on the geometric sensor (`sitl paper`).",
        "Figures: `fig<N>_trajectory.png`, `fig<N>_states.png`; per-run outputs in `fig<N>_<law>/`.",
        "",
        "| fig | law | quantity | measured | predicted | ok |",
        "|---|---|---|---|---|---|",
    ]
    lines += [f"| {c.figure} | {c.law} | {c.quantity} | {c.measured} | {c.predicted} | {'yes' if c.ok else 'NO'} |"
              for c in checks]
    lines += ["", f"{sum(c.ok for c in checks)} of {len(checks)} checks hold.", ""]
    path.write_text("\n".join(lines))
