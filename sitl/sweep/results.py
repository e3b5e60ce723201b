"""What a sweep leaves for people: report.md and its plots, from the table's rows.

Success is "avoided": flown to the end without touching an obstacle. An error or a
timed-out encounter is neither a success nor a collision; it is counted and listed
apart. The envelope's verdict against the outcome: inside and collided is a broken
guarantee (each listed with the command that replays it), outside and avoided is where
the envelope is conservative.
"""

from __future__ import annotations

import math
from collections import Counter, defaultdict
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from sitl.sweep.spec import SweepSpec
from sitl.sweep.stats import clopper_pearson_upper, wilson

PLOTS = ("success_vs_detection_ratio.png", "min_clearance_hist.png", "heatmap.png", "envelope_vs_outcome.png")


def _flown(rows: list[dict]) -> list[dict]:
    return [r for r in rows if r["outcome"] in ("avoided", "collided")]


def _pct(k: int, n: int) -> str:
    if n == 0:
        return "n/a"
    lo, hi = wilson(k, n)
    return f"{100.0 * k / n:.1f} % [{100.0 * lo:.1f}, {100.0 * hi:.1f}]"


def _numeric(rows: list[dict], name: str) -> bool:
    vals = [r.get(name) for r in rows if r.get(name) is not None]
    return bool(vals) and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals)


def _edges(rows: list[dict], name: str, bins: int) -> np.ndarray:
    vals = np.array([r[name] for r in rows if r.get(name) is not None and math.isfinite(r[name])], dtype=float)
    lo, hi = (float(vals.min()), float(vals.max())) if len(vals) else (0.0, 1.0)
    if hi <= lo:
        hi = lo + 1.0
    return np.linspace(lo, hi, bins + 1)


def _binner(rows: list[dict], name: str, bins: int):
    """A function row -> label of ``name``'s bin (numeric, equal widths) or value."""
    if not _numeric(rows, name):
        return lambda r: str(r.get(name))
    edges = _edges(rows, name, bins)

    def label(r):
        v = r.get(name)
        if v is None or not math.isfinite(v):
            return "-"
        i = min(int(np.searchsorted(edges, v, side="right")) - 1, bins - 1)
        return f"{edges[max(i, 0)]:.3g}-{edges[max(i, 0) + 1]:.3g}"
    return label


def replay_command(out: Path, row_id: int) -> str:
    return f"sitl sweep replay {out} {row_id} --out {out}/replay/{row_id}"


