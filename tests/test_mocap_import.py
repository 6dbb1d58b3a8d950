"""`pbdr import` (analysis.mocap_import, analysis.bvh, analysis.c3d_markers) and the salsa corpus.

- BVH forward kinematics against an independent computation (scipy's intrinsic Euler angles
  composed frame by frame) on a synthetic skeleton whose joints each have their own channel
  order and count;
- the shared salsa BVHs (../shared/data/cmu_salsa/, skipped without it) import to the shipped
  CSVs within 1 mm and 1e-4 rad of yaw, leader and follower, 120 Hz, 100 Hz and the toe
  columns of the `_ext` files;
- a synthetic C3D (known motion, mm units, a short gap) round-trips;
- bad files and settings give one line on stderr and exit 2 through `pbdr import`, nothing written.
"""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from analysis import bvh, c3d_markers, salsa_corpus
from analysis.mocap_import import MocapError, import_motion, parse_joints
from diagrams.trajectory_csv import read_trajectory_csv
from pbdr.cli import main

SHARED = salsa_corpus.SHARED_SALSA
needs_shared = pytest.mark.skipif(not (SHARED / "salsa_leader_cmu60_04.csv").is_file()
                                  or not salsa_corpus.RAW_TAKES.is_dir(),
                                  reason="../shared/data/cmu_salsa/ (the salsa takes) is not there")


# ------------------------------------------------------------------ synthetic BVH

def bvh_text(joints, values, frame_time=1 / 120):
    """A BVH file: `joints` is a list of (name, parent name or None, offset, channels), parents
    first; an end site is a joint named '<parent>_End' with no channels; `values` (F, C)."""
    children = {}
    for name, parent, _, _ in joints:
        children.setdefault(parent, []).append(name)
    spec = {name: (offset, channels) for name, _, offset, channels in joints}

    def block(name, depth):
        pad = "  " * depth
        offset, channels = spec[name]
        head = "End Site" if name.endswith("_End") else (("ROOT " if depth == 0 else "JOINT ") + name)
        lines = [pad + head, pad + "{", pad + "  OFFSET " + " ".join(f"{v:.6f}" for v in offset)]
        if channels:
            lines.append(pad + f"  CHANNELS {len(channels)} " + " ".join(channels))
        for child in children.get(name, []):
            lines += block(child, depth + 1)
        return lines + [pad + "}"]

    root = children[None][0]
    rows = "\n".join(" ".join(f"{v:.6f}" for v in row) for row in np.atleast_2d(values))
    return ("HIERARCHY\n" + "\n".join(block(root, 0)) + f"\nMOTION\nFrames: {len(np.atleast_2d(values))}\n"
            f"Frame Time: {frame_time:.6f}\n" + rows + "\n")


ROT = ("Zrotation", "Xrotation", "Yrotation")
POS = ("Xposition", "Yposition", "Zposition")
# a CMU/cgspeed-named leg skeleton, every joint its own channel order (the shin also translates)
CMU_JOINTS = [
    ("Hips", None, (0, 0, 0), POS + ("Zrotation", "Yrotation", "Xrotation")),
    ("LeftUpLeg", "Hips", (0.1, -0.05, 0.0), ("Xrotation", "Yrotation", "Zrotation")),
    ("LeftLeg", "LeftUpLeg", (0.0, -0.42, 0.0), ("Yposition", "Yrotation", "Zrotation", "Xrotation")),
    ("LeftFoot", "LeftLeg", (0.0, -0.40, 0.0), ("Yrotation", "Xrotation", "Zrotation")),
    ("LeftToeBase", "LeftFoot", (0.0, -0.05, 0.12), ("Xrotation",)),
    ("LeftToeBase_End", "LeftToeBase", (0.0, 0.0, 0.05), ()),
    ("RightUpLeg", "Hips", (-0.1, -0.05, 0.0), ROT),
    ("RightLeg", "RightUpLeg", (0.0, -0.42, 0.0), ROT),
    ("RightFoot", "RightLeg", (0.0, -0.40, 0.0), ROT),
    ("RightToeBase", "RightFoot", (0.0, -0.05, 0.12), ROT),
    ("RightToeBase_End", "RightToeBase", (0.0, 0.0, 0.05), ()),
]


