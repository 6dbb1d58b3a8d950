"""The closed loop's period, before and after: two versions of the code side by side, same run.

    .venv/bin/python benchmarks/bench_period.py [--before main] [--repeats 5] [--duration 60]
        [--solvers osqp_persistent daqp] [--instructions]

"before" is a git revision of this repository (`git archive` into a temporary folder; by
default where the branch left main, `git merge-base main HEAD`),
"after" the working tree this script is in. Each repeat runs, for each solver, one
`sim-velocity` closed loop of `--duration` s in each version, in a subprocess of its own,
the order of the two alternating from repeat to repeat so that both see the same machine
load. Per run: the realtime factor as `pbdr simulate` reports it (simulated s over the wall
time of `Simulator.AdvanceTo`), the same over the main thread's CPU time (`thread_time`: less
sensitive to being descheduled), and the median of the logged update time (solver_status
column 1). The logs of the two versions are compared: every signal equal except the
wall-clock columns of solver_status (the update's time; the after version's extra timing
columns). `--instructions` adds valgrind (callgrind) instruction counts of a 3 s run's
`AdvanceTo` per version: deterministic, the figure to trust on a loaded machine (slow: a few
minutes); `--profile` with it, where they go (inclusive counts of the simulator's phases and
the solvers' C entry points, `PROFILE_PARTS`). Prints the machine, its load average before and after, the command, the table.
A script, never a timed test.
"""

import argparse
import json
import os
import platform
import re
import shlex
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

# One closed loop in the version on PYTHONPATH; prints a JSON line and saves the log. Uses
# only what both versions have (the follow diagram, the simulator config, collect_log).
RUN = r"""
import json, sys, time
import numpy as np
from pydrake.common import RandomGenerator
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from diagrams.follow import build_follow_diagram
from diagrams.scenario import load_scenario
from diagrams.simulate import collect_log, simulator_config
solver, duration, out = sys.argv[1], float(sys.argv[2]), sys.argv[3]
config = load_scenario("sim-velocity", [f"sim.duration_s={duration}", f"controller.solver={solver}",
                                        "controller.profile=paper"])  # as BENCHMARKS.md measured it
diagram, handles = build_follow_diagram(config)
simulator = Simulator(diagram)
context = simulator.get_mutable_context()
diagram.SetRandomContext(context, RandomGenerator(config.sim.seed))
ApplySimulatorConfig(simulator_config(config), simulator)
simulator.Initialize()
wall, cpu = time.perf_counter(), time.thread_time()
simulator.AdvanceTo(duration)
wall, cpu = time.perf_counter() - wall, time.thread_time() - cpu
log = collect_log(handles, simulator.get_context())
np.savez(out, **log)
status = log["solver_status"]
update = status[status[:, 3] > 0.5, 1]
print(json.dumps({"rtf": duration / wall, "cpu_rtf": duration / cpu, "update_p50_ms": float(np.median(update)),
                  "periods": round(duration / config.controller.dt)}))
"""

# solver_status columns that hold wall-clock times (the update's; the after version's solve
# and overhead), left out of the log comparison.
WALL_CLOCK_COLUMNS = (1, 4, 5)


def machine_lines():
    cpu = "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return [f"machine: {platform.platform()}, {cpu}, nproc {os.cpu_count()}, Python {platform.python_version()}"]


def load_average() -> str:
    return "(" + ", ".join(f"{x:.2f}" for x in os.getloadavg()) + ")"


def export_revision(revision: str, into: Path) -> str:
    """`git archive` of `revision` extracted into `into`; returns its short hash."""
    sha = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", revision], check=True,
                         capture_output=True, text=True).stdout.strip()
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", revision], check=True, capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(into)], input=archive, check=True)
    return sha


