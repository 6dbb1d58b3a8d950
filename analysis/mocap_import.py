"""Motion capture (BVH, C3D) to the project's trajectory CSV: what `pbdr import` runs.

`import_motion(path, ...)` reads a BVH (`analysis.bvh`) or a C3D (`analysis.c3d_markers`),
told apart by their content (a BVH starts with `HIERARCHY`, a C3D has the key 0x50 as its
second byte), and returns a `diagrams.trajectory_csv.RecordedTrajectory` (SI units, z up):

- **BVH**: the joints are found by name, the first of these skeletons that the file has:
  Poser-style (`hip`, `lFoot`, `rFoot`, toes the feet's end sites `lFoot_End`, `rFoot_End`: the
  shared CMU salsa files), CMU/cgspeed (`Hips`, `LeftFoot`, `RightFoot`, toes `LeftToeBase`'s end
  site, else `LeftToeBase`, else Mixamo's `LeftToe_End`); or as given
  in `joints` (`{"pelvis": "Hips", "lfoot": ..., "rfoot": ..., "ltoe": ..., "rtoe": ...,
  "lheel": ..., "rheel": ...}`, `pbdr import --joints pelvis=Hips,lfoot=LeftFoot,...`; given
  names must exist, the others come from the skeletons above). Feet are the ankle joints.
  Positions are multiplied by `scale` (file units to metres; 1 = the file is in metres). The
  pelvis is the pelvis joint, or, where the skeleton's root is not the pelvis centre,
  `scale * (p_root - R_root c)` with `c = pelvis_offset`: where the root joint sits from the
  pelvis, in the root's own frame and BVH units (SOURCES.md's step 4: subject 60 of the
  salsa files c = (-0.00318, -0.09006, 0.03091), 9 cm below it). The heading is the pelvis
  joint's forward axis (its local +z, BVH's forward) projected on the floor, unwrapped.
- **C3D**: markers as `analysis.c3d_markers.dancer_points` says (pelvis, heading, ankles, heels,
  toes; units from POINT:UNITS, gaps up to `max_gap_s` filled, longer ones refused; up axis
  detected or given); `scale` multiplies on top of the units.

Then, in this order and on the source's own frames:

- **floor** (`floor`): "lowest" shifts z so that the 1st percentile over frames of the lowest
  foot point (toes and heels where there are, else the ankles) is 0, the rule of the shipped
  salsa CSVs (SOURCES.md step 7: a BVH skeleton has no floor of its own); "none" keeps z; a
  number is the floor's height [m], subtracted. "auto" (the default): "lowest" for a BVH,
  "none" for a C3D (a lab's calibrated floor is z = 0 already);
- **origin** (`origin`): "pelvis" shifts x, y so that the pelvis starts at (0, 0) (SOURCES.md
  step 8; no rotation); "none" keeps them; an (x, y) pair [m] is subtracted (e.g. the leader's
  start pelvis, to put his follower in his frame);
- **rate** (`rate_hz`): resampled to `rate_hz` [Hz] (default 100, the paper's 10 ms) by linear
  interpolation from t = 0 to the last frame (the shipped `_100hz` files' rule); None keeps the
  source's own frames (a BVH's frame k at k times its `Frame Time`).

The CSV (`run`, through `diagrams.trajectory_csv.write_trajectory_csv`) has the optional
`ltoe`, `rtoe`, `lheel`, `rheel` columns of the points the source has. Bad input raises
`MocapError`, one line naming the file and the problem.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Dict, Mapping, Optional, Sequence, Tuple, Union

import numpy as np

from diagrams.trajectory_csv import OPTIONAL_POINTS, RecordedTrajectory, write_trajectory_csv
from systems.sampling import interp_columns

DEFAULT_RATE_HZ = 100.0
DEFAULT_MAX_GAP_S = 0.1
FLOOR_PERCENTILE = 1.0
# bump when the conversion changes: `analysis.salsa_corpus` re-imports its cached takes then
IMPORTER_VERSION = 1
ROLES = ("pelvis", "lfoot", "rfoot") + OPTIONAL_POINTS
REQUIRED_ROLES = ("pelvis", "lfoot", "rfoot")
# BVH skeleton namings: role -> candidate joint names, the first present taken
BVH_SKELETONS = {
    "Poser-style": {"pelvis": ("hip",), "lfoot": ("lFoot",), "rfoot": ("rFoot",),
                    "ltoe": ("lFoot_End", "lToe"), "rtoe": ("rFoot_End", "rToe")},
    "CMU/cgspeed": {"pelvis": ("Hips",), "lfoot": ("LeftFoot",), "rfoot": ("RightFoot",),
                    "ltoe": ("LeftToeBase_End", "LeftToeBase", "LeftToe_End"),
                    "rtoe": ("RightToeBase_End", "RightToeBase", "RightToe_End")},
}
Origin = Union[str, Tuple[float, float]]
Floor = Union[str, float]


class MocapError(ValueError):
    """A motion capture file or setting that cannot be used; one line naming the file and the problem."""


def sniff_format(path) -> str:
    """"bvh" or "c3d" from the file's first bytes; MocapError for anything else."""
    path = Path(path)
    if not path.exists():
        raise MocapError(f"{path}: no such file")
    if path.is_dir():
        raise MocapError(f"{path}: is a folder, expected a BVH or C3D file")
    try:
        with path.open("rb") as handle:
            head = handle.read(64)
    except OSError as e:
        raise MocapError(f"{path}: cannot read ({e.strerror or e})") from None
    if head.lstrip(b"\xef\xbb\xbf \t\r\n").startswith(b"HIERARCHY"):
        return "bvh"
    if len(head) >= 2 and head[1] == 0x50 and head[0] >= 2:
        return "c3d"
    if not head:
        raise MocapError(f"{path}: empty file, expected a BVH or C3D file")
    hint = f" (named {path.suffix})" if path.suffix.lower() in (".bvh", ".c3d") else ""
    raise MocapError(f"{path}: not a BVH or C3D file{hint}: a BVH starts with HIERARCHY, a C3D "
                     f"has 0x50 as its second byte")