def cmu_values(frames=40, seed=0):
    """(F, C) channel values for CMU_JOINTS: the root walking along BVH's +z, turning."""
    rng = np.random.default_rng(seed)
    n = sum(len(c) for *_, c in CMU_JOINTS)
    values = rng.uniform(-40, 40, (frames, n))
    t = np.arange(frames) / 120
    values[:, 0:3] = np.column_stack([0.2 * t, 0.9 + 0.01 * np.sin(9 * t), 1.0 * t])
    values[:, 3] = rng.uniform(-10, 10, frames)
    values[:, 4] = 120 * t  # yaw about BVH's y (up)
    values[:, 5] = rng.uniform(-10, 10, frames)
    values[:, 9] = -0.42 + 0.01 * rng.standard_normal(frames)  # LeftLeg's Yposition (replaces its offset's y)
    return values


def reference_fk(joints, values):
    """World positions by scipy's intrinsic Euler angles, frame by frame (an independent FK)."""
    out = {name: np.zeros((len(values), 3)) for name, *_ in joints}
    for f, row in enumerate(values):
        world = {}
        k = 0
        for name, parent, offset, channels in joints:
            p = np.array(offset, float)
            axes, angles = "", []
            for ch in channels:
                if ch.endswith("position"):
                    p["XYZ".index(ch[0])] = row[k]
                else:
                    axes += ch[0]
                    angles.append(row[k])
                k += 1
            r = Rotation.from_euler(axes, angles, degrees=True) if axes else Rotation.identity()
            if parent is None:
                world[name] = (r, p)
            else:
                pr, pp = world[parent]
                world[name] = (pr * r, pp + pr.apply(p))
            out[name][f] = world[name][1]
    return out


def test_forward_kinematics_matches_an_independent_euler_composition(tmp_path):
    values = cmu_values()
    path = tmp_path / "cmu.bvh"
    path.write_text(bvh_text(CMU_JOINTS, values))
    motion = bvh.read_bvh(path)
    assert motion.frames == len(values) and motion.frame_time_s == pytest.approx(1 / 120, abs=1e-6)
    positions, _ = bvh.forward_kinematics(motion)
    expected = reference_fk(CMU_JOINTS, np.round(values, 6))
    for name in expected:
        np.testing.assert_allclose(positions[name], expected[name], atol=1e-9, err_msg=name)
    assert bvh.y_up_to_z_up(np.array([1.0, 2.0, 3.0])).tolist() == [3.0, 1.0, 2.0]


def test_cmu_names_found_toes_from_the_end_sites_and_joints_given_by_name(tmp_path):
    values = cmu_values()
    path = tmp_path / "cmu.bvh"
    path.write_text(bvh_text(CMU_JOINTS, values))
    expected = reference_fk(CMU_JOINTS, np.round(values, 6))
    traj = import_motion(path, rate_hz=None, floor="none", origin="none")
    np.testing.assert_allclose(traj.pelvis, expected["Hips"][:, [2, 0, 1]], atol=1e-9)
    np.testing.assert_allclose(traj.ltoe, expected["LeftToeBase_End"][:, [2, 0, 1]], atol=1e-9)
    np.testing.assert_allclose(traj.rfoot, expected["RightFoot"][:, [2, 0, 1]], atol=1e-9)
    # heading: the root's local +z (BVH forward) on the floor; the root turns about y
    rot = Rotation.from_euler("ZYX", np.round(values[:, 3:6], 6), degrees=True).apply([0, 0, 1])
    yaw = np.unwrap(np.arctan2(rot[:, 0], rot[:, 2]))  # z-up Y = x_bvh, X = z_bvh
    np.testing.assert_allclose(traj.pelvis_yaw, yaw, atol=1e-9)
    assert traj.pelvis_yaw[-1] - traj.pelvis_yaw[0] > np.radians(30)
    # other names, given: the toes from the toe joint itself
    given = parse_joints("pelvis=Hips, lfoot=LeftFoot,rfoot=RightFoot,ltoe=LeftToeBase,rtoe=RightToeBase")
    traj = import_motion(path, rate_hz=None, joints=given, floor="none", origin="none", scale=2.0)
    np.testing.assert_allclose(traj.ltoe, 2.0 * expected["LeftToeBase"][:, [2, 0, 1]], atol=1e-9)
    # the default normalisation: pelvis starts at (0, 0), lowest toe's 1st percentile at z = 0
    traj = import_motion(path, rate_hz=None)
    assert np.abs(traj.pelvis[0, :2]).max() < 1e-12
    assert np.percentile(np.minimum(traj.ltoe[:, 2], traj.rtoe[:, 2]), 1.0) == pytest.approx(0.0, abs=1e-12)
    # the pelvis offset, in the root's frame: pelvis = root - R c
    c = np.array([0.01, -0.09, 0.03])
    traj = import_motion(path, rate_hz=None, pelvis_offset=c, floor="none", origin="none")
    root = Rotation.from_euler("ZYX", np.round(values[:, 3:6], 6), degrees=True)
    np.testing.assert_allclose(traj.pelvis, (expected["Hips"] - root.apply(c))[:, [2, 0, 1]], atol=1e-9)