def write(spec: SweepSpec, rows: list[dict], out: Path, figures: dict | None = None) -> dict:
    """report.md and the plots in ``out``; returns the headline figures."""
    flown = _flown(rows)
    inside = [r for r in flown if r["envelope_inside"]]
    outside = [r for r in flown if not r["envelope_inside"]]
    inside_hit = [r for r in inside if r["collided"]]
    outside_ok = [r for r in outside if not r["collided"]]
    avoided = sum(1 for r in flown if not r["collided"])
    errors = [r for r in rows if r["outcome"] == "error"]
    timeouts = [r for r in rows if r["outcome"] == "timeout"]
    head = {
        "encounters": len(rows),
        "flown": len(flown),
        "avoided": avoided,
        "errors": len(errors),
        "timeouts": len(timeouts),
        "inside": len(inside),
        "inside_collided": len(inside_hit),
        "inside_failure_upper95": clopper_pearson_upper(len(inside_hit), len(inside)),
        "outside": len(outside),
        "outside_avoided": len(outside_ok),
    }
    lines = [f"# Sweep `{spec.name}`", "",
             f"{len(rows)} encounters of {spec.encounters} (seed {spec.seed}, base `{spec.base.name}`): "
             f"{len(flown)} flown, {len(errors)} errors, {len(timeouts)} timed out."]
    if figures and figures.get("flown"):
        lines.append(f"This run flew {figures['flown']} on {figures['workers']} workers in "
                     f"{figures['wall_s']:.1f} s ({figures['flown'] / figures['wall_s']:.1f} encounters/s).")
    lines += ["", "Success = avoided (flown to its end without a collision); rates with Wilson 95 % intervals.", "",
              f"**Overall: {_pct(avoided, len(flown))}** ({avoided} / {len(flown)}).", "",
              "## The envelope's verdict against the outcome", "",
              "| verdict | avoided | collided | success |", "|---|---|---|---|",
              f"| inside | {len(inside) - len(inside_hit)} | {len(inside_hit)} | "
              f"{_pct(len(inside) - len(inside_hit), len(inside))} |",
              f"| outside | {len(outside_ok)} | {len(outside) - len(outside_ok)} | "
              f"{_pct(len(outside_ok), len(outside))} |", "",
              f"Inside the envelope: {len(inside_hit)} collisions in {len(inside)} encounters; the 95 % upper bound "
              "on the failure rate (Clopper-Pearson, one-sided) is "
              f"**{100.0 * head['inside_failure_upper95']:.3g} %**.",
              "The verdict is `companion.envelope.check` less the link check (no link in process) and, for the "
              "geometric sensor, the camera's horizon checks.", ""]
    kinds: dict[str, list[dict]] = defaultdict(list)
    for r in outside:
        for k in (r["envelope_kinds"] or "").split(","):
            if k:
                kinds[k].append(r)
    if kinds:
        lines += ["Outside: by the check that fails (an encounter may fail several); avoided anyway = where "
                  "that check is conservative here.", "", "| check | encounters | avoided anyway |", "|---|---|---|"]
        for k, rs in sorted(kinds.items()):
            lines.append(f"| {k} | {len(rs)} | {_pct(sum(1 for r in rs if not r['collided']), len(rs))} |")
        lines.append("")
    lines += ["## Broken guarantees (inside and collided)", ""]
    if inside_hit:
        for r in inside_hit:
            params = ", ".join(f"{c}={_fmt(r.get(c))}" for c in spec.columns() if r.get(c) is not None)
            lines += [f"- row {r['row_id']}: min clearance {r['min_clearance_m']:.2f} m; {params}",
                      f"  `{replay_command(out, r['row_id'])}`"]
    else:
        lines.append("None.")
    lines += ["", "## Cells", "", *_cell_table(spec, flown), "",
              "## Against detection range / envelope minimum", "", *_ratio_table(spec, flown), ""]
    if errors or timeouts:
        lines += ["## Errors and timeouts", ""]
        for r in (errors + timeouts)[:30]:
            lines.append(f"- row {r['row_id']} ({r['outcome']}): {(r['error'] or '').splitlines()[0][:300]}")
        if len(errors) + len(timeouts) > 30:
            lines.append(f"- ... and {len(errors) + len(timeouts) - 30} more")
        common = Counter((r["error"] or "").splitlines()[0][:80] for r in errors + timeouts).most_common(5)
        lines += ["", "Most common: " + "; ".join(f"{n} x `{msg}`" for msg, n in common), ""]
    lines += ["## Plots", ""] + [f"![{p}]({p})" for p in PLOTS] + [""]
    (out / "report.md").write_text("\n".join(lines))
    _plot_ratio(spec, flown, out / PLOTS[0])
    _plot_clearance(inside, outside, out / PLOTS[1])
    _plot_heatmap(spec, flown, out / PLOTS[2])
    _plot_verdict(inside, outside, out / PLOTS[3])
    return head


def _fmt(v) -> str:
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def _cell_table(spec: SweepSpec, flown: list[dict]) -> list[str]:
    cols = list(spec.report.cells) + ["envelope_inside"]
    labels = [_binner(flown, c, spec.report.bins) for c in cols]
    groups: dict[tuple, list[dict]] = defaultdict(list)
    for r in flown:
        groups[tuple(f(r) for f in labels)].append(r)
    out = ["| " + " | ".join(cols) + " | n | collided | success [95 % CI] | median min clearance (m) |",
           "|" + "---|" * (len(cols) + 4)]
    for key in sorted(groups):
        rs = groups[key]
        hit = sum(1 for r in rs if r["collided"])
        med = float(np.median([r["min_clearance_m"] for r in rs]))
        out.append("| " + " | ".join(key) + f" | {len(rs)} | {hit} | {_pct(len(rs) - hit, len(rs))} | {med:.1f} |")
    return out


def _ratio_groups(spec: SweepSpec, flown: list[dict]):
    edges = _edges(flown, "detection_range_ratio", spec.report.bins)
    if edges[0] < 1.0 < edges[-1]:  # a bin edge at the envelope's minimum, so no bin straddles it
        edges = np.concatenate([np.linspace(edges[0], 1.0, max(2, int(np.sum(edges < 1.0))) + 1)[:-1],
                                np.linspace(1.0, edges[-1], max(2, int(np.sum(edges > 1.0))) + 1)])
    by_law: dict[str, list[list[dict]]] = defaultdict(lambda: [[] for _ in range(len(edges) - 1)])
    for r in flown:
        i = min(max(int(np.searchsorted(edges, r["detection_range_ratio"], side="right")) - 1, 0), len(edges) - 2)
        by_law[str(r["law"])][i].append(r)
    return edges, by_law


def _ratio_table(spec: SweepSpec, flown: list[dict]) -> list[str]:
    if not flown:
        return ["(no flown encounters)"]
    edges, by_law = _ratio_groups(spec, flown)
    laws = sorted(by_law)
    out = ["| r_det / r_det_min | " + " | ".join(laws) + " |", "|---|" + "---|" * len(laws)]
    for i in range(len(edges) - 1):
        cells = []
        for law in laws:
            rs = by_law[law][i]
            cells.append(f"{_pct(sum(1 for r in rs if not r['collided']), len(rs))} (n={len(rs)})")
        out.append(f"| {edges[i]:.2f}-{edges[i + 1]:.2f} | " + " | ".join(cells) + " |")
    return out


