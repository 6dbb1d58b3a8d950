"""How well the perception finds legs and people in real laser scans: detection against labels, false people.

Reads the real labelled bags of `../shared/data/leg_scans/` (A. Leigh et al., ICRA 2015; see
its SOURCES.md) through `analysis.scan_bags` and runs the leg-only perception
(`systems.perception.LrfPerception` with one leg scanner at the identity) on them:

- **detection** (`positive_*_extracted`): a label (the centroid of one leg's returns, 1.4 a
  scan) is recalled when a leg candidate's centroid lies within `match_m` (0.1 m); a candidate
  within `match_m` of no label is false. Four stages are scored: the shape detector alone
  (every leg candidate of the scan), the candidates off the scenery, the legs of the people
  tracked (every person, confirmed or not, seen on the scan), and the partner's legs (the
  person the perception keeps). Where the labels come from: the repository's
  `src/extract_positive_training_clusters.cpp` with
  `launch/training/extract_positive_training_clusters_res=0.33.launch` marks every cluster
  (returns split at 0.13 m, at least 3) whose centroid lies in a fixed arc of the scanner's
  frame, `LABEL_ARCS` (+-15 deg, +10 for positive_4, within 5 m), and keeps only the scans
  with one: outside the arc nothing is labelled, so a leg found there (the room's other people,
  a walker who left the arc, furniture) counts as false. Precision is therefore given twice:
  over the whole scan (the issue's measure), and over what was found inside the arc, where
  every cluster is labelled;
- **false people** (`negative_2`, a robot moving through a room with nobody in it, no
  odometry): the share of scans on which a person is confirmed, and on which a partner is held.

`python -m analysis.leg_scan_eval` prints both tables.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path
from typing import Dict, Optional, Sequence

import numpy as np

from analysis.scan_bags import read_leg_labels, read_scans
from systems.lrf_scan import LrfMountConfig
from systems.perception import LrfPerception, PerceptionConfig

SHARED_SCANS = Path(__file__).resolve().parent.parent.parent / "shared" / "data" / "leg_scans"
LABELLED = tuple(f"positive_{k}_extracted.bag" for k in (1, 2, 3, 4, 6, 7))
MATCH_M = 0.1


def leg_only_perception(n_scanners: int = 1, config: Optional[PerceptionConfig] = None) -> LrfPerception:
    """The leg-only perception with `n_scanners` leg scanners at the identity."""
    mounts = LrfMountConfig(waist_mounts=(), leg_mounts=((0.0, 0.0, 0.0),) * n_scanners)
    base = config or PerceptionConfig()
    return LrfPerception(dataclasses.replace(base, mounts=mounts))


def _matches(labels: np.ndarray, found: np.ndarray, match_m: float):
    """(labels recalled, found that match a label)."""
    if len(labels) == 0 or len(found) == 0:
        return 0, 0
    d = np.hypot(*(labels[:, None, :] - found[None, :, :]).transpose(2, 0, 1))
    return int((d.min(1) < match_m).sum()), int((d.min(0) < match_m).sum())


def _zeros() -> Dict[str, int]:
    return {k: 0 for k in STAGES}


@dataclasses.dataclass
class DetectionScore:
    labels: int = 0
    found: Dict[str, int] = dataclasses.field(default_factory=_zeros)
    recalled: Dict[str, int] = dataclasses.field(default_factory=_zeros)
    true: Dict[str, int] = dataclasses.field(default_factory=_zeros)
    # the same, of what was found inside the labelled arc
    found_in_arc: Dict[str, int] = dataclasses.field(default_factory=_zeros)
    true_in_arc: Dict[str, int] = dataclasses.field(default_factory=_zeros)

    def add(self, other: "DetectionScore") -> None:
        self.labels += other.labels
        for k in STAGES:
            for name in ("found", "recalled", "true", "found_in_arc", "true_in_arc"):
                getattr(self, name)[k] += getattr(other, name)[k]

    def recall(self, stage: str) -> float:
        return self.recalled[stage] / max(self.labels, 1)

    def precision(self, stage: str) -> float:
        return self.true[stage] / max(self.found[stage], 1)

    def precision_in_arc(self, stage: str) -> float:
        """Precision of what was found inside the labelled arc (where every cluster is labelled)."""
        return self.true_in_arc[stage] / max(self.found_in_arc[stage], 1)


STAGES = ("shape", "off_scenery", "people", "partner")

# The arc in which the labels were made (see the module docstring): (min, max) bearing [deg] in
# the scanner's frame and the range bound [m] of launch/training/
# extract_positive_training_clusters_res=0.33.launch (github:angusleigh/leg_tracker, the
# repository of ../shared/data/leg_scans/SOURCES.md); every label of the six bags lies inside
# its bag's arc (bearings -14.9..15.0 deg, +9.8 at most on positive_4; ranges up to 5.00 m).
LABEL_ARCS = {name: ((-15.0, 10.0) if name.startswith("positive_4") else (-15.0, 15.0), 5.0) for name in LABELLED}


def in_label_arc(points: np.ndarray, arc) -> np.ndarray:
    """(K,) bool: points (K, 2) in the scanner frame inside the labelled arc ((min, max) deg, m)."""
    (lo_deg, hi_deg), max_m = arc
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    bearing = np.degrees(np.arctan2(p[:, 1], p[:, 0]))
    return (bearing > lo_deg) & (bearing < hi_deg) & (np.hypot(p[:, 0], p[:, 1]) < max_m)


def score_labelled_bag(path, match_m: float = MATCH_M) -> DetectionScore:
    """Detection scores of the stages on one labelled bag (the scanner at the identity: W is
    the scanner's frame, where the labelled arc is)."""
    scans = read_scans(path, ["/training_scan"])["/training_scan"]
    labels = read_leg_labels(path)
    arc = LABEL_ARCS.get(Path(path).name, ((-15.0, 15.0), 5.0))
    perception = leg_only_perception()
    score = DetectionScore()
    for k, (t, ranges) in enumerate(zip(scans.stamps_s, scans.ranges)):
        out = perception.update({"legs_0": ranges}, np.zeros(3), float(t), geometry={"legs_0": scans.geometry})
        lab = labels[k]
        score.labels += len(lab)
        stages = {"shape": out.candidates, "off_scenery": out.candidates[~out.candidates_scenery],
                  "people": out.people_leg_centroids, "partner": out.leg_centroids}
        for name, found in stages.items():
            r, tp = _matches(lab, found, match_m)
            score.recalled[name] += r
            score.true[name] += tp
            score.found[name] += len(found)
            inside = found[in_label_arc(found, arc)]
            score.true_in_arc[name] += _matches(lab, inside, match_m)[1]
            score.found_in_arc[name] += len(inside)
    return score


def false_people(path, topic: str, scan_odometry: bool = True) -> Dict[str, float]:
    """On a scene with nobody in it (a robot moving without odometry: the scans' own
    registration gives its motion): the share of scans with a confirmed person, and with a
    partner held."""
    scans = read_scans(path, [topic])[topic]
    perception = leg_only_perception(config=PerceptionConfig(scan_odometry=scan_odometry))
    confirmed = partner = 0
    for t, ranges in zip(scans.stamps_s, scans.ranges):
        out = perception.update({"legs_0": ranges}, np.zeros(3), float(t), geometry={"legs_0": scans.geometry})
        confirmed += len(out.people) > 0
        partner += out.mode != "none"
    n = len(scans.stamps_s)
    return {"scans": n, "confirmed_share": confirmed / n, "partner_share": partner / n}


def main(argv: Optional[Sequence[str]] = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m analysis.leg_scan_eval", description=__doc__.split("\n")[0])
    parser.add_argument("--data", type=Path, default=SHARED_SCANS, help="folder of the leg_scans bags")
    args = parser.parse_args(argv)
    if not (args.data / LABELLED[0]).exists():
        sys.stderr.write(f"python -m analysis.leg_scan_eval: no labelled bags in {args.data}\n")
        return 2
    total = DetectionScore()
    print("Recall / precision over the whole scan / precision inside the labelled arc:")
    print()
    print("| bag | labels | " + " | ".join(f"{s}" for s in STAGES) + " |")
    print("| --- | ---: | " + " | ".join("---:" for _ in STAGES) + " |")

    def row(name, s):
        return (f"| {name} | {s.labels} | "
                + " | ".join(f"{s.recall(k):.1%} / {s.precision(k):.1%} / {s.precision_in_arc(k):.1%}" for k in STAGES)
                + " |")

    for name in LABELLED:
        s = score_labelled_bag(args.data / name)
        total.add(s)
        print(row(name, s))
    print(row("all", total))
    print()
    # (per-scan time: benchmarks/bench_real_scans.py, not this table)
    print("| negative_2 topic | scans | scans with a confirmed person | with a partner |")
    print("| --- | ---: | ---: | ---: |")
    for topic in ("/left_scan", "/right_scan", "/rear_scan"):
        f = false_people(args.data / "negative_2.bag", topic)
        print(f"| {topic} | {f['scans']} | {f['confirmed_share']:.1%} | {f['partner_share']:.1%} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
