"""The run's plots draw what they label (sitl.report)."""

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from companion.config import load_config
from sitl import report, sim

FIG4 = Path(__file__).resolve().parent.parent / "configs" / "paper_fig4_cylinder.yaml"


def test_the_states_figure_draws_the_clearance_r_min_in_its_fourth_panel():
    # GIVEN fig 4's first 40 s in process: the aircraft closes on the cylinder and turns off it
    result = sim.run(load_config(FIG4, {"sim.duration_s": 40.0}))
    clearance = result.log.array("clearance_m")
    # WHEN the states figure is drawn
    fig = report.states_figure([result], ["run"], "fig 4")
    try:
        panels = fig.axes
        # THEN it has the four labelled panels, and every one of them has data drawn
        assert [ax.get_ylabel() for ax in panels][3] == "R_min clearance (m)"
        assert all(any(np.isfinite(np.asarray(line.get_ydata(), dtype=float)).any() for line in ax.get_lines())
                   for ax in panels)
        # AND the fourth is the run's clearance against time, row for row
        curve = next(line for line in panels[3].get_lines() if len(line.get_ydata()) == len(clearance))
        np.testing.assert_array_equal(curve.get_xdata(), result.log.array("time_s"))
        np.testing.assert_array_equal(curve.get_ydata(), clearance)
        # AND what it shows agrees with the summary: it closes from far off, and no logged
        # instant is closer than the run's minimum clearance (taken at every simulation step)
        assert clearance[0] > 100.0
        assert result.min_clearance_m <= float(np.min(clearance)) < clearance[0]
    finally:
        plt.close(fig)
