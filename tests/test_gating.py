"""InnovationGate (systems/gating.py): the chi-square gate, heading re-resolution, foot jumps,
the reacquire time against a direct computation, the re-acquisition shift, the coasting lead and
the state round trip."""

import math

import numpy as np
import pytest

from systems import gating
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
    assert (v.last_seen_t, v.accepted_t, v.estimate_t, v.rejected, v.flips, v.disagreed, v.reacquired) == (
        0.52, 0.51, 0.51 + DT, 1.0, 1.0, 1.0, 0.0)
    assert (v.run_h, v.run_x, v.run_hx) == pytest.approx((DT, 5.0, 5.0 * DT))  # the rejected sample's innovation
    h = _gate()
    h.load(g.state_values())
    assert h.state_values() == g.state_values()


def _track(g, samples, v=(0.5, 0.0, 0.0)):
    """Feeds (t, x) samples of a waist moving along x at v[0] (the filtered velocity given as v,
    the last accepted waist as the track's) to g; returns [(t, accepted, shift)]."""
    out, last = [], None
    for t, x in samples:
        w = [x, 0.0, 0.0]
        ok, w = g.accept([1.0 if math.isfinite(t) else 0.0, t], w, [0.0] * 4, last, list(v), [0.0] * 4)
        if ok:
            last = w
        out.append((t, ok, g.shift))
    return out


def test_a_persistent_shift_is_re_acquired_with_its_size_and_velocity_kept():
    """The track at 0.5 m/s; from t = 0.5 s the measurement is 7 cm ahead for good. Rejected
    until the gate has widened to 7 cm (`reacquire_time`), then accepted as a re-acquisition,
    once: the track moved by 7 cm, its velocity unchanged (the samples move at 0.5 m/s); the
    samples after it are on the track again."""
    jump = 0.07
    g = _gate()
    v = 0.5
    samples = [(k * DT, v * k * DT + (jump if k >= 50 else 0.0)) for k in range(80)]
    out = _track(g, samples, (v, 0.0, 0.0))
    shifted = [(t, s) for t, ok, s in out if s is not None]
    assert len(shifted) == 1 and g.reacquired == 1
    t_acc, s = shifted[0]
    # first accepted at or after the reacquire time from the last sample on the track (0.49 s)
    assert t_acc == pytest.approx(0.49 + math.ceil((reacquire_time(R, jump) - 1e-12) / DT) * DT)
    (a, b) = s
    assert a == pytest.approx((jump, 0.0, 0.0), abs=1e-12) and b == pytest.approx((0.0, 0.0, 0.0), abs=1e-9)
    assert all(ok for t, ok, _ in out if t < 0.5 - 1e-9 or t > t_acc - 1e-9)
    assert not any(ok for t, ok, _ in out if 0.5 - 1e-9 < t < t_acc - 1e-9)


def test_a_re_acquisition_takes_the_velocity_the_rejected_samples_show():
    """The track believes 0.5 m/s; from t = 0.3 s (x = 0.15, the last sample on the track) the
    samples move at 2 m/s, beyond what the gate allows: rejected until the gate has widened,
    then re-acquired with the samples' own line: through the last accepted sample (a = 0) at
    2 m/s (b = 1.5). A line through one rejected sample and the accepted one: the velocity is
    kept (b = 0)."""
    g = _gate()
    samples = [(k * DT, 0.5 * k * DT if k < 30 else 0.15 + 2.0 * (k * DT - 0.3)) for k in range(60)]
    shifted = [s for _, ok, s in _track(g, samples, (0.5, 0.0, 0.0)) if s is not None]
    assert len(shifted) == 1
    (a, b) = shifted[0]
    assert a[0] == pytest.approx(0.0, abs=1e-9) and b[0] == pytest.approx(1.5, abs=1e-9)
    assert a[1:] == pytest.approx((0.0, 0.0), abs=1e-12) and b[1:] == pytest.approx((0.0, 0.0), abs=1e-9)
    assert gating.fit_line(2.0, 0.03, 0.0005, 0.2, 0.005) == (0.1, 0.0)


