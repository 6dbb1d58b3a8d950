"""The perception of the laser scans (paper Sect. VI), on the robot's computer.

`ScanPerception` runs the tracker of `systems/perception.py` (`LrfPerception`: the waist
ellipse fit and the two leg tracks) on the scans a robot's scanner drivers deliver (what the
world's `systems.lrf_scan_sensor.LrfScanner` outputs: the ranges, the robot pose they were
taken from, their time stamp) and outputs the measurement the estimator takes, in the mocap
sensor's layout (`systems/measurement.py`). It sits in the follower diagram
(diagrams/follower.py) for sensor.kind lrf_scan.

Timing. A scan is seen as soon as it is on the inputs: the outputs are the committed tracker
(every scan before) updated by the scan on the inputs, computed once per scan (a cache
entry: the inputs and the committed state are its prerequisites; an update already made from
the same committed value and the same scan is kept when an upstream block invalidates the
inputs without changing them). A periodic event at the
sensor's period and offset commits that update when the input holds a scan newer than the
committed one. In the simulated world that event, at a scan time, reads the previous scan
(Drake's events at one time see the state before any of them), so the measurement of the
scan at t is on the outputs from t on, exactly as when the scanner and the perception were
one block; over LCM (diagrams/hil.py), where a scan can arrive before the event, the same
rule commits it once. A scan that a newer one replaces before any event is lost (as a
dropped message is; tests/test_scan_perception.py).

Injected measurement faults. The measurement-level kinds of `sensor.faults` ("dropout",
"heading_flip", "outlier", "garbage": `systems.faults.MEASUREMENT_FAULTS`) model the
measurement failing, and the measurement is made here now: the world delivers scans, so it
has no measurement to corrupt. They are applied to the measurement row before it is held
(`apply_measurement_faults`, as the unsplit sensor did: a held value keeps its fault). On a
real robot `injected_faults` is empty. The scan-level faults are the world's (the scanner).

State. The committed tracker (`LrfPerception`), the last measurement row and the committed
scan's time live in abstract state, one `PerceivedScans` value that is never mutated: Drake's
copies of it (at every unrestricted update, with the context) are the value itself, and a
new scan updates a deep copy of the tracker (which continues exactly as the original:
tests/test_perception.py) into a new value.
"""

import copy
import dataclasses
from typing import Optional, Tuple

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, LeafSystem, ValueProducer

from systems import measurement
from systems.faults import apply_measurement_faults
from systems.lrf_scan_sensor import NO_SCAN_TIME_S, scan_names, unflatten_scans
from systems.perception import LrfPerception, PerceptionConfig, PerceptionOutput


@dataclasses.dataclass(frozen=True)
class ScanPerceptionParams:
    """The perception block's settings.

    Attributes:
        perception: the tracker's settings; its `mounts` say how the scanners sit on the
            robot and the `scan` input's layout (`systems.lrf_scan_sensor.lrf_setup`).
        period_s, offset_s: the scanners' period and offset [s] (the commit event's).
        injected_faults: measurement-level `sensor.faults` entries (simulation only).
    """

    perception: PerceptionConfig
    period_s: float
    offset_s: float = 0.0
    injected_faults: Tuple = ()


def held_measurement(out: PerceptionOutput, previous: np.ndarray, t: float) -> np.ndarray:
    """The measurement row [waist 3, feet 4, valid, sample time] after a scan.

    Never NaN: an entry the perception does not have (before the first fit, a lost leg)
    keeps its previous value (zero before any), and then valid = 0 anyway.
    """
    values = np.array(previous, dtype=float, copy=True)
    fresh = np.concatenate([out.waist_pose, out.feet])
    ok = np.isfinite(fresh)
    values[:7][ok] = fresh[ok]
    values[measurement.STATUS] = (1.0 if out.valid else 0.0, t)
    return values


def perceive_scan(perception: LrfPerception, scan, scan_pose, scan_time: float, previous: np.ndarray,
                  faults=()) -> np.ndarray:
    """One scan through the tracker (mutates `perception`): the new measurement row.

    Args:
        perception: the tracker, updated in place.
        scan: the flattened ranges (`systems.lrf_scan_sensor.flatten_scans` layout).
        scan_pose: (3,) the robot's pose in W when the scan was taken.
        scan_time: the scan's time stamp [s].
        previous: the row before (`held_measurement`).
        faults: the injected measurement-level faults (`apply_measurement_faults`).
    """
    scans = unflatten_scans(np.array(scan, dtype=float), perception.config.mounts)
    out = perception.update(scans, np.asarray(scan_pose, dtype=float), scan_time)
    values = held_measurement(out, previous, scan_time)
    if faults:
        m = measurement
        values[m.WAIST], values[m.FEET], values[m.VALID] = apply_measurement_faults(
            scan_time, values[m.WAIST], values[m.FEET], values[m.VALID], faults)
    return values


