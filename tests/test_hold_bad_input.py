"""Bad input in the hold's settings (the `hold` section, controller.force and its settings),
through the real entry point (`python -m pbdr` in a subprocess): exit code 2, exactly one
line on stderr that names the key and where it came from (the file or the --set), never a
traceback, and no run folder left behind."""

import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
HOLD_ON = "hold:\n  enabled: true\n"

# name -> file contents, written into the test's folder
FILES = {
    "negative_stiffness.yaml": "hold:\n  enabled: true\n  stiffness_n_per_m: -300.0\n",
    "nan_damping.yaml": "hold:\n  enabled: true\n  damping_n_s_per_m: .nan\n",
    "text_damping.yaml": "hold:\n  enabled: true\n  damping_n_s_per_m: soft\n",
    "unknown_hold_key.yaml": "hold:\n  enabled: true\n  stifness_n_per_m: 300.0\n",
    "bad_force_mode.yaml": "controller:\n  force: costt\n" + HOLD_ON,
    "force_without_hold.yaml": "controller:\n  force: cost\n",
    "short_hand.yaml": "hold:\n  enabled: true\n  leader_hand_m: [0.25, -0.1, 0.0]\n",
    "zero_sensor_period.yaml": "hold:\n  enabled: true\n  sensor: {period_s: 0.0}\n",
}

# (case id, argv after `python -m pbdr` with {d} the folder, what stderr must name)
CASES = [
    ("file-negative-stiffness", "simulate --scenario {d}/negative_stiffness.yaml",
     ["negative_stiffness.yaml", "hold.stiffness_n_per_m must be non-negative"]),
    ("file-nan-damping", "simulate --scenario {d}/nan_damping.yaml",
     ["nan_damping.yaml", "hold.damping_n_s_per_m must be non-negative"]),
    ("file-text-damping", "simulate --scenario {d}/text_damping.yaml", ["text_damping.yaml", "hold.damping_n_s_per_m"]),
    ("file-unknown-hold-key", "simulate --scenario {d}/unknown_hold_key.yaml",
     ["unknown_hold_key.yaml", "hold.stifness_n_per_m"]),
    ("file-bad-force-mode", "simulate --scenario {d}/bad_force_mode.yaml",
     ["bad_force_mode.yaml", "controller.force must be one of", "'costt'"]),
    ("file-force-without-hold", "simulate --scenario {d}/force_without_hold.yaml",
     ["force_without_hold.yaml", "controller.force cost needs the hold"]),
    ("file-short-hand", "simulate --scenario {d}/short_hand.yaml", ["short_hand.yaml", "hold.leader_hand_m"]),
    ("file-zero-sensor-period", "simulate --scenario {d}/zero_sensor_period.yaml",
     ["zero_sensor_period.yaml", "hold.sensor.period_s must be positive"]),
    ("set-negative-stiffness", "simulate --scenario sim-hold --set hold.stiffness_n_per_m=-1",
     ["--set hold.stiffness_n_per_m=-1", "hold.stiffness_n_per_m must be non-negative"]),
    ("set-inf-torsion", "simulate --scenario sim-hold --set hold.torsional_damping_nm_s_per_rad=.inf",
     ["hold.torsional_damping_nm_s_per_rad must be non-negative"]),
    ("set-text-stiffness", "simulate --scenario sim-hold --set hold.stiffness_n_per_m=stiff",
     ["--set hold.stiffness_n_per_m=stiff", "hold.stiffness_n_per_m"]),
    ("set-bad-force-mode", "simulate --scenario sim-hold --set controller.force=magic",
     ["controller.force must be one of", "'magic'"]),
    ("set-force-without-hold", "simulate --scenario sim-velocity --set controller.force=admittance",
     ["controller.force admittance needs the hold"]),
    ("set-zero-force-weight", "simulate --scenario sim-hold --set controller.force=cost --set controller.force_weight=0",
     ["controller.force_weight must be positive"]),
    ("set-negative-quadrature", "simulate --scenario sim-hold --set controller.force_quadrature=-1",
     ["controller.force_quadrature must be an integer from 0 to 8"]),
    ("set-negative-noise", "simulate --scenario sim-hold --set hold.sensor.force_noise_std_n=-0.1",
     ["hold.sensor.force_noise_std_n must be non-negative"]),
]


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    d = tmp_path_factory.mktemp("bad_hold")
    for name, content in FILES.items():
        (d / name).write_text(content)

    def run(case):
        name, argv, _ = case
        args = [a.replace("{d}", str(d)) for a in argv.split()] + ["--out", str(d / f"out-{name}")]
        proc = subprocess.run([sys.executable, "-m", "pbdr", *args], cwd=ROOT,
                              capture_output=True, text=True, timeout=120)
        return name, proc

    with ThreadPoolExecutor(max_workers=2) as pool:
        out = dict(pool.map(run, CASES))
    out["_dir"] = d
    return out


@pytest.mark.parametrize("name, argv, needles", CASES, ids=[c[0] for c in CASES])
def test_bad_hold_input_exits_2_with_one_line(results, name, argv, needles):
    proc = results[name]
    err = proc.stderr
    assert proc.returncode == 2, (argv, proc.returncode, err[-2000:])
    assert "Traceback" not in err, err
    assert err.count("\n") == 1 and err.endswith("\n"), err
    for needle in needles:
        assert needle in err, (needle, err)
    assert not (results["_dir"] / f"out-{name}").exists()  # no run folder left behind