def run_once(tree: Path, solver: str, duration: float, out: Path) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree))
    done = subprocess.run([sys.executable, "-c", RUN, solver, str(duration), str(out)], env=env, cwd=tree,
                          capture_output=True, text=True)
    if done.returncode:
        raise RuntimeError(f"run in {tree} failed:\n{done.stderr[-3000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def logs_equal(a: Path, b: Path) -> list:
    """Names of the signals that differ between two saved logs (solver_status: the columns
    both have, wall-clock ones left out)."""
    differ = []
    with np.load(a) as x, np.load(b) as y:
        for name in sorted(set(x.files) | set(y.files)):
            if name not in x.files or name not in y.files:
                differ.append(name)
                continue
            p, q = x[name], y[name]
            if name == "solver_status":
                keep = [c for c in range(min(p.shape[1], q.shape[1])) if c not in WALL_CLOCK_COLUMNS]
                p, q = p[:, keep], q[:, keep]
            if p.shape != q.shape or not np.array_equal(p, q, equal_nan=True):
                differ.append(name)
    return differ


VALGRIND_RUN = r"""
import sys
from pydrake.common import RandomGenerator
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from diagrams.follow import build_follow_diagram
from diagrams.scenario import load_scenario
from diagrams.simulate import simulator_config
config = load_scenario("sim-velocity", ["sim.duration_s=3.0", f"controller.solver={sys.argv[1]}",
                                        "controller.profile=paper"])  # as BENCHMARKS.md measured it
diagram, handles = build_follow_diagram(config)
simulator = Simulator(diagram)
diagram.SetRandomContext(simulator.get_mutable_context(), RandomGenerator(config.sim.seed))
ApplySimulatorConfig(simulator_config(config), simulator)
simulator.Initialize()
simulator.AdvanceTo(3.0)
"""


# Where a period's instructions go (`--profile`): callgrind's inclusive counts of these
# functions (regular expressions on callgrind_annotate's lines), per period.
PROFILE_PARTS = (
    ("Simulator.AdvanceTo, the whole run", r"drake::systems::Simulator<double>::AdvanceTo\(double const&\)"),
    ("discrete updates (sensor, estimator, MPC: Python)", r"Simulator<double>::HandleDiscreteUpdate\("),
    ("  of which DAQP's C solve (daqp_solve)", r"api\.c:daqp_solve "),
    ("  of which OSQP's C solve (osqp_solve)", r"\?\?\?:osqp_solve "),
    ("integration (Omnibase derivatives x3, Euler)", r"Simulator<double>::IntegrateContinuousState\("),
    ("  of which witness bookkeeping", r"Simulator<double>::RedetermineActiveWitnessFunctionsIfNecessary\("),
    ("publish (the logger: leader sample, robot_velocity)", r"Simulator<double>::HandlePublish\("),
    ("unrestricted updates (the noise source)", r"Simulator<double>::HandleUnrestrictedUpdate\("),
    ("input-port evaluations (EvalAbstractInputImpl)", r"SystemBase::EvalAbstractInputImpl\("),
    ("numpy arrays made (PyArray_NewFromDescr_int)", r"PyArray_NewFromDescr_int "),
)
PERIODS_COUNTED = 300  # the 3 s run at dt = 10 ms (100 periods before the control start)


def instructions(tree: Path, solver: str, workdir: Path) -> dict:
    """Instructions executed inside `Simulator.AdvanceTo` of a 3 s run (callgrind), per period:
    {"total": ..., and the PROFILE_PARTS' inclusive counts by name}."""
    out = workdir / f"callgrind.{tree.name}.{solver}"
    done = subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", "--collect-atstart=no",
                           "--toggle-collect=*Simulator*AdvanceTo*", sys.executable, "-c", VALGRIND_RUN, solver],
                          env=dict(os.environ, PYTHONPATH=str(tree)), cwd=tree, capture_output=True, text=True)
    counts = {}
    for line in done.stderr.splitlines():
        if "Collected :" in line:
            counts["total"] = float(line.split(":")[-1]) / PERIODS_COUNTED
    if "total" not in counts:
        raise RuntimeError(f"callgrind gave no count:\n{done.stderr[-2000:]}")
    annotated = subprocess.run(["callgrind_annotate", "--inclusive=yes", "--threshold=100", str(out)],
                               capture_output=True, text=True).stdout.splitlines()
    for name, pattern in PROFILE_PARTS:
        values = [int(line.split()[0].replace(",", "")) for line in annotated
                  if re.search(pattern, line) and line.split() and line.split()[0].replace(",", "").isdigit()]
        counts[name] = max(values, default=0) / PERIODS_COUNTED
    return counts


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--before", default=None,
                        help="git revision of the before version (default: where this branch left main, "
                             "git merge-base main HEAD)")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--duration", type=float, default=60.0)
    parser.add_argument("--solvers", nargs="+", default=["osqp_persistent", "daqp"])
    parser.add_argument("--instructions", action="store_true", help="also callgrind instruction counts")
    parser.add_argument("--profile", action="store_true",
                        help="with --instructions: where they go (callgrind_annotate, PROFILE_PARTS)")
    args = parser.parse_args(argv)
    if args.before is None:
        args.before = subprocess.run(["git", "-C", str(ROOT), "merge-base", "main", "HEAD"], check=True,
                                     capture_output=True, text=True).stdout.strip()
    command = "python benchmarks/bench_period.py " + " ".join(shlex.quote(a) for a in (argv or sys.argv[1:]))
    after_sha = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True,
                               text=True).stdout.strip()
    dirty = subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain", "--untracked-files=no"],
                           capture_output=True, text=True).stdout.strip()
    load_start = load_average()
    results = {}
    differ = {}
    with tempfile.TemporaryDirectory(prefix="bench_period_") as tmp:
        tmp = Path(tmp)
        before = tmp / "before"
        before.mkdir()
        before_sha = export_revision(args.before, before)
        trees = {"before": before, "after": ROOT}
        for r in range(args.repeats):
            for solver in args.solvers:
                order = list(trees) if r % 2 == 0 else list(reversed(list(trees)))
                for name in order:
                    res = run_once(trees[name], solver, args.duration, tmp / f"{name}_{solver}.npz")
                    results.setdefault((solver, name), []).append(res)
                    print(f"  repeat {r + 1} {solver:<16} {name:<6} realtime factor {res['rtf']:6.2f}", file=sys.stderr)
                differ[solver] = logs_equal(tmp / f"before_{solver}.npz", tmp / f"after_{solver}.npz")
        counts = {}
        if args.instructions:
            for solver in args.solvers:
                for name, tree in trees.items():
                    counts[(solver, name)] = instructions(tree, solver, tmp)
    print(f"$ {command}")
    for line in machine_lines():
        print(line)
    print(f"before: {args.before} ({before_sha}); after: the working tree at {after_sha}"
          f"{' with uncommitted changes' if dirty else ''}")
    print(f"load average (1, 5, 15 min) at start {load_start}, at end {load_average()}")
    print(f"sim-velocity, {args.duration:g} s, {args.repeats} runs per version and solver, alternating")
    header = (f"{'solver':<16}{'version':<8}{'realtime factor':>17}{'(min-max)':>14}{'period ms':>11}"
              f"{'CPU rtf':>9}{'update p50 ms':>15}")
    print(header)
    print("-" * len(header))
    for solver in args.solvers:
        med = {}
        for name in ("before", "after"):
            runs = results[(solver, name)]
            rtf = [x["rtf"] for x in runs]
            med[name] = statistics.median(rtf)
            cpu = statistics.median(x["cpu_rtf"] for x in runs)
            upd = statistics.median(x["update_p50_ms"] for x in runs)
            period_ms = 1e3 * args.duration / runs[0]["periods"] / med[name]  # wall time of one period
            print(f"{solver:<16}{name:<8}{med[name]:>17.2f}{f'({min(rtf):.1f}-{max(rtf):.1f})':>14}"
                  f"{period_ms:>11.3f}{cpu:>9.2f}{upd:>15.3f}")
        ratio = med["after"] / med["before"]
        cpu_ratio = (statistics.median(x["cpu_rtf"] for x in results[(solver, "after")])
                     / statistics.median(x["cpu_rtf"] for x in results[(solver, "before")]))
        line = f"{solver:<16}{'ratio':<8}{ratio:>17.3f}{'':>14}{'':>11}{cpu_ratio:>9.3f}"
        print(line)
        print(f"{'':<16}logs: {'equal (every signal; solver_status but its wall-clock columns)' if not differ[solver] else 'DIFFER in ' + ', '.join(differ[solver])}")
    if counts:
        print("instructions per period in Simulator.AdvanceTo (callgrind, 3 s run: 100 periods before the "
              "control start, 200 with it)")
        for solver in args.solvers:
            b, a = counts[(solver, "before")]["total"], counts[(solver, "after")]["total"]
            print(f"{solver:<16} before {b / 1e3:9.0f} k   after {a / 1e3:9.0f} k   ratio {a / b:.3f}")
        if args.profile:
            head = f"{'k instructions per period (inclusive)':<52}"
            head += "".join(f"{solver + ' ' + name:>28}" for solver in args.solvers for name in ("before", "after"))
            print(head)
            print("-" * len(head))
            for name, _ in PROFILE_PARTS:
                print(f"{name:<52}" + "".join(f"{counts[(solver, version)][name] / 1e3:>28.0f}"
                                              for solver in args.solvers for version in ("before", "after")))
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
