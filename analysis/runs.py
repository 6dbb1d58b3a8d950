"""Runs of a scenario scored and written: what `pbdr simulate` and the studies call.

    from diagrams import load_scenario
    from analysis.runs import simulate
    log, metrics, stats = simulate(scenario=load_scenario("sim-velocity"))
"""

from pathlib import Path

import numpy as np

from analysis.metrics import compute_metrics
from analysis.run_folder import provenance, write_json
from diagrams.scenario import ScenarioConfig, dump_scenario
from diagrams.simulate import simulate_log


def simulate(*, scenario: ScenarioConfig, quiet: bool = True):
    """Runs the closed loop of `scenario` and scores it.

    Args:
        scenario: the resolved scenario.
        quiet: no progress bar.

    Returns:
        (log, metrics, stats): the log dict, the metrics.json dict, simulator statistics.
    """
    log, stats = simulate_log(scenario=scenario, quiet=quiet)
    return log, compute_metrics(log, scenario, stats["wall_time_s"]), stats


def run(*, scenario: ScenarioConfig, out_dir, quiet: bool = False, figures: bool = True) -> dict:
    """Simulates and writes log.npz, metrics.json, scenario.yaml, run.json and figures into out_dir.

    Args:
        scenario: the resolved scenario.
        out_dir: an existing, empty folder (the CLI hands a temporary one).
        quiet: no progress bar.
        figures: write the PNG figures.

    Returns:
        The metrics dict.
    """
    out_dir = Path(out_dir)
    (out_dir / "scenario.yaml").write_text(dump_scenario(scenario))
    log, metrics, stats = simulate(scenario=scenario, quiet=quiet)
    np.savez_compressed(out_dir / "log.npz", **log)
    write_json(out_dir / "metrics.json", metrics)
    write_json(out_dir / "run.json", {"verb": "simulate", "simulator": stats, **provenance(),
                                      "scenario": scenario.name, "seed": int(scenario.sim.seed),
                                      "leader_seed": int(scenario.leader_seed)})
    if figures:
        from analysis.figures import write_run_figures

        write_run_figures(log, scenario, out_dir)
    return metrics
