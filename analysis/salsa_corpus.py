"""The corpus of real takes: the nine CMU salsa takes of one couple, imported from their BVH.

`../shared/data/cmu_salsa/raw/beemsoft_cmu_salsa/` (beside the project; SOURCES.md there) holds
takes 01, 02, 03, 04, 05, 12, 13, 14 and 15 of CMU subjects 60 (the leader, `60_KK_scaled.bvh`)
and 61 (the follower, `61_KK_scaled.bvh`). `take_csv(take, role, rate)` imports one with
`analysis.mocap_import` and the subject's conversion of SOURCES.md, and returns the trajectory
CSV, cached under `logs/corpus/`:

- leader (subject 60): scale s = 1.27211 and pelvis offset c = (-0.00318, -0.09006, 0.03091)
  (SOURCES.md "Conversion", steps 3-4); floor and origin of steps 7-8 (z = 0 at the 1st
  percentile of the lower toe end site, the pelvis starting at (0, 0));
- follower (subject 61): her own s and c, fitted the same way (`raw/calibration_take10/
  scale_fit.json`, entry `61_10`: s61 = 1.19185, c61 = (0.00064, -0.09509, 0.04444)); her own
  floor, and x, y shifted by the **leader's** start pelvis, so that row i of both CSVs is the
  couple at one instant in one frame (SOURCES.md "The follower");
- rate "native" keeps the BVH's frames (120 Hz, `Frame Time` 0.008333 s), "100hz" interpolates
  them linearly at 10 ms (as the shipped `_100hz` files); the toe end sites go into the
  `ltoe`/`rtoe` columns.

Takes 04, 14 and 15 so imported equal the shipped `salsa_*_cmu6?_KK*.csv` to 1 mm
(tests/test_mocap_import.py). The cache file's name carries a key of the BVH files' content
(the leader's too, for a follower), the subject's settings and `IMPORTER_VERSION`: a take is
imported again when one of them changes (older files of that take are removed), written
atomically. The split: tune on `TRAIN_TAKES`, report `HELD_OUT_TAKES` apart; nothing is tuned
on the held-out takes.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path
from typing import Optional, Tuple

from analysis.mocap_import import IMPORTER_VERSION, import_motion, write_csv

ROOT = Path(__file__).resolve().parent.parent
SHARED_SALSA = ROOT.parent / "shared" / "data" / "cmu_salsa"
RAW_TAKES = SHARED_SALSA / "raw" / "beemsoft_cmu_salsa"
CALIBRATION = SHARED_SALSA / "raw" / "calibration_take10" / "scale_fit.json"
CACHE_DIR = ROOT / "logs" / "corpus"
TAKES = ("01", "02", "03", "04", "05", "12", "13", "14", "15")
TRAIN_TAKES = ("01", "02", "03", "04", "05")
HELD_OUT_TAKES = ("12", "13", "14", "15")
ROLES = ("leader", "follower")
RATES = {"100hz": 100.0, "native": None}


@dataclasses.dataclass(frozen=True)
class SubjectConversion:
    """How one subject's BVH becomes a trajectory: CMU subject number, scale s (BVH units to
    metres) and pelvis offset c (where the root joint sits from the pelvis, root frame, BVH units)."""

    subject: int
    scale: float
    pelvis_offset: Tuple[float, float, float]


LEADER = SubjectConversion(60, 1.27211, (-0.00318, -0.09006, 0.03091))


def follower_conversion(calibration: Path = CALIBRATION) -> SubjectConversion:
    """Subject 61's s and c from the calibration file (`61_10`)."""
    fit = json.loads(Path(calibration).read_text())["61_10"]
    return SubjectConversion(61, float(fit["s"]), tuple(float(v) for v in fit["c"]))


def bvh_path(take: str, role: str = "leader") -> Path:
    """The raw BVH of a take and role."""
    _check(take, role)
    return RAW_TAKES / f"{60 if role == 'leader' else 61}_{take}_scaled.bvh"


