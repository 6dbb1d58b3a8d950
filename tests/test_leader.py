"""Tests of the truth leader (systems/leader.py, systems/choreography.py, analysis/leader_report.py).

Human waltz ranges used below, and where they come from:

- Tempo: slow (English) waltz is danced at 28-30 bars per minute, 3 beats a bar, one step a
  beat in the basic figures, i.e. 84-90 steps per minute (WDSF / ISTD tempo rules; e.g. the
  tempo table of stepstodance.com, "Tempo"). The brief's wider band for a human leader,
  60-120 steps per minute, is asserted; the default tempo must also land in 84-90.
- Pace: mean waist speed 0.2-1.2 m/s (a human waltz pace: slower than comfortable walking,
  ~1.3 m/s, Bohannon 1997, Age Ageing 26:15; far slower than Viennese-waltz turns of top
  couples, mean 2.09 m/s, Prosen et al. 2013, J. Hum. Kinet. 37:55).
- Peak waist speed below 1.5 m/s and peak turn rate below 180 deg/s: the paper's recorded
  human waltz never saturated its follower bounds v_max = (1.5 m/s, 1.5 m/s, 180 deg/s)
  (Sect. V-A, Table IV). 180 deg/s is also the mean rotation of a Viennese waltz (a full
  turn every two bars at 60 bars per minute), which a slow waltz stays under.
- Peak turn rate above 45 deg/s and peak speed above 0.4 m/s: a natural or reverse turn is
  3/4 of a turn in two bars (ISTD chart), 67.5 deg/s on average at 30 bars per minute, so
  its peak must exceed that; a full heel-lead step of ~0.45 m in one beat (0.69 s) needs a
  peak above its 0.65 m/s mean minus the CoM smoothing.
"""

import math

import numpy as np
import pytest

from diagrams.scenario import LeaderConfig, LeaderVariabilityConfig, ScenarioConfig
from systems import choreography, lipm
from systems.leader import (HEADING_SMOOTHING_S, PORT_NAMES, PORT_SLICES, SAMPLE_SIZE, WaltzLeader, add_leader, generate_leader_motion,
                            smoothed_heading)
from diagrams import params

DT = 0.001


@pytest.fixture(scope="module")
def motion60():
    return generate_leader_motion(LeaderConfig(), seed=3, dt_s=DT, duration_s=60.0)


@pytest.fixture(scope="module")
def exact_motion():
    """No variability at all: the choreography danced exactly."""
    config = LeaderConfig(variability=LeaderVariabilityConfig(0.0, 0.0, 0.0))
    return config, generate_leader_motion(config, seed=0, dt_s=DT, duration_s=40.0)


def _phase_changes(m):
    return np.flatnonzero(np.diff(m.double_support.astype(int)) != 0)


def _single_support_interior(m, margin=3):
    """Indices in single support at least `margin` samples from a phase change."""
    ss = ~m.double_support & (m.step_index >= 0)
    ok = ss.copy()
    for shift in range(1, margin + 1):
        ok[shift:] &= ss[:-shift]
        ok[:-shift] &= ss[shift:]
    idx = np.flatnonzero(ok)
    return idx[(idx > margin) & (idx < len(m.t) - margin - 1)]


def _swing_and_stance(m):
    left, right = m.left_foot[:, :2], m.right_foot[:, :2]
    stance_left = (m.support == 0)[:, None]
    swing = np.where(stance_left, right, left)
    stance = np.where(stance_left, left, right)
    return swing, stance


# ---------------------------------------------------------------------------------------


def test_generates_a_minute_of_motion_on_the_grid():
    # Its cost is measured in benchmarks/bench_perception.py's table, not asserted here.
    m = generate_leader_motion(LeaderConfig(), seed=1, dt_s=DT, duration_s=60.0)
    assert m.t[-1] >= 60.0 - 1e-9 and np.allclose(np.diff(m.t), DT)
    for name in ("com", "com_velocity", "waist_pose", "waist_velocity", "left_foot", "right_foot", "cop"):
        assert getattr(m, name).shape == (len(m.t), 3), name
    assert m.model_state.shape == (len(m.t), 6)
    assert np.all(np.isfinite(m.model_state))


