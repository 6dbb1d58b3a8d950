"""The README's results tables, made by code: one command writes them, a test reruns the
cheapest rows and fails when the README and the code disagree.

    python -m analysis.readme_tables                  # print every table
    python -m analysis.readme_tables simulation       # print one
    python -m analysis.readme_tables --write [NAME]   # rewrite the README's blocks in place
    python -m analysis.readme_tables --check [NAME]   # exit 1 where the README differs

In README.md a generated table sits between `<!-- readme_tables: NAME -->` and
`<!-- /readme_tables -->`; everything else in the README is prose. Deterministic tables only:
the timing tables (`pbdr bench`, `pbdr hil`) depend on the machine and its load, and say so
beside them, with their own commands (`analysis.bench`, `analysis.hil_table`).
"""

import argparse
import math
import re
import sys
from pathlib import Path
from typing import Callable, Dict, List, Tuple

import numpy as np

README = Path(__file__).resolve().parents[1] / "README.md"

# (scenario, profile, seed) rows of the simulation table (20 s runs): the scenarios' default
# profile (robust) and the paper's, side by side.
SIMULATION_ROWS = (("sim-velocity", "robust", 0), ("sim-velocity", "robust", 11), ("sim-acceleration", "robust", 0),
                   ("sim-velocity", "paper", 0), ("sim-velocity", "paper", 11), ("sim-acceleration", "paper", 0))
SIMULATION_HEADER = (
    "| scenario, profile, seed (20 s) | first < 1 cm | < 1 cm for good | RMS after 2 s | max after 2 s | share >= 1 cm "
    "after 2 s | mean pos. error | mean ang. error | bound violations | MPC failures |\n"
    "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")


def _seconds(value) -> str:
    return "never" if value is None else f"{value:.2f} s"


def simulation_row(scenario: str, profile: str, seed: int, duration_s: float = 20.0) -> str:
    """One row of the simulation table: `pbdr simulate --scenario S --seed K --set
    controller.profile=P`'s metrics (times since the control start)."""
    from analysis.runs import simulate
    from diagrams.scenario import load_scenario

    _, m, _ = simulate(scenario=load_scenario(scenario, [f"sim.seed={seed}", f"sim.duration_s={duration_s}",
                                                         f"controller.profile={profile}"]))
    return (f"| {scenario}, {profile}, {seed} | {_seconds(m['first_below_1cm_s'])} | {_seconds(m['time_to_1cm_s'])} | "
            f"{1000 * m['pos_err_rms_after_2s_m']:.2f} mm | {1000 * m['pos_err_max_after_2s_m']:.2f} mm | "
            f"{100 * m['share_above_1cm_after_2s']:.2f}% | {1000 * m['pos_err_mean_m']:.2f} mm | "
            f"{m['ang_err_mean_deg']:.2f}° | {m['bound_violations']} | {m['mpc_failures']} |")


def simulation_table() -> str:
    return SIMULATION_HEADER + "\n" + "\n".join(simulation_row(s, p, k) for s, p, k in SIMULATION_ROWS)


# Seeds of the summary under the simulation table: 0-9 and 11 (sim-velocity, 20 s).
SEED_SUMMARY_SEEDS = tuple(range(10)) + (11,)


def simulation_seeds_row(seeds=SEED_SUMMARY_SEEDS, scenario: str = "sim-velocity", profile: str = "robust",
                         duration_s: float = 20.0) -> str:
    """One row over many seeds of `pbdr simulate --scenario S --seed K --set
    controller.profile=P`: the mean of the per-seed mean errors, their range, the range of the
    largest error after 2 s, the totals of bound violations and MPC failures."""
    from analysis.runs import simulate
    from diagrams.scenario import load_scenario

    runs = [simulate(scenario=load_scenario(scenario, [f"sim.seed={k}", f"sim.duration_s={duration_s}",
                                                       f"controller.profile={profile}"]))[1]
            for k in seeds]
    mean = [1000 * m["pos_err_mean_m"] for m in runs]
    late = [1000 * m["pos_err_max_after_2s_m"] for m in runs]
    names = f"{seeds[0]}-{seeds[-2]} and {seeds[-1]}" if len(seeds) > 2 else ", ".join(map(str, seeds))
    return (f"| {scenario}, {profile}, {names} | {np.mean(mean):.2f} mm | {min(mean):.2f}-{max(mean):.2f} mm | "
            f"{min(late):.2f}-{max(late):.2f} mm | {sum(m['bound_violations'] for m in runs)} | "
            f"{sum(m['mpc_failures'] for m in runs)} |")


