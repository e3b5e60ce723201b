"""The envelope's camera and timing checks (companion/envelope.py, (a)-(c) of its docstring).

Each check against numbers derived by hand from the geometry, the shipped configs
against all of them, and flights of configs the checks reject showing the failure each
predicts: the horizon leaving the image at the held edge (through the camera), and the
capture transient carrying the edge out of view for longer than the brain keeps a target.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from companion import cli as companion_cli
from companion import envelope
from companion.config import load_config, parse_config
from companion.guidance import GRAVITY_M_S2 as G
from companion.vision.camera_model import Intrinsics
from companion.vision.detector import DetectionParams
from sitl import cli as sitl_cli
from sitl import sim

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
SHIPPED = sorted(CONFIGS.glob("*.yaml"))
CAMERA = Intrinsics.from_fov(640, 480, math.radians(90.0))  # fx = fy = 320 px
V = 15.0
ORBIT_ROLL = math.radians(65.8)
# The cylinder whose orbit R / cos(35 deg) needs 65.8 deg of bank at 15 m/s: 8.45 m
R_STEEP = V**2 * math.cos(math.radians(35.0)) / (G * math.tan(ORBIT_ROLL))


def steep(rho_hat_min_m: float, kind: str = "vision", **extra) -> object:
    """The issue's case: orbit roll 65.8 deg at eta_d 35, roll limit 70, 640x480 90 deg camera."""
    data = {
        "scenario": "steep_orbit",
        "vehicle": {"airspeed_m_s": V, "altitude_m": 50, "initial": {"position_ne_m": [-150, 0], "heading_deg": 0}},
        "autopilot": {"roll_limit_deg": 70, "roll_time_constant_s": 0.3, "roll_rate_limit_deg_s": 90},
        "guidance": {"law": "sliding", "eta_d_cylinder_deg": 35, "rho_hat_min_m": rho_hat_min_m, "control_rate_hz": 50},
        "sensor": {"kind": kind, "fov_deg": 90, "detection_range_m": 100, "rate_hz": 30},
        "camera": {"width_px": 640, "height_px": 480, "frame_rate_hz": 30},
        "world": {"obstacles": [{"type": "cylinder", "center_ne_m": [0, R_STEEP / 2], "radius_m": R_STEEP,
                                 "height_m": 120}]},
        # the waypoint is the cylinder's centre: the aircraft keeps orbiting while it holds the edge
        "mission": {"waypoints_ne_m": [[0, R_STEEP / 2]], "waypoint_radius_m": 1},
        "sim": {"duration_s": 30},
    }
    for dotted, value in extra.items():
        section, key = dotted.split("__")
        data.setdefault(section, {})[key] = value
    return parse_config(data)


# ----------------------------------------------------------------------------- (a) horizon


def test_horizon_at_the_issues_bank_is_38_9_deg_and_the_detector_needs_its_band_beyond():
    # GIVEN a 640x480, 90 deg camera banked 65.8 deg: the horizon point of bearing eta is
    # 320 tan(eta) sin(phi) px above the centre, the usable half-height 239.5 - 4 = 235.5 px
    border_only = math.degrees(math.atan(235.5 / (320.0 * math.sin(ORBIT_ROLL))))
    assert border_only == pytest.approx(38.90, abs=0.005)  # the issue's +-38.9 deg
    no_band = DetectionParams(horizon_band_px=1e-9)
    assert math.degrees(envelope.horizon_limit_rad(CAMERA, ORBIT_ROLL, params=no_band)) == pytest.approx(
        border_only, abs=1e-3)
    # THEN with the band (2.5 px, crossed cos(phi)/cos(eta) px higher) the edge is measured to
    # the fixed point of tan(eta) = (235.5 - 2.5 cos(phi) / cos(eta)) / (320 sin(phi)): 38.74 deg
    eta = math.radians(border_only)
    for _ in range(20):
        eta = math.atan((235.5 - 2.5 * math.cos(ORBIT_ROLL) / math.cos(eta)) / (320.0 * math.sin(ORBIT_ROLL)))
    assert math.degrees(envelope.horizon_limit_rad(CAMERA, ORBIT_ROLL)) == pytest.approx(math.degrees(eta), abs=1e-3)
    assert math.degrees(eta) == pytest.approx(38.74, abs=0.01)  # rendered frames: 38.75 seen, 39.0 lost


