"""What a run leaves behind: summary.json (the contract), timeseries.csv and plots.

summary.json keys (DESIGN.md): scenario, mission_complete, collided, min_clearance_m,
waypoints_reached, waypoints_total, sim_time_s, wall_time_s, time_in_mode_s{...}, plus
the scenario metrics: law, sensor, scene (``camera.scene`` for the vision sensor, else
None), envelope_warnings and, when the run ends settled on
one obstacle, ``steady`` (measured against the paper's prediction, see
:func:`steady_metrics`).
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure

from companion import envelope
from companion import guidance as gd
from companion.navigation import Mode
from companion.recorder import escape
from sitl.sim import LOG_COLUMNS, SimResult

STEADY_WINDOW_S = 20.0
"""The settled figures are taken over the last this-many seconds of the run."""

MODE_COLORS = {
    Mode.WAYPOINT.value: "tab:blue",
    Mode.AVOID_CYLINDER.value: "tab:red",
    Mode.FOLLOW_WALL.value: "tab:orange",
    Mode.ORBIT.value: "tab:green",
}


def _wall_direction_rad(points: np.ndarray, heading_rad: float) -> float:
    """Direction of a straight wall, the one of its two within 90 deg of the heading."""
    d = points[-1] - points[0]
    psi_w = math.atan2(d[1], d[0])
    if abs(gd.wrap_pi(heading_rad - psi_w)) > math.pi / 2:
        psi_w = gd.wrap_pi(psi_w + math.pi)
    return psi_w


def steady_metrics(result: SimResult) -> dict | None:
    """Figures over the last STEADY_WINDOW_S, if the aircraft spent it on one target."""
    log = result.log
    t = log.array("time_s")
    if len(t) == 0 or t[-1] < STEADY_WINDOW_S:
        return None
    sel = t >= t[-1] - STEADY_WINDOW_S
    modes = set(log.array("mode")[sel])
    targets = set(log.array("target_id")[sel])
    if len(modes) != 1 or len(targets) != 1 or math.isnan(next(iter(targets))):
        return None
    mode, target = modes.pop(), int(targets.pop())
    eta_hat = log.array("eta_hat_rad")[sel]
    eta_d = float(log.array("eta_d_rad")[sel][-1])  # set on every avoidance row
    out = {
        "window_s": STEADY_WINDOW_S,
        "mode": mode,
        "target_id": target,
        "eta_d_deg": math.degrees(eta_d),
        "eta_hat_mean_deg": math.degrees(float(np.nanmean(eta_hat))),
        "eta_hat_max_error_deg": math.degrees(float(np.nanmax(np.abs(eta_hat - eta_d)))),
    }
    # Geometry from truth: the target's track id is the sensor's, not the world's.
    cylinder_ids = set(log.array("cylinder_id")[sel])
    cyl = None
    if len(cylinder_ids) == 1 and not math.isnan(next(iter(cylinder_ids))):
        cyl = next(c for c in result.world.cylinders if c.index == int(next(iter(cylinder_ids))))
    if mode == Mode.AVOID_CYLINDER.value and cyl is not None:
        rho = log.array("cylinder_range_m")[sel]
        predicted = gd.orbit_radius_m(cyl.radius_m, eta_d)
        out |= {
            "orbit_radius_mean_m": float(np.mean(rho)),
            "orbit_radius_min_m": float(np.min(rho)),
            "orbit_radius_max_m": float(np.max(rho)),
            "orbit_radius_predicted_m": predicted,
            "orbit_radius_error_pct": 100.0 * (float(np.mean(rho)) - predicted) / predicted,
        }
    here = np.array([log.array("north_m")[-1], log.array("east_m")[-1]])
    wall = min(result.world.walls, key=lambda w: float(np.min(np.hypot(*(w.points_ne_m - here).T))), default=None)
    if mode == Mode.FOLLOW_WALL.value and wall is not None:
        clear = log.array("clearance_m")[sel]
        heading = log.array("heading_rad")[sel]
        predicted = gd.wall_standoff_m(result.config.sensor.detection_range_m, eta_d)
        out |= {
            "standoff_mean_m": float(np.mean(clear)),
            "standoff_min_m": float(np.min(clear)),
            "standoff_predicted_m": predicted,
            "standoff_error_pct": 100.0 * (float(np.mean(clear)) - predicted) / predicted,
        }
        if len(wall.points_ne_m) == 2:
            psi_w = _wall_direction_rad(wall.points_ne_m, float(heading[-1]))
            mean_heading = math.atan2(np.mean(np.sin(heading)), np.mean(np.cos(heading)))
            out |= {
                "heading_mean_deg": math.degrees(mean_heading),
                "wall_direction_deg": math.degrees(psi_w),
                "heading_error_deg": math.degrees(gd.wrap_pi(mean_heading - psi_w)),
            }
    return out


def summary(result: SimResult) -> dict:
    cfg = result.config
    return {
        "scenario": cfg.scenario,
        "mission_complete": result.mission_complete,
        "collided": result.collided,
        "min_clearance_m": result.min_clearance_m,
        "waypoints_reached": result.waypoints_reached,
        "waypoints_total": len(cfg.mission.waypoints_ne_m),
        "sim_time_s": round(result.sim_time_s, 3),
        "wall_time_s": round(result.wall_time_s, 3),
        "time_in_mode_s": result.time_in_mode_s,
        "law": cfg.guidance.law,
        "sensor": result.sensor_kind,
        "scene": cfg.camera.scene if result.sensor_kind == "vision" else None,
        "envelope_warnings": envelope.check(cfg),
        "steady": steady_metrics(result),
    }


def write_timeseries(result: SimResult, path: Path) -> None:
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(LOG_COLUMNS)
        for row in result.log.rows:
            w.writerow(["" if x is None else (f"{x:.6g}" if isinstance(x, float) else x) for x in row])


def _draw_world(ax, result: SimResult) -> None:
    for c in result.world.cylinders:
        ax.add_patch(plt.Circle((c.east_m, c.north_m), c.radius_m, color="0.35", alpha=0.6))
    for w in result.world.walls:
        ax.plot(w.points_ne_m[:, 1], w.points_ne_m[:, 0], color="0.2", lw=2.5)
    wps = np.asarray(result.config.mission.waypoints_ne_m, dtype=float)
    ax.plot(wps[:, 1], wps[:, 0], "k*", ms=11, label="waypoints")


def plot_trajectory(results: list[SimResult], labels: list[str], path: Path, title: str) -> None:
    """Top view: obstacles, waypoints, and each path coloured by mode (linestyle by run)."""
    fig, ax = plt.subplots(figsize=(8, 8))
    _draw_world(ax, results[0])
    styles = ["-", "--", ":", "-."]
    for i, (res, label) in enumerate(zip(results, labels, strict=True)):
        e, n, modes = res.log.array("east_m"), res.log.array("north_m"), res.log.array("mode")
        start = 0
        for j in range(1, len(modes) + 1):
            if j == len(modes) or modes[j] != modes[start]:
                ax.plot(e[start:j + 1], n[start:j + 1], styles[i % 4], color=MODE_COLORS[modes[start]], lw=1.6)
                start = j
        ax.plot([], [], styles[i % 4], color="k", label=label)
    for mode, color in MODE_COLORS.items():
        ax.plot([], [], color=color, lw=4, label=mode)
    ax.set_aspect("equal")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_states(results: list[SimResult], labels: list[str], path: Path, title: str) -> None:
    """:func:`states_figure`, saved as ``path``."""
    fig = states_figure(results, labels, title)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def states_figure(results: list[SimResult], labels: list[str], title: str) -> Figure:
    """psi, eta_hat (with eta_d), rho and R_min against time, as the paper's figs 4b/6b/7b.

    R_min is the clearance: the distance from the aircraft to the nearest obstacle
    surface (truth, the log's ``clearance_m``), zero at a collision."""
    fig, axes = plt.subplots(4, 1, figsize=(8, 9), sharex=True)
    for res, label in zip(results, labels, strict=True):
        t = res.log.array("time_s")
        axes[0].plot(t, np.degrees(np.unwrap(res.log.array("heading_rad"))), label=label)
        axes[1].plot(t, np.degrees(res.log.array("eta_hat_rad")), label=f"{label} eta_hat")
        axes[1].plot(t, np.degrees(res.log.array("eta_d_rad")), "k--", lw=0.8)
        avoiding = res.log.array("mode") == Mode.AVOID_CYLINDER.value
        axes[2].plot(t, np.where(avoiding, res.log.array("cylinder_range_m"), np.nan), label=label)
        axes[3].plot(t, res.log.array("clearance_m"), label=label)
    if not any(np.any(r.log.array("mode") == Mode.AVOID_CYLINDER.value) for r in results):
        axes[2].text(0.5, 0.5, "no cylinder avoided: for a wall the virtual obstacle sits at the\n"
                     "detection range, so rho = r_det by construction", ha="center", va="center",
                     transform=axes[2].transAxes, fontsize=9)
    axes[3].axhline(0.0, color="k", lw=0.8)  # below it: inside an obstacle
    names = ("psi (deg)", "eta_hat, eta_d (deg)", "rho to cylinder centre (m)", "R_min clearance (m)")
    for ax, name in zip(axes, names, strict=True):
        ax.set_ylabel(name, fontsize=9)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    axes[0].set_title(title)
    axes[-1].set_xlabel("time (s)")
    fig.tight_layout()
    return fig


def write_outputs(result: SimResult, out_dir: Path, plots: bool = True) -> dict:
    """summary.json, timeseries.csv, events.log and, with ``plots``, trajectory.png and
    states.png in ``out_dir`` (the two plots cost 0.6-0.8 s of CPU, whatever the flight's
    length: most of writing the outputs)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    s = summary(result)
    (out_dir / "summary.json").write_text(json.dumps(s, indent=2) + "\n")
    write_timeseries(result, out_dir / "timeseries.csv")
    (out_dir / "events.log").write_text("".join(f"{t:9.2f}  {escape(ev)}\n" for t, ev in result.log.events))
    if not plots:
        return s
    label = f"{result.config.guidance.law} / {result.sensor_kind}"
    plot_trajectory([result], [label], out_dir / "trajectory.png", result.config.scenario)
    plot_states([result], [label], out_dir / "states.png", result.config.scenario)
    return s