def _plot_ratio(spec: SweepSpec, flown: list[dict], path: Path) -> None:
    fig, ax = plt.subplots(figsize=(7, 4.5))
    if flown:
        edges, by_law = _ratio_groups(spec, flown)
        mids = 0.5 * (edges[:-1] + edges[1:])
        for law, groups in sorted(by_law.items()):
            rate, lo, hi, x = [], [], [], []
            for m, rs in zip(mids, groups, strict=True):
                if not rs:
                    continue
                k = sum(1 for r in rs if not r["collided"])
                a, b = wilson(k, len(rs))
                x.append(m)
                rate.append(k / len(rs))
                lo.append(max(0.0, k / len(rs) - a))  # rounding can put the rate a hair outside
                hi.append(max(0.0, b - k / len(rs)))
            ax.errorbar(x, rate, yerr=[lo, hi], marker="o", capsize=3, label=law)
    ax.axvline(1.0, color="k", ls="--", lw=0.8, label="envelope minimum")
    ax.set_xlabel("detection range / envelope minimum")
    ax.set_ylabel("success rate (Wilson 95 % CI)")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title(f"{spec.name}: success against detection range")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _plot_clearance(inside: list[dict], outside: list[dict], path: Path) -> None:
    fig, ax = plt.subplots(figsize=(7, 4.5))
    vals = [r["min_clearance_m"] for r in inside + outside]
    if vals:
        bins = np.linspace(min(vals), max(vals) + 1e-9, 50).tolist()
        for rs, label in ((inside, "inside the envelope"), (outside, "outside")):
            if rs:
                ax.hist([r["min_clearance_m"] for r in rs], bins=bins, alpha=0.6, label=f"{label} (n={len(rs)})")
    ax.axvline(0.0, color="r", lw=1, label="contact")
    ax.set_xlabel("minimum clearance (m; negative: collided)")
    ax.set_ylabel("encounters")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _plot_heatmap(spec: SweepSpec, flown: list[dict], path: Path) -> None:
    xname, yname = spec.report.heatmap
    fig, ax = plt.subplots(figsize=(7.5, 5.5))
    fx, fy = _binner(flown, xname, spec.report.bins), _binner(flown, yname, spec.report.bins)

    def order(name, f):
        labels = {f(r) for r in flown}
        if _numeric(flown, name):
            return sorted(labels, key=lambda s: float(s.split("-")[0]) if s[0].isdigit() else math.inf)
        return sorted(labels)

    xs, ys = order(xname, fx), order(yname, fy)
    k = np.zeros((len(ys), len(xs)))
    n = np.zeros_like(k)
    for r in flown:
        i, j = ys.index(fy(r)), xs.index(fx(r))
        n[i, j] += 1
        k[i, j] += not r["collided"]
    rate = np.where(n > 0, k / np.maximum(n, 1), np.nan)
    im = ax.imshow(rate, origin="lower", cmap="RdYlGn", vmin=0.0, vmax=1.0, aspect="auto")
    for i in range(len(ys)):
        for j in range(len(xs)):
            if n[i, j]:
                ax.text(j, i, f"{rate[i, j]:.2f}\nn={int(n[i, j])}", ha="center", va="center", fontsize=6)
    ax.set_xticks(range(len(xs)), xs, rotation=45, ha="right", fontsize=7)
    ax.set_yticks(range(len(ys)), ys, fontsize=7)
    ax.set_xlabel(xname)
    ax.set_ylabel(yname)
    fig.colorbar(im, label="success rate")
    ax.set_title(f"{spec.name}: success rate")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _plot_verdict(inside: list[dict], outside: list[dict], path: Path) -> None:
    fig, ax = plt.subplots(figsize=(6, 4.5))
    counts = [[sum(1 for r in rs if not r["collided"]), sum(1 for r in rs if r["collided"])]
              for rs in (inside, outside)]
    x = np.arange(2)
    ax.bar(x - 0.2, [c[0] for c in counts], 0.4, label="avoided", color="tab:green")
    ax.bar(x + 0.2, [c[1] for c in counts], 0.4, label="collided", color="tab:red")
    for xi, c in zip(x, counts, strict=True):
        ax.text(xi - 0.2, c[0], str(c[0]), ha="center", va="bottom")
        ax.text(xi + 0.2, c[1], str(c[1]), ha="center", va="bottom")
    ax.set_xticks(x, ["envelope: inside", "envelope: outside"])
    ax.set_ylabel("encounters")
    ax.set_title("inside + collided = broken guarantee; outside + avoided = conservative", fontsize=9)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