def test_com_position_and_velocity_are_continuous_across_phases(motion60):
    m = motion60
    c, v = m.com[:, :2], m.com_velocity[:, :2]
    # The velocity is the derivative of the position everywhere (central differences).
    fd = (c[2:] - c[:-2]) / (2 * DT)
    assert np.abs(fd - v[1:-1]).max() < 2e-4
    # Across every single/double-support change: no jump in position or velocity.
    changes = _phase_changes(m)
    assert len(changes) > 100
    dpos = np.abs(c[changes + 1] - c[changes]).max()
    dvel = np.abs(v[changes + 1] - v[changes]).max()
    assert dpos < 1.5 * DT, dpos  # at most 1.5 m/s times a sample
    assert dvel < 6.0 * DT, dvel  # bounded acceleration: no velocity step
    # The CoM acceleration is continuous too (the effective ZMP is continuous).
    a = m.com_acceleration[:, :2]
    assert np.abs(a[changes + 1] - a[changes]).max() < 0.05


def test_footholds_are_where_the_choreography_puts_them(exact_motion):
    config, m = exact_motion
    L, w = config.step_length_m, choreography.TRACK_WIDTH_M
    steps = [f for f in m.footholds if f.index >= 0]
    routine = choreography.expand_routine(config.routine, len(steps))
    feet = {0: np.array([0.0, w / 2]), 1: np.array([0.0, -w / 2])}
    heading = 0.0
    for f, rs in zip(steps, routine):
        st = rs.step
        moving = 0 if st.foot == "L" else 1
        heading += math.radians(st.turn_deg)
        c, s = math.cos(heading), math.sin(heading)
        dx, dy = st.forward * L, st.side * L + (w if moving == 0 else -w)
        expected = feet[1 - moving] + np.array([c * dx - s * dy, s * dx + c * dy])
        assert f.foot == moving and f.figure == rs.figure
        np.testing.assert_allclose(f.position, expected, atol=1e-12)
        assert f.yaw == pytest.approx(heading, abs=1e-12)
        feet[moving] = expected
        # The foot arrays sit on the foothold from touchdown until it swings again.
        k = int(round(f.t_weight / m.dt)) - 1
        if k < len(m.t):
            foot = m.left_foot if moving == 0 else m.right_foot
            np.testing.assert_allclose(foot[k, :2], f.position, atol=1e-12)
    assert np.all(m.left_foot[:, 2] == 0.0) and np.all(m.right_foot[:, 2] == 0.0)


def test_step_length_spread_scales_the_steps_within_the_spread(motion60):
    spread = LeaderConfig().variability.step_length_spread
    ratios = []
    for f in motion60.footholds:
        if f.index >= 0 and abs(f.nominal_displacement[0]) > 0.3:
            ratios.append(f.displacement[0] / f.nominal_displacement[0])
    ratios = np.array(ratios)
    assert len(ratios) > 10
    assert np.all(np.abs(ratios - 1.0) <= 3 * spread + 1e-12)
    assert 0.3 * spread < np.std(ratios) < 2.0 * spread


def test_phases_alternate_at_the_tempo(motion60, exact_motion):
    m = motion60
    beat = 60.0 / (3 * LeaderConfig().tempo_bpm)
    steps = [f for f in m.footholds if f.index >= 0]
    # Each step: one single-support phase on the other foot, then one double support.
    ss_support = []
    for k in range(len(steps) - 1):
        sel = m.step_index == k
        ds = m.double_support[sel]
        assert ds[0] == False and ds[-1] == True  # noqa: E712
        assert np.count_nonzero(np.diff(ds.astype(int))) == 1
        ss_support.append(int(m.support[sel][0]))
        assert m.support[sel][-1] == steps[k].foot  # the weight goes to the moved foot
    ss_support = np.array(ss_support)
    assert np.all(ss_support[1:] != ss_support[:-1])  # stance feet alternate
    durations = np.diff([f.t_weight for f in steps])
    assert np.mean(durations) == pytest.approx(beat, rel=0.03)
    assert 0.02 < np.std(durations) / beat < 0.07  # timing jitter 0.04
    share = np.mean(m.double_support[m.step_index >= 0])
    assert share == pytest.approx(LeaderConfig().double_support_fraction, abs=0.01)
    # Without jitter every step is exactly one beat.
    _, m0 = exact_motion
    d0 = np.diff([f.t_weight for f in m0.footholds if f.index >= 0])
    np.testing.assert_allclose(d0, beat, atol=1e-9)


