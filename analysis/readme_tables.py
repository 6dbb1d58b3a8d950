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
import re
import sys
from pathlib import Path
from typing import Callable, Dict, List, Tuple

README = Path(__file__).resolve().parents[1] / "README.md"

# (scenario, seed) rows of the simulation table (20 s runs).
SIMULATION_ROWS = (("sim-velocity", 0), ("sim-velocity", 11), ("sim-acceleration", 0))
SIMULATION_HEADER = (
    "| scenario, seed (20 s) | first < 1 cm | < 1 cm for good | RMS after 2 s | max after 2 s | share >= 1 cm "
    "after 2 s | mean pos. error | mean ang. error | bound violations | MPC failures |\n"
    "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")


def _seconds(value) -> str:
    return "never" if value is None else f"{value:.2f} s"


def simulation_row(scenario: str, seed: int, duration_s: float = 20.0) -> str:
    """One row of the simulation table: `pbdr simulate --scenario S --seed K`'s metrics
    (times since the control start)."""
    from analysis.runs import simulate
    from diagrams.scenario import load_scenario

    _, m, _ = simulate(scenario=load_scenario(scenario, [f"sim.seed={seed}", f"sim.duration_s={duration_s}"]))
    return (f"| {scenario}, {seed} | {_seconds(m['first_below_1cm_s'])} | {_seconds(m['time_to_1cm_s'])} | "
            f"{1000 * m['pos_err_rms_after_2s_m']:.2f} mm | {1000 * m['pos_err_max_after_2s_m']:.2f} mm | "
            f"{100 * m['share_above_1cm_after_2s']:.2f}% | {1000 * m['pos_err_mean_m']:.2f} mm | "
            f"{m['ang_err_mean_deg']:.2f}° | {m['bound_violations']} | {m['mpc_failures']} |")


def simulation_table() -> str:
    return SIMULATION_HEADER + "\n" + "\n".join(simulation_row(s, k) for s, k in SIMULATION_ROWS)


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


# name -> (the command a reader reruns, the function that makes the table)
TABLES: Dict[str, Tuple[str, Callable[[], str]]] = {
    "scenarios": ("pbdr scenarios", scenarios_table),
    "simulation": ("python -m analysis.readme_tables simulation", simulation_table),
    "controllers": ("python -m analysis.compare_controllers --seeds 0 11 --duration 20", controllers_table),
    "experiments": ("python -m analysis.experiment_table --seeds 0 5 --duration 30", experiments_table),
    "experiments-paper": ("python -m analysis.experiment_table --seeds 0 5 --duration 30 --set controller.profile=paper",
                          lambda: experiments_table("paper")),
    "faults": ("python -m analysis.fault_matrix --set controller.profile=paper", faults_table),
    "channels": ("python -m analysis.hil_table --channels", channels_table),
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