def test_wings_level_the_horizontal_border_limits_the_edge():
    # GIVEN no bank: the horizon is the image's middle row, THEN only the side border
    # (319.5 - 4 = 315.5 px from the centre) limits the bearing: atan(315.5 / 320) = 44.6 deg
    assert math.degrees(envelope.horizon_limit_rad(CAMERA, 0.0)) == pytest.approx(
        math.degrees(math.atan(315.5 / 320.0)), abs=1e-3)


def test_a_camera_pitched_up_loses_the_horizon_of_a_right_bank_sooner():
    # GIVEN the same bank, WHEN the camera looks 10 deg up, THEN the horizon sits lower, so
    # the raised (guided) side leaves later... and a 40 deg up-tilt puts it out of a 73.7 deg
    # vertical field of view altogether
    level = envelope.horizon_limit_rad(CAMERA, ORBIT_ROLL)
    assert envelope.horizon_limit_rad(CAMERA, ORBIT_ROLL, math.radians(10.0)) > level
    assert envelope.horizon_limit_rad(CAMERA, 0.0, math.radians(40.0)) == 0.0


def test_held_bearing_is_the_laws_boundary_layer_solution():
    # GIVEN the sliding law with rho_hat_min so large that G = beta0: tan(phi) = V/g beta0 s/eps
    law = envelope.SlidingLaw(V, math.radians(35.0), math.radians(5.0), 1e12, 0.5, wall=False)
    # THEN at 10 deg of roll s = eps tan(10 deg) g / (V beta0) = 5 deg x 0.2306 = 1.153 deg
    s_hand = 5.0 * math.tan(math.radians(10.0)) * G / (V * 0.5)
    assert math.degrees(law.held_bearing_rad(math.radians(10.0))) == pytest.approx(35.0 + s_hand, abs=1e-6)
    # AND a roll beyond V/g beta0 (tan 37.4 deg) cannot be commanded at all
    assert math.isnan(law.held_bearing_rad(math.radians(60.0)))


def test_held_bearing_at_the_issues_orbit_roll_for_the_papers_and_a_low_gain():
    # GIVEN the paper's rho_hat_min = 1 m: G(35 deg) = 15 sin(35 deg) + 0.5 = 9.10 rad/s, so the
    # orbit roll is commanded 5 deg x tan(65.8 deg) g / (V G) = 0.80 deg past eta_d
    paper = envelope.SlidingLaw(V, math.radians(35.0), math.radians(5.0), 1.0, 0.5, wall=False)
    assert math.degrees(paper.held_bearing_rad(ORBIT_ROLL)) == pytest.approx(35.8, abs=0.02)
    # AND with rho_hat_min = 10 m the gain is so low that the edge sits 5 deg out, beyond the horizon
    low = envelope.SlidingLaw(V, math.radians(35.0), math.radians(5.0), 10.0, 0.5, wall=False)
    held = low.held_bearing_rad(ORBIT_ROLL)
    assert math.tan(ORBIT_ROLL) == pytest.approx(low.tan_roll(held), rel=1e-9)  # (H1) solved
    assert held > envelope.horizon_limit_rad(CAMERA, ORBIT_ROLL)


# ----------------------------------------------------------------------------- (b) capture


def test_capture_overshoot_under_a_pure_rate_limit_is_the_closed_form():
    # GIVEN a bang-bang law (huge gain), no lag, no delay: the roll ramps from -50 deg at 90 deg/s
    # and the edge, drifting at f = V sin(35 deg) / 100 m, stops where tan(phi) = V f / g
    phi0, p = math.radians(50.0), math.radians(90.0)
    c = G / V
    f = V * math.sin(math.radians(35.0)) / 100.0
    phi_f = math.atan(f / c)
    hand = (f * (phi0 + phi_f) + c * math.log(math.cos(phi_f) / math.cos(phi0))) / p
    law = envelope.SlidingLaw(V, math.radians(35.0), math.radians(5.0), 1e-6, 0.5, wall=False)
    tr = envelope.capture_transient(law, phi0, 1e-5, 0.0, p, 0.0, 100.0, math.radians(10.0))
    # THEN the integrated peak is the closed form: 13.5 deg, past a 10 deg margin
    assert tr.overshoot_rad == pytest.approx(hand, rel=2e-3)
    assert math.degrees(hand) == pytest.approx(13.48, abs=0.01)
    assert tr.edge_rate_rad_s == pytest.approx(f + c * math.tan(phi0), rel=1e-12)
    assert 0.0 < tr.out_of_view_s < 2.0
    # AND with a margin wider than the peak the edge never leaves the view
    assert envelope.capture_transient(law, phi0, 1e-5, 0.0, p, 0.0, 100.0, math.radians(20.0)).out_of_view_s == 0.0