def test_rate_resamples_linearly_from_zero_to_the_last_frame(tmp_path):
    values = cmu_values(frames=121)
    path = tmp_path / "cmu.bvh"
    path.write_text(bvh_text(CMU_JOINTS, values, frame_time=1 / 120))
    native = import_motion(path, rate_hz=None)
    resampled = import_motion(path)  # 100 Hz by default
    assert native.t[-1] == pytest.approx(120 * 0.008333)  # the file's frame time, as printed
    rows = int(np.floor(native.t[-1] * 100)) + 1
    np.testing.assert_allclose(resampled.t, np.arange(rows) / 100.0, atol=1e-12)
    np.testing.assert_allclose(resampled.pelvis[:, 0], np.interp(resampled.t, native.t, native.pelvis[:, 0]))


# ------------------------------------------------------------------ the shared salsa takes

SHIPPED = [(role, take, rate, suffix) for role in ("leader", "follower") for take in ("04", "14", "15")
           for rate, suffix in (("native", ""), ("native", "_ext"), ("100hz", "_100hz"))]
POSITION_TOL_M = 1e-3
YAW_TOL_RAD = 1e-4  # the shipped files' yaw is printed to 1e-6 rad; measured max difference 0


@pytest.fixture(scope="module")
def corpus_cache(tmp_path_factory):
    """One cache folder for the module (a 120 Hz CSV is compared with two shipped files)."""
    return tmp_path_factory.mktemp("corpus")


@needs_shared
@pytest.mark.parametrize("role,take,rate,suffix", SHIPPED)
def test_shared_salsa_bvh_imports_to_the_shipped_csv(corpus_cache, role, take, rate, suffix):
    mine = read_trajectory_csv(salsa_corpus.take_csv(take, role, rate, cache_dir=corpus_cache))
    subject = 60 if role == "leader" else 61
    shipped = read_trajectory_csv(SHARED / f"salsa_{role}_cmu{subject}_{take}{suffix}.csv")
    assert mine.t.shape == shipped.t.shape
    np.testing.assert_allclose(mine.t, shipped.t, atol=1e-6)
    points = ("pelvis", "lfoot", "rfoot") + (("ltoe", "rtoe") if suffix == "_ext" else ())
    for point in points:
        error = np.abs(getattr(mine, point) - getattr(shipped, point)).max()
        assert error < POSITION_TOL_M, f"{point}: {1e3 * error:.3f} mm"
    assert np.abs(mine.pelvis_yaw - shipped.pelvis_yaw).max() < YAW_TOL_RAD


@needs_shared
def test_pbdr_import_with_the_subject_settings_gives_the_shipped_leader_csv(tmp_path, capsys):
    out = tmp_path / "leader04.csv"
    code = main(["import", str(salsa_corpus.bvh_path("04")), "--out", str(out), "--rate", "native",
                 "--scale", "1.27211", "--pelvis-offset", "-0.00318", "-0.09006", "0.03091"])
    assert code == 0
    line = capsys.readouterr().out.strip()
    assert line.startswith(f"wrote {out}: 1871 rows") and "ltoe, rtoe" in line
    mine = read_trajectory_csv(out)
    shipped = read_trajectory_csv(SHARED / "salsa_leader_cmu60_04_ext.csv")
    for point in ("pelvis", "lfoot", "rfoot", "ltoe", "rtoe"):
        assert np.abs(getattr(mine, point) - getattr(shipped, point)).max() < POSITION_TOL_M