def test_pace_step_rate_speed_and_turn_rate_are_human_waltz(motion60):
    m = motion60
    speed = np.hypot(m.waist_velocity[:, 0], m.waist_velocity[:, 1])
    turn_rate = np.degrees(np.abs(m.waist_velocity[:, 2]))
    steps = [f for f in m.footholds if f.index >= 0]
    steps_per_minute = 60.0 / np.mean(np.diff([f.t_weight for f in steps]))
    assert 0.2 <= speed.mean() <= 1.2, speed.mean()
    assert 60.0 <= steps_per_minute <= 120.0
    assert 84.0 * 0.97 <= steps_per_minute <= 90.0 * 1.03  # 28-30 bars/min, with jitter
    assert 0.4 < speed.max() < 1.5, speed.max()
    assert 45.0 < turn_rate.max() < 180.0, turn_rate.max()


def test_routine_turns_natural_right_and_reverse_left_by_three_quarters(motion60):
    m = motion60
    steps = {f.index: f for f in m.footholds}
    instances = []  # figure instances: a new one at each step 1
    for f in m.footholds:
        if f.index >= 0 and f.step_in_figure == 1:
            instances.append([f])
        elif f.index >= 0 and instances:
            instances[-1].append(f)
    complete = [g for g in instances if len(g) == len(choreography.figure(g[0].figure).steps)]
    names = {g[0].figure for g in complete}
    assert {"natural_turn", "reverse_turn", "closed_change_forward", "box_step", "closed_change_backward"} <= names
    checked = 0
    for g in complete:
        expected = {"natural_turn": -270.0, "reverse_turn": 270.0}.get(g[0].figure, 0.0)
        assert math.degrees(sum(f.turn for f in g)) == pytest.approx(expected, abs=1e-9)
        # The heading array turns by the same amount over the figure. The heading is the
        # step-wise linear one smoothed by a kernel of half-width HEADING_SMOOTHING_S, so it
        # equals the chart heading a half-width before the figure and after it, where the
        # neighbouring steps do not turn.
        t_start = steps[g[0].index - 1].t_weight if g[0].index > 0 else 0.0
        before = steps.get(g[0].index - 1)
        after = steps.get(g[-1].index + 1)
        if before is None or after is None or before.turn != 0.0 or after.turn != 0.0:
            continue
        h = HEADING_SMOOTHING_S
        i0 = int(round(max(0.0, t_start - h) / m.dt))
        i1 = int(round((g[-1].t_weight + h) / m.dt))
        if i1 < len(m.t):
            turned = math.degrees(m.waist_pose[i1, 2] - m.waist_pose[i0, 2])
            assert turned == pytest.approx(expected, abs=1e-6)
            checked += 1
        # A natural turn turns clockwise on every step, a reverse turn counter-clockwise.
        if expected:
            assert all(np.sign(expected) * f.turn > 0 for f in g)
    assert checked >= 6


def test_single_support_motion_satisfies_the_full_model(motion60):
    """Finite-differenced CoM and heading accelerations against model (2) with alpha_s and tau_z."""
    m = motion60
    p = m.params
    w2 = p.g / p.z_c
    idx = _single_support_interior(m)
    c = m.com[:, :2]
    acc = (c[idx + 1] - 2 * c[idx] + c[idx - 1]) / DT**2
    th = m.waist_pose[:, 2]
    thdd = (th[idx + 1] - 2 * th[idx] + th[idx - 1]) / DT**2
    swing, _ = _swing_and_stance(m)
    swing_acc = (swing[idx + 1] - 2 * swing[idx] + swing[idx - 1]) / DT**2
    cop = m.cop[idx, :2]
    xs, ys = (swing[idx] - cop).T
    x, y = (c[idx] - cop).T
    # Translation, with the shared model code (paper eq. (2), f = 0): exact for the leader.
    xdot = np.array([
        lipm.continuous_dynamics(m.model_state[k], swing[k] - m.cop[k, :2], p) for k in idx[::50]
    ])
    np.testing.assert_allclose(xdot[:, [1, 3]], acc[::50], atol=1e-4)
    # Translation, written out here: c_dd = w2 (x + mu x_s).
    model_acc = w2 * np.column_stack([x + p.m_s / p.m * xs, y + p.m_s / p.m * ys])
    assert np.abs(acc - model_acc).max() < 1e-4  # of accelerations up to ~2.5 m/s^2
    # Yaw, with everything the estimator drops.
    alpha_s = ys * swing_acc[:, 0] - xs * swing_acc[:, 1]
    swing_term = w2 * p.m_s / p.I * (xs * y - ys * x)
    full = swing_term + p.m_s / p.I * alpha_s + m.tau_z[idx] / p.I
    tol = 2e-3  # rad/s^2, of heading accelerations up to ~7 rad/s^2
    assert np.abs(thdd - full).max() < tol
    # ... and the estimator's model (alpha_s and tau_z neglected) does not describe the leader.
    assert np.abs(thdd - swing_term).max() > 1000 * tol
    assert np.abs(thdd - (swing_term + m.tau_z[idx] / p.I)).max() > 1000 * tol
    # The leader's body is its own, not Table III.
    assert (p.m, p.m_s, p.I, p.z_c) != (55.0, 10.0, 2.5, 0.9)


