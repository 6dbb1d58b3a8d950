"""Sensor faults: what the sensors inject when the scenario asks for it. Pure numpy; no Drake.

Faults are scenario settings, `sensor.faults` (a list of `FaultConfig`: kind, start_s,
duration_s, size, leg), each active over [start_s, start_s + duration_s). Both sensor modes
apply them with the functions here:

- `DelayLine` + `delayed_truth`: kind "delay", the sensor measures the truth of `size`
  seconds ago (stamped with the current sample time: the sensor does not know it is late).
  The line records the truth at every sample, fault or not, and interpolates linearly.
- `occluded_feet`: kind "occlusion", lrf_scan: the leg's circle leaves the ray casting (it
  is moved out of range); mocap: the foot's marker is held at its last measured value.
- `corrupt_scans`: kind "spurious" (lrf_scan only): a share `size` of every scanner's beams
  is replaced by uniform random ranges in [DMIN, DMAX] (quantised as real ranges).
- `apply_measurement_faults`: kinds "dropout" (valid = 0), "heading_flip" (heading + size
  deg, 180 by default), "outlier" (waist x + size m), "garbage" (NaN with valid = 1).

The estimator's defence against them is `systems.gating.InnovationGate`.
"""


import dataclasses
import math
from typing import Iterable, List, Optional

import numpy as np

from systems.sampling import interp_columns

# The kinds that `apply_measurement_faults` applies to a measurement (the lrf_scan mode's
# perception applies them; its scanner applies the scan-level "delay", "occlusion", "spurious").
MEASUREMENT_FAULTS = ("dropout", "heading_flip", "outlier", "garbage")

_FAR = 1.0e3  # an occluded leg's circle is moved this far away (beyond every scanner's DMAX)


@dataclasses.dataclass
class FaultConfig:
    """One injected sensor fault (the functions of systems/faults.py apply it), active over
    [start_s, start_s + duration_s) of simulated time.

    kind and the meaning of `size`:
      - dropout: the sensor reports valid = 0 (bursts up to 0.3 s); size unused.
      - spurious: a share `size` (0..1] of every beam replaced by a random range in
        [DMIN, DMAX] (sensor.kind lrf_scan only).
      - occlusion: the leg `leg` ("left" / "right") is removed from the ray casting
        (lrf_scan; in mocap its measured foot is held at its last value and valid = 0).
      - delay: the measurement is the truth of `size` seconds ago (stamped now).
      - heading_flip: the measured heading is offset by `size` degrees (default 180).
      - outlier: the measured waist position is offset by `size` metres along x.
      - garbage: NaN in every measured value with valid = 1.
    Applied at the controller (systems/mpc.py), not the sensor:
      - solver_fail: every QP answer discarded (as when OSQP hits its iteration cap and the
        Clarabel retry fails too): the MPC brakes (MpcQp.brake_command) and counts it.
      - nan_target: NaN in the MPC's predicted target.
    """

    kind: str = "dropout"
    start_s: float = 0.0
    duration_s: float = 0.1
    size: float = 0.0
    leg: str = "left"  # occlusion only


def active(faults: Iterable, t: float, kind: Optional[str] = None) -> List:
    """The faults (of `kind`, if given) active at time t."""
    return [f for f in faults
            if (kind is None or f.kind == kind) and f.start_s - 1e-9 <= t < f.start_s + f.duration_s - 1e-9]


# ---------------------------------------------------------------------------------------
# Sensor side.


class DelayLine:
    """The truth at the last sample times (waist 3, left foot 3, right foot 3), for "delay".

    Args:
        horizon_s: the longest delay to serve [s].
        period_s: the sensor period [s].
    """

    def __init__(self, horizon_s: float, period_s: float):
        self.n = max(2, int(math.ceil(horizon_s / period_s)) + 3)
        self.t = np.full(self.n, np.nan)
        self.x = np.zeros((self.n, 9))
        self.k = 0

    def push(self, t: float, waist, left, right) -> None:
        i = self.k % self.n
        self.t[i] = t
        self.x[i, 0:3] = np.asarray(waist, float)[:3]
        self.x[i, 3:6] = np.asarray(left, float)[:3]
        self.x[i, 6:9] = np.asarray(right, float)[:3]
        self.k += 1

    def at(self, t: float) -> np.ndarray:
        """(9,) truth at time t, linearly interpolated (clamped to the oldest kept sample)."""
        ok = np.isfinite(self.t)
        ts, xs = self.t[ok], self.x[ok]
        order = np.argsort(ts)
        ts, xs = ts[order], xs[order]
        return interp_columns([t], ts, xs)[0]


def max_delay(faults) -> float:
    return max([f.size for f in faults if f.kind == "delay"], default=0.0)


def delayed_truth(t: float, waist, left, right, faults, line: Optional[DelayLine]):
    """(waist, left, right): the truth, or with an active "delay" the truth of size s ago.
    Records the current truth in `line` first (every sample)."""
    if line is None:
        return waist, left, right
    line.push(t, waist, left, right)
    d = active(faults, t, "delay")
    if not d:
        return waist, left, right
    x = line.at(t - d[0].size)
    return x[0:3], x[3:6], x[6:9]


def occluded_feet(t: float, left, right, faults):
    """(left, right, occluded (2,) bool): an occluded leg's circle moved out of range."""
    left = np.array(left, float)
    right = np.array(right, float)
    occ = np.zeros(2, bool)
    for f in active(faults, t, "occlusion"):
        k = 0 if f.leg == "left" else 1
        occ[k] = True
        foot = left if k == 0 else right
        foot[0] += _FAR
        foot[1] += _FAR
    return left, right, occ


def corrupt_scans(scans: dict, t: float, faults, rng: np.random.Generator, params) -> dict:
    """Kind "spurious": a share `size` of each scan's beams replaced by random ranges."""
    spur = active(faults, t, "spurious")
    if not spur:
        return scans
    share = min(1.0, max(f.size for f in spur))
    out = {}
    for name in sorted(scans):
        r = np.array(scans[name], float)
        mask = rng.random(r.shape) < share
        fake = rng.uniform(params.dmin_m, params.dmax_m, r.shape)
        if params.quantum_m > 0:
            fake = np.round(fake / params.quantum_m) * params.quantum_m
        r[mask] = fake[mask]
        out[name] = r
    return out


def apply_measurement_faults(t: float, waist, feet, valid: float, faults, previous_feet=None):
    """(waist (3,), feet (4,), valid) after the measurement-level faults active at t.

    previous_feet: the last output feet (mocap occlusion holds the occluded foot there).
    """
    waist = np.array(waist, float)
    feet = np.array(feet, float)
    for f in active(faults, t):
        if f.kind == "dropout":
            valid = 0.0
        elif f.kind == "heading_flip":
            waist[2] += math.radians(f.size if f.size != 0.0 else 180.0)
        elif f.kind == "outlier":
            waist[0] += f.size
        elif f.kind == "garbage":
            waist[:] = np.nan
            feet[:] = np.nan
            valid = 1.0
        elif f.kind == "occlusion" and previous_feet is not None:
            k = 0 if f.leg == "left" else 1
            feet[2 * k:2 * k + 2] = np.asarray(previous_feet, float)[2 * k:2 * k + 2]
    return waist, feet, valid