def corpus_missing(takes=TAKES) -> Optional[Path]:
    """The first raw BVH (either role) of these takes that is not there, or None."""
    for take in takes:
        for role in ROLES:
            if not bvh_path(take, role).is_file():
                return bvh_path(take, role)
    return None


def takes_problem(takes) -> Optional[str]:
    """Why these takes cannot be run (an unknown take, a raw file missing), or None."""
    unknown = [t for t in takes if t not in TAKES]
    if unknown:
        return f"unknown take {unknown[0]!r}; the corpus has {' '.join(TAKES)}"
    missing = corpus_missing(takes)
    return f"missing {missing} (the shared CMU data)" if missing else None


def _check(take: str, role: str, rate: str = "100hz") -> None:
    if take not in TAKES:
        raise ValueError(f"take {take!r}: expected one of {', '.join(TAKES)}")
    if role not in ROLES:
        raise ValueError(f"role {role!r}: expected leader or follower")
    if rate not in RATES:
        raise ValueError(f"rate {rate!r}: expected 100hz or native")


def _digest(path: Path) -> str:
    try:
        return hashlib.sha1(path.read_bytes()).hexdigest()
    except FileNotFoundError:
        raise FileNotFoundError(f"{path}: no such take (the corpus needs ../shared/data/cmu_salsa/)") from None


def take_csv(take: str, role: str = "leader", rate: str = "100hz", cache_dir: Optional[Path] = None) -> Path:
    """The trajectory CSV of a take, imported from its BVH on first use and cached.

    Args:
        take: one of TAKES ("01" ... "15").
        role: "leader" (subject 60) or "follower" (subject 61, in the leader's frame).
        rate: "100hz" (10 ms, linear interpolation) or "native" (the BVH's 120 Hz frames).
        cache_dir: where the CSVs are kept (default logs/corpus/ of the project).

    Returns:
        The CSV's path (`salsa_{role}_cmu{60|61}_{take}_{rate}_{key}.csv`).

    Raises:
        ValueError: an unknown take, role or rate.
        FileNotFoundError: the raw takes are not there.
    """
    _check(take, role, rate)
    cache = Path(cache_dir) if cache_dir is not None else CACHE_DIR
    leader_bvh = bvh_path(take, "leader")
    conversion = LEADER if role == "leader" else follower_conversion()
    bvh = bvh_path(take, role)
    settings = {"importer": IMPORTER_VERSION, "bvh": _digest(bvh), "scale": conversion.scale,
                "pelvis_offset": conversion.pelvis_offset, "rate": rate, "floor": "lowest"}
    if role == "follower":
        settings["leader"] = {"bvh": _digest(leader_bvh), "scale": LEADER.scale,
                              "pelvis_offset": LEADER.pelvis_offset}
    key = hashlib.sha1(json.dumps(settings, sort_keys=True).encode()).hexdigest()[:12]
    stem = f"salsa_{role}_cmu{conversion.subject}_{take}_{rate}"
    path = cache / f"{stem}_{key}.csv"
    if path.is_file():
        return path
    if role == "leader":
        origin = "pelvis"
    else:  # the leader's start pelvis, before any shift
        start = import_motion(leader_bvh, rate_hz=None, scale=LEADER.scale, pelvis_offset=LEADER.pelvis_offset,
                              floor="none", origin="none")
        origin = (float(start.pelvis[0, 0]), float(start.pelvis[0, 1]))
    trajectory = import_motion(bvh, rate_hz=RATES[rate], scale=conversion.scale,
                               pelvis_offset=conversion.pelvis_offset, floor="lowest", origin=origin)
    cache.mkdir(parents=True, exist_ok=True)
    write_csv(trajectory, path)
    for old in cache.glob(f"{stem}_*.csv"):
        if old != path:
            old.unlink(missing_ok=True)
    return path