def test_cop_rolls_inside_the_stance_foot_heel_to_toe_forward(exact_motion):
    config, m = exact_motion
    _, stance = _swing_and_stance(m)
    steps = {f.index: f for f in m.footholds}
    # Step k stands on the foot that moved in step k - 1 (step 0 on an initial foot).
    first_stance = steps[-2] if m.support[m.step_index == 0][0] == 0 else steps[-1]
    n_steps = int(m.step_index.max()) + 1
    stance_yaw = np.array([first_stance.yaw] + [steps[k].yaw for k in range(n_steps - 1)])
    idx = _single_support_interior(m, margin=1)
    rel = m.cop[idx, :2] - stance[idx]
    yaw = stance_yaw[m.step_index[idx]]
    c, s = np.cos(yaw), np.sin(yaw)
    along = c * rel[:, 0] + s * rel[:, 1]
    across = -s * rel[:, 0] + c * rel[:, 1]
    assert np.all((along / 0.13) ** 2 + (across / 0.05) ** 2 <= 1.0)  # inside a 26 x 10 cm foot
    assert np.abs(along).max() > 0.05  # it does roll
    # Forward steps: the CoP moves towards the toe; backward steps: towards the heel.
    tested = 0
    for f in m.footholds:
        if f.index < 0 or abs(f.nominal_displacement[0]) < 0.3:
            continue
        a = along[m.step_index[idx] == f.index]
        if len(a) < 100:
            continue
        assert np.sign(a[-1] - a[0]) == np.sign(f.nominal_displacement[0]), (f.index, f.figure)
        assert abs(a[-1] - a[0]) > 0.07
        tested += 1
    assert tested > 10


def test_swing_foot_moves_smoothly_on_the_floor(motion60):
    m = motion60
    swing, stance = _swing_and_stance(m)
    for name in ("left_foot", "right_foot"):
        foot = getattr(m, name)
        assert np.all(foot[:, 2] == 0.0)
        v = np.diff(foot[:, :2], axis=0) / DT
        a = np.diff(v, axis=0) / DT
        assert np.hypot(v[:, 0], v[:, 1]).max() < 4.0  # human swing-foot speeds
        assert np.abs(a).max() < 40.0  # no jumps: bounded acceleration
        # At rest when landing and lifting (minimum jerk ends).
        moving = np.hypot(v[:, 0], v[:, 1]) > 1e-9
        starts = np.flatnonzero(np.diff(moving.astype(int)) == 1)
        assert np.all(np.hypot(v[starts + 1, 0], v[starts + 1, 1]) < 0.01)
    idx = _single_support_interior(m)
    gap = np.hypot(*(swing[idx] - stance[idx]).T)
    assert gap.min() > 0.085  # never through the stance foot


def test_same_seed_same_motion_other_seed_differs():
    config = LeaderConfig()
    a = generate_leader_motion(config, seed=11, duration_s=15.0)
    b = generate_leader_motion(config, seed=11, duration_s=15.0)
    c = generate_leader_motion(config, seed=12, duration_s=15.0)
    for name in a.ARRAY_FIELDS:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert a.params == b.params
    assert np.abs(a.com - c.com).max() > 0.01
    assert a.params != c.params
    ta = [f.t_weight for f in a.footholds]
    tc = [f.t_weight for f in c.footholds]
    assert ta[:10] != tc[:10]


