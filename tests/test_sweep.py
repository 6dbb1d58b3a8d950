"""Monte Carlo sweeps: local processes and a Dask LocalCluster take the same code path."""

import csv

import numpy as np
import pytest

from analysis.sweep import SweepError, load_sweep, mean_interval, run_sweep, sweep_tasks

SWEEP = """\
scenario: sim-velocity
duration_s: 1.5
seeds: {first: 3, count: 2}
settings:
  - {name: nominal, set: ["sim.control_start_s=0.5"]}
  - {name: no jerk, set: ["sim.control_start_s=0.5", "controller.use_jerk=false"]}
"""


@pytest.fixture
def sweep_file(tmp_path):
    path = tmp_path / "sweep.yaml"
    path.write_text(SWEEP)
    return path


def _rows(path):
    with open(path) as f:
        return list(csv.DictReader(f))


def test_sweep_tasks_cover_every_setting_and_seed(sweep_file):
    tasks = sweep_tasks(load_sweep(sweep_file))
    assert [(name, seed) for name, seed, _ in tasks] == [
        ("nominal", 3), ("nominal", 4), ("no jerk", 3), ("no jerk", 4)]
    assert all("sim.duration_s=1.5" in overrides for _, _, overrides in tasks)


def test_sweep_on_a_dask_local_cluster_matches_local_processes(sweep_file, tmp_path):
    from distributed import Client, LocalCluster

    sweep = load_sweep(sweep_file)
    local = tmp_path / "local"
    local.mkdir()
    run_sweep(sweep, local, workers=2, progress=False)
    dask_out = tmp_path / "dask"
    dask_out.mkdir()
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        with Client(cluster) as client:
            run_sweep(sweep, dask_out, client=client, progress=False)
    for out in (local, dask_out):
        assert {p.name for p in out.iterdir()} >= {"runs.csv", "summary.csv", "summary.png", "sweep.yaml"}
    a, b = _rows(local / "runs.csv"), _rows(dask_out / "runs.csv")
    assert len(a) == len(b) == 4
    for ra, rb in zip(a, b):
        assert (ra["setting"], ra["seed"]) == (rb["setting"], rb["seed"])
        # Same seed, same scenario: the same motion and errors wherever it ran. Not bit for
        # bit: Dask workers run BLAS single-threaded, and the closed loop (OSQP's iteration
        # count, its warm start) carries last-bit differences forward.
        assert float(ra["pos_err_mean_m"]) == pytest.approx(float(rb["pos_err_mean_m"]), rel=1e-3)
        assert int(ra["bound_violations"]) == 0
    summary = _rows(local / "summary.csv")
    assert [s["setting"] for s in summary] == ["nominal", "no jerk"]


def test_mean_interval_is_the_t_interval():
    values = [1.0, 2.0, 3.0, 4.0]
    mean, low, high, n = mean_interval(values)
    # t_{0.975, 3} = 3.182; s = 1.291; half-width = 3.182 * 1.291 / 2 = 2.054
    assert (mean, n) == (2.5, 4)
    assert high - mean == pytest.approx(2.054, abs=1e-3) and mean - low == pytest.approx(2.054, abs=1e-3)
    assert np.isnan(mean_interval([None, float("nan")])[0])


@pytest.mark.parametrize(
    "text, needle",
    [
        ("seeds: {count: 0}\n", "seeds.count"),
        ("duration_s: -1\n", "duration_s"),
        ("settings:\n  - {name: a, set: [controller.nope=1]}\n", "controller.nope"),
        ("settings:\n  - {name: a}\n  - {name: a}\n", "unique"),
        ("setings: []\n", "setings"),
    ],
)
def test_bad_sweep_file_names_the_problem(tmp_path, text, needle):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(SweepError) as info:
        load_sweep(path)
    assert needle in str(info.value) and str(path) in str(info.value)


def test_a_run_that_raises_is_counted_not_fatal(monkeypatch):
    from analysis import sweep as sweep_module

    def broken(*args, **kwargs):
        raise RuntimeError("the follower blew up\nsecond line")

    monkeypatch.setattr("analysis.runs.simulate", broken)
    row = sweep_module.run_one("sim-velocity", "nominal", 3, ["sim.duration_s=1.0"])
    assert row["error"] == "RuntimeError: the follower blew up second line"
    assert row["seed"] == 3 and row["pos_err_mean_m"] is None
    summary = sweep_module.summarize([row, dict(row, error="", bound_violations=0, mpc_failures=0,
                                                pos_err_mean_m=0.01, pos_err_max_m=0.02, ang_err_mean_deg=0.1,
                                                ang_err_max_deg=0.2, mpc_solve_ms_p999=0.7)], ["nominal"])
    assert summary[0]["unhandled_failures"] == 1 and summary[0]["mpc_solve_ms_p999_max"] == 0.7


def test_the_local_cluster_option_writes_throughput(sweep_file, tmp_path):
    import json

    from analysis.sweep import load_sweep, run_sweep

    run_sweep(load_sweep(sweep_file), tmp_path, workers=2, progress=False, local_cluster=True)
    throughput = json.loads((tmp_path / "throughput.json").read_text())
    assert throughput["executor"] == "dask LocalCluster" and throughput["unhandled_failures"] == 0
    assert throughput["runs"] == len(load_sweep(sweep_file).settings) * load_sweep(sweep_file).seeds.count
    assert throughput["runs_per_minute"] > 0 and throughput["mpc_solve_ms_p999_max_over_runs"] > 0
