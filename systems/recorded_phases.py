"""Support phases of a recorded motion from its feet: the truth labelling of recordings.

A recording holds the pelvis and the feet, never the phase: the phase comes from the feet,
by the contact rule of `../shared/data/cmu_salsa/SOURCES.md`. A foot is in contact when
its ankle is within `contact_height_m` of its low height (5th percentile) and its
horizontal speed (smoothed over `smoothing_s`) is below `contact_speed_mps`. One foot in
contact: single support on it; both: double support, the support being the foot that
landed last; none (a hop, or a pivot the retargeting blurred): double support. Phases
shorter than `min_phase_s` are merged into their neighbours. Non-causal (centred
smoothing): the truth of a recorded world and of its analysis, never the estimator's.
"""

import numpy as np

CONTACT_HEIGHT_M = 0.03  # above the foot's 5th-percentile height
CONTACT_SPEED_MPS = 0.35  # horizontal speed below which a low foot is planted
SMOOTHING_S = 0.05  # centred moving average of the foot speed
MIN_PHASE_S = 0.03  # shorter phases are merged into their neighbours


def median3(x) -> np.ndarray:
    """Median of three neighbours along axis 0 (removes single-frame glitches)."""
    x = np.asarray(x, dtype=float)
    out = x.copy()
    if len(x) > 2:
        out[1:-1] = np.median(np.stack([x[:-2], x[1:-1], x[2:]]), axis=0)
    return out


def ankle_contact(t, foot, contact_height_m: float = CONTACT_HEIGHT_M,
                  contact_speed_mps: float = CONTACT_SPEED_MPS, smoothing_s: float = SMOOTHING_S) -> np.ndarray:
    """(K,) bool: the foot (K, 3) is planted, by the ankle rule above."""
    t = np.asarray(t, dtype=float)
    foot = np.asarray(foot, dtype=float)
    dt = float(np.median(np.diff(t)))
    win = max(1, int(round(smoothing_s / dt)))
    kernel = np.ones(win) / win
    xy = median3(foot[:, :2])
    v = np.gradient(xy, t, axis=0)
    v = np.column_stack([np.convolve(v[:, j], kernel, mode="same") for j in range(2)])
    speed = np.hypot(v[:, 0], v[:, 1])
    low = np.percentile(foot[:, 2], 5)
    return (foot[:, 2] < low + contact_height_m) & (speed < contact_speed_mps)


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


def recorded_phases(t, left_foot, right_foot, **contact_options):
    """(support, double_support) of a recording by the ankle rule (`ankle_contact` options)."""
    min_phase_s = contact_options.pop("min_phase_s", MIN_PHASE_S)
    return phases_from_contacts(t, ankle_contact(t, left_foot, **contact_options),
                                ankle_contact(t, right_foot, **contact_options), min_phase_s)
