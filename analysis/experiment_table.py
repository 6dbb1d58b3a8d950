"""The experiment scenarios (paper Sect. VI) against the paper's reported errors, as Markdown.

    .venv/bin/python -m analysis.experiment_table [--seeds 0 5] [--duration 30] [--out DIR]
    .venv/bin/python -m analysis.experiment_table --runs /tmp/ev0 /tmp/ev5 /tmp/ea0 ...

Without `--runs` it simulates `experiment-velocity` and `experiment-acceleration` for each
seed (writing full run folders, figures included, under `--out` if given); with `--runs` it
reads the `metrics.json` (and `scenario.yaml`) of existing run folders (`pbdr simulate`).
Prints one row per run, the paper's row beside each scenario, and the worst case over the
seeds (the Done-when of the velocity experiment is checked against the paper's values on it).

Paper, Sect. VI-A (velocity level, Figs. 7-8): max 19.81 cm, mean 6.71 cm, max 13.78 deg,
mean 5.08 deg. Sect. VI-B (acceleration level, Figs. 9-10) gives plots only.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Dict, List, Optional

SCENARIOS = ("experiment-velocity", "experiment-acceleration")

# The paper's numbers (Sect. VI); None where it gives none.
PAPER = {
    "experiment-velocity": dict(pos_max_cm=19.81, pos_mean_cm=6.71, ang_max_deg=13.78, ang_mean_deg=5.08),
    "experiment-acceleration": dict(pos_max_cm=None, pos_mean_cm=None, ang_max_deg=None, ang_mean_deg=None),
}
COLUMNS = ("pos_max_cm", "pos_mean_cm", "ang_max_deg", "ang_mean_deg")


def row_from_metrics(metrics: dict) -> dict:
    """The table's quantities from a `metrics.json` dict."""
    return dict(
        scenario=metrics["scenario"],
        seed=metrics["seed"],
        duration_s=metrics["duration_s"],
        pos_max_cm=100.0 * metrics["pos_err_max_m"],
        pos_mean_cm=100.0 * metrics["pos_err_mean_m"],
        ang_max_deg=metrics["ang_err_max_deg"],
        ang_mean_deg=metrics["ang_err_mean_deg"],
        bound_violations=int(metrics["bound_violations"]),
        mpc_failures=int(metrics.get("mpc_failures", 0)),
        realtime_factor=metrics.get("realtime_factor"),
    )


def read_runs(folders: List[str]) -> List[dict]:
    rows = []
    for folder in folders:
        path = Path(folder) / "metrics.json"
        if not path.is_file():
            raise SystemExit(f"{folder}: no metrics.json (not a run folder)")
        rows.append(row_from_metrics(json.loads(path.read_text())))
    return rows


def simulate_runs(seeds: List[int], duration: float, out: Optional[str], scenarios=SCENARIOS,
                  overrides=()) -> List[dict]:
    from diagrams.scenario import load_scenario
    from analysis.runs import run, simulate

    rows = []
    for name in scenarios:
        for seed in seeds:
            config = load_scenario(name, [*overrides, f"sim.seed={seed}", f"sim.duration_s={duration}"])
            if out:
                folder = Path(out) / f"{name}-seed{seed}"
                folder.mkdir(parents=True, exist_ok=True)
                metrics = run(scenario=config, out_dir=folder, quiet=True)
            else:
                _, metrics, _ = simulate(scenario=config)
            rows.append(row_from_metrics(metrics))
            print(f"  ran {name} seed {seed}", file=sys.stderr)
    return rows


def _fmt(value, digits=2) -> str:
    if value is None:
        return "–"
    if isinstance(value, int):
        return str(value)
    return f"{value:.{digits}f}"


def markdown_table(rows: List[dict]) -> str:
    """Rows per run, the worst case per scenario, and the paper's row."""
    head = ("| scenario | seed | duration s | max pos err cm | mean pos err cm | max ang err deg "
            "| mean ang err deg | bound violations | MPC fallbacks |")
    lines = [head, "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    by_scenario: Dict[str, List[dict]] = {}
    for r in rows:
        by_scenario.setdefault(r["scenario"], []).append(r)
    for name, group in by_scenario.items():
        for r in sorted(group, key=lambda r: r["seed"]):
            lines.append(f"| {name} | {r['seed']} | {r['duration_s']:.0f} | "
                         + " | ".join(_fmt(r[c]) for c in COLUMNS)
                         + f" | {r['bound_violations']} | {r['mpc_failures']} |")
        if len(group) > 1:
            worst = {c: max(r[c] for r in group) for c in COLUMNS}
            lines.append(f"| **{name}, worst** | | | " + " | ".join(f"**{_fmt(worst[c])}**" for c in COLUMNS)
                         + f" | **{sum(r['bound_violations'] for r in group)}** | "
                         f"**{sum(r['mpc_failures'] for r in group)}** |")
        paper = PAPER.get(name)
        if paper is not None:
            figs = "Figs. 7-8" if "velocity" in name else "Figs. 9-10 (plots only)"
            lines.append(f"| *paper, {figs}* | | | " + " | ".join(_fmt(paper[c]) for c in COLUMNS)
                         + " | – | – |")
    return "\n".join(lines)


def done_when(rows: List[dict]) -> List[str]:
    """The issue's acceptance checks, one line each ("ok"/"FAIL")."""
    out = []
    vel = [r for r in rows if r["scenario"] == "experiment-velocity"]
    acc = [r for r in rows if r["scenario"] == "experiment-acceleration"]
    p = PAPER["experiment-velocity"]
    for r in vel:
        ok = all(r[c] <= p[c] for c in COLUMNS) and r["bound_violations"] == 0
        half = all(r[c] <= 0.5 * p[c] for c in COLUMNS)
        ratio = ", ".join(f"{c} {r[c] / p[c]:.0%}" for c in COLUMNS)
        out.append(f"velocity seed {r['seed']}: {'ok' if ok else 'FAIL'} (of the paper's: {ratio}; "
                   f"half of each: {'yes' if half else 'no'})")
    for r in acc:
        ok = r["bound_violations"] == 0 and r["pos_max_cm"] < 25.0
        out.append(f"acceleration seed {r['seed']}: {'ok' if ok else 'FAIL'} (violations "
                   f"{r['bound_violations']}, max pos err {r['pos_max_cm']:.1f} cm < 25)")
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", nargs="+", help="existing run folders to read instead of simulating")
    ap.add_argument("--seeds", nargs="+", type=int, default=[0, 5])
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--out", help="write run folders here (simulating)")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY.PATH=VALUE",
                    help="scenario override for every run (e.g. controller.profile=paper)")
    args = ap.parse_args(argv)
    rows = read_runs(args.runs) if args.runs else simulate_runs(args.seeds, args.duration, args.out,
                                                                overrides=args.overrides)
    print(markdown_table(rows))
    print()
    for line in done_when(rows):
        print(f"- {line}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