def parse_joints(text: str) -> Dict[str, str]:
    """`pelvis=Hips,lfoot=LeftFoot,...` as a role -> joint name dict; MocapError if malformed."""
    joints: Dict[str, str] = {}
    for item in (part.strip() for part in text.split(",")):
        if not item:
            continue
        role, eq, name = item.partition("=")
        role, name = role.strip().lower(), name.strip()
        if not eq or not name:
            raise MocapError(f"--joints {text}: {item!r} is not ROLE=JOINT")
        if role not in ROLES:
            raise MocapError(f"--joints {text}: unknown role {role!r} (roles: {', '.join(ROLES)})")
        joints[role] = name
    return joints


def _bvh_joint_names(motion, joints: Optional[Mapping[str, str]]) -> Tuple[Dict[str, str], str]:
    """(role -> joint name, which naming) for a BVH skeleton."""
    present = set(motion.names)
    given = dict(joints or {})
    for role, name in given.items():
        if role not in ROLES:
            raise MocapError(f"{motion.source}: unknown joint role {role!r} (roles: {', '.join(ROLES)})")
        if name not in present:
            raise MocapError(f"{motion.source}: no joint {name!r} (given for the {role}); the skeleton has "
                             f"{_some(motion.names)}")
    for naming, candidates in BVH_SKELETONS.items():
        chosen = {}
        for role, names in candidates.items():
            hit = next((n for n in names if n in present), None)
            if hit is not None:
                chosen[role] = hit
        chosen.update(given)
        if all(role in chosen for role in REQUIRED_ROLES):
            return chosen, naming if not given else f"{naming}, with --joints"
    if all(role in given for role in REQUIRED_ROLES):
        return given, "--joints"
    # the naming that the skeleton matches best, and what it lacks
    best = max(BVH_SKELETONS, key=lambda k: sum(any(n in present for n in BVH_SKELETONS[k][r])
                                                 for r in REQUIRED_ROLES))
    missing = [f"the {r} ({'/'.join(BVH_SKELETONS[best][r])})" for r in REQUIRED_ROLES
               if r not in given and not any(n in present for n in BVH_SKELETONS[best][r])]
    raise MocapError(f"{motion.source}: no joint for {', '.join(missing)} of the {best} names; the skeleton has "
                     f"{_some(motion.names)}: name them with --joints pelvis=...,lfoot=...,rfoot=...")


def _some(names: Sequence[str], k: int = 10) -> str:
    return ", ".join(names[:k]) + (f", ... ({len(names)} joints)" if len(names) > k else "")


def _bvh_points(path, *, scale, joints, pelvis_offset):
    from analysis import bvh

    try:
        motion = bvh.read_bvh(path)
    except bvh.BvhError as e:
        raise MocapError(str(e)) from None
    names, naming = _bvh_joint_names(motion, joints)
    positions, rotations = bvh.forward_kinematics(motion, names.values())
    root = names["pelvis"]
    pelvis = positions[root]
    if pelvis_offset is not None:
        pelvis = pelvis - np.einsum("fij,j->fi", rotations[root], np.asarray(pelvis_offset, dtype=float))
    forward = bvh.y_up_to_z_up(rotations[root][:, :, 2])
    points = {"pelvis": bvh.y_up_to_z_up(pelvis) * scale}
    for role, name in names.items():
        if role != "pelvis":
            points[role] = bvh.y_up_to_z_up(positions[name]) * scale
    points["pelvis_yaw"] = np.unwrap(np.arctan2(forward[:, 1], forward[:, 0]))
    detail = f"BVH, {naming} joints " + "/".join(names[r] for r in ROLES if r in names)
    return motion.times, points, detail, 1.0 / motion.frame_time_s