@pytest.mark.parametrize("what", ["spike", "dropout", "garbage", "small step"])
def test_spikes_gaps_and_small_errors_are_no_shift(what):
    """A 20 cm spike shorter than its reacquire time is never accepted and the track goes on
    without a shift; the first sample after a dropout or NaNs is read as usual even when it is
    off the constant-velocity prediction (the leader accelerated: motion, not a shift); a
    sample rejected once and then one inside the one-period gate: no shift."""
    g = _gate()
    v = 0.5
    samples = []
    for k in range(60):
        t, x = k * DT, v * k * DT
        if what == "spike" and 20 <= k < 20 + round(0.15 / DT):
            x += 0.2
        elif what in ("dropout", "garbage") and 20 <= k < 50:
            x = math.nan if what == "garbage" else x
            t = t if what == "garbage" else math.nan
        elif what in ("dropout", "garbage") and k >= 50:
            x += 0.04  # 4 cm off the prediction after 0.3 s: within that gap's gate
        elif what == "small step" and k == 20:
            x += 0.05
        samples.append((t, x))
    assert 0.15 < reacquire_time(R, 0.2)
    out = _track(g, samples, (v, 0.0, 0.0))
    assert all(s is None for _, _, s in out) and g.reacquired == 0
    assert out[-1][1]  # the track goes on
    if what == "spike":
        assert not any(ok for t, ok, _ in out if 0.2 - 1e-9 < t < 0.35 - 1e-9)


def test_coast_limit_default_is_the_step_length_at_the_gate_acceleration():
    """COAST_LIMIT_S: a leader accelerating at GATE_ACCEL from the extrapolated motion is
    COAST_STEP_M off after it (x = a h^2 / 2)."""
    h = gating.COAST_LIMIT_S
    assert 0.5 * GATE_ACCEL * h * h == pytest.approx(gating.COAST_STEP_M, rel=1e-12)
    assert 0.3 < h < 0.6  # longer than the fault matrix's 0.3 s dropout, shorter than a waltz step's swing


def test_coasting_holds_after_the_limit_at_rest_and_reacquires_at_rest():
    """No sample for longer than the limit: `holding` from the first tick past it (not before),
    `hold` at the estimate moved `lead` ahead at its velocity with zero velocity, kept while
    holding; the next accepted sample ends the hold with a shift that moves the track onto the
    sample with zero velocity (the prediction at rest), heading taken as measured (no pi flip)."""
    limit = 0.2
    g = InnovationGate(R, DT, 0.001, False, coast_limit_s=limit)
    g.accept([1.0, 0.0], [0.0, 0.0, 0.0], [0.0] * 4, None, [0.0] * 3, [0.0] * 4)
    g.coasting_lead(0.0, True, False)
    first = None
    for k in range(1, 40):
        t = k * DT
        lead = g.coasting_lead(t, False, False)
        if g.holding and first is None:
            first = t
            x = [1.0, 0.5, 2.0, -0.25, 0.3, 0.1]
            held = g.hold(x, lead)
            assert held == pytest.approx([1.0 + 0.5 * lead, 0.0, 2.0 - 0.25 * lead, 0.0, 0.3 + 0.1 * lead, 0.0])
        elif g.holding:
            assert g.hold([9.0] * 6, lead) == held  # kept, whatever the estimate does
    assert first == pytest.approx(limit + DT) and g.holds == 1  # the first tick with t - 0 > limit
    # a sample 1 s after the last, 1.1 m away, heading turned by 0.7 pi (continuity would flip it)
    v = [0.4, -0.2, 0.5]
    t = 1.0
    ok, w = g.accept([1.0, t], [1.0, 0.5, 0.7 * math.pi], [0.0] * 4, [0.0, 0.0, 0.0], v, [0.0] * 4)
    assert ok and not g.holding
    assert w[2] == pytest.approx(0.7 * math.pi) and g.flips == 0
    (ax, ay, _), (bx, by, _) = g.shift
    # the translated track (last waist + a, velocity v + b) predicts the sample at rest
    assert (ax + (v[0] + bx) * t, ay + (v[1] + by) * t) == pytest.approx((1.0, 0.5))
    assert (v[0] + bx, v[1] + by) == pytest.approx((0.0, 0.0))
    g.coasting_lead(t, True, False)
    assert not g.holding


def test_no_hold_with_samples_or_an_infinite_limit():
    for limit in (gating.COAST_LIMIT_S, math.inf):
        g = InnovationGate(R, DT, 0.001, False, coast_limit_s=limit)
        g.accept([1.0, 0.0], [0.0, 0.0, 0.0], [0.0] * 4, None, [0.0] * 3, [0.0] * 4)
        for k in range(1, 300):
            t = k * DT
            new = limit == gating.COAST_LIMIT_S and k % 20 == 0  # a sample every 0.2 s
            if new:
                assert g.accept([1.0, t], [0.0, 0.0, 0.0], [0.0] * 4, [0.0, 0.0, 0.0], [0.0] * 3, [0.0] * 4)[0]
            g.coasting_lead(t, new, False)
            assert not g.holding
    with pytest.raises(ValueError):
        InnovationGate(R, DT, 0.001, False, coast_limit_s=0.0)