def test_sample_interpolates_the_grid_linearly(motion60):
    m = motion60
    t = np.array([0.0, 1.2345, 7.0005, 59.9999])
    s = m.sample(t)
    k = np.floor(t / DT).astype(int)
    f = (t - m.t[k]) / DT
    expected = m.com[k] * (1 - f)[:, None] + m.com[k + 1] * f[:, None]
    np.testing.assert_allclose(s["com"], expected, atol=1e-12)
    np.testing.assert_array_equal(s["support"], m.support[k])
    one = m.sample(3.0)
    np.testing.assert_allclose(one["waist_pose"], m.waist_pose[3000], atol=1e-12)


def test_tracked_frame_is_d_ahead_along_the_heading(motion60):
    m = motion60
    d = 0.3
    p_h = m.tracked_frame(d)
    np.testing.assert_allclose(np.hypot(*(p_h[:, :2] - m.waist_pose[:, :2]).T), d, atol=1e-12)
    np.testing.assert_array_equal(p_h[:, 2], m.waist_pose[:, 2])
    fd = (p_h[2:] - p_h[:-2]) / (2 * DT)
    assert np.abs(fd - m.tracked_frame_velocity(d)[1:-1]).max() < 2e-3


def test_leaf_system_outputs_equal_the_arrays():
    from pydrake.systems.framework import DiagramBuilder

    config = ScenarioConfig()
    config.sim.duration_s = 6.0
    builder = DiagramBuilder()
    leader = add_leader(builder, **params.leader_params(config))
    assert isinstance(leader, WaltzLeader) and leader.get_name() == "WaltzLeader"
    assert [leader.get_output_port(i).get_name() for i in range(leader.num_output_ports())] == [*PORT_NAMES, "sample"]
    assert leader.num_input_ports() == 0
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    m = leader.motion
    assert m.t[-1] >= config.sim.duration_s
    d = config.controller.d
    expected = {
        "waist_pose": m.waist_pose, "waist_velocity": m.waist_velocity, "com": m.com,
        "left_foot": m.left_foot, "right_foot": m.right_foot, "cop": m.cop,
        "model_state": m.model_state, "tracked_frame": m.tracked_frame(d),
        "tracked_frame_velocity": m.tracked_frame_velocity(d),
        "phase": np.column_stack([m.double_support, m.support]).astype(float),
    }
    lc = leader.GetMyContextFromRoot(context)
    for k in (0, 1, 1234, 2500, 4321, 5999):
        context.SetTime(m.t[k])
        for name, arr in expected.items():
            np.testing.assert_allclose(leader.GetOutputPort(name).Eval(lc), arr[k], atol=1e-12, err_msg=name)
    # Between grid points: the linear interpolation of `sample`.
    context.SetTime(2.3456)
    s = m.sample(2.3456)
    for name in ("waist_pose", "com", "left_foot", "cop", "model_state"):
        np.testing.assert_allclose(leader.GetOutputPort(name).Eval(lc), s[name], atol=1e-12)
    np.testing.assert_allclose(leader.GetOutputPort("phase").Eval(lc), [s["double_support"], s["support"]])
    # Model state is the paper state in the CoP frame.
    np.testing.assert_allclose(m.model_state, lipm.world_to_cop(
        np.column_stack([m.com[:, 0], m.com_velocity[:, 0], m.com[:, 1], m.com_velocity[:, 1],
                         m.waist_pose[:, 2], m.waist_velocity[:, 2]]), m.cop[:, :2]), atol=1e-12)


def test_choreography_figures_and_chaining():
    names = LeaderConfig().routine
    for name in ("closed_change_forward", "closed_change_backward", "natural_turn", "reverse_turn", "box_step"):
        fig = choreography.figure(name)
        assert fig.source
        feet = [s.foot for s in fig.steps]
        assert all(a != b for a, b in zip(feet, feet[1:]))
    assert choreography.nominal_turn_deg("natural_turn") == pytest.approx(-270.0)
    assert choreography.nominal_turn_deg("reverse_turn") == pytest.approx(270.0)
    routine = choreography.expand_routine(names, 100)
    feet = [rs.step.foot for rs in routine]
    assert all(a != b for a, b in zip(feet, feet[1:]))  # the feet alternate throughout
    for rs in routine:
        if rs.figure == "natural_turn" and rs.step_in_figure == 1:
            assert rs.step.foot == "R"
        if rs.figure == "reverse_turn" and rs.step_in_figure == 1:
            assert rs.step.foot == "L"
    first_pass = sum(len(choreography.figure(n).steps) for n in names)
    assert not any(rs.inserted for rs in routine[:first_pass])
    with pytest.raises(ValueError, match="unknown waltz figure"):
        choreography.expand_routine(["tango_walk"], 3)


