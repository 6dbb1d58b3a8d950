"""Run folders that appear whole or not at all.

A run writes into a temporary sibling folder and renames it into place when complete, so a
crash or Ctrl-C leaves no half-written run behind and earlier runs stay intact.
"""

import contextlib
import hashlib
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
from importlib import metadata
from pathlib import Path


class RunFolderError(ValueError):
    """The output folder cannot be used; the message names it."""


def check_out_dir(out_dir, force: bool) -> Path:
    """Refuses an existing folder unless `force`; returns the path."""
    out_dir = Path(out_dir)
    if out_dir.exists() and not force:
        raise RunFolderError(f"{out_dir}: run folder exists (use --force to replace it)")
    if out_dir.exists() and not out_dir.is_dir():
        raise RunFolderError(f"{out_dir}: exists and is not a folder")
    return out_dir


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_run_folder(out_dir, force: bool = False):
    """Yields a temporary folder that becomes `out_dir` when the block completes.

    Args:
        out_dir: the final folder.
        force: replace an existing folder (only once the new run is complete).
    """
    out_dir = check_out_dir(out_dir, force)
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.partial-", dir=out_dir.parent))
    tmp.chmod(0o777 & ~_umask())  # mkdtemp makes it 0700; a run folder is the user's as any other
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if out_dir.exists():
        trash = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.old-", dir=out_dir.parent))
        out_dir.rename(trash / out_dir.name)
        tmp.rename(out_dir)
        shutil.rmtree(trash, ignore_errors=True)
    else:
        tmp.rename(out_dir)


def _git(*args):
    """stdout of a git command in this checkout, or None."""
    try:
        proc = subprocess.run(["git", *args], cwd=Path(__file__).resolve().parent, capture_output=True,
                              timeout=5)
    except (OSError, subprocess.SubprocessError):
        return None
    return proc.stdout if proc.returncode == 0 else None


def provenance() -> dict:
    """Package versions, Python, machine and git revision of this run.

    `git_dirty` tells whether tracked files differ from that revision; `git_diff_sha1` is the
    SHA-1 of `git diff HEAD` (the uncommitted changes the run used), null when clean.
    """
    versions = {}
    for name in ("pbdr", "drake", "numpy", "scipy", "matplotlib", "osqp", "pyyaml"):
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    head = _git("rev-parse", "HEAD")
    revision = head.decode().strip() or None if head is not None else None
    diff = _git("diff", "HEAD") if revision else None
    return {
        "versions": versions,
        "python": sys.version.split()[0],
        "machine": f"{platform.system()} {platform.machine()} {platform.processor() or ''}".strip(),
        "git_revision": revision,
        "git_dirty": None if diff is None else bool(diff),
        "git_diff_sha1": hashlib.sha1(diff).hexdigest() if diff else None,
        "argv": sys.argv,
    }


def record_run(out_dir, verb: str, config=None, **extra) -> None:
    """Writes what a run needs to be reproduced, unless the verb wrote it already:
    `run.json` (provenance, verb, scenario name, seed, extras) and `scenario.yaml` (the
    resolved scenario, when there is one)."""
    out_dir = Path(out_dir)
    if config is not None and not (out_dir / "scenario.yaml").exists():
        from diagrams.scenario import dump_scenario

        (out_dir / "scenario.yaml").write_text(dump_scenario(config))
    if not (out_dir / "run.json").exists():
        info = {"verb": verb, **provenance(), **extra}
        if config is not None:
            info.update(scenario=config.name, seed=int(config.sim.seed), leader_seed=int(config.leader_seed))
        write_json(out_dir / "run.json", info)


def write_json(path, data) -> None:
    """Writes JSON with sorted keys and a trailing newline."""
    Path(path).write_text(json.dumps(data, indent=2, sort_keys=True) + "\n")
