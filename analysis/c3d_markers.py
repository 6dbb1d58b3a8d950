"""C3D motion capture: marker trajectories to the pelvis, heading and feet of a dancer.

Reading goes through the `ezc3d` package (PyPI), chosen over `c3d` by
`benchmarks/bench_c3d_readers.py` (2026-12-25, 2-core AMD EPYC, load 3.4; the two side by side):

- speed: equal on takes of a Plug-in-Gait size (39 markers, 10 s at 100 Hz: 27 / 29 ms; 2 min:
  387 / 339 ms, ezc3d / c3d), `c3d` 3x faster on a 58 MB file (120 markers, 2.5 min at 200 Hz:
  2.8 s / 1.0 s): both well within what an import takes;
- robustness: ezc3d read every readable file, with its values and invalid points right
  (written by this module, by ezc3d and by c3d; float and int16), and refused every damaged one
  with a message of its own (empty, not a C3D, header only, cut in or random bytes in the
  parameters). `c3d` refused three readable files with an AssertionError or AttributeError: no
  analog channels but an ANALOG:RATE (as some writers put), a header point count other than
  POINT:USED, no POINT:LABELS; its other refusals are bare `struct.error`s ("unpack requires a
  buffer of 512 bytes"). Neither crashed. Both read a file truncated in its data without a word
  (ezc3d even rewrites the frame count), so `read_c3d_markers` compares the frames read with the
  header's own count (ezc3d also reads a file whose DATA_START points past its end as 0 frames,
  and one whose header point count differs from POINT:USED by POINT:USED, rightly).

What is taken from a file:

- the markers (`POINT:LABELS`, then `LABELS2`, `LABELS3`, ... past 255 markers), matched by
  name without case and without a `Subject:` prefix (Vicon writes `Anna:LASI`; with markers of
  several subjects in one file, `subject` picks one);
- their positions every frame, invalid where the reader says so (ezc3d gives NaN for a point
  whose residual is negative), where the residual is negative, or where all three coordinates
  are exactly zero (the old writers' "not seen");
- the frame rate (`POINT:RATE`, else the header's) and the units (`POINT:UNITS`: mm, cm or m).

`dancer_points` turns them into the trajectory CSV's points, in metres, z up:

- pelvis: the mean of the four pelvis markers, Plug-in-Gait `LASI, RASI, LPSI, RPSI` (or
  `SACR` for the two posterior ones) or the `LFWT, RFWT, LBWT, RBWT` naming;
- heading: from the midpoint of the posterior markers to the midpoint of the anterior ones,
  projected on the floor, `atan2`, unwrapped (continuous beyond +-pi);
- feet: the ankle markers `LANK`, `RANK`; heels `LHEE`, `RHEE` and toes `LTOE`, `RTOE` where the
  file has them (a point seen in no frame counts as absent);
- gaps: a marker's run of invalid frames inside the take lasting at most `max_gap_s` is filled
  by a cubic spline through that marker's valid samples; a longer one is refused, naming the
  marker and the time. At the take's ends, frames until every used marker is seen are cut;
- up: `up="auto"` takes the axis along which the pelvis sits highest above the ankles (mean
  over frames, the largest of the three components; it must be positive); a Y-up file is turned
  to z up by X = z, Y = x, Z = y (as BVH's), an X-up one by X = y, Y = z, Z = x; or `up` names
  the axis ("x", "y", "z").

`write_c3d` writes a minimal C3D file (float or integer data, any parameters left out) for
tests and benchmarks. Bad files raise `C3dError`, one line naming the file and the problem.
"""

from __future__ import annotations

import dataclasses
import math
import struct
from pathlib import Path
from typing import Dict, Optional, Sequence, Tuple

import numpy as np

UNITS_M = {"mm": 1e-3, "cm": 1e-2, "m": 1.0}
# marker sets of the pelvis: (anterior left, anterior right, posterior left, posterior right)
PELVIS_SETS = (("LASI", "RASI", "LPSI", "RPSI"), ("LFWT", "RFWT", "LBWT", "RBWT"))
SACRUM = "SACR"
FEET = {"lfoot": "LANK", "rfoot": "RANK"}
FOOT_EXTRAS = {"ltoe": "LTOE", "rtoe": "RTOE", "lheel": "LHEE", "rheel": "RHEE"}
# up axis -> the permutation of the file's axes that puts it at z, right-handed kept
UP_PERMUTATIONS = {"x": (1, 2, 0), "y": (2, 0, 1), "z": (0, 1, 2)}