def test_capture_overshoot_grows_with_delay_lag_and_roll_overshoot():
    law = envelope.SlidingLaw(V, math.radians(35.0), math.radians(5.0), 1.0, 0.5, wall=False)
    args = dict(roll_limit_rad=math.radians(50.0), roll_rate_limit_rad_s=math.radians(90.0),
                capture_range_m=100.0, margin_rad=math.radians(10.0))
    base = envelope.capture_transient(law, lag_s=0.3, overshoot_fraction=0.0, delay_s=0.01, **args)
    # GIVEN 100 ms more delay, THEN about omega_0 x 0.1 s more overshoot (0.87 rad/s: 5 deg)
    late = envelope.capture_transient(law, lag_s=0.3, overshoot_fraction=0.0, delay_s=0.11, **args)
    assert late.overshoot_rad - base.overshoot_rad == pytest.approx(base.edge_rate_rad_s * 0.1, rel=0.15)
    # AND a slower roll loop or one that overshoots its step swings it further
    assert envelope.capture_transient(law, lag_s=0.6, overshoot_fraction=0.0, delay_s=0.01, **args).overshoot_rad \
        > base.overshoot_rad
    assert envelope.capture_transient(law, lag_s=0.3, overshoot_fraction=0.1, delay_s=0.01, **args).overshoot_rad \
        > base.overshoot_rad


# ----------------------------------------------------------------------------- (c) latency


def test_latency_budget_is_the_detection_range_margin_over_the_airspeed():
    config = load_config(CONFIGS / "paper_fig4_cylinder.yaml")
    env = envelope.Envelope.from_config(config)
    hand_ms = 1000.0 * (100.0 - env.min_detection_range_cylinder_m(20.0)) / 15.0
    figures = envelope.figures(config)
    assert figures["range_delay_budget_ms"] == pytest.approx(hand_ms, abs=0.1)
    assert figures["accepted_delay_ms"] == config.link.max_telemetry_age_ms + config.link.max_frame_age_ms
    # 1 deg of de-rotation error at the 90 deg/s roll rate limit: 11.1 ms of misalignment
    assert figures["derotation_alignment_budget_ms"] == pytest.approx(1000.0 / 90.0, abs=0.1)


def test_a_companion_that_flies_on_data_older_than_the_range_margin_is_warned():
    # GIVEN fig 4 with a detection range 2 m above its minimum (133 ms of margin at 15 m/s)
    base = load_config(CONFIGS / "paper_fig4_cylinder.yaml")
    needed = envelope.Envelope.from_config(base).min_detection_range_cylinder_m(20.0)
    config = load_config(CONFIGS / "paper_fig4_cylinder.yaml", {"sensor.detection_range_m": needed + 2.0})
    warnings = [w for w in envelope.check(config) if w.startswith("link:")]
    # THEN what the link section accepts is flagged against the 133 ms the margin covers
    accepted = config.link.max_telemetry_age_ms + config.link.max_frame_age_ms
    assert len(warnings) == 1 and f"{accepted:.0f} ms in all" in warnings[0] and "covers only 133 ms" in warnings[0]
    # AND de-rotating with 20 ms of extrapolation (1.8 deg at 90 deg/s) is beyond 1 deg
    config = load_config(CONFIGS / "paper_fig4_cylinder.yaml", {"link.max_extrapolation_ms": 20})
    (w,) = [w for w in envelope.check(config) if w.startswith("link:")]
    assert "1.80 deg of roll error" in w and "(11.1 ms)" in w


# ----------------------------------------------------------------------------- configs


@pytest.mark.parametrize("path", SHIPPED, ids=[p.stem for p in SHIPPED])
def test_the_shipped_configs_are_inside_every_check(path):
    assert envelope.check(load_config(path)) == []


def test_the_issues_steep_orbit_is_flagged():
    # GIVEN the paper's gains: the edge is held 0.8 deg out, inside the 38.7 deg the camera
    # measures, but the capture at 70 deg of bank swings it far out of view
    paper = envelope.check(steep(1.0))
    assert len(paper) == 1 and paper[0].startswith("guidance (cylinders): capturing the edge")
    # GIVEN a lower gain (rho_hat_min 10 m): the held edge itself is beyond the horizon
    low = envelope.check(steep(10.0))
    assert any("holding roll the horizon is measurable only to +-38.7 deg" in w and "at 40.0 deg" in w for w in low)
    assert any("above 62.9 deg of bank the horizon leaves the image" in w for w in low)


# ----------------------------------------------------------------------------- flown


def _lost(result) -> list[float]:
    return [t for t, e in result.log.events if e.endswith("lost")]