def simulation_seeds_table(seeds=SEED_SUMMARY_SEEDS) -> str:
    return ("| scenario, profile, seeds (20 s) | mean of the mean errors | mean error per seed | max after 2 s per "
            "seed | bound violations | MPC failures |\n| --- | ---: | ---: | ---: | ---: | ---: |\n"
            + "\n".join(simulation_seeds_row(seeds, "sim-velocity", profile) for profile in ("robust", "paper")))

def channels_table() -> str:
    from analysis.hil_table import channel_table

    return channel_table()


def controllers_table(rows=None) -> str:
    """`python -m analysis.compare_controllers --seeds 0 11 --duration 20` (all its rows, or
    the first `rows`)."""
    from analysis.compare_controllers import ROWS, markdown_table, run_rows

    return markdown_table(run_rows("sim-velocity", [0, 11], 20.0, rows=ROWS[:rows] if rows else ROWS))


def experiments_table(profile: str = "") -> str:
    """`python -m analysis.experiment_table --seeds 0 5 --duration 30 [--set controller.profile=P]`."""
    from analysis.experiment_table import markdown_table, simulate_runs

    overrides = [f"controller.profile={profile}"] if profile else []
    return markdown_table(simulate_runs([0, 5], 30.0, None, overrides=overrides))


def faults_table() -> str:
    """`python -m analysis.fault_matrix --set controller.profile=paper`."""
    from analysis.fault_matrix import fault_matrix, markdown

    return markdown(fault_matrix(14.0, 0, None, overrides=["controller.profile=paper"]))


def scenarios_table() -> str:
    from diagrams.scenario_doc import shipped_scenarios

    rows = ["| scenario | what it is |", "| --- | --- |"]
    rows += [f"| `{name}` | {line} |" for name, line in shipped_scenarios()]
    return "\n".join(rows)


def _predict(**kwargs) -> dict:
    """`pbdr predict`'s prediction.json for these run_predict arguments (files in a temp dir)."""
    import tempfile

    from analysis.prediction import run_predict

    with tempfile.TemporaryDirectory() as tmp:
        return run_predict(out_dir=tmp, quiet=True, **kwargs)


def _rmse_cells(pos_m, ang_deg) -> str:
    return " | ".join(f"{100 * p:.2f} / {a:.2f}" for p, a in zip(pos_m, ang_deg))


# Seeds of the prediction table (sim-velocity's leader); the first is rerun by the test.
PREDICTION_SEEDS = (0, 7)
PREDICTION_HEADER = ("| | T = 0.1 s | T = 0.2 s | T = 0.3 s |\n"
                     "| --- | ---: | ---: | ---: |")


def prediction_rows(seed: int) -> List[str]:
    """`pbdr predict --scenario sim-velocity --seed S`: the paper's LIPM predictor and, for the
    first seed, constant velocity and the phase-aware predictor on the same samples."""
    from analysis.prediction import PREDICT_DURATION_S
    from diagrams.scenario import load_scenario

    config = load_scenario("sim-velocity", [f"sim.seed={seed}", f"sim.duration_s={PREDICT_DURATION_S}"])
    r = _predict(config=config, seed=seed)
    rows = [f"| LIPM predictor (paper's), seed {seed} | {_rmse_cells(r['pos_rmse_m'], r['ang_rmse_deg'])} |"]
    if seed == PREDICTION_SEEDS[0]:
        cv, aware = r["baselines"]["const_velocity"], r["variants"]["phase_aware"]
        rows.append(f"| constant velocity, seed {seed} | {_rmse_cells(cv['pos_rmse_m'], cv['ang_rmse_deg'])} |")
        rows.append(f"| LIPM, phase-aware (`estimator.predictor=phase_aware`), seed {seed} | "
                    f"{_rmse_cells(aware['pos_rmse_m'], aware['ang_rmse_deg'])} |")
    return rows


