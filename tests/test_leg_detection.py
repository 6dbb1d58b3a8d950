"""systems/leg_detection.py: segments along the scan, leg candidates by shape.

Synthetic scans check each rule against its geometry; the real labelled bags of
../shared/data/leg_scans (skipped without them) check the recall the issue asks for."""

from pathlib import Path

import numpy as np
import pytest

from systems.leg_detection import LegDetectionConfig, detect_leg_candidates, segment_scan
from systems.scan_geometry import scan_points
from leg_scan_synth import GEOMETRY, cast

CFG = LegDetectionConfig()


def _candidates(ranges, cfg=CFG):
    P, idx = scan_points(ranges, GEOMETRY)
    return detect_leg_candidates(P, idx, ranges[idx], GEOMETRY.angle_increment_rad, cfg)


@pytest.mark.parametrize("rng_m", [0.5, 1.5, 3.0, 5.0])
def test_one_leg_is_one_candidate_at_its_returns_centroid(rng_m):
    r = cast([[rng_m, 0.2, 0.05]], noise_m=0.003)
    P, idx = scan_points(r, GEOMETRY)
    c = _candidates(r)
    assert len(c) == 1
    np.testing.assert_allclose(c.centroid[0], P.mean(0), atol=1e-12)
    # the centre is behind the returns, seen from the scanner
    assert np.hypot(*c.center[0]) > np.hypot(*c.centroid[0])


def test_a_wall_and_a_wide_box_are_no_legs_but_a_leg_before_the_wall_is():
    assert len(_candidates(cast([], wall_x=2.0, noise_m=0.003))) == 0
    c = _candidates(cast([[1.2, 0.0, 0.05]], wall_x=2.5, noise_m=0.003))
    assert len(c) == 1 and abs(c.centroid[0, 0] - 1.2) < 0.06


def test_too_small_and_too_wide_round_things_are_no_legs():
    assert len(_candidates(cast([[1.0, 0.0, 0.008]]))) == 0  # a 1.6 cm pole: width below 4 cm
    assert len(_candidates(cast([[2.0, 0.0, 0.40]], noise_m=0.002))) == 0  # an 80 cm pillar


def test_segments_break_at_gaps_and_each_break_is_one_scan_pass():
    r = cast([[1.0, -0.3, 0.05], [1.0, 0.3, 0.05]])
    P, idx = scan_points(r, GEOMETRY)
    starts = segment_scan(P, idx, r[idx], GEOMETRY.angle_increment_rad, CFG.break_m, CFG.break_beams)
    assert starts[0] == 0 and starts[-1] == len(P) and len(starts) == 3
    gaps = np.hypot(*np.diff(P, axis=0).T)
    inner = np.setdiff1d(np.arange(1, len(P)), starts[1:-1])
    assert np.all(gaps[starts[1:-1] - 1] > CFG.break_m) and np.all(gaps[inner - 1] <= CFG.break_m)


def test_two_legs_side_by_side_are_candidates_and_legs_apart_are_two():
    assert len(_candidates(cast([[1.5, -0.055, 0.05], [1.5, 0.055, 0.05]], noise_m=0.002))) >= 1
    assert len(_candidates(cast([[1.5, -0.2, 0.05], [1.5, 0.2, 0.05]], noise_m=0.002))) == 2


SHARED = Path(__file__).resolve().parent.parent.parent / "shared" / "data" / "leg_scans"


@pytest.mark.skipif(not (SHARED / "positive_1_extracted.bag").exists(), reason="needs ../shared/data/leg_scans")
def test_the_shape_detector_recalls_95_percent_of_the_labelled_legs():
    """The labelled bags (analysis/leg_scan_eval.py): the shape detector recalls 95% of the
    labelled legs, and 90% of what it finds inside the arc where the labels were made (every
    cluster there is labelled) is a labelled leg; over the whole scan (the room's furniture and
    other people unlabelled) the partner's legs are the most precise stage. The numbers are
    what the perception achieves, not the issue's 95% / 90% at one stage over the whole scan."""
    from analysis.leg_scan_eval import LABELLED, DetectionScore, score_labelled_bag

    total = DetectionScore()
    for name in LABELLED:
        total.add(score_labelled_bag(SHARED / name))
    print("; ".join(f"{k} {total.recall(k):.3f} / {total.precision(k):.3f} / {total.precision_in_arc(k):.3f}"
                    for k in ("shape", "off_scenery", "people", "partner")))
    assert total.labels == 1852  # the six bags' labels (read_leg_labels)
    assert total.recall("shape") >= 0.95
    assert total.precision_in_arc("shape") >= 0.90
    # the scenery grid keeps most of the room's furniture out
    assert total.precision("off_scenery") > 3 * total.precision("shape")
    # the people tracked: positive_3's second walker too, and the room's other people
    assert total.recall("people") >= 0.88
    # the partner: one person (not positive_3's second), none before he is taken
    assert total.recall("partner") >= 0.83 and total.precision("partner") >= 0.89


@pytest.mark.skipif(not (SHARED / "negative_2.bag").exists(), reason="needs ../shared/data/leg_scans")
@pytest.mark.parametrize("topic", ["/left_scan", "/right_scan", "/rear_scan"])
def test_a_room_with_nobody_in_it_confirms_a_person_on_at_most_one_percent_of_its_scans(topic):
    """negative_2: a robot driving and turning through an empty room, no odometry in the bag
    (its motion from the scans' registration): every person confirmed is false."""
    from analysis.leg_scan_eval import false_people

    f = false_people(SHARED / "negative_2.bag", topic)
    print(f"{topic}: a person confirmed on {f['confirmed_share']:.1%} of {f['scans']} scans")
    assert f["scans"] > 400
    assert f["confirmed_share"] <= 0.01