class C3dError(ValueError):
    """A C3D file that cannot be used; the message names the file and the problem."""


@dataclasses.dataclass(frozen=True)
class C3dMarkers:
    """The markers of a C3D file, as stored.

    Attributes:
        labels: the marker names as in the file (stripped).
        points: (F, M, 3) positions in the file's units and axes, NaN where invalid.
        rate_hz: the point frame rate [Hz].
        units: the file's `POINT:UNITS` ("mm", "cm" or "m").
        source: the file.
    """

    labels: Tuple[str, ...]
    points: np.ndarray
    rate_hz: float
    units: str
    source: str = ""

    @property
    def frames(self) -> int:
        return int(self.points.shape[0])


def _parameter_value(parameters, group: str, name: str):
    """A parameter's value from ezc3d's parameter mapping, or None when absent or empty."""
    try:
        value = parameters[group][name]["value"]
    except (KeyError, TypeError):
        return None
    if value is None or len(value) == 0:
        return None
    return value


def read_c3d_markers(path) -> C3dMarkers:
    """Reads the markers of a C3D file (through ezc3d).

    Raises:
        C3dError: no such file, not a C3D, a truncated or damaged file (ezc3d's own refusal),
            no markers, a non-positive frame rate, missing or unknown `POINT:UNITS`.
    """
    path = Path(path)
    if not path.is_file():
        raise C3dError(f"{path}: no such file")
    with path.open("rb") as handle:
        head = handle.read(_BLOCK)
    if len(head) < 2 or head[1] != 0x50:
        raise C3dError(f"{path}: not a C3D file (no 0x50 key in its header)")
    declared = header_frames(path)
    import ezc3d

    try:
        c3d = ezc3d.c3d(str(path))
    except Exception as e:  # ezc3d raises RuntimeError / IOError etc. from C++, text of its own
        raise C3dError(f"{path}: cannot read as C3D ({' '.join(str(e).split()) or type(e).__name__})") from None
    parameters = c3d["parameters"]
    labels_value = _parameter_value(parameters, "POINT", "LABELS")
    points = np.asarray(c3d["data"]["points"], dtype=float)  # (4, M, F)
    if points.ndim != 3 or points.shape[1] == 0:
        raise C3dError(f"{path}: no markers")
    if declared is not None and points.shape[2] < declared:
        raise C3dError(f"{path}: truncated C3D: {points.shape[2]} frames of data, its header declares {declared}")
    if points.shape[2] == 0:
        raise C3dError(f"{path}: no frames")
    n_markers = points.shape[1]
    labels = [str(s).strip() for s in (labels_value if labels_value is not None else ())]
    more = 2
    while len(labels) < n_markers and _parameter_value(parameters, "POINT", f"LABELS{more}") is not None:
        labels += [str(s).strip() for s in _parameter_value(parameters, "POINT", f"LABELS{more}")]
        more += 1
    labels = tuple(labels)
    if len(labels) < n_markers:
        raise C3dError(f"{path}: POINT:LABELS names {len(labels)} of the {n_markers} markers")
    labels = labels[:n_markers]
    rate_value = _parameter_value(parameters, "POINT", "RATE")
    rate = float(rate_value[0]) if rate_value is not None else float(c3d["header"]["points"]["frame_rate"])
    if not (math.isfinite(rate) and rate > 0):
        raise C3dError(f"{path}: point rate {rate:g} Hz: time must increase (a positive POINT:RATE)")
    units_value = _parameter_value(parameters, "POINT", "UNITS")
    if units_value is None:
        raise C3dError(f"{path}: no POINT:UNITS (expected mm, cm or m)")
    units = str(units_value[0]).strip().lower()
    if units not in UNITS_M:
        raise C3dError(f"{path}: POINT:UNITS {units!r} unknown (expected mm, cm or m)")
    xyz = np.moveaxis(points[:3], 0, -1).transpose(1, 0, 2).copy()  # (F, M, 3)
    residuals = np.asarray(c3d["data"]["meta_points"]["residuals"], dtype=float)
    invalid = ~np.all(np.isfinite(xyz), axis=2) | np.all(xyz == 0.0, axis=2)
    if residuals.shape == (1, n_markers, xyz.shape[0]):
        invalid |= residuals[0].T < 0
    xyz[invalid] = np.nan
    return C3dMarkers(labels=labels, points=xyz, rate_hz=rate, units=units, source=str(path))


