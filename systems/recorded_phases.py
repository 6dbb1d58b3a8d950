"""Support phases of a recorded motion from its feet: the truth labelling of recordings.

A recording holds the pelvis and the feet, never the phase: the phase comes from the feet.
A point of a foot (the ankle; the toe and the heel where the recording has them) touches the
floor when it is within `contact_height_m` of its own low height (its `LOW_PERCENTILE`th
percentile over the recording) and its horizontal speed (single-frame glitches removed,
smoothed over `smoothing_s`) is below `contact_speed_mps`. A foot is planted when any of its
points touches: its ankle, or its toe (a waltz rise, a salsa pivot on the ball of the foot:
heel and ankle up, weight on the toes), or its heel. Without toes and heels this is the
ankle rule of `../shared/data/cmu_salsa/SOURCES.md`, unchanged.

One foot planted: single support on it; both: double support, the support being the foot
that landed last; none (a hop, or a pivot a recording without toes blurs): double support.
Phases shorter than `min_phase_s` are merged into their neighbours. Non-causal (centred
smoothing, whole-recording percentiles): the truth of a recorded world and of its analysis,
never the estimator's.
"""

import numpy as np

CONTACT_HEIGHT_M = 0.03  # above the point's low height
CONTACT_SPEED_MPS = 0.35  # horizontal speed below which a low point is on the floor
SMOOTHING_S = 0.05  # centred moving average of the point's speed
MIN_PHASE_S = 0.03  # shorter phases are merged into their neighbours
LOW_PERCENTILE = 5.0  # a point's low height: this percentile of its height over the recording


def median3(x) -> np.ndarray:
    """Median of three neighbours along axis 0 (removes single-frame glitches)."""
    x = np.asarray(x, dtype=float)
    out = x.copy()
    if len(x) > 2:
        out[1:-1] = np.median(np.stack([x[:-2], x[1:-1], x[2:]]), axis=0)
    return out


def horizontal_speed(t, point, smoothing_s: float = SMOOTHING_S) -> np.ndarray:
    """(K,) horizontal speed [m/s] of a point (K, 3): median of three on x, y, central
    differences, centred moving average over smoothing_s."""
    t = np.asarray(t, dtype=float)
    dt = float(np.median(np.diff(t)))
    win = max(1, int(round(smoothing_s / dt)))
    kernel = np.ones(win) / win
    v = np.gradient(median3(np.asarray(point, dtype=float)[:, :2]), t, axis=0)
    v = np.column_stack([np.convolve(v[:, j], kernel, mode="same") for j in range(2)])
    return np.hypot(v[:, 0], v[:, 1])


def point_contact(t, point, contact_height_m: float = CONTACT_HEIGHT_M,
                  contact_speed_mps: float = CONTACT_SPEED_MPS, smoothing_s: float = SMOOTHING_S) -> np.ndarray:
    """(K,) bool: the point (K, 3) is on the floor: low relative to its own low height, and slow."""
    point = np.asarray(point, dtype=float)
    low = np.percentile(point[:, 2], LOW_PERCENTILE)
    return (point[:, 2] < low + contact_height_m) & (horizontal_speed(t, point, smoothing_s) < contact_speed_mps)


def foot_contact(t, ankle, toe=None, heel=None, contact_height_m: float = CONTACT_HEIGHT_M,
                 contact_speed_mps: float = CONTACT_SPEED_MPS, smoothing_s: float = SMOOTHING_S) -> np.ndarray:
    """(K,) bool: the foot is planted: its ankle, or its toe or heel where given ((K, 3) or
    None), is on the floor (`point_contact`). Ankle alone: the ankle rule."""
    out = np.zeros(len(np.asarray(t)), dtype=bool)
    for point in (ankle, toe, heel):
        if point is not None:
            out |= point_contact(t, point, contact_height_m, contact_speed_mps, smoothing_s)
    return out


def phases_from_contacts(t, contact_left, contact_right, min_phase_s: float = MIN_PHASE_S):
    """(support (K,) int, double_support (K,) bool) from the two feet's contact masks."""
    t = np.asarray(t, dtype=float)
    cl = np.asarray(contact_left, dtype=bool)
    cr = np.asarray(contact_right, dtype=bool)
    K = len(t)
    ds = np.ones(K, dtype=bool)
    support = np.zeros(K, dtype=int)
    last = 0
    for k in range(K):
        if cl[k] and not cr[k]:
            ds[k], last = False, 0
        elif cr[k] and not cl[k]:
            ds[k], last = False, 1
        elif k > 0 and cl[k] and cr[k]:
            # the foot that was in the air before is the one receiving the weight
            if not cl[k - 1]:
                last = 0
            elif not cr[k - 1]:
                last = 1
        support[k] = last
    dt = float(np.median(np.diff(t))) if K > 1 else 1.0
    nmin = max(1, int(round(min_phase_s / dt)))
    label = np.where(ds, 2, support)
    start = 0
    for k in range(1, K + 1):
        if k == K or label[k] != label[start]:
            if k - start < nmin and start > 0:
                label[start:k] = label[start - 1]
            start = k
    ds = label == 2
    return np.where(ds, support, label), ds


def recorded_phases(t, left, right, *, ltoe=None, rtoe=None, lheel=None, rheel=None,
                    contact_height_m: float = CONTACT_HEIGHT_M, contact_speed_mps: float = CONTACT_SPEED_MPS,
                    smoothing_s: float = SMOOTHING_S, min_phase_s: float = MIN_PHASE_S):
    """(support (K,) int, double_support (K,) bool) of a recording from its feet.

    Args:
        t: (K,) times [s].
        left, right: (K, 3) the ankles in W [m].
        ltoe, rtoe, lheel, rheel: (K, 3) the toes and heels in W [m], each or None (a foot
            without them: the ankle rule).
        contact_height_m, contact_speed_mps, smoothing_s: `point_contact`'s thresholds.
        min_phase_s: shorter phases merged into their neighbours.
    """
    options = dict(contact_height_m=contact_height_m, contact_speed_mps=contact_speed_mps, smoothing_s=smoothing_s)
    return phases_from_contacts(t, foot_contact(t, left, ltoe, lheel, **options),
                                foot_contact(t, right, rtoe, rheel, **options), min_phase_s)


def no_foot_planted_share(t, left, right, *, ltoe=None, rtoe=None, lheel=None, rheel=None, **contact_options) -> float:
    """Share of the samples in which neither foot is planted (`foot_contact`, before the
    phases' merging): what the rule labels double support for want of a foot."""
    cl = foot_contact(t, left, ltoe, lheel, **contact_options)
    cr = foot_contact(t, right, rtoe, rheel, **contact_options)
    return float(np.mean(~cl & ~cr))