def test_leader_report_writes_npz_csv_png(tmp_path):
    from analysis.leader_report import CSV_HEADER, write_leader_run

    config = ScenarioConfig()
    config.sim.duration_s = 12.0
    summary = write_leader_run(config, tmp_path)
    lines = (tmp_path / "leader.csv").read_text().splitlines()
    assert lines[0] == CSV_HEADER
    rows = np.loadtxt(tmp_path / "leader.csv", delimiter=",", skiprows=1)
    np.testing.assert_allclose(np.diff(rows[:, 0]), 0.01, atol=1e-6)
    assert rows[-1, 0] == pytest.approx(12.0)
    assert np.all((rows[:, 3] > 0.8) & (rows[:, 3] < 1.1))  # pelvis height ~ z_c
    assert np.all(rows[:, [7, 10]] == 0.0)  # feet on the floor
    data = np.load(tmp_path / "leader.npz")
    assert data["com"].shape[0] == 12001 and "foothold_position" in data
    assert (tmp_path / "leader.png").stat().st_size > 20000
    assert 0.2 < summary["mean_waist_speed_mps"] < 1.2
    assert summary["natural_turn_total_deg"] == pytest.approx(-270.0)


def test_com_integrates_the_model_step_by_step_with_rk4(motion60):
    """An independent RK4 rollout of c_dd = w2 (c - z), z = (1 + mu) p - mu s, over single supports."""
    m = motion60
    p = m.params
    w2, mu = p.g / p.z_c, p.m_s / p.m
    swing, _ = _swing_and_stance(m)
    z = (1 + mu) * m.cop[:, :2] - mu * swing
    starts = np.flatnonzero(np.diff(m.double_support.astype(int)) == -1) + 1
    checked = 0
    for k0 in starts[2:14]:
        ss = np.flatnonzero(~m.double_support[k0:])
        k1 = k0 + np.flatnonzero(np.diff(ss) > 1)[0] if np.any(np.diff(ss) > 1) else k0 + len(ss) - 1
        x = np.concatenate([m.com[k0, :2], m.com_velocity[k0, :2]])

        def f(state, zz):
            return np.concatenate([state[2:], w2 * (state[:2] - zz)])

        for k in range(k0, k1):
            zm = 0.5 * (z[k] + z[k + 1])
            a = f(x, z[k])
            b = f(x + 0.5 * DT * a, zm)
            c = f(x + 0.5 * DT * b, zm)
            d = f(x + DT * c, z[k + 1])
            x = x + DT / 6 * (a + 2 * b + 2 * c + d)
        np.testing.assert_allclose(x[:2], m.com[k1, :2], atol=2e-6)
        np.testing.assert_allclose(x[2:], m.com_velocity[k1, :2], atol=2e-5)
        checked += 1
    assert checked == 12
    # The CoM stays over a human base of support: within 25 cm of the CoP.
    assert np.hypot(m.model_state[:, 0], m.model_state[:, 2]).max() < 0.25


# ---------------------------------------------------------------------------------------
# Smoothness: what a human's ground reaction force allows, and what the follower can do.


def test_smoothed_heading_is_monotone_exact_and_differentiates_consistently():
    t = np.arange(0.0, 6.0, DT)
    knot_t = np.array([0.0, 1.0, 1.7, 2.4, 3.1, 4.5])
    knot_th = np.array([0.0, 0.0, -0.5, -1.6, -2.3, -2.3])  # a turn to the right, then straight
    h = 0.3
    th, thd, thdd, thddd = smoothed_heading(t, knot_t, knot_th, h)
    assert np.all(np.diff(th) <= 1e-12)  # monotone like the knots: no overshoot
    np.testing.assert_allclose(np.gradient(th, DT)[5:-5], thd[5:-5], atol=1e-5)
    np.testing.assert_allclose(np.gradient(thd, DT)[5:-5], thdd[5:-5], atol=1e-4)
    np.testing.assert_allclose(np.gradient(thdd, DT)[5:-5], thddd[5:-5], atol=2e-3)
    # acceleration and jerk continuous (no jumps between samples beyond the next derivative)
    assert np.abs(np.diff(thdd)).max() < 1.01 * np.abs(thddd).max() * DT + 1e-9
    # exactly the piecewise-linear heading where that is straight over [t - h, t + h]
    flat = (t < 1.0 - h) | (t > 3.1 + h)
    np.testing.assert_allclose(th[flat], np.interp(t[flat], knot_t, knot_th), atol=1e-12)