def header_frames(path) -> Optional[int]:
    """The number of frames a C3D file's header declares (words 4-5, in the byte order of its
    processor type), None when the header cannot tell. ezc3d reads a truncated file without a
    word, rewriting its frame count to what it found, so the count is taken here. Files of more
    than 65535 frames overflow the header's words; the count is then too small, never too large."""
    with Path(path).open("rb") as handle:
        header = handle.read(_BLOCK)
        if len(header) < _BLOCK or header[0] < 2:
            return None
        handle.seek((header[0] - 1) * _BLOCK + 3)
        processor = handle.read(1)
    if not processor:
        return None
    words = np.frombuffer(header[:10], dtype=">u2" if processor[0] == 86 else "<u2")  # 86: MIPS
    first, last = int(words[3]), int(words[4])
    return last - first + 1 if last >= first else None


def find_marker(markers: C3dMarkers, name: str, subject: Optional[str] = None) -> Optional[int]:
    """Index of marker `name` (no case, `Subject:` prefix dropped), None if absent.

    Raises:
        C3dError: the name is there for several subjects and `subject` does not pick one.
    """
    hits = []
    for i, label in enumerate(markers.labels):
        prefix, _, bare = label.rpartition(":")
        if bare.strip().upper() != name.upper():
            continue
        if subject is not None and prefix.strip().upper() != subject.upper():
            continue
        hits.append((i, prefix))
    if len(hits) > 1:
        subjects = ", ".join(sorted({p or "(none)" for _, p in hits}))
        raise C3dError(f"{markers.source}: marker {name} of several subjects ({subjects}): give the subject")
    return hits[0][0] if hits else None


def fill_gaps(t: np.ndarray, xyz: np.ndarray, max_gap_s: float, name: str, source: str = "") -> np.ndarray:
    """One marker's trajectory with its short gaps filled.

    Args:
        t: (F,) frame times [s].
        xyz: (F, 3) positions, NaN where the marker was not seen (none at the ends).
        max_gap_s: the longest gap filled [s] (a gap of n missing frames lasts n frame periods).
        name: the marker, for the message.
        source: the file, for the message.

    Returns:
        (F, 3) positions, each gap filled by a cubic spline through the valid samples.

    Raises:
        C3dError: a gap longer than `max_gap_s`, naming the marker, its start time and length.
    """
    missing = ~np.all(np.isfinite(xyz), axis=1)
    if not missing.any():
        return xyz
    edges = np.diff(np.concatenate([[0], missing.astype(int), [0]]))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    period = float(np.median(np.diff(t)))
    lengths = (ends - starts) * period
    too_long = np.flatnonzero(lengths > max_gap_s + 1e-9)
    if too_long.size:
        k = too_long[0]
        raise C3dError(f"{source}: marker {name} missing for {lengths[k]:.3f} s from t = {t[starts[k]]:.3f} s "
                       f"(longer than the max gap {max_gap_s:g} s)")
    from scipy.interpolate import CubicSpline

    seen = ~missing
    spline = CubicSpline(t[seen], xyz[seen], axis=0)
    out = xyz.copy()
    out[missing] = spline(t[missing])
    return out


