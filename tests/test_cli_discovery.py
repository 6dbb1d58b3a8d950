"""Finding one's way: `pbdr scenarios`, `pbdr show`, `pbdr --version`, and run folders that
belong to the user."""

import os
import stat
import subprocess
import sys
from pathlib import Path

import yaml

from diagrams.scenario import SCENARIO_DIR, dump_scenario, load_scenario
from diagrams.scenario_doc import annotated_scenario, field_comments

ROOT = Path(__file__).resolve().parent.parent


def _pbdr(*args):
    return subprocess.run([sys.executable, "-m", "pbdr", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=120)


def test_scenarios_lists_every_shipped_file_with_its_first_comment():
    proc = _pbdr("scenarios")
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    shipped = sorted(p.stem for p in SCENARIO_DIR.glob("*.yaml"))
    assert [line.split()[0] for line in lines] == shipped
    first = (SCENARIO_DIR / "sim-velocity.yaml").read_text().splitlines()[0].lstrip("# ")
    assert any(line.startswith("sim-velocity") and line.endswith(first) for line in lines)


def test_show_prints_yaml_that_loads_back_as_the_same_scenario(tmp_path):
    proc = _pbdr("show", "experiment-velocity", "--set", "controller.N=7")
    assert proc.returncode == 0, proc.stderr
    path = tmp_path / "shown.yaml"
    path.write_text(proc.stdout)
    again = load_scenario(str(path))
    expected = load_scenario("experiment-velocity", ["controller.N=7"])
    again.name = expected.name
    assert dump_scenario(again) == dump_scenario(expected)


def test_show_names_the_paper_table_of_a_default_and_the_default_of_a_changed_value():
    text = annotated_scenario(load_scenario("experiment-velocity", ["controller.N=7"]))
    lines = {line.split(":")[0].strip(): line for line in text.splitlines() if ":" in line}
    assert "Table IV" in lines["v_max"] and "(default [1.5, 1.5, 180.0])" in lines["v_max"]
    assert lines["N"].endswith("# (default 10) Table III")
    assert "default" not in lines["use_jerk"]  # unchanged


def test_field_comments_are_read_from_the_dataclass_source():
    from diagrams.scenario import ControllerConfig

    comments = field_comments(ControllerConfig)
    assert comments["N"] == "Table III" and comments["j_max"] == "Table IV"
    assert "use_jerk" not in comments  # no comment on its line


def test_version_prints_a_version():
    proc = _pbdr("--version")
    assert proc.returncode == 0 and proc.stdout.startswith("pbdr ")


def test_help_lists_each_verb_once():
    proc = _pbdr("--help")
    assert proc.returncode == 0
    listed = [line.split()[0] for line in proc.stdout.splitlines() if line.startswith("    ") and line.split()]
    assert len(listed) == len(set(listed)) and {"simulate", "scenarios", "show", "hil"} <= set(listed)


def test_a_run_folder_gets_the_users_umask(tmp_path):
    out = tmp_path / "run"
    old = os.umask(0o022)
    try:
        proc = _pbdr("diagram", "--scenario", "sim-velocity", "--out", str(out))
    finally:
        os.umask(old)
    assert proc.returncode == 0, proc.stderr
    assert stat.S_IMODE(out.stat().st_mode) == 0o755
    assert yaml.safe_load((out / "scenario.yaml").read_text())["name"] == "sim-velocity"