@dataclasses.dataclass(frozen=True)
class PerceivedScans:
    """The tracker after the scans up to `scan_time`, and its measurement row. Never mutated
    once made (a new scan makes a new one), so the cache and the state may share one.

    An update not yet committed also names what it was made from: the committed value
    (`basis`) and the scan (`scan`, `scan_pose`), so that it is not made again from the same."""

    perception: LrfPerception
    row: np.ndarray
    scan_time: float = NO_SCAN_TIME_S
    basis: Optional["PerceivedScans"] = None
    scan: Optional[np.ndarray] = None
    scan_pose: Optional[np.ndarray] = None

    def made_from(self, basis: "PerceivedScans", scan, scan_pose, scan_time: float) -> bool:
        return (self.basis is basis and self.scan_time == scan_time and np.array_equal(self.scan_pose, scan_pose)
                and np.array_equal(self.scan, scan))

    def __copy__(self):
        return self

    def __deepcopy__(self, memo):
        # Drake copies abstract state at every unrestricted update and with the context;
        # never mutated, the value itself is the copy (no deep copy of the tracker a period).
        return self


class ScanPerception(LeafSystem):
    """The laser scans' perception (sensor.kind lrf_scan, in the follower diagram).

    Input ports (what a robot's scanner drivers deliver; `systems.lrf_scan_sensor.LrfScanner`):
      - `scan` (n_scanners * n_beams; 2728 with the default mounts) [m]: the ranges,
        flattened scanner after scanner (waist_0, waist_1, legs_0, legs_1), beams from AMIN
        to AMAX; values below 0.02 m are SCIP error codes * 1e-3.
      - `scan_pose` 3 (x m, y m, theta rad W): the robot's pose when the scan was taken.
      - `scan_time` 1 [s]: the scan's time stamp; a new value is a new scan, -inf (or any
        time not after the last scan's) none.
    Output ports (zero with valid = 0 before the first scan; held between scans):
    `measured_waist_pose` 3 (x m, y m, heading rad W, heading continuous), `measured_feet` 4
    (lx, ly, rx, ry m W), `measurement_status` 2 = [valid 0/1, sample time s] (valid = the
    waist was fitted on this scan and both legs are tracked; the sample time is the scan's
    time stamp; an invalid scan holds the previous values, never NaN).
    Periodic unrestricted update every `period_s` from `offset_s`: commits the latest scan
    (see the module docstring).
    """

    def __init__(self, params: ScanPerceptionParams):
        super().__init__()
        self.set_name("ScanPerception")
        self._params = params
        mounts = params.perception.mounts
        n_scan = len(scan_names(mounts)) * mounts.scanner.n_beams
        self._scan_in = self.DeclareVectorInputPort("scan", n_scan)
        self._pose_in = self.DeclareVectorInputPort("scan_pose", 3)
        self._time_in = self.DeclareVectorInputPort("scan_time", 1)
        initial = PerceivedScans(LrfPerception(params.perception), np.zeros(measurement.SIZE))
        self._state_index = self.DeclareAbstractState(AbstractValue.Make(initial))
        self._perceived = self.DeclareCacheEntry(
            "the committed tracker updated by the scan on the inputs",
            ValueProducer(allocate=lambda: AbstractValue.Make(initial), calc=self._calc_perceived),
            prerequisites_of_calc={self._scan_in.ticket(), self._pose_in.ticket(), self._time_in.ticket(),
                                   self.abstract_state_ticket(self._state_index)})
        self.DeclarePeriodicUnrestrictedUpdateEvent(params.period_s, params.offset_s, self._commit)
        for name, block in measurement.PORTS:
            self.DeclareVectorOutputPort(name, block.stop - block.start, self._out(block),
                                         prerequisites_of_calc={self._perceived.ticket()})

    @property
    def params(self) -> ScanPerceptionParams:
        return self._params

    def tracker(self, context) -> LrfPerception:
        """The committed tracker in `context` (for diagnostics; do not mutate)."""
        return context.get_abstract_state(self._state_index).get_value().perception

    def _calc_perceived(self, context, value):
        committed = context.get_abstract_state(self._state_index).get_value()
        t = float(self._time_in.Eval(context)[0])
        if not t > committed.scan_time:
            value.set_value(committed)
            return
        scan, pose = self._scan_in.Eval(context), self._pose_in.Eval(context)
        if value.get_value().made_from(committed, scan, pose, t):
            # Recomputed only because an upstream output was invalidated (Drake's
            # Demultiplexer, over LCM, makes its outputs depend on the time): same update.
            return
        perception = copy.deepcopy(committed.perception)
        row = perceive_scan(perception, scan, pose, t, committed.row, self._params.injected_faults)
        value.set_value(PerceivedScans(perception, row, t, basis=committed, scan=np.array(scan),
                                       scan_pose=np.array(pose)))

    def _out(self, block: slice):
        def calc(context, output: BasicVector):
            output.SetFromVector(self._perceived.Eval(context).row[block])

        return calc

    def _commit(self, context, state):
        perceived = self._perceived.Eval(context)
        if perceived.scan_time > context.get_abstract_state(self._state_index).get_value().scan_time:
            # committed, it needs no record of what it was made from (and holds no chain of
            # every earlier tracker)
            state.get_mutable_abstract_state(self._state_index).set_value(
                PerceivedScans(perceived.perception, perceived.row, perceived.scan_time))


def add_scan_perception(builder, params: ScanPerceptionParams) -> ScanPerception:
    """Adds a ScanPerception to a DiagramBuilder. Returns it."""
    return builder.AddSystem(ScanPerception(params))
