"""InnovationGate (systems/gating.py): the chi-square gate, heading re-resolution, foot jumps,
the reacquire time against a direct computation, the coasting lead and the state round trip."""

import math

import numpy as np
import pytest

from systems.gating import (CHI2_GATE, FOOT_JUMP_M, FOOT_SPEED_MPS, GATE_ACCEL, GATE_SIZE, GATE_VELOCITY_ERR, GateState,
                            InnovationGate, gate_variance, reacquire_time)

R = 0.003 ** 2
DT = 0.01


def _gate(compensate=False):
    return InnovationGate(R, DT, 0.001, compensate)


def test_reacquire_time_solves_the_gate_equation():
    """jump^2 = CHI2 (R + (A h^2 / 2)^2 + (V h)^2): a quadratic in u = h^2,
    (A^2 / 4) u^2 + V^2 u + R - jump^2 / CHI2 = 0, solved in closed form."""
    assert reacquire_time(R, 0.005) == 0.0  # inside the gate at once
    for jump in (0.05, 0.2, 1.0):
        a, b, c = GATE_ACCEL ** 2 / 4.0, GATE_VELOCITY_ERR ** 2, R - jump ** 2 / CHI2_GATE
        u = (-b + math.sqrt(b * b - 4.0 * a * c)) / (2.0 * a)
        assert reacquire_time(R, jump) == pytest.approx(math.sqrt(u), abs=1e-12)
        assert jump ** 2 == pytest.approx(CHI2_GATE * gate_variance(R, math.sqrt(u)), rel=1e-12)


def test_a_persistent_jump_is_accepted_after_the_reacquire_time_and_a_spike_never():
    jump = 0.2
    h_acc = reacquire_time(R, jump)
    g = _gate()
    ok, _ = g.accept([1.0, 0.0], [0.0, 0.0, 0.0], [0.0] * 4, None, [0.0] * 3, [0.0] * 4)
    assert ok and g.accepted_t == 0.0
    accepted_at = None
    for k in range(1, 60):
        t = k * DT
        ok, _ = g.accept([1.0, t], [jump, 0.0, 0.0], [0.0] * 4, [0.0, 0.0, 0.0], [0.0] * 3, [0.0] * 4)
        if ok:
            accepted_at = t
            break
    # the first sample at or after the reacquire time (the last accepted sample is at t = 0)
    assert accepted_at == pytest.approx(math.ceil(h_acc / DT - 1e-9) * DT)
    assert g.rejected == round(accepted_at / DT) - 1


def test_heading_is_re_resolved_by_pi_and_a_big_turn_rejected():
    g = _gate()
    g.accept([1.0, 0.0], [0.0, 0.0, 0.2], [0.0] * 4, None, [0.0] * 3, [0.0] * 4)
    ok, w = g.accept([1.0, DT], [0.0, 0.0, 0.2 + math.pi + 0.01], [0.0] * 4, [0.0, 0.0, 0.2], [0.0] * 3, [0.0] * 4)
    assert ok and w[2] == pytest.approx(0.21, abs=1e-12) and g.flips == 1
    ok, _ = g.accept([1.0, 2 * DT], [0.0, 0.0, 0.2 + math.radians(60)], [0.0] * 4, [0.0, 0.0, 0.2], [0.0] * 3,
                     [0.0] * 4)
    assert not ok and g.rejected == 1


def test_non_finite_stale_and_foot_jumps_are_rejected():
    g = _gate()
    g.accept([1.0, 0.0], [0.0, 0.0, 0.0], [0.0] * 4, None, [0.0] * 3, [0.0] * 4)
    last = ([0.0, 0.0, 0.0], [0.0] * 3, [0.0] * 4)
    assert not g.accept([1.0, DT], [math.nan, 0.0, 0.0], [0.0] * 4, *last)[0]
    assert not g.accept([1.0, -DT], [0.0, 0.0, 0.0], [0.0] * 4, *last)[0]  # older than the last accepted
    assert not g.accept([0.0, 3 * DT], [0.0, 0.0, 0.0], [0.0] * 4, *last)[0]  # not valid: not even seen
    jump = FOOT_JUMP_M + FOOT_SPEED_MPS * 4 * DT + 0.01
    assert not g.accept([1.0, 4 * DT], [0.0, 0.0, 0.0], [jump, 0.0, 0.0, 0.0], *last)[0]
    assert g.rejected == 3
    assert g.accept([1.0, 5 * DT], [0.0, 0.0, 0.0], [0.01, 0.0, 0.0, 0.0], *last)[0]
    assert not g.accept([1.0, 5 * DT], [0.0, 0.0, 0.0], [0.01, 0.0, 0.0, 0.0], *last)[0]  # the same sample again


def test_coasting_lead():
    g = _gate()
    g.accept([1.0, 1.0], [0.0, 0.0, 0.0], [0.0] * 4, None, [0.0] * 3, [0.0] * 4)
    assert g.coasting_lead(1.001, True, True) == 0.0  # a new sample: no lead
    # no sample, EKF running: its time update moved the estimate one period per tick
    assert g.coasting_lead(1.011, False, True) == 0.0 and g.estimate_t == pytest.approx(1.01)
    # no sample, no EKF: the pose is the last sample's, the lead grows once over a period
    assert g.coasting_lead(1.021, False, False) == pytest.approx(0.021)
    c = _gate(compensate=True)
    c.accept([1.0, 1.0], [0.0, 0.0, 0.0], [0.0] * 4, None, [0.0] * 3, [0.0] * 4)
    assert c.coasting_lead(1.001, True, False) == pytest.approx(0.002)  # tick + controller delay


def test_state_round_trips_through_its_named_layout():
    g = _gate()
    g.accept([1.0, 0.5], [0.0, 0.0, 0.0], [0.0] * 4, None, [0.0] * 3, [0.0] * 4)
    g.accept([1.0, 0.51], [0.0, 0.0, math.pi], [0.0] * 4, [0.0, 0.0, 0.0], [0.0] * 3, [0.0] * 4)
    g.coasting_lead(0.511, True, True)
    g.accept([1.0, 0.52], [5.0, 0.0, 0.0], [0.0] * 4, [0.0, 0.0, 0.0], [0.0] * 3, [0.0] * 4)
    g.coasting_lead(0.521, False, True)
    v = GateState(np.array(g.state_values()))
    assert len(g.state_values()) == GATE_SIZE
    assert (v.last_seen_t, v.accepted_t, v.estimate_t, v.rejected, v.flips) == (0.52, 0.51, 0.51 + DT, 1.0, 1.0)
    h = _gate()
    h.load(g.state_values())
    assert h.state_values() == g.state_values()