def _c3d_points(path, *, scale, max_gap_s, up, subject):
    from analysis import c3d_markers

    try:
        markers = c3d_markers.read_c3d_markers(path)
        found = c3d_markers.dancer_points(markers, max_gap_s=max_gap_s, up=up or "auto", subject=subject)
    except c3d_markers.C3dError as e:
        raise MocapError(str(e)) from None
    points = {role: found[role] * scale for role in ROLES if role in found}
    points["pelvis_yaw"] = found["pelvis_yaw"]
    detail = f"C3D, {markers.units}, {found['up']} up"
    cut = float(found["cut_start_s"]) + float(found["cut_end_s"])
    if cut > 0:
        detail += f", {float(found['cut_start_s']):.2f} s / {float(found['cut_end_s']):.2f} s cut at the ends"
    return found["t"], points, detail, markers.rate_hz


def _normalise(path, points, floor: Floor, origin: Origin, kind: str) -> None:
    """The floor and origin shifts, in place."""
    if floor == "auto":
        floor = "lowest" if kind == "bvh" else "none"
    if floor == "lowest":
        feet = [points[r] for r in ("ltoe", "rtoe", "lheel", "rheel") if r in points] or \
               [points["lfoot"], points["rfoot"]]
        z0 = float(np.percentile(np.min([p[:, 2] for p in feet], axis=0), FLOOR_PERCENTILE))
    elif floor == "none":
        z0 = 0.0
    elif isinstance(floor, (int, float)) and not isinstance(floor, bool) and math.isfinite(floor):
        z0 = float(floor)
    else:
        raise MocapError(f"{path}: floor {floor!r}: expected auto, lowest, none or a height in metres")
    if isinstance(origin, str):
        if origin == "pelvis":
            xy0 = points["pelvis"][0, :2].copy()
        elif origin == "none":
            xy0 = np.zeros(2)
        else:
            raise MocapError(f"{path}: origin {origin!r}: expected pelvis, none or an x, y pair in metres")
    else:
        xy0 = np.asarray(origin, dtype=float)
        if xy0.shape != (2,) or not np.all(np.isfinite(xy0)):
            raise MocapError(f"{path}: origin {origin!r}: expected pelvis, none or an x, y pair in metres")
    for role in ROLES:
        if role in points:
            points[role] = points[role] - np.array([xy0[0], xy0[1], z0])


def convert_motion(path, *, rate_hz: Optional[float] = DEFAULT_RATE_HZ, max_gap_s: float = DEFAULT_MAX_GAP_S,
                   scale: float = 1.0, joints: Optional[Mapping[str, str]] = None,
                   pelvis_offset: Optional[Sequence[float]] = None, floor: Floor = "auto",
                   origin: Origin = "pelvis", up: Optional[str] = None,
                   subject: Optional[str] = None) -> Tuple[RecordedTrajectory, dict]:
    """`import_motion` with a summary: (trajectory, {"format", "detail", "source_rate_hz"})."""
    path = Path(path)
    kind = sniff_format(path)
    if not (math.isfinite(scale) and scale > 0):
        raise MocapError(f"{path}: scale {scale:g}: must be a positive number")
    if rate_hz is not None and not (math.isfinite(rate_hz) and rate_hz > 0):
        raise MocapError(f"{path}: rate {rate_hz:g} Hz: must be a positive number")
    if not (math.isfinite(max_gap_s) and max_gap_s >= 0):
        raise MocapError(f"{path}: max gap {max_gap_s:g} s: must be a number >= 0")
    if kind == "bvh":
        if up is not None or subject is not None:
            raise MocapError(f"{path}: --up and --subject are for C3D markers; a BVH is Y-up by definition")
        if pelvis_offset is not None:
            pelvis_offset = np.asarray(pelvis_offset, dtype=float)
            if pelvis_offset.shape != (3,) or not np.all(np.isfinite(pelvis_offset)):
                raise MocapError(f"{path}: pelvis offset {pelvis_offset.tolist()}: expected three numbers")
        t, points, detail, source_rate = _bvh_points(path, scale=scale, joints=joints, pelvis_offset=pelvis_offset)
    else:
        if joints or pelvis_offset is not None:
            raise MocapError(f"{path}: --joints and --pelvis-offset are for BVH skeletons; a C3D has markers")
        t, points, detail, source_rate = _c3d_points(path, scale=scale, max_gap_s=max_gap_s, up=up, subject=subject)
    _normalise(path, points, floor, origin, kind)
    if rate_hz is not None:
        rows = int(math.floor((t[-1] - t[0]) * rate_hz + 1e-9)) + 1
        t_new = t[0] + np.arange(rows) / rate_hz
        points = {k: interp_columns(t_new, t, v) for k, v in points.items()}
        t = t_new
    if len(t) < 2:
        raise MocapError(f"{path}: fewer than two samples at {rate_hz:g} Hz")
    trajectory = RecordedTrajectory(
        t=t, pelvis=points["pelvis"], pelvis_yaw=points["pelvis_yaw"], lfoot=points["lfoot"],
        rfoot=points["rfoot"], source=str(path), **{p: points[p] for p in OPTIONAL_POINTS if p in points})
    return trajectory, {"format": kind, "detail": detail, "source_rate_hz": float(source_rate)}


