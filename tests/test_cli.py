"""The pbdr command line: bad input gets one clear line and exit code 2, never a traceback."""

import subprocess
import sys

import pytest

from pbdr.cli import main


def _run_main(capsys, argv):
    try:
        code = main(argv)
    except SystemExit as e:
        code = e.code
    captured = capsys.readouterr()
    return code, captured.err


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["simulate", "--scenario", "no-such-scenario"], "no-such-scenario"),
        (["simulate", "--scenario", "sim-velocity", "--set", "controller.nope=3"], "controller.nope"),
        (["simulate", "--scenario", "sim-velocity", "--set", "controller.N=0"], "controller.N"),
        (["simulate", "--scenario", "sim-velocity", "--set", "controller.dt=-1"], "controller.dt"),
        (["simulate", "--scenario", "sim-velocity", "--set", "controller.a_max=[0, 1, 1]"], "a_max"),
        (["simulate", "--scenario", "sim-velocity", "--duration", "abc"], "duration"),
        (["simulate"], "--scenario"),
        (["fly", "--scenario", "sim-velocity"], "fly"),
        (["predict", "--trajectory", "/nonexistent.csv"], "/nonexistent.csv"),
    ],
)
def test_bad_command_line_exits_2_with_one_line(capsys, argv, needle):
    code, err = _run_main(capsys, argv)
    assert code == 2
    assert needle in err
    assert err.count("\n") == 1 and "Traceback" not in err


@pytest.mark.parametrize(
    "text, needle",
    [
        ("t,pelvis_x\n0,1\n1,2\n", "missing columns"),
        ("", "empty"),
        (
            "t,pelvis_x,pelvis_y,pelvis_z,pelvis_yaw,lfoot_x,lfoot_y,lfoot_z,rfoot_x,rfoot_y,rfoot_z\n"
            "0,0,0,0,0,0,0,0,0,0,0\n0,0,0,0,0,0,0,0,0,0,0\n",
            "strictly increasing",
        ),
        (
            "t,pelvis_x,pelvis_y,pelvis_z,pelvis_yaw,lfoot_x,lfoot_y,lfoot_z,rfoot_x,rfoot_y,rfoot_z\n"
            "0,0,0,0,0,0,0,0,0,0,0\n0.01,nan,0,0,0,0,0,0,0,0,0\n",
            "non-finite",
        ),
    ],
)
def test_bad_trajectory_csv_exits_2_naming_the_file(capsys, tmp_path, text, needle):
    path = tmp_path / "motion.csv"
    path.write_text(text)
    code, err = _run_main(capsys, ["predict", "--trajectory", str(path), "--out", str(tmp_path / "out")])
    assert code == 2
    assert str(path) in err and needle in err and err.count("\n") == 1
    assert not (tmp_path / "out").exists()


def test_bad_scenario_file_through_the_console_script_has_no_traceback(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("controller:\n  kindd: velocity\n")
    proc = subprocess.run(
        [sys.executable, "-m", "pbdr", "simulate", "--scenario", str(bad), "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0
    assert "controller.kindd" in proc.stderr and str(bad) in proc.stderr
    assert not (tmp_path / "o").exists()


def test_existing_run_folder_is_refused_without_force(capsys, tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "keep.txt").write_text("earlier run")
    code, err = _run_main(capsys, ["simulate", "--scenario", "sim-velocity", "--out", str(out)])
    assert code == 2 and "--force" in err
    assert (out / "keep.txt").read_text() == "earlier run"


def test_version_names_the_installed_package(capsys):
    from importlib import metadata

    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0
    assert capsys.readouterr().out.strip() == f"pbdr {metadata.version('pbdr')}"
