"""The figures of docs/figures/: every PNG the README embeds that code makes.

    python -m analysis.doc_figures [--out docs/figures] [--duration 20] [--only NAME ...]

- `sim-velocity-*.png`, `sim-acceleration-*.png`: a run's errors, poses, commands and path
  figures (seed 0, `--duration` s);
- `replay.png`: the sim-velocity replay page (`pbdr view --html`), paused REPLAY_AT_S after
  the control start, in headless Chromium;
- `experiment_velocity_errors.png`, `experiment_velocity_commands.png`: experiment-velocity,
  seed 0, 30 s, its default profile (robust; named in the figures' titles);
- `leader_sim_velocity_seed0.png`: `pbdr leader --scenario sim-velocity --duration 30`;
- `prediction_fig2_sim_velocity_seed0.png`, `prediction_horizons_sim_velocity_seed0.png`:
  `pbdr predict --scenario sim-velocity --seed 0`;
- `sweep_sim_velocity_robustness.png`: `pbdr sweep --sweep diagrams/sweeps/sim-velocity-robustness.yaml`;
- `salsa04_replay.png`: CMU salsa take 04 through `pbdr simulate --trajectory`, replayed with
  its recorded human follower (`pbdr view --follower`); skipped without the data
  (`--salsa-dir`);
- `follow_diagram.png` / `.svg`: `pbdr diagram --scenario sim-velocity`, with a caption.

The screenshots need a Chromium binary (or PBDR_CHROMIUM); without one they are skipped.
`--only` makes some of them: sim, experiment, leader, prediction, sweep, salsa, diagram.
"""

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from analysis.runs import run
from analysis.view import view_run
from diagrams.scenario import load_scenario

SCENARIOS = ("sim-velocity", "sim-acceleration")
FIGURES = ("errors", "poses", "commands", "path", "timing")
REPLAY_AT_S = 3.0  # the replay screenshots: seconds since the control start (the robot tracks)
PARTS = ("sim", "experiment", "leader", "prediction", "sweep", "salsa", "diagram")
SALSA_DIR = Path("../shared/data/cmu_salsa")
SWEEP_FILE = Path("diagrams/sweeps/sim-velocity-robustness.yaml")


def chromium_binary():
    """A headless-capable Chromium: $PBDR_CHROMIUM or the first of the usual names on PATH."""
    named = os.environ.get("PBDR_CHROMIUM")
    if named:
        return named
    for name in ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable"):
        found = shutil.which(name)
        if found:
            return found
    return None


def screenshot(html: Path, png: Path, size=(1280, 900), timeout_ms: int = 12000, at_s=None) -> bool:
    """Renders a page in headless Chromium (software WebGL) to png; False without Chromium.
    `at_s`: a replay page opened paused at that time since the control start."""
    binary = chromium_binary()
    if binary is None:
        return False
    uri = html.resolve().as_uri() + (f"#at={at_s:g}" if at_s is not None else "")
    with tempfile.TemporaryDirectory() as profile:
        subprocess.run([binary, "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
                        "--use-angle=swiftshader", "--enable-unsafe-swiftshader", f"--screenshot={png}",
                        f"--window-size={size[0]},{size[1]}", f"--timeout={timeout_ms}",
                        f"--user-data-dir={profile}", uri],
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=120)
    return png.is_file()


def _pbdr(*args):
    """Runs a `pbdr` command line (the README's commands, as a reader would)."""
    subprocess.run([sys.executable, "-m", "pbdr", *map(str, args)], check=True, stdout=subprocess.DEVNULL)


def sim_figures(out: Path, duration_s: float):
    for name in SCENARIOS:
        config = load_scenario(name, [f"sim.duration_s={duration_s}"])
        with tempfile.TemporaryDirectory() as tmp:
            run(scenario=config, out_dir=tmp, quiet=True, figures=True)
            for figure in FIGURES:
                shutil.copy(Path(tmp) / f"{figure}.png", out / f"{name}-{figure}.png")
            if name == "sim-velocity":
                html = Path(tmp) / "replay.html"
                view_run(tmp, html_path=html)
                made = screenshot(html, out / "replay.png", at_s=REPLAY_AT_S)
                print("replay.png" if made else "replay.png skipped (no Chromium)")
        print(f"{name}: {', '.join(f'{name}-{f}.png' for f in FIGURES)}")