def dancer_points(markers: C3dMarkers, *, max_gap_s: float = 0.1, up: str = "auto",
                  subject: Optional[str] = None) -> Dict[str, np.ndarray]:
    """The trajectory CSV's points from a C3D file's markers.

    Args:
        markers: the file's markers.
        max_gap_s: the longest marker gap filled [s].
        up: "auto", or the file's up axis "x", "y" or "z".
        subject: the `Subject:` prefix of the markers to use, when several subjects share a file.

    Returns:
        "t" (F,) [s] from 0 at the first frame kept, "pelvis", "lfoot", "rfoot" (F, 3) [m],
        "pelvis_yaw" (F,) [rad], unwrapped; "ltoe", "rtoe", "lheel", "rheel" (F, 3) [m] where the
        file has them; "cut_start_s" and "cut_end_s" (0-d): the time cut at each end where a
        marker was not yet (no longer) seen; "up": the file's up axis ("x", "y" or "z").

    Raises:
        C3dError: missing pelvis or ankle markers, a long gap, no frame where all are seen,
            an up axis that cannot be told or is upside down.
    """
    source = markers.source
    pelvis_names = None
    for names in PELVIS_SETS:
        found = [find_marker(markers, n, subject) for n in names]
        if all(i is not None for i in found):
            pelvis_names = names
            break
        if found[0] is not None and found[1] is not None and find_marker(markers, SACRUM, subject) is not None:
            pelvis_names = names[:2] + (SACRUM,)
            break
    if pelvis_names is None:
        wanted = " or ".join("/".join(n) for n in PELVIS_SETS)
        raise C3dError(f"{source}: no pelvis markers ({wanted}; found {', '.join(markers.labels[:12]) or 'none'}"
                       f"{', ...' if len(markers.labels) > 12 else ''})")
    used: Dict[str, int] = {n: find_marker(markers, n, subject) for n in pelvis_names}
    for role, name in FEET.items():
        index = find_marker(markers, name, subject)
        if index is None:
            raise C3dError(f"{source}: no ankle marker {name} (the {role} of the trajectory CSV)")
        used[name] = index
    for name in FOOT_EXTRAS.values():
        index = find_marker(markers, name, subject)
        if index is not None and np.any(np.all(np.isfinite(markers.points[:, index]), axis=1)):
            used[name] = index
    scale = UNITS_M[markers.units]
    frames = markers.frames
    t_all = np.arange(frames) / markers.rate_hz
    seen = np.all(np.isfinite(markers.points[:, list(used.values())]), axis=2)  # (F, used)
    every = np.all(seen, axis=1)
    if not every.any():
        unseen = [n for n, col in zip(used, seen.T) if not col.any()]
        raise C3dError(f"{source}: no frame where all of {', '.join(unseen or used)} are seen")
    first, last = int(np.argmax(every)), int(frames - 1 - np.argmax(every[::-1]))
    if last - first < 1:
        raise C3dError(f"{source}: fewer than two frames where every marker is seen")
    t = t_all[first:last + 1] - t_all[first]
    points = {}
    for name, index in used.items():
        xyz = fill_gaps(t_all[first:last + 1], markers.points[first:last + 1, index], max_gap_s,
                        markers.labels[index], source)
        points[name] = xyz * scale
    ankles = (points["LANK"] + points["RANK"]) / 2.0
    centre = np.mean([points[n] for n in pelvis_names], axis=0)
    if up == "auto":
        lift = np.mean(centre - ankles, axis=0)
        axis = int(np.argmax(np.abs(lift)))
        if lift[axis] <= 0:
            raise C3dError(f"{source}: the pelvis is below the ankles along the {'xyz'[axis]} axis "
                           f"(upside down?); give the up axis")
        up = "xyz"[axis]
    if up not in UP_PERMUTATIONS:
        raise C3dError(f"{source}: up axis {up!r}: expected auto, x, y or z")
    order = list(UP_PERMUTATIONS[up])
    points = {name: xyz[:, order] for name, xyz in points.items()}
    anterior = (points[pelvis_names[0]] + points[pelvis_names[1]]) / 2.0
    posterior = np.mean([points[n] for n in pelvis_names[2:]], axis=0)
    forward = anterior - posterior
    out = {
        "t": t,
        "pelvis": (anterior + posterior) / 2.0,
        "pelvis_yaw": np.unwrap(np.arctan2(forward[:, 1], forward[:, 0])),
        "lfoot": points["LANK"],
        "rfoot": points["RANK"],
        "cut_start_s": np.asarray(t_all[first]),
        "cut_end_s": np.asarray(t_all[-1] - t_all[last]),
        "up": up,
    }
    for role, name in FOOT_EXTRAS.items():
        if name in points:
            out[role] = points[name]
    return out


# ---------------------------------------------------------------- a minimal writer

_BLOCK = 512
_INTEL = 84


def _record(name: str, group_id: int, payload: bytes) -> bytes:
    """A group (id < 0) or parameter (id > 0) record; `payload` follows the next-record offset."""
    raw = name.upper().encode("ascii")
    return struct.pack("<bb", len(raw), group_id) + raw + struct.pack("<h", len(payload) + 2) + payload


def _parameter(name: str, group_id: int, value) -> bytes:
    """A parameter record: str (char), a list of str (char, 2-D), int (int16) or float (float32)
    scalars and sequences."""
    if isinstance(value, str):
        kind, dims, data = -1, [len(value)], value.encode("ascii")
    elif isinstance(value, (list, tuple)) and value and all(isinstance(s, str) for s in value):
        width = max(1, max(len(s) for s in value))
        kind, dims = -1, [width, len(value)]
        data = b"".join(s.ljust(width).encode("ascii") for s in value)
    else:
        array = np.asarray(value)
        kind = 4 if np.issubdtype(array.dtype, np.floating) else 2
        dims = list(array.shape)
        data = array.astype("<f4" if kind == 4 else "<i2").tobytes()
    if any(d > 255 for d in dims):
        raise ValueError(f"parameter {name}: dimension above 255 (not written by this minimal writer)")
    return _record(name, group_id, struct.pack("<bB", kind, len(dims)) + bytes(dims) + data + b"\x00")