@needs_shared
def test_corpus_caches_and_reimports_when_the_settings_change(tmp_path, monkeypatch):
    first = salsa_corpus.take_csv("12", "follower", cache_dir=tmp_path)
    stamp = first.stat().st_mtime_ns
    assert salsa_corpus.take_csv("12", "follower", cache_dir=tmp_path) == first
    assert first.stat().st_mtime_ns == stamp
    traj = read_trajectory_csv(first)
    assert traj.dt_s == pytest.approx(0.01) and traj.ltoe is not None
    assert 0.6 < np.median(traj.pelvis[:, 2]) < 1.1
    monkeypatch.setattr(salsa_corpus, "IMPORTER_VERSION", -1)
    second = salsa_corpus.take_csv("12", "follower", cache_dir=tmp_path)
    assert second != first and second.is_file() and not first.exists()
    assert set(salsa_corpus.TRAIN_TAKES) | set(salsa_corpus.HELD_OUT_TAKES) == set(salsa_corpus.TAKES)
    assert not set(salsa_corpus.TRAIN_TAKES) & set(salsa_corpus.HELD_OUT_TAKES)


# ------------------------------------------------------------------ synthetic C3D

RATE_HZ = 80.0


def c3d_truth(t):
    """Truth of a dancer at times t [s], metres, z up: the pelvis on a circle (radius 1 m,
    0.8 rad/s) turning on top of it (heading unwrapped through 9 rad in 4 s), bobbing; feet
    stepping with swing, heels and toes. Returns (marker name -> (F, 3), pelvis, heading)."""
    phi = 0.8 * t
    heading = phi + np.pi / 2 + 1.5 * t + 0.3 * np.sin(2 * t)
    pelvis = np.column_stack([0.5 + np.cos(phi), -0.3 + np.sin(phi), 0.95 + 0.02 * np.sin(3 * np.pi * t)])
    c, s = np.cos(heading), np.sin(heading)

    def body(x, y, z=0.0):  # a vector of the pelvis frame (x forward, y left) in the world
        return np.column_stack([c * x - s * y, s * x + c * y, np.full_like(t, z)])

    markers = {"LASI": pelvis + body(0.09, 0.12), "RASI": pelvis + body(0.09, -0.12),
               "LPSI": pelvis + body(-0.09, 0.05), "RPSI": pelvis + body(-0.09, -0.05)}
    for side, sign, phase in (("L", 1, 0.0), ("R", -1, np.pi)):
        ankle = pelvis + body(0.15 * np.sin(2 * np.pi * t + phase), 0.1 * sign)
        ankle[:, 2] = 0.08 + 0.05 * (1 - np.cos(2 * np.pi * t + phase))
        markers[side + "ANK"] = ankle
        markers[side + "HEE"] = ankle + body(-0.05, 0.0, -0.05)
        markers[side + "TOE"] = ankle + body(0.15, 0.0, -0.06)
    return markers, pelvis, heading


FRAMES = 321  # 4 s at 80 Hz
T = np.arange(FRAMES) / RATE_HZ


def write_take(path, units="mm", gaps=(), y_up=False, drop=(), rate_hz=RATE_HZ, **kw):
    """Writes the truth markers at 80 Hz as a C3D in `units`; `gaps`: (marker, first frame,
    frames) not seen; `drop`: markers left out."""
    markers, _, _ = c3d_truth(T)
    factor = {"mm": 1e3, "cm": 1e2, "m": 1.0}[units]
    labels = [name for name in markers if name not in drop]
    points = np.stack([markers[n] for n in labels], axis=1) * factor
    if y_up:  # the file's x, y, z are the world's Y, Z, X
        points = points[..., [1, 2, 0]]
    for name, first, count in gaps:
        points[first:first + count, labels.index(name)] = np.nan
    c3d_markers.write_c3d(path, labels, points, rate_hz, units=units, **kw)
    return path


