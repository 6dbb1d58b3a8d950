"""Which C3D reader `analysis.c3d_markers` uses: `ezc3d` against `c3d` (both on PyPI), side by
side in one run, on C3D files synthesized here.

    .venv/bin/python benchmarks/bench_c3d_readers.py [--reps 5] [--quick]

Needs both packages (`pip install ezc3d c3d`; the project depends on the one chosen only).
Files, written by `analysis.c3d_markers.write_c3d` (float and int16 data) and one by each
library's own writer: a Plug-in-Gait-sized take (39 markers) of 10 s and of 2 min at 100 Hz,
and a large one (120 markers, 2.5 min at 200 Hz), with 1% of the points invalid. Speed: wall
time to open a file and have its markers as an (F, M, 3) array with the invalid points NaN,
its labels, rate and units (what `read_c3d_markers` needs), median of `--reps` runs, the two
readers interleaved run by run so that both see the same load; the import time of each
package in a fresh interpreter. Robustness: each reader, in its own subprocess (so that a crash
or a hang is seen as such), on good files (are the values right, are the invalid points
found?) and on bad ones: truncated in the data, in the parameters, header only, empty, not a
C3D, a parameter section of random bytes, a header whose point count or DATA_START is wrong,
POINT:UNITS / LABELS / RATE left out, ANALOG:RATE set without analog channels. Prints the
machine and its load, then both tables. A script, never a timed test.

The result this project took its choice from is in `analysis/c3d_markers.py`'s docstring.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
import warnings
from importlib import metadata
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from analysis.c3d_markers import write_c3d  # noqa: E402

READERS = ("ezc3d", "c3d")
PIG_MARKERS = ("LFHD RFHD LBHD RBHD C7 T10 CLAV STRN RBAK LSHO LELB LWRA LWRB LFIN RSHO RELB RWRA RWRB "
               "RFIN LASI RASI LPSI RPSI LTHI LKNE LTIB LANK LHEE LTOE RTHI RKNE RTIB RANK RHEE RTOE "
               "LUPA RUPA LFRM").split()


def read_ezc3d(path):
    """(points (F, M, 3) NaN where invalid, labels, rate [Hz], units, frames the header
    declares) through ezc3d."""
    import ezc3d

    c = ezc3d.c3d(str(path))
    xyz = np.moveaxis(np.asarray(c["data"]["points"][:3]), 0, -1).transpose(1, 0, 2)
    residual = np.asarray(c["data"]["meta_points"]["residuals"])[0].T
    xyz = np.where((residual < 0)[..., None], np.nan, xyz)
    point = c["parameters"]["POINT"]
    labels = list(point["LABELS"]["value"]) if "LABELS" in point else []
    rate = float(point["RATE"]["value"][0]) if "RATE" in point and len(point["RATE"]["value"]) else float("nan")
    units = point["UNITS"]["value"][0] if "UNITS" in point and len(point["UNITS"]["value"]) else ""
    header = c["header"]["points"]
    declared = int(header["last_frame"] - header["first_frame"] + 1)
    return xyz, labels, rate, units, declared


def read_c3d(path):
    """The same through the `c3d` package (frame by frame, as its Reader yields them)."""
    import c3d

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "No analog data found in file."
        with open(path, "rb") as handle:
            reader = c3d.Reader(handle)
            rows = [p[:, :4] for _, p, _ in reader.read_frames()]
            declared = int(reader.last_frame - reader.first_frame + 1)
            labels = [s.strip() for s in reader.point_labels]
            rate = float(reader.point_rate)
            units_param = reader.get("POINT:UNITS")
            units = units_param.string_value.strip() if units_param is not None else ""
    raw = np.stack(rows) if rows else np.zeros((0, 0, 4))
    xyz = np.where((raw[..., 3] < 0)[..., None], np.nan, raw[..., :3])
    return xyz, labels, rate, units, declared


READ = {"ezc3d": read_ezc3d, "c3d": read_c3d}


def synthetic_take(markers: int, frames: int, rate_hz: float, seed: int = 0):
    """(labels, points (F, M, 3) [mm] with 1% NaN) of markers moving on smooth random paths."""
    rng = np.random.default_rng(seed)
    labels = (PIG_MARKERS + [f"M{k:03d}" for k in range(markers)])[:markers]
    t = np.arange(frames) / rate_hz
    base = rng.uniform(-1000, 1000, (1, markers, 3)) + [0, 0, 1000]
    freq = rng.uniform(0.2, 2.0, (1, markers, 3))
    points = base + 300 * np.sin(2 * np.pi * freq * t[:, None, None] + rng.uniform(0, 6, (1, markers, 3)))
    points[rng.random((frames, markers)) < 0.01] = np.nan
    return labels, points


def write_with_ezc3d(path, labels, points, rate_hz):
    import ezc3d

    c = ezc3d.c3d()
    c["parameters"]["POINT"]["RATE"]["value"] = [rate_hz]
    c["parameters"]["POINT"]["LABELS"]["value"] = list(labels)
    c.add_parameter("POINT", "UNITS", ["mm"])
    data = np.ones((4,) + points.shape[1::-1])
    data[:3] = np.nan_to_num(points.transpose(2, 1, 0))
    c["data"]["points"] = data
    residual = np.where(np.isnan(points[..., 0]).T, -1.0, 1.0)[None]
    c["data"]["meta_points"]["residuals"] = residual
    c.write(str(path))


def write_with_c3d(path, labels, points, rate_hz):
    import c3d

    warnings.simplefilter("ignore")  # "No analog data found in file."
    writer = c3d.Writer(point_rate=rate_hz, point_units="mm  ")
    writer.set_point_labels(list(labels))
    frames = []
    for row in points:
        p = np.zeros((row.shape[0], 5), dtype=np.float32)
        p[:, :3] = np.nan_to_num(row)
        p[:, 3] = np.where(np.isnan(row[:, 0]), -1.0, 1.0)
        frames.append((p, np.zeros((0, 0), dtype=np.float32)))
    writer.add_frames(frames)
    with open(path, "wb") as handle:
        writer.write(handle)


def make_files(folder: Path, quick: bool):
    """name -> (path, truth points or None, what it is)."""
    files = {}
    sizes = [("10 s, 39 markers, 100 Hz", 39, 1000, 100.0)]
    if not quick:
        sizes += [("2 min, 39 markers, 100 Hz", 39, 12000, 100.0), ("2.5 min, 120 markers, 200 Hz", 120, 30000, 200.0)]
    for text, markers, frames, rate in sizes:
        labels, points = synthetic_take(markers, frames, rate)
        for integer in (False, True):
            name = f"{text}, {'int16' if integer else 'float'}"
            path = folder / f"take_{markers}_{frames}_{int(integer)}.c3d"
            write_c3d(path, labels, points, rate, integer=integer)
            files[name] = (path, labels, points)
    labels, points = synthetic_take(39, 1000, 100.0, seed=1)
    for writer, name in ((write_with_ezc3d, "ezc3d"), (write_with_c3d, "c3d")):
        path = folder / f"by_{name}.c3d"
        writer(path, labels, points, 100.0)
        files[f"10 s, 39 markers, written by {name}"] = (path, labels, points)
    return files


def bad_files(folder: Path, good: Path):
    """name -> path of damaged or incomplete files made from `good` (a 10 s float take)."""
    data = good.read_bytes()
    labels, points = synthetic_take(39, 1000, 100.0)
    out = {}

    def put(name, content):
        path = folder / (name.replace(" ", "_").replace(":", "").replace("/", "") + ".c3d")
        path.write_bytes(content)
        out[name] = path

    put("truncated at 60% of the data", data[:int(len(data) * 0.6)])
    put("truncated in the parameters", data[:700])
    put("header only", data[:512])
    put("empty", b"")
    put("not a C3D (BVH text)", b"HIERARCHY\nROOT hip\n{\n\tOFFSET 0 0 0\n}\nMOTION\nFrames: 0\n")
    rng = np.random.default_rng(7)
    put("parameters of random bytes", data[:516] + rng.integers(0, 256, 1020, dtype=np.uint8).tobytes() + data[1536:])
    header = bytearray(data)
    header[2:4] = (30000).to_bytes(2, "little")  # the header's point count, not POINT:USED
    put("header says 30000 points", bytes(header))
    header = bytearray(data)
    header[16:18] = (60000).to_bytes(2, "little")  # DATA_START far beyond the end
    put("DATA_START beyond the end", bytes(header))
    for param in ("UNITS", "LABELS", "RATE"):
        path = folder / f"no_{param}.c3d"
        write_c3d(path, labels, points, 100.0, omit=(param,))
        out[f"no POINT:{param}"] = path
    path = folder / "analog_rate.c3d"
    write_c3d(path, labels, points, 100.0, analog_rate_hz=100.0)
    out["ANALOG:RATE 100 Hz, no analog channels"] = path
    return out


def probe(reader: str, path: str, truth: str | None) -> dict:
    """Runs one reader on one file in this process; a JSON-able outcome."""
    try:
        xyz, labels, rate, units, declared = READ[reader](path)
    except Exception as e:  # what each library raises is the measurement
        return {"outcome": "refused", "error": f"{type(e).__name__}: {' '.join(str(e).split())[:70]}"}
    result = {"outcome": "read", "frames": int(xyz.shape[0]), "markers": int(xyz.shape[1]) if xyz.ndim == 3 else 0,
              "labels": len(labels), "rate": rate, "units": str(units).strip(), "declared": declared}
    if truth:
        expected = np.load(truth)
        if xyz.shape != expected.shape:
            result["values"] = f"shape {xyz.shape} != {expected.shape}"
        else:
            same_nan = bool(np.array_equal(np.isnan(xyz), np.isnan(expected)))
            err = float(np.nanmax(np.abs(xyz - expected)))
            result["values"] = f"max error {err:.3g} mm, invalid points {'found' if same_nan else 'MISSED'}"
    return result


def run_probe(reader, path, truth=None, timeout_s=120.0) -> str:
    """One probe in a subprocess: its outcome as a short text (a crash or a hang as such)."""
    cmd = [sys.executable, __file__, "--probe", reader, str(path)] + ([str(truth)] if truth else [])
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s)
    except subprocess.TimeoutExpired:
        return f"HUNG (> {timeout_s:g} s)"
    if proc.returncode != 0:
        return f"CRASHED (exit {proc.returncode}{', signal' if proc.returncode < 0 else ''})"
    r = json.loads(proc.stdout.strip().splitlines()[-1])
    if r["outcome"] == "refused":
        return "refused: " + r["error"]
    frames = f"{r['frames']}" + (f" (header: {r['declared']})" if r["declared"] != r["frames"] else "")
    text = f"read {frames} frames x {r['markers']} markers, {r['labels']} labels, {r['rate']:g} Hz, " \
           f"units {r['units']!r}"
    return text + (f"; {r['values']}" if "values" in r else "")


def import_time_s(package: str) -> float:
    code = f"import time; t = time.perf_counter(); import {package}; print(time.perf_counter() - t)"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return float(proc.stdout.strip())


def machine_line() -> str:
    model = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return (f"machine: {model}, {os.cpu_count()} cores, load {', '.join(f'{x:.2f}' for x in os.getloadavg())} "
            f"(1, 5, 15 min), python {platform.python_version()}, "
            + ", ".join(f"{p} {metadata.version(p)}" for p in READERS) + f", {time.strftime('%Y-%m-%d %H:%M')}")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--reps", type=int, default=5, help="timed reads per file and reader")
    parser.add_argument("--quick", action="store_true", help="the 10 s files only")
    parser.add_argument("--probe", nargs="+", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.probe:
        print(json.dumps(probe(args.probe[0], args.probe[1], args.probe[2] if len(args.probe) > 2 else None)))
        return 0
    missing = [p for p in READERS if importlib.util.find_spec(p) is None]
    if missing:
        print(f"bench_c3d_readers: needs both readers; pip install {' '.join(missing)}", file=sys.stderr)
        return 2
    print(machine_line())
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        files = make_files(folder, args.quick)
        print("\nimport time (fresh interpreter): " + ", ".join(f"{p} {1e3 * import_time_s(p):.0f} ms" for p in READERS))
        print(f"\nread time, median of {args.reps} [ms] (open, markers as (F, M, 3) with NaN, labels, rate, units)")
        print(f"| file | size | {' | '.join(READERS)} | ratio |")
        print("| --- | ---: | ---: | ---: | ---: |")
        for name, (path, _, _) in files.items():
            times = {r: [] for r in READERS}
            for _ in range(args.reps):
                for r in READERS:
                    start = time.perf_counter()
                    READ[r](path)
                    times[r].append(time.perf_counter() - start)
            med = {r: 1e3 * float(np.median(v)) for r, v in times.items()}
            print(f"| {name} | {path.stat().st_size / 1e6:.1f} MB | {med['ezc3d']:.1f} | {med['c3d']:.1f} | "
                  f"c3d / ezc3d {med['c3d'] / med['ezc3d']:.1f}x |")
        print(f"(load after: {os.getloadavg()[0]:.2f})")

        print("\nrobustness (each reader in its own subprocess)")
        print(f"| file | {' | '.join(READERS)} |")
        print("| --- | --- | --- |")
        first_float = next(p for n, (p, _, _) in files.items() if n.startswith("10 s") and n.endswith("float"))
        for name, (path, _, points) in files.items():
            if not name.startswith("10 s"):
                continue
            truth = folder / (path.stem + "_truth.npy")
            np.save(truth, points)
            print(f"| {name} | " + " | ".join(run_probe(r, path, truth) for r in READERS) + " |")
        for name, path in bad_files(folder, first_float).items():
            print(f"| {name} | " + " | ".join(run_probe(r, path) for r in READERS) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