def write_c3d(path, labels: Sequence[str], points: np.ndarray, rate_hz: float, *, units: str = "mm",
              residuals: Optional[np.ndarray] = None, integer: bool = False, omit: Sequence[str] = (),
              analog_rate_hz: float = 0.0) -> None:
    """Writes a minimal C3D file: markers only, Intel byte order, no analog data.

    Args:
        path: destination.
        labels: (M,) marker names (at most 255).
        points: (F, M, 3) positions in `units`; NaN marks a point not seen (written invalid:
            coordinates 0, residual word -1).
        rate_hz: the frame rate [Hz] (header and POINT:RATE).
        units: POINT:UNITS as written.
        residuals: (F, M) residuals in `units` (default 1 unit), < 0 marks invalid.
        integer: int16 data (POINT:SCALE chosen to fit) instead of float.
        omit: POINT parameters not written ("UNITS", "LABELS", "RATE", ...), to make bad files.
        analog_rate_hz: ANALOG:RATE as written (there are no analog channels: 0, or e.g. the
            point rate as some writers put).
    """
    points = np.asarray(points, dtype=float)
    frames, n = points.shape[:2]
    if residuals is None:
        residuals = np.ones((frames, n))
    invalid = ~np.all(np.isfinite(points), axis=2) | (np.asarray(residuals) < 0)
    finite = points[~invalid]
    if integer:
        scale = max(float(np.max(np.abs(finite))) / 32000.0, 1e-6) if finite.size else 1.0
    else:
        scale = -0.01
    step = abs(scale)
    residual_word = np.clip(np.round(np.asarray(residuals) / step), 0, 255)
    residual_word = np.where(invalid, -1, residual_word + 256 * 0x01)  # one camera bit
    # POINT parameters, in the order most writers use
    point_params = [("USED", np.int16(n)), ("SCALE", np.float32(scale)), ("RATE", np.float32(rate_hz)),
                    ("DATA_START", np.int16(0)), ("FRAMES", np.int16(frames)),
                    ("LABELS", list(labels)), ("DESCRIPTIONS", [""] * n), ("UNITS", units)]
    point_params = [(k, v) for k, v in point_params if k not in omit and not (isinstance(v, list) and not v)]

    def parameter_section(data_start: int) -> bytes:
        records = [_record("POINT", -1, b"\x00"), _record("ANALOG", -2, b"\x00")]
        for key, value in point_params:
            records.append(_parameter(key, 1, np.int16(data_start) if key == "DATA_START" else value))
        records += [_parameter("USED", 2, np.int16(0)), _parameter("RATE", 2, np.float32(analog_rate_hz))]
        body = b"".join(records[:-1])
        last = records[-1]
        name_len = last[0]
        last = last[:2 + name_len] + struct.pack("<h", 0) + last[4 + name_len:]  # offset 0: the end
        body += last
        blocks = -(-(4 + len(body)) // _BLOCK)
        return (struct.pack("<BBBB", 1, 0x50, blocks, _INTEL) + body).ljust(blocks * _BLOCK, b"\x00")

    params = parameter_section(0)
    data_start = 2 + len(params) // _BLOCK
    params = parameter_section(data_start)
    header = np.zeros(256, dtype="<i2")
    header.view("u1")[:2] = (2, 0x50)
    header[1], header[2], header[3], header[4], header[5] = n, 0, 1, frames, 10
    header[6:8] = np.frombuffer(np.float32(scale).tobytes(), dtype="<i2")
    header[8], header[9] = data_start, 0
    header[10:12] = np.frombuffer(np.float32(rate_hz).tobytes(), dtype="<i2")
    coords = np.where(invalid[..., None], 0.0, points)
    if integer:
        block = np.concatenate([np.round(coords / scale), residual_word[..., None]], axis=2).astype("<i2")
    else:
        block = np.concatenate([coords, residual_word[..., None]], axis=2).astype("<f4")
    data = block.tobytes()
    data = data.ljust(-(-len(data) // _BLOCK) * _BLOCK, b"\x00")
    Path(path).write_bytes(header.tobytes() + params + data)