def test_cop_rate_is_continuous_through_the_weight_transfer(motion60):
    m = motion60
    changes = _phase_changes(m)
    v = np.diff(m.cop[:, :2], axis=0) / DT
    # the CoP rolls and crosses to the other foot without a jump of its rate (a jump would be
    # a step of the ground reaction force's rate: a jump of the CoM jerk)
    # (the CoP's rate is ~0.3 m/s rolling and ~2-3 m/s crossing: a jump would be of that size;
    # a continuous rate changes by at most its acceleration, < 100 m/s^2, times 1 ms)
    jumps = np.hypot(*(v[changes] - v[changes - 1]).T)
    assert jumps.max() < 0.1, jumps.max()  # m/s, over one 1 ms sample
    assert np.abs(np.diff(v, axis=0)).max() < 0.1
    speed = np.hypot(*v.T)
    assert 1.0 < speed.max() < 4.0  # it does cross quickly (feet 0.1-0.5 m apart in ~0.17 s)


def test_tracked_frame_stays_inside_the_robots_bounds_with_margin():
    """The tracked frame p_h (d = 0.3 m) of the default routine against Table IV.

    A human waist cannot demand more: horizontal ground reaction forces of walking peak at
    about 0.2 body weight at normal speed, i.e. ~2 m/s^2 of CoM acceleration (D. A. Winter,
    "Biomechanics and Motor Control of Human Movement", 4th ed., 2009; larger the faster one
    walks: A. Nilsson, A. Thorstensson, Acta Physiol. Scand. 136:217, 1989), and they change
    sign through a double support of ~0.1 s, ~0.4 body weight in ~0.1 s: ~40 m/s^3 of CoM jerk.
    The leader's waist (its CoM) peaks at 2.3-2.6 m/s^2 in the side steps of a slow waltz
    (foot centres 0.44 m apart in one beat) and at ~45-52 m/s^3 through the weight transfers:
    a human's, and below a_max = 3 m/s^2 and j_max = 105 m/s^3 with margin. The heading
    (peaks ~100 deg/s, 4-4.6 rad/s^2) is far inside 180 deg/s, 360 deg/s^2, 25200 deg/s^3.
    Differences at the control period (10 ms), what the MPC sees.
    """
    config = ScenarioConfig()
    c = config.controller
    v_max = np.array(c.v_max) * np.array([1.0, 1.0, math.pi / 180.0])
    a_max = np.array(c.a_max) * np.array([1.0, 1.0, math.pi / 180.0])
    j_max = np.array(c.j_max) * np.array([1.0, 1.0, math.pi / 180.0])
    worst = np.zeros((3, 3))
    for seed in (1, 2, 3):
        m = generate_leader_motion(config.leader, seed=seed, dt_s=DT, duration_s=60.0)
        step = int(round(c.dt / DT))
        p = m.tracked_frame(c.d)[::step]
        v = np.diff(p, axis=0) / c.dt
        a = np.diff(v, axis=0) / c.dt
        j = np.diff(a, axis=0) / c.dt
        for row, x in enumerate((v, a, j)):
            worst[row] = np.maximum(worst[row], np.abs(x).max(axis=0))
        com_a = np.abs(np.diff(m.com[::step, :2], n=2, axis=0)).max() / c.dt**2
        assert 1.0 < com_a < 2.8, com_a  # a human's CoM (see above), not a robot's
    v_w, a_w, j_w = worst
    assert np.all(v_w < 0.7 * v_max), v_w
    assert np.all(a_w[:2] < 0.9 * a_max[:2]), a_w
    assert a_w[2] < 0.8 * a_max[2], a_w
    assert np.all(j_w[:2] < 0.6 * j_max[:2]), j_w
    assert j_w[2] < 0.1 * j_max[2], j_w