# Tolerances. The file stores float32 (2000 mm to 1.2e-4 mm) and the CSV 1e-6 m: the native round
# trip holds to 2 um except in the gap, where the cubic spline through the marker's other frames
# errs by about (7 h)^4 max|f| / 384 (the gap and its two ends, h = 12.5 ms), f at most
# 0.02 (3 pi)^4 = 160 m/s^4 (the pelvis bob): 25 um for the filled marker, a quarter of it for the
# pelvis (the mean of four markers, one filled): 10 um with the storage. At 100 Hz the output is a
# linear interpolation of the 80 Hz frames, off the truth by at most a_max h^2 / 8, a_max the
# point's largest acceleration (below 1.5 m/s^2 for the pelvis, 9 m/s^2 for the swinging ankle):
# 0.03 and 0.18 mm; the heading likewise from its largest second derivative (below 2 rad/s^2).
# int16 data (the y-up file) rounds to 0.06 mm steps: 0.1 mm more, and 0.5 mrad of heading
# (two markers' steps over the 0.18 m between the anterior and posterior midpoints).
H = 1 / RATE_HZ
SPLINE_TOL_M = (7 * H) ** 4 * 0.02 * (3 * np.pi) ** 4 / 384
NATIVE_TOL_M = SPLINE_TOL_M / 4 + 4e-6
GAP = ("RASI", 100, 6)  # 6 frames at 80 Hz: 0.075 s, under the default --max-gap 0.1 s


@pytest.mark.parametrize("units", ["mm", "cm", "m"])
def test_synthetic_c3d_round_trips_with_a_short_gap_filled(tmp_path, units, capsys):
    markers, pelvis, heading = c3d_truth(T)
    path = write_take(tmp_path / "take.c3d", units=units, gaps=[GAP])
    out = tmp_path / "take.csv"
    assert main(["import", str(path), "--out", str(out), "--rate", "native"]) == 0
    assert "with ltoe, rtoe, lheel, rheel" in capsys.readouterr().out
    traj = read_trajectory_csv(out)
    origin = np.array([pelvis[0, 0], pelvis[0, 1], 0.0])  # the pelvis starts at (0, 0); the lab floor kept
    np.testing.assert_allclose(traj.t, T, atol=1e-6)
    assert np.abs(traj.pelvis - (pelvis - origin)).max() < NATIVE_TOL_M
    assert np.abs(traj.pelvis_yaw - heading).max() < 1e-5
    for role, name in (("lfoot", "LANK"), ("rfoot", "RANK"), ("ltoe", "LTOE"), ("rtoe", "RTOE"),
                       ("lheel", "LHEE"), ("rheel", "RHEE")):
        assert np.abs(getattr(traj, role) - (markers[name] - origin)).max() < NATIVE_TOL_M, role
    assert traj.pelvis_yaw[-1] - traj.pelvis_yaw[0] > 9.0  # unwrapped, beyond 2 pi


def test_the_gap_is_filled_by_the_spline_not_a_straight_line():
    """RASI alone, filled: within the spline's bound (25 um) of the truth, where a straight line
    across the gap is 0.1 mm or more off (the chord of its curved path)."""
    markers, _, _ = c3d_truth(T)
    xyz = markers["RASI"].copy()
    name, first, count = GAP
    xyz[first:first + count] = np.nan
    filled = c3d_markers.fill_gaps(T, xyz, 0.1, name)
    gap = slice(first, first + count)
    assert np.abs(filled[gap] - markers["RASI"][gap]).max() < SPLINE_TOL_M
    ends = [first - 1, first + count]
    chord = np.column_stack([np.interp(T[gap], T[ends], xyz[ends, k]) for k in range(3)])
    assert np.abs(chord - markers["RASI"][gap]).max() > 1e-4