def import_motion(path, *, rate_hz: Optional[float] = DEFAULT_RATE_HZ, max_gap_s: float = DEFAULT_MAX_GAP_S,
                  scale: float = 1.0, joints: Optional[Mapping[str, str]] = None,
                  pelvis_offset: Optional[Sequence[float]] = None, floor: Floor = "auto",
                  origin: Origin = "pelvis", up: Optional[str] = None,
                  subject: Optional[str] = None) -> RecordedTrajectory:
    """A BVH or C3D file as a recorded trajectory (SI units, z up; see the module docstring).

    Args:
        path: the file (its content tells BVH from C3D).
        rate_hz: output rate [Hz] (linear interpolation), None for the source's own frames.
        max_gap_s: C3D: the longest marker gap filled [s].
        scale: multiplies every position (BVH: file units to metres).
        joints: BVH: role -> joint name (roles `pelvis`, `lfoot`, `rfoot`, `ltoe`, `rtoe`,
            `lheel`, `rheel`), for a skeleton of other names.
        pelvis_offset: BVH: c (3,), where the root joint sits from the pelvis in the root's
            frame [BVH units]: pelvis = scale (p_root - R_root c). None: the root is the pelvis.
        floor: "auto", "lowest", "none" or the floor's height [m].
        origin: "pelvis", "none" or an (x, y) [m] subtracted.
        up: C3D: "auto" (default), "x", "y" or "z".
        subject: C3D: the `Subject:` prefix of the markers, when several subjects share a file.

    Raises:
        MocapError: a bad file or setting.
    """
    return convert_motion(path, rate_hz=rate_hz, max_gap_s=max_gap_s, scale=scale, joints=joints,
                          pelvis_offset=pelvis_offset, floor=floor, origin=origin, up=up, subject=subject)[0]


def write_csv(trajectory: RecordedTrajectory, out) -> None:
    """A trajectory as a trajectory CSV (atomic), with the optional points it has."""
    write_trajectory_csv(out, trajectory.t, trajectory.pelvis, trajectory.pelvis_yaw, trajectory.lfoot,
                         trajectory.rfoot, **{p: getattr(trajectory, p) for p in OPTIONAL_POINTS})


def run(*, path, out, force: bool = False, **options) -> dict:
    """`pbdr import`: converts `path` and writes the trajectory CSV `out`.

    Args:
        path: the BVH or C3D file.
        out: the CSV written; an existing file is refused unless `force`.
        force: replace an existing `out`.
        options: `import_motion`'s keyword arguments.

    Returns:
        A summary: "rows", "rate_hz", "duration_s", "format", "detail", "source_rate_hz",
        "points" (the optional points written).

    Raises:
        MocapError: a bad file, setting or output path; nothing is written then.
    """
    out = Path(out)
    if out.is_dir():
        raise MocapError(f"{out}: is a folder, expected the CSV file to write")
    if out.exists() and not force:
        raise MocapError(f"{out}: exists (use --force to replace it)")
    trajectory, info = convert_motion(path, **options)
    if not out.parent.is_dir():
        try:
            out.parent.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise MocapError(f"{out}: cannot make its folder ({e.strerror or e})") from None
    try:
        write_csv(trajectory, out)
    except OSError as e:
        raise MocapError(f"{out}: cannot write ({e.strerror or e})") from None
    rate = options.get("rate_hz", DEFAULT_RATE_HZ)
    return {
        "rows": int(len(trajectory.t)),
        "rate_hz": float(rate) if rate is not None else info["source_rate_hz"],
        "duration_s": float(trajectory.t[-1] - trajectory.t[0]),
        "points": [p for p in OPTIONAL_POINTS if getattr(trajectory, p) is not None],
        **info,
    }