def test_flown_through_the_camera_the_edge_beyond_the_horizon_is_lost():
    # GIVEN the low-gain steep orbit, which (a) rejects: the law holds the edge at 40.0 deg
    # where the banked camera's horizon reaches only 38.7 deg
    geometric = sim.run(steep(10.0, "geometric"))
    vision = sim.run(steep(10.0, "vision"))
    # THEN the geometric sensor (no horizon needed) keeps the target for the whole flight...
    assert _lost(geometric) == [] and not geometric.collided
    assert geometric.time_in_mode_s["avoid_cylinder"] > 0.85 * geometric.sim_time_s
    # ...at the bearing (H1) predicts, with the orbit's roll past 62.9 deg
    held = envelope.SlidingLaw.from_config(steep(10.0), wall=False).held_bearing_rad(ORBIT_ROLL)
    eta_hat = geometric.log.array("eta_hat_rad")[geometric.log.array("time_s") > 15.0]
    # (within 1 deg: between 30 Hz frames the brain steers on the edge dead-reckoned from
    # the heading at 50 Hz, which the continuous-time prediction does not model)
    assert abs(np.nanmean(eta_hat) - held) < math.radians(1.0)
    # AND through the camera the same orbit loses the target: the horizon left the image
    assert _lost(vision), "the vision flight kept a target whose edge is beyond the horizon"
    assert vision.time_in_mode_s["avoid_cylinder"] < 0.7 * geometric.time_in_mode_s["avoid_cylinder"]


def test_flown_the_capture_transient_is_survived_by_dead_reckoning_so_check_b_is_conservative():
    # GIVEN the paper-gain steep orbit, which (b) rejects: at 70 deg of bank the capture
    # swings the edge 32 deg past eta_d, out of the 90 deg view for longer than the
    # brain's target-lost time
    config = steep(1.0, "geometric")
    predicted = envelope.transient_for(config, wall=False)
    assert predicted.out_of_view_s > config.navigation.target_lost_s
    assert any("capturing the edge" in w for w in envelope.check(config))
    result = sim.run(config)
    # THEN flown, the brain keeps the target through the whole predicted window: while the
    # edge is out of view it steers on the edge dead-reckoned from the heading change
    # (companion.navigation), which brings it back. Check (b) is therefore conservative
    # for cylinders: it warns of a loss the brain no longer suffers, and nothing collides.
    entered = next(t for t, e in result.log.events if "AVOID_CYLINDER" in e.split("->")[-1])
    window_end = entered + 2.0 + config.navigation.target_lost_s + predicted.out_of_view_s
    assert not [t for t in _lost(result) if t < window_end]
    assert not result.collided
    # AND the same config with a 50 deg roll limit (the orbit then not flyable, so a wider
    # cylinder) and the capture margin inside 1 s is not: the loss is the transient's
    calm = steep(1.0, "geometric", autopilot__roll_limit_deg=50)
    assert envelope.transient_for(calm, wall=False).out_of_view_s < predicted.out_of_view_s


# ----------------------------------------------------------------------------- at load


def _steep_file(tmp_path) -> Path:
    path = tmp_path / "steep.yaml"
    path.write_text(
        "scenario: steep\n"
        "vehicle: {initial: {position_ne_m: [-150, 0]}}\n"
        "autopilot: {roll_limit_deg: 70}\n"
        f"world: {{obstacles: [{{type: cylinder, center_ne_m: [0, 4], radius_m: {R_STEEP:.3f}}}]}}\n"
        "mission: {waypoints_ne_m: [[300, 0]]}\n"
        "sim: {duration_s: 5}\n"
    )
    return path


def test_every_command_prints_the_envelope_warnings_once_at_load(tmp_path, capsys):
    path = _steep_file(tmp_path)
    expected = envelope.check(load_config(path))
    assert expected
    line = f"warning: outside the guarantee envelope: {expected[0]}"
    # sitl sim
    assert sitl_cli.main(["sim", str(path), "--out", str(tmp_path / "out")]) == 0
    assert capsys.readouterr().err.count(line) == 1
    # sitl fly: warned before anything starts (a bad --speedup then ends it, status 2)
    assert sitl_cli.main(["fly", str(path), "--out", str(tmp_path / "fly"), "--no-lockstep", "--speedup", "-1"]) == 2
    assert capsys.readouterr().err.count(line) == 1
    # companion run: likewise (a bad --source-system ends it before any connection)
    assert companion_cli.main(["run", str(path), "--source-system", "0"]) == 2
    assert capsys.readouterr().err.count(line) == 1