def prediction_table() -> str:
    from systems.paper_tables import TABLE_II_PREDICTION_RMSE as paper

    first = ("| paper Table II | " + " | ".join(
        f"{100 * p:.2f} cm / {a:.2f}°" for p, a in zip(paper["pos_rmse_m"], paper["ang_rmse_deg"])) + " |")
    rows = [row for seed in PREDICTION_SEEDS for row in prediction_rows(seed)]
    # the LIPM rows of every seed together, then the first seed's comparisons
    rows.sort(key=lambda row: not row.startswith("| LIPM predictor"))
    return PREDICTION_HEADER + "\n" + "\n".join([first] + rows)


SALSA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "cmu_salsa"
MOCAP_TAKES = (("04", ""), ("14", " (held out)"), ("15", " (held out)"))
MOCAP_HEADER = ("| take | LIPM position RMSE, T = 0.1 / 0.2 / 0.3 s [cm] | constant velocity [cm] | "
                "LIPM heading [deg] | constant velocity [deg] |\n| --- | --- | --- | --- | --- |")


def _slash(values, scale=1.0) -> str:
    return " / ".join(f"{scale * v:.2f}" for v in values)


def mocap_prediction_rows(take: str, label: str = "") -> List[str]:
    """`pbdr predict --trajectory ../shared/data/cmu_salsa/salsa_leader_cmu60_TAKE_100hz.csv`
    (the recorded-motion estimator settings, the phase-aware predictor), and for take 04 the
    paper's predictor on the same samples."""
    from diagrams.trajectory_csv import read_trajectory_csv

    r = _predict(trajectory=read_trajectory_csv(SALSA / f"salsa_leader_cmu60_{take}_100hz.csv"))
    cv = r["baselines"]["const_velocity"]
    rows = [f"| {take}{label} | {_slash(r['pos_rmse_m'], 100)} | {_slash(cv['pos_rmse_m'], 100)} | "
            f"{_slash(r['ang_rmse_deg'])} | {_slash(cv['ang_rmse_deg'])} |"]
    if take == MOCAP_TAKES[0][0]:
        paper = r["variants"]["paper"]
        rows.append(f"| {take}, the paper's predictor (`--set estimator.predictor=paper`) | "
                    f"{_slash(paper['pos_rmse_m'], 100)} | {_slash(cv['pos_rmse_m'], 100)} | "
                    f"{_slash(paper['ang_rmse_deg'])} | {_slash(cv['ang_rmse_deg'])} |")
    return rows


def mocap_prediction_table() -> str:
    rows = [row for take, label in MOCAP_TAKES for row in mocap_prediction_rows(take, label)]
    return MOCAP_HEADER + "\n" + "\n".join(rows)


def real_table(takes=None) -> str:
    """`python -m analysis.real_table` (every take of the corpus, or those named)."""
    import os

    from analysis.real_table import markdown, run
    from analysis.salsa_corpus import TAKES

    return markdown(run(takes=list(takes or TAKES), jobs=os.cpu_count() or 1))


ROBUSTNESS_SWEEP = Path(__file__).resolve().parents[1] / "diagrams" / "sweeps" / "sim-velocity-robustness.yaml"
ROBUSTNESS_HEADER = ("| setting | runs | mean pos. error [cm], 95% interval of the mean | worst run: mean / max "
                     "[cm] | mean ang. error [deg] | bound violations | MPC failures | unhandled failures |\n"
                     "| --- | ---: | --- | --- | ---: | ---: | ---: | ---: |")


