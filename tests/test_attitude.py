"""Body rates <-> Euler rates (companion.attitude)."""

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from companion.attitude import body_rates_from_euler, euler_rates_from_body
from companion.guidance import GRAVITY_M_S2


def test_steady_banked_turn_body_rates():
    # GIVEN a coordinated turn at 30 deg bank, 15 m/s, wings-level pitch
    phi, v = math.radians(30.0), 15.0
    psi_dot = GRAVITY_M_S2 / v * math.tan(phi)
    # WHEN the Euler rates (0, 0, psi_dot) are expressed as body rates
    p, q, r = body_rates_from_euler(phi, 0.0, 0.0, 0.0, psi_dot)
    # THEN p = 0, q = psi_dot sin(phi), r = psi_dot cos(phi): a gyro sees pitch rate in a turn
    assert p == pytest.approx(0.0, abs=1e-12)
    assert q == pytest.approx(psi_dot * math.sin(phi))
    assert r == pytest.approx(psi_dot * math.cos(phi))
    # and back: the pitch angle does not change, though q is not zero
    assert euler_rates_from_body(phi, 0.0, p, q, r) == pytest.approx((0.0, 0.0, psi_dot), abs=1e-12)


angle = st.floats(-1.4, 1.4)
rate = st.floats(-5.0, 5.0)


@given(angle, angle, rate, rate, rate)
def test_round_trip(phi, theta, a, b, c):
    # the two conversions are inverse away from the pitch singularity
    assert euler_rates_from_body(phi, theta, *body_rates_from_euler(phi, theta, a, b, c)) == pytest.approx(
        (a, b, c), abs=1e-9)