def experiment_figures(out: Path):
    config = load_scenario("experiment-velocity", ["sim.duration_s=30", "sim.seed=0"])
    with tempfile.TemporaryDirectory() as tmp:
        run(scenario=config, out_dir=tmp, quiet=True, figures=True)
        for figure in ("errors", "commands"):
            shutil.copy(Path(tmp) / f"{figure}.png", out / f"experiment_velocity_{figure}.png")
    print(f"experiment_velocity_errors.png, experiment_velocity_commands.png (profile {config.controller.profile})")


def leader_figure(out: Path):
    with tempfile.TemporaryDirectory() as tmp:
        _pbdr("leader", "--scenario", "sim-velocity", "--duration", 30, "--out", Path(tmp) / "leader")
        shutil.copy(Path(tmp) / "leader" / "leader.png", out / "leader_sim_velocity_seed0.png")
    print("leader_sim_velocity_seed0.png")


def prediction_figures(out: Path):
    with tempfile.TemporaryDirectory() as tmp:
        _pbdr("predict", "--scenario", "sim-velocity", "--seed", 0, "--out", Path(tmp) / "predict")
        shutil.copy(Path(tmp) / "predict" / "prediction.png", out / "prediction_fig2_sim_velocity_seed0.png")
        shutil.copy(Path(tmp) / "predict" / "prediction_horizons.png",
                    out / "prediction_horizons_sim_velocity_seed0.png")
    print("prediction_fig2_sim_velocity_seed0.png, prediction_horizons_sim_velocity_seed0.png")


def sweep_figure(out: Path):
    with tempfile.TemporaryDirectory() as tmp:
        _pbdr("sweep", "--sweep", SWEEP_FILE, "--out", Path(tmp) / "sweep", "--quiet")
        shutil.copy(Path(tmp) / "sweep" / "summary.png", out / "sweep_sim_velocity_robustness.png")
    print("sweep_sim_velocity_robustness.png")


def salsa_figure(out: Path, salsa_dir: Path):
    leader = salsa_dir / "salsa_leader_cmu60_04_100hz.csv"
    follower = salsa_dir / "salsa_follower_cmu61_04_100hz.csv"
    if not (leader.is_file() and follower.is_file()):
        print(f"salsa04_replay.png skipped (no {leader} or {follower})")
        return
    with tempfile.TemporaryDirectory() as tmp:
        run_dir, html = Path(tmp) / "salsa04", Path(tmp) / "salsa04.html"
        _pbdr("simulate", "--trajectory", leader, "--out", run_dir, "--quiet", "--no-figures")
        _pbdr("view", run_dir, "--html", html, "--follower", follower)
        made = screenshot(html, out / "salsa04_replay.png", at_s=REPLAY_AT_S)
    print("salsa04_replay.png" if made else "salsa04_replay.png skipped (no Chromium)")


def diagram_figure(out: Path):
    from analysis.diagram_export import export_diagram

    with tempfile.TemporaryDirectory() as tmp:
        paths = export_diagram(load_scenario("sim-velocity"), tmp)
        for fmt in ("png", "svg"):
            shutil.copy(paths[fmt], out / f"follow_diagram.{fmt}")
    print("follow_diagram.png, follow_diagram.svg")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m analysis.doc_figures", description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, default=Path("docs/figures"), help="folder to write (made if missing)")
    p.add_argument("--duration", type=float, default=20.0, help="simulated seconds per sim-* run")
    p.add_argument("--only", nargs="+", choices=PARTS, default=list(PARTS), help="make only these")
    p.add_argument("--salsa-dir", type=Path, default=SALSA_DIR, help="the CMU salsa trajectory CSVs")
    args = p.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    makers = {"sim": lambda: sim_figures(args.out, args.duration), "experiment": lambda: experiment_figures(args.out),
              "leader": lambda: leader_figure(args.out), "prediction": lambda: prediction_figures(args.out),
              "sweep": lambda: sweep_figure(args.out), "salsa": lambda: salsa_figure(args.out, args.salsa_dir),
              "diagram": lambda: diagram_figure(args.out)}
    for part in PARTS:
        if part in args.only:
            makers[part]()
    return 0


if __name__ == "__main__":
    sys.exit(main())