def robustness_row(name: str, rows) -> str:
    from analysis.sweep import summarize

    s = summarize(rows, [name])[0]
    worst = max(rows, key=lambda r: r["pos_err_mean_m"] if r["pos_err_mean_m"] is not None else math.inf)
    return (f"| {name} | {s['runs']} | {100 * s['pos_err_mean_m_mean']:.2f} [{100 * s['pos_err_mean_m_ci_low']:.2f}, "
            f"{100 * s['pos_err_mean_m_ci_high']:.2f}] | seed {worst['seed']}: {100 * worst['pos_err_mean_m']:.2f} / "
            f"{100 * worst['pos_err_max_m']:.2f} | {s['ang_err_mean_deg_mean']:.2f} | {s['bound_violations']} | "
            f"{s['mpc_failures']} | {s['unhandled_failures']} |")


def robustness_rows(settings=None) -> List[str]:
    """Rows of `pbdr sweep --sweep diagrams/sweeps/sim-velocity-robustness.yaml` (every
    setting, or those named), the runs one after the other in this process."""
    from analysis.sweep import load_sweep, run_one, sweep_tasks

    sweep = load_sweep(ROBUSTNESS_SWEEP)
    names = [s.name for s in sweep.settings if settings is None or s.name in settings]
    runs = [run_one(sweep.scenario, name, seed, overrides) for name, seed, overrides in sweep_tasks(sweep)
            if name in names]
    return [robustness_row(name, [r for r in runs if r["setting"] == name]) for name in names]


def robustness_table() -> str:
    return ROBUSTNESS_HEADER + "\n" + "\n".join(robustness_rows())


# The hold's rows: the paper's follower, the force-aware follower (cost) and its cost on the
# estimator's targets alone (cost_predicted), seeds 0-9, 20 s.
HOLD_FORCES = ("none", "cost_predicted", "cost")
HOLD_PROFILE = "controller.profile=paper"
HOLD_SEEDS = tuple(range(10))
HOLD_HEADER = ("| scenario, controller.force (seeds 0-9, 20 s) | force RMS [N] | force max [N] | torque RMS "
               "[N m] | pos. error RMS [mm] | leader's deviation RMS / max [mm] | force RMS / the paper's "
               "follower's, per seed | bound violations |\n"
               "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")


def hold_rows(scenario: str = "sim-hold", forces=HOLD_FORCES, seeds=HOLD_SEEDS) -> List[str]:
    """`python -m analysis.hold_study --scenario S --seeds 0-9 --force none cost_predicted cost`: means over
    the seeds, and per seed the force RMS over the paper's follower's (`none`, run too)."""
    from analysis.hold_study import study

    # the paper's profile: the follower docs/HOLD.md measured the hold with
    runs = study(scenario, list(seeds), list(dict.fromkeys(("none",) + tuple(forces))), overrides=[HOLD_PROFILE])
    paper = [m["hold_force_rms_n"] for m in runs["none"]]
    rows = []
    for force in forces:
        ms = runs[force]
        mean = lambda key, scale=1.0: scale * float(np.mean([m[key] for m in ms]))
        ratio = [m["hold_force_rms_n"] / p for m, p in zip(ms, paper)]
        rows.append(f"| {scenario}, {force} | {mean('hold_force_rms_n'):.3f} | {mean('hold_force_max_n'):.2f} | "
                    f"{mean('hold_torque_rms_nm'):.3f} | {mean('pos_err_rms_m', 1000):.2f} | "
                    f"{mean('leader_deviation_rms_m', 1000):.2f} / {mean('leader_deviation_max_m', 1000):.2f} | "
                    + ("the reference | " if force == "none" else
                       f"{min(ratio):.2f}-{max(ratio):.2f} (mean {np.mean(ratio):.2f}) | ")
                    + f"{sum(m['bound_violations'] for m in ms)} |")
    return rows


def hold_table() -> str:
    rows = hold_rows("sim-hold") + hold_rows("sim-hold-acceleration")
    return HOLD_HEADER + "\n" + "\n".join(rows)