def test_synthetic_c3d_at_100hz_and_a_y_up_file_detected(tmp_path):
    z_up = write_take(tmp_path / "z.c3d", gaps=[GAP])
    y_up = write_take(tmp_path / "y.c3d", gaps=[GAP], y_up=True, integer=True)  # int16: 0.06 mm steps
    _, pelvis0, _ = c3d_truth(T[:1])
    origin = np.array([pelvis0[0, 0], pelvis0[0, 1], 0.0])
    for path, storage, storage_rad in ((z_up, 0.0, 0.0), (y_up, 0.1e-3, 5e-4)):
        traj = import_motion(path)
        np.testing.assert_allclose(traj.t, np.arange(401) / 100.0, atol=1e-12)
        markers, pelvis, heading = c3d_truth(traj.t)  # the truth at the output times
        assert np.abs(traj.pelvis - (pelvis - origin)).max() < 1.5 * H ** 2 / 8 + NATIVE_TOL_M + storage
        assert np.abs(traj.lfoot - (markers["LANK"] - origin)).max() < 9.0 * H ** 2 / 8 + NATIVE_TOL_M + storage
        assert np.abs(traj.pelvis_yaw - heading).max() < 2.0 * H ** 2 / 8 + 1e-5 + storage_rad
    np.testing.assert_allclose(import_motion(y_up, up="y").pelvis, import_motion(y_up).pelvis)


def test_labels_with_a_subject_prefix_and_the_other_pelvis_naming(tmp_path):
    markers, pelvis, heading = c3d_truth(T)
    rename = {"LASI": "LFWT", "RASI": "RFWT", "LPSI": "LBWT", "RPSI": "RBWT"}
    labels = ["Anna:" + rename.get(n, n) for n in markers] + ["Bob:LASI"]
    points = np.stack(list(markers.values()) + [markers["LASI"]], axis=1) * 1e3
    path = tmp_path / "fwt.c3d"
    c3d_markers.write_c3d(path, labels, points, RATE_HZ)
    traj = import_motion(path, rate_hz=None)
    assert np.abs(traj.pelvis[:, 2] - pelvis[:, 2]).max() < NATIVE_TOL_M
    assert np.abs(traj.pelvis_yaw - heading).max() < 1e-5
    assert import_motion(path, rate_hz=None, subject="Anna").t.shape == T.shape
    # the sacrum marker for the two posterior ones
    names = [n for n in markers if n not in ("LPSI", "RPSI")]
    sacrum = (markers["LPSI"] + markers["RPSI"]) / 2
    path = tmp_path / "sacr.c3d"
    c3d_markers.write_c3d(path, names + ["SACR"], np.stack([markers[n] for n in names] + [sacrum], axis=1) * 1e3,
                          RATE_HZ)
    traj = import_motion(path, rate_hz=None, origin="none")
    assert np.abs(traj.pelvis - pelvis).max() < NATIVE_TOL_M
    assert np.abs(traj.pelvis_yaw - heading).max() < 1e-5


# ------------------------------------------------------------------ bad input: one line, exit 2

def run_import(capsys, *args):
    """`pbdr import ARGS` in-process: (exit code, stderr)."""
    try:
        code = main(["import", *map(str, args)])
    except SystemExit as e:  # argparse's own refusals
        code = e.code
    return code, capsys.readouterr().err


def bad_bvh(folder, name, edit):
    path = folder / name
    path.write_text(edit(bvh_text(CMU_JOINTS, cmu_values(frames=10))))
    return path


def text_file(folder, name, content):
    path = folder / name
    path.write_bytes(content)
    return path


