"""Nothing lost: a run folder appears whole or not at all, and earlier runs survive."""

import os
import signal
import subprocess
import sys
import time

import pytest

from analysis.run_folder import RunFolderError, atomic_run_folder, check_out_dir


def test_completed_block_renames_the_temporary_folder_into_place(tmp_path):
    out = tmp_path / "run"
    with atomic_run_folder(out) as tmp:
        assert tmp != out and tmp.parent == out.parent
        (tmp / "metrics.json").write_text("{}")
        assert not out.exists()
    assert (out / "metrics.json").read_text() == "{}"
    assert [p.name for p in tmp_path.iterdir()] == ["run"]


def test_failed_block_leaves_no_folder_and_keeps_the_earlier_run(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "keep.txt").write_text("earlier")
    with pytest.raises(RuntimeError):
        with atomic_run_folder(out, force=True) as tmp:
            (tmp / "half.npz").write_text("partial")
            raise RuntimeError("crash mid-run")
    assert (out / "keep.txt").read_text() == "earlier"
    assert [p.name for p in tmp_path.iterdir()] == ["run"]


def test_force_replaces_only_once_the_new_run_is_complete(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "old.txt").write_text("old")
    with atomic_run_folder(out, force=True) as tmp:
        (tmp / "new.txt").write_text("new")
        assert (out / "old.txt").exists()
    assert sorted(p.name for p in out.iterdir()) == ["new.txt"]


def test_existing_folder_is_refused_without_force(tmp_path):
    with pytest.raises(RunFolderError, match="--force"):
        check_out_dir(tmp_path, force=False)


def test_killed_simulation_leaves_no_half_run_and_the_earlier_run_intact(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "metrics.json").write_text('{"earlier": true}')
    proc = subprocess.Popen(
        [sys.executable, "-m", "pbdr", "simulate", "--scenario", "sim-velocity", "--duration", "600",
         "--out", str(out), "--force", "--quiet"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        # Wait until the run has started writing into its temporary folder.
        deadline = time.time() + 60
        while time.time() < deadline and not any(p.name.startswith(".run.partial-") for p in tmp_path.iterdir()):
            time.sleep(0.1)
        assert any(p.name.startswith(".run.partial-") for p in tmp_path.iterdir()), "run never started"
        time.sleep(1.0)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert (out / "metrics.json").read_text() == '{"earlier": true}'
    assert sorted(p.name for p in out.iterdir()) == ["metrics.json"]


def test_interrupted_simulation_cleans_up_its_temporary_folder(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [sys.executable, "-m", "pbdr", "simulate", "--scenario", "sim-velocity", "--duration", "600",
         "--out", str(out), "--quiet"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    # the run folder's partial twin appears once the simulation is under way (imports and the
    # diagram take seconds, more on a loaded machine); interrupted only then
    deadline = time.time() + 180
    while time.time() < deadline and not any(p.name.startswith(".run.partial-") for p in tmp_path.iterdir()):
        time.sleep(0.1)
    assert any(p.name.startswith(".run.partial-") for p in tmp_path.iterdir()), "the run never started"
    time.sleep(1.0)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130
    assert "interrupted" in err and "Traceback" not in err
    assert list(tmp_path.iterdir()) == []
