"""The figures of docs/figures/: a run's PNGs for both levels and a replay screenshot.

    python -m analysis.doc_figures [--out docs/figures] [--duration 20]

Simulates sim-velocity and sim-acceleration (seed 0), writes their errors, poses, commands
and path figures as `<scenario>-<figure>.png`, and a screenshot of the sim-velocity replay
page (`pbdr view --html`) taken by headless Chromium (`replay.png`; skipped without a
Chromium binary, or set PBDR_CHROMIUM).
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
FIGURES = ("errors", "poses", "commands", "path")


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


def screenshot(html: Path, png: Path, size=(1280, 900), timeout_ms: int = 12000) -> bool:
    """Renders a page in headless Chromium (software WebGL) to png; False without Chromium."""
    binary = chromium_binary()
    if binary is None:
        return False
    with tempfile.TemporaryDirectory() as profile:
        subprocess.run([binary, "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
                        "--use-angle=swiftshader", "--enable-unsafe-swiftshader", f"--screenshot={png}",
                        f"--window-size={size[0]},{size[1]}", f"--timeout={timeout_ms}",
                        f"--user-data-dir={profile}", html.resolve().as_uri()],
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=120)
    return png.is_file()


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m analysis.doc_figures", description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, default=Path("docs/figures"), help="folder to write (made if missing)")
    p.add_argument("--duration", type=float, default=20.0, help="simulated seconds per run")
    args = p.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    for name in SCENARIOS:
        config = load_scenario(name, [f"sim.duration_s={args.duration}"])
        with tempfile.TemporaryDirectory() as tmp:
            run(scenario=config, out_dir=tmp, quiet=True, figures=True)
            for figure in FIGURES:
                shutil.copy(Path(tmp) / f"{figure}.png", args.out / f"{name}-{figure}.png")
            if name == "sim-velocity":
                html = Path(tmp) / "replay.html"
                view_run(tmp, html_path=html)
                made = screenshot(html, args.out / "replay.png")
                print("replay.png" if made else "replay.png skipped (no Chromium)")
        print(f"{name}: {', '.join(f'{name}-{f}.png' for f in FIGURES)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