def truncated_c3d(folder):
    full = write_take(folder / "full.c3d").read_bytes()
    return text_file(folder, "truncated.c3d", full[:len(full) // 2])


# name -> (make the file in a folder, what the message says)
BAD_FILES = {
    "not a BVH or C3D": (lambda d: text_file(d, "take.bvh", b"time,x,y\n0,1,2\n"), "not a BVH or C3D file"),
    "empty": (lambda d: text_file(d, "empty.c3d", b""), "empty file"),
    "BVH missing the feet": (lambda d: bad_bvh(d, "no_feet.bvh", lambda t: t.replace("LeftFoot", "LeftAnkle")),
                             "no joint for the lfoot (LeftFoot"),
    "BVH zero frame time": (lambda d: bad_bvh(d, "zero.bvh", lambda t: t.replace("Frame Time: 0.008333",
                                                                                 "Frame Time: 0")),
                            "time must increase"),
    "BVH negative frame time": (lambda d: bad_bvh(d, "negative.bvh", lambda t: t.replace("Frame Time: 0.008333",
                                                                                         "Frame Time: -0.01")),
                                "time must increase"),
    "BVH truncated": (lambda d: bad_bvh(d, "truncated.bvh", lambda t: t[:len(t) - 300]), "Frames says 10"),
    "BVH cut in the hierarchy": (lambda d: bad_bvh(d, "cut.bvh", lambda t: t[:400]), "no MOTION"),
    "BVH non-numeric": (lambda d: bad_bvh(d, "nan.bvh", lambda t: t[:-12] + " x.5\n"), "not a number"),
    "C3D missing the posterior pelvis": (lambda d: write_take(d / "no_pelvis.c3d", drop=("LPSI", "RPSI")),
                                         "no pelvis markers"),
    "C3D missing an ankle": (lambda d: write_take(d / "no_ankle.c3d", drop=("RANK",)), "no ankle marker RANK"),
    "C3D without POINT:UNITS": (lambda d: write_take(d / "no_units.c3d", omit=("UNITS",)), "no POINT:UNITS"),
    "C3D zero rate": (lambda d: write_take(d / "zero_rate.c3d", rate_hz=0.0), "time must increase"),
    "C3D truncated": (truncated_c3d, "its header declares 321"),
    "C3D long gap": (lambda d: write_take(d / "long_gap.c3d", gaps=[("LASI", 80, 16)]),
                     "marker LASI missing for 0.200 s from t = 1.000 s"),
}


@pytest.mark.parametrize("case", sorted(BAD_FILES))
def test_bad_files_give_one_line_and_exit_2_and_write_nothing(tmp_path, capsys, case):
    make, expected = BAD_FILES[case]
    path = make(tmp_path)
    out = tmp_path / "out.csv"
    code, err = run_import(capsys, path, "--out", out)
    assert code == 2, err
    assert err.count("\n") == 1 and err.startswith("pbdr import: ") and "Traceback" not in err, err
    assert expected in err and str(path) in err, err
    assert not list(tmp_path.glob("out.csv*"))


def test_bad_settings_and_an_existing_out(tmp_path, capsys):
    path = write_take(tmp_path / "take.c3d")
    out = tmp_path / "out.csv"
    out.write_text("keep me")
    code, err = run_import(capsys, path, "--out", out)
    assert code == 2 and "exists (use --force" in err and out.read_text() == "keep me"
    assert run_import(capsys, path, "--out", out, "--force")[0] == 0
    assert read_trajectory_csv(out).t.shape == (401,)
    fresh = tmp_path / "fresh.csv"
    for args, expected in ((("--rate", "fast"), "--rate"), (("--rate", "0"), "--rate"),
                           (("--origin", "1,2,3"), "--origin"), (("--up", "w"), "--up"),
                           (("--pelvis-offset", "1", "2", "3"), "--pelvis-offset"),
                           (("--joints", "pelvis=hip"), "--joints"), (("--scale", "-1"), "scale"),
                           (("--max-gap", "-0.1"), "max gap"), (("--subject", "Bob"), "no pelvis markers")):
        code, err = run_import(capsys, path, "--out", fresh, *args)
        assert code == 2 and err.count("\n") == 1 and expected in err and "Traceback" not in err, (args, err)
        assert not fresh.exists()
    skeleton = tmp_path / "cmu.bvh"
    skeleton.write_text(bvh_text(CMU_JOINTS, cmu_values(frames=10)))
    for args, expected in ((("--joints", "pelvis=Pelvis"), "no joint 'Pelvis'"),
                           (("--joints", "knee=LeftLeg"), "unknown role 'knee'"),
                           (("--joints", "pelvis"), "is not ROLE=JOINT"), (("--up", "y"), "--up")):
        code, err = run_import(capsys, skeleton, "--out", fresh, *args)
        assert code == 2 and err.count("\n") == 1 and expected in err, (args, err)
        assert not fresh.exists()
    with pytest.raises(MocapError, match="no such file"):
        import_motion(tmp_path / "missing.bvh")