def test_the_leader_stands_in_hold_for_the_preparation_beats():
    from diagrams.scenario import ScenarioError, load_scenario

    config = LeaderConfig()
    beat = 60.0 / (3 * config.tempo_bpm)
    m = generate_leader_motion(config, seed=4, dt_s=DT, duration_s=6.0)
    first = min(f.t_touchdown for f in m.footholds if f.index >= 0)
    standing = m.t < config.preparation_beats * beat * 0.97  # the first step may come a little early
    assert np.all(m.double_support[standing]) and np.all(m.step_index[standing] == -1)
    still = m.t < (config.preparation_beats - 1.0) * beat - 0.5  # weight shift in the last beat
    assert np.hypot(*m.com_velocity[still, :2].T).max() < 0.02
    assert first > config.preparation_beats * beat
    with pytest.raises(ScenarioError, match="preparation_beats"):
        load_scenario("sim-velocity", ["leader.preparation_beats=0"])


@pytest.mark.parametrize("duration_s", [0.2, 3.0])
def test_run_shorter_than_the_preparation_bar_has_a_motion(duration_s):
    """At 5.5 bars/min the leader stands in hold for ~11 s; a shorter run still gets samples."""
    from diagrams.scenario import load_scenario

    config = load_scenario("experiment-acceleration").leader
    motion = generate_leader_motion(config, 0, duration_s=duration_s)
    assert motion.t[0] == 0.0 and motion.t[-1] == pytest.approx(duration_s)
    assert np.all(np.isfinite(motion.com)) and np.all(motion.double_support)


def _per_port_interpolation(motion, d, t):
    """The leader's outputs at t as each port interpolated its own array before the ports
    became slices of one cache entry (the former WaltzLeader, verbatim arithmetic)."""
    s = (t - float(motion.t[0])) / float(motion.dt)
    K = len(motion.t)
    if s <= 0.0:
        k, f = 0, 0.0
    elif s >= K - 1:
        k, f = K - 2, 1.0
    else:
        k = min(int(math.floor(s + 1e-9)), K - 2)
        f = min(max(s - k, 0.0), 1.0)
    arrays = {
        "waist_pose": motion.waist_pose, "waist_velocity": motion.waist_velocity, "com": motion.com,
        "left_foot": motion.left_foot, "right_foot": motion.right_foot, "cop": motion.cop,
        "model_state": motion.model_state, "tracked_frame": motion.tracked_frame(d),
        "tracked_frame_velocity": motion.tracked_frame_velocity(d),
    }
    out = {name: a[k] * (1.0 - f) + a[k + 1] * f for name, a in arrays.items()}
    phase = np.column_stack([motion.double_support.astype(float), motion.support.astype(float)])
    out["phase"] = phase[k + 1] if f > 1.0 - 1e-9 else phase[k]
    return out


def test_ports_are_bit_equal_to_per_port_interpolation_at_random_times():
    """One cache entry serves every port: same values, to the bit, as interpolating each
    port's own array, at random times, grid times, phase changes and beyond both ends."""
    from pydrake.systems.framework import DiagramBuilder

    config = ScenarioConfig()
    config.sim.duration_s = 8.0
    builder = DiagramBuilder()
    leader = add_leader(builder, **params.leader_params(config))
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    lc = leader.GetMyContextFromRoot(context)
    m, d = leader.motion, leader.d
    rng = np.random.default_rng(7)
    changes = _phase_changes(m)
    times = np.concatenate([rng.uniform(0.0, m.t[-1], 300), m.t[rng.integers(0, len(m.t), 50)],
                            m.t[changes], m.t[changes + 1], m.t[changes] + 0.3 * DT, m.t[changes] + (1 - 1e-12) * DT,
                            [-1.0, 0.0, m.t[-1], m.t[-1] + 2.0], 0.01 * np.arange(1, 700)])
    assert SAMPLE_SIZE == sum(s.stop - s.start for s in PORT_SLICES.values())
    for t in times:
        context.SetTime(float(t))
        expected = _per_port_interpolation(m, d, float(t))
        sample = np.array(leader.GetOutputPort("sample").Eval(lc))
        for name in PORT_NAMES:
            got = np.array(leader.GetOutputPort(name).Eval(lc))
            assert np.array_equal(got, expected[name]), (name, t)
            assert np.array_equal(sample[PORT_SLICES[name]], expected[name]), (name, t)