# name -> (the command a reader reruns, the function that makes the table)
TABLES: Dict[str, Tuple[str, Callable[[], str]]] = {
    "scenarios": ("pbdr scenarios", scenarios_table),
    "simulation": ("python -m analysis.readme_tables simulation", simulation_table),  # both profiles
    "simulation-seeds": ("python -m analysis.readme_tables simulation-seeds", simulation_seeds_table),
    "controllers": ("python -m analysis.compare_controllers --seeds 0 11 --duration 20", controllers_table),
    "experiments": ("python -m analysis.experiment_table --seeds 0 5 --duration 30", experiments_table),
    "experiments-paper": ("python -m analysis.experiment_table --seeds 0 5 --duration 30 --set controller.profile=paper",
                          lambda: experiments_table("paper")),
    "faults": ("python -m analysis.fault_matrix --set controller.profile=paper", faults_table),
    "channels": ("python -m analysis.hil_table --channels", channels_table),
    "prediction": ("pbdr predict --scenario sim-velocity --seed S (S = 0, 7)", prediction_table),
    "prediction-mocap": ("pbdr predict --trajectory ../shared/data/cmu_salsa/salsa_leader_cmu60_TAKE_100hz.csv "
                         "(TAKE = 04, 14, 15)", mocap_prediction_table),
    "real": ("python -m analysis.real_table", real_table),
    "robustness": ("pbdr sweep --sweep diagrams/sweeps/sim-velocity-robustness.yaml", robustness_table),
    "hold": ("python -m analysis.hold_study --scenario S --seeds 0-9 --force none cost --set controller.profile=paper "
             "(S = sim-hold, sim-hold-acceleration)", hold_table),
}

# A block: its opening line, the table (possibly empty), the closing line; never across blocks.
_BLOCK = re.compile(r"(<!-- readme_tables: (?P<name>[\w-]+) -->\n)(?P<body>(?:(?!<!-- readme_tables).)*?)"
                    r"(\n?<!-- /readme_tables -->)", re.S)


def readme_blocks(text: str) -> Dict[str, str]:
    """The generated blocks of a README text (name -> table)."""
    return {m.group("name"): m.group("body") for m in _BLOCK.finditer(text)}


def replace_blocks(text: str, tables: Dict[str, str]) -> str:
    """The README text with the named blocks replaced."""
    def sub(m):
        name = m.group("name")
        return m.group(1) + tables[name] + "\n<!-- /readme_tables -->" if name in tables else m.group(0)

    return _BLOCK.sub(sub, text)


def table_rows(table: str) -> List[str]:
    """The data rows of a Markdown table (no header, no rule)."""
    lines = [line for line in table.splitlines() if line.startswith("|")]
    return lines[2:]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m analysis.readme_tables", description=__doc__.split("\n\n")[0])
    p.add_argument("names", nargs="*", help=f"tables (default all: {', '.join(TABLES)})")
    p.add_argument("--write", action="store_true", help="rewrite the README's blocks")
    p.add_argument("--check", action="store_true", help="exit 1 if the README's blocks differ")
    args = p.parse_args(argv)
    unknown = [n for n in args.names if n not in TABLES]
    if unknown:
        print(f"python -m analysis.readme_tables: unknown table {unknown[0]!r} (known: {', '.join(TABLES)})",
              file=sys.stderr)
        return 2
    names = args.names or list(TABLES)
    tables = {name: TABLES[name][1]() for name in names}
    text = README.read_text()
    blocks = readme_blocks(text)
    if args.write:
        missing = [n for n in names if n not in blocks]
        if missing:
            print(f"README.md has no block for {', '.join(missing)}", file=sys.stderr)
            return 2
        README.write_text(replace_blocks(text, tables))
        print(f"wrote {', '.join(names)} into {README}")
        return 0
    if args.check:
        differ = [n for n in names if blocks.get(n) != tables[n]]
        for n in differ:
            print(f"README.md's {n} table differs from `{TABLES[n][0]}`")
        return 1 if differ else 0
    for name in names:
        print(f"<!-- {TABLES[name][0]} -->")
        print(tables[name])
        print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
