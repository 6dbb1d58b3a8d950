"""Support-phase detection from measured foot positions (paper Sect. V: "an algorithm based
on velocity thresholds").

Never reads truth: the inputs are the measured floor positions of the two feet at the sensor's
sample times and their horizontal velocities (a filtered differentiation of the same samples,
`systems.differentiators`, which the caller owns: the estimator differentiates the feet once for
the detector and the predictor). A foot starts swinging when its speed exceeds
`estimator.swing_speed_on_mps` and lands when it falls below `swing_speed_off_mps`
(hysteresis). Exactly one foot swinging: single support on the other foot. No foot swinging
(or, transiently, both): double support; the support foot reported then is the foot that
landed last (the one receiving the weight), as in the leader's `phase` port.

A swing foot starts from rest on a minimum-jerk profile: it moves < 0.3 mm in the first 10 ms
and the speed threshold sees it ~4 samples after the true lift-off. Two optional earlier
lift-offs (`estimator.lift_off_from_rhythm`, on by default; `estimator.lift_off_displacement_m`,
off): from the learned length of the double supports (the swing's start dated backwards from
the foot's displacement, the t^3 of minimum jerk), and on displacement from the foot's settled
position. Both are withdrawn unless the foot reaches swing speed; `swing_confirmed` says it has
(the estimator starts model (4) then, as with speed alone). Landings are the speed threshold's.
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.common.containers import namedview

from systems.differentiators import FilteredDifferentiator, as_floats

LEFT, RIGHT = 0, 1
# Cascaded first-order stages of the feet's differentiator (`detect_phases`; the estimator's
# uses the same order). With the default 3 mm foot noise
# at 100 Hz a first-order 8 Hz dirty derivative has 0.13 m/s of noise per axis (the 2D speed
# of a still foot exceeds 0.25 m/s on 17 % of the samples); two stages bring it to 0.05 m/s.
DETECTOR_ORDER = 2
# Gain of the running estimate of the single-support duration (the dance's rhythm).
RHYTHM_GAIN = 0.5
# Lift-off on displacement (`PhaseDetector(lift_off_m=...)`): a foot at rest is averaged into
# its settled position (running mean, then a low-pass of this gain per sample); it lifts off
# when a sample is farther than lift_off_m from it (after at least LIFT_OFF_MIN_SAMPLES at
# rest). A lift-off seen on displacement alone is withdrawn if the foot comes back within
# LIFT_OFF_HYSTERESIS * lift_off_m or does not reach the swing speed within LIFT_OFF_CONFIRM_S.
ANCHOR_GAIN = 0.1
LIFT_OFF_MIN_SAMPLES = 5
LIFT_OFF_HYSTERESIS = 0.5
LIFT_OFF_CONFIRM_S = 0.06
# Lift-off from the rhythm (`PhaseDetector(rhythm_lift_off=True)`): the swing's start is dated
# from its displacement (`_fit_onset`, levels ONSET_FIT_M, the first within ONSET_FIT_WINDOW_S
# of the detection); the double support's length, last landing detected to that start, is
# learned (RHYTHM_GAIN, if below RHYTHM_MAX_DS_S). When a double support has lasted that long
# (less RHYTHM_LEAD_S) the foot that did not receive the weight lifts off; withdrawn if it has
# not reached the swing speed within RHYTHM_CONFIRM_S.
ONSET_FIT_M = (0.001, 0.004)
ONSET_FIT_WINDOW_S = 0.1
RHYTHM_MAX_DS_S = 1.0
RHYTHM_LEAD_S = 0.0
RHYTHM_CONFIRM_S = 0.1
MODE_REST, MODE_SPEED, MODE_DISPLACEMENT, MODE_RHYTHM = 0, 1, 2, 3


# The detector's state as the Drake block keeps it (`PhaseDetector.state_values` / `load`):
# per foot (left, right) where a pair, times in seconds, nan where unknown.
PhaseState = namedview("PhaseState", (
    "swinging_left", "swinging_right", "double_support", "support", "swing", "speed_left", "speed_right",
    "phase_start_t", "ss_duration", "t_now", "anchor_lx", "anchor_ly", "anchor_rx", "anchor_ry",
    "displacement_left", "displacement_right", "settled_n_left", "settled_n_right", "fast_left", "fast_right",
    "swing_t0_left", "swing_t0_right", "mode_left", "mode_right", "fit_t_left", "fit_d_left", "fit_t_right",
    "fit_d_right", "t_land", "prior_used", "ds_duration", "confirm_t"))


class PhaseDetector:
    """Stateful support-phase detector with speed thresholds and hysteresis, and optional
    lift-offs from the rhythm (`rhythm_lift_off`) and on displacement (`lift_off_m` > 0), see
    the module's docstring and the constants above. The per-foot state is kept in Python
    lists (two numbers each); the array attributes below are copies. `update` takes the
    feet's positions and their velocities (the caller differentiates them).

    Attributes (after each `update`):
        swinging: (2,) bool, per foot (0 left, 1 right).
        double_support: bool.
        support: 0 left / 1 right (stance foot in single support; in double support the foot
            that landed last).
        swing: the swinging foot in single support, else -1.
        speed: (2,) foot speeds.
        displacement: (2,) distance of each foot from its settled position.
        ds_duration: learned length of a double support (last landing seen to swing start).
        swing_confirmed: single support whose swing foot has reached swing speed.
    """

    def __init__(self, on_mps: float, off_mps: float, initial_support: int = LEFT, lift_off_m: float = 0.0,
                 rhythm_lift_off: bool = False):
        if not (on_mps > off_mps >= 0):
            raise ValueError(f"need swing_speed_on > swing_speed_off >= 0, got {on_mps}, {off_mps}")
        if not lift_off_m >= 0:
            raise ValueError(f"need lift_off_m >= 0 (0: off), got {lift_off_m}")
        self.on = float(on_mps)
        self.off = float(off_mps)
        self.lift_off = float(lift_off_m)
        self.rhythm_lift_off = bool(rhythm_lift_off)
        self._initial_support = int(initial_support)
        self.reset()

    @classmethod
    def from_config(cls, settings, initial_support: int = LEFT) -> "PhaseDetector":
        """The detector of `settings` (a `systems.estimator.EstimatorConfig`)."""
        return cls(settings.swing_speed_on_mps, settings.swing_speed_off_mps, initial_support,
                   lift_off_m=settings.lift_off_displacement_m, rhythm_lift_off=settings.lift_off_from_rhythm)

    def reset(self) -> None:
        self._swinging = [False, False]
        self.double_support = True
        self.support = self._initial_support
        self.swing = -1
        self._speed = [0.0, 0.0]
        self._anchor = [0.0, 0.0, 0.0, 0.0]  # settled (lx, ly, rx, ry) of the feet not swinging
        self._displacement = [0.0, 0.0]  # distance of each foot from its settled position
        self._settled_n = [0.0, 0.0]  # samples averaged into the anchor since the foot settled
        self._fast = [False, False]  # the swing's speed has exceeded `on`
        self._swing_t0 = [math.nan, math.nan]  # lift-off detection time per foot
        self._mode = [MODE_REST, MODE_REST]  # how each swing was detected (MODE_*)
        self._fit = [[math.nan, math.nan], [math.nan, math.nan]]  # per foot (t, d) of the onset fit
        self._t_land = math.nan  # detection time of the last landing
        self._prior_used = False  # the rhythm's lift-off was tried in this double support
        self.ds_duration = math.nan  # running estimate of a double support's length (landing seen to swing start)
        self.phase_start_t = math.nan  # detection time of the current phase's start
        self._confirm_t = math.nan  # time the current single support's swing was confirmed
        self.ss_duration = math.nan  # running estimate of a (detected) single support's length
        self._t_now = math.nan

    @property
    def swinging(self) -> np.ndarray:
        return np.array(self._swinging, dtype=bool)

    @property
    def speed(self) -> np.ndarray:
        return np.array(self._speed)

    @property
    def anchor(self) -> np.ndarray:
        return np.array(self._anchor)

    @property
    def displacement(self) -> np.ndarray:
        return np.array(self._displacement)

    def update(self, t: float, feet, foot_velocity) -> None:
        """Feeds one measurement of the feet (lx, ly, rx, ry) taken at time t and their
        filtered velocities (vlx, vly, vrx, vry) at that sample."""
        feet = as_floats(feet)
        v = foot_velocity
        speed = self._speed = [math.hypot(v[0], v[1]), math.hypot(v[2], v[3])]
        swinging, fast, anchor, settled_n = self._swinging, self._fast, self._anchor, self._settled_n
        displacement, on = self._displacement, self.on
        for foot in (LEFT, RIGHT):
            i = 2 * foot
            if settled_n[foot] > 0:
                d = math.hypot(feet[i] - anchor[i], feet[i + 1] - anchor[i + 1])
            else:
                d = 0.0
            displacement[foot] = d
            if swinging[foot]:
                if speed[foot] > on:
                    fast[foot] = True
                self._fit_onset(foot, t)
                if fast[foot]:
                    if speed[foot] < self.off:
                        swinging[foot] = False
                        self.support = foot  # it landed: it receives the weight
                        self._settle(foot, feet)
                        self._t_land = float(t)
                        self._prior_used = False
                elif self._mode[foot] == MODE_RHYTHM:
                    if t - self._swing_t0[foot] > RHYTHM_CONFIRM_S:
                        # expected to lift off, but it did not move: the dancer waits
                        swinging[foot] = False
                        self._settle(foot, feet)
                elif d < LIFT_OFF_HYSTERESIS * self.lift_off or t - self._swing_t0[foot] > LIFT_OFF_CONFIRM_S:
                    # lifted off on displacement alone and never reached swing speed: a slide
                    # or noise, not a step (no landing: the weight stays where it was)
                    swinging[foot] = False
                    self._settle(foot, feet)
            elif speed[foot] > on:
                self._lift(foot, t, MODE_SPEED)
                fast[foot] = True
            elif self.lift_off > 0.0 and settled_n[foot] >= LIFT_OFF_MIN_SAMPLES and d > self.lift_off:
                self._lift(foot, t, MODE_DISPLACEMENT)
            elif (self.rhythm_lift_off and self.double_support and not self._prior_used
                  and foot != self.support and not swinging[self.support]
                  and not math.isnan(self.ds_duration) and t >= self._t_land + self.ds_duration - RHYTHM_LEAD_S):
                # the double support has lasted as long as the learned ones: the foot that did
                # not receive the weight lifts off now (withdrawn unless it reaches swing speed)
                self._prior_used = True
                self._lift(foot, t, MODE_RHYTHM)
            else:
                # a foot at rest: running mean of its position (then a slow low-pass)
                n = settled_n[foot] = settled_n[foot] + 1.0
                g = max(1.0 / n, ANCHOR_GAIN)
                anchor[i] += g * (feet[i] - anchor[i])
                anchor[i + 1] += g * (feet[i + 1] - anchor[i + 1])
        n_swing = int(swinging[0]) + int(swinging[1])
        was_ds, was_swing = self.double_support, self.swing
        if n_swing == 1:
            self.swing = LEFT if swinging[LEFT] else RIGHT
            self.support = 1 - self.swing
            self.double_support = False
        else:
            self.swing = -1
            self.double_support = True
        if self.double_support != was_ds or self.swing != was_swing:
            if not was_ds and not math.isnan(self._confirm_t):
                # a single support ended: learn its (detected) duration, the rhythm; from the
                # swing's confirmation at swing speed (the speed threshold's lift-off)
                d = t - self._confirm_t
                self.ss_duration = d if math.isnan(self.ss_duration) else (
                    self.ss_duration + RHYTHM_GAIN * (d - self.ss_duration))
            self.phase_start_t = float(t)
            self._confirm_t = math.nan
        if math.isnan(self._confirm_t) and self.swing_confirmed:
            self._confirm_t = float(t)
        self._t_now = float(t)

    def _settle(self, foot: int, feet) -> None:
        """Restarts the settled position of a foot at its current sample."""
        i = 2 * foot
        self._anchor[i], self._anchor[i + 1] = feet[i], feet[i + 1]
        self._settled_n[foot] = 1.0
        self._fast[foot] = False
        self._mode[foot] = MODE_REST
        self._swing_t0[foot] = math.nan

    def _lift(self, foot: int, t: float, mode: int) -> None:
        self._swinging[foot] = True
        self._fast[foot] = False
        self._mode[foot] = mode
        self._swing_t0[foot] = float(t)
        self._fit[foot] = [math.nan, math.nan]  # (t, d) at the first displacement above ONSET_FIT_M[0]

    def _fit_onset(self, foot: int, t: float) -> None:
        """Dates the swing's start from its displacement from the settled position, which
        grows as (t - t0)^3 from rest (minimum jerk): from the first samples above the two
        levels of ONSET_FIT_M, t0 = t_a - (t_b - t_a) d_a^(1/3) / (d_b^(1/3) - d_a^(1/3)). The
        double support's length (last landing detected to t0) is learned as the rhythm."""
        d = self._displacement[foot]
        fit = self._fit[foot]
        if math.isnan(fit[0]):
            if d > ONSET_FIT_M[0] and t - self._swing_t0[foot] < ONSET_FIT_WINDOW_S:
                fit[0], fit[1] = float(t), d
            return
        if math.isnan(fit[1]) or d <= ONSET_FIT_M[1] or math.isnan(self._t_land):
            return
        if not d > fit[1]:
            # not growing from the first level (a foot that jumped and stopped, a recording
            # glitch): no cubic onset to fit; this swing teaches no rhythm
            fit[1] = math.nan
            return
        ca, cb = fit[1] ** (1.0 / 3.0), d ** (1.0 / 3.0)
        t0 = fit[0] - (t - fit[0]) * ca / (cb - ca)
        fit[1] = math.nan  # done for this swing
        dur = t0 - self._t_land
        if 0.0 < dur < RHYTHM_MAX_DS_S:
            self.ds_duration = dur if math.isnan(self.ds_duration) else (
                self.ds_duration + RHYTHM_GAIN * (dur - self.ds_duration))

    @property
    def swing_confirmed(self) -> bool:
        """In single support: the swing foot has reached the swing speed (`on`). A lift-off
        from the rhythm or on displacement is reported before that; the estimator runs model
        (4) only once it is confirmed (the speed-threshold timing: measured on seeds 1-5,
        (4) from the true lift-off on predicts the first ~40 ms worse, see EstimatorConfig)."""
        if self.double_support:
            return False
        if self.lift_off <= 0.0 and not self.rhythm_lift_off:
            return True  # speed thresholds alone: every detected swing is at swing speed
        return self._fast[self.swing]

    def ss_remaining(self) -> float:
        """Expected time left in the current single support [s] from the learned rhythm (the
        detected length of past single supports minus the time since this one was detected,
        both from the swing's confirmation at swing speed, `swing_confirmed`); nan if unknown,
        in double support or not confirmed yet. Detection lags cancel: both are detection times."""
        if self.double_support or math.isnan(self.ss_duration) or math.isnan(self._confirm_t):
            return math.nan
        return max(0.0, self.ss_duration - (self._t_now - self._confirm_t))

    @property
    def state_size(self) -> int:
        return len(PhaseState.get_fields())

    def state_values(self) -> list:
        """The state `save` writes, as a list of floats in the order of `PhaseState`'s fields."""
        swinging, fast, mode, fit = self._swinging, self._fast, self._mode, self._fit
        return [float(swinging[0]), float(swinging[1]), float(self.double_support), float(self.support),
                float(self.swing), *self._speed, self.phase_start_t, self.ss_duration, self._t_now, *self._anchor,
                *self._displacement, *self._settled_n, float(fast[0]), float(fast[1]), *self._swing_t0,
                float(mode[0]), float(mode[1]), *fit[0], *fit[1], self._t_land, float(self._prior_used),
                self.ds_duration, self._confirm_t]

    def save(self, out) -> None:
        """Writes the detector's state into out (state_size,)."""
        out[:self.state_size] = self.state_values()

    def load(self, v) -> None:
        """Restores the state written by `save`."""
        s = PhaseState(as_floats(v[:self.state_size]))
        self._swinging = [s.swinging_left > 0.5, s.swinging_right > 0.5]
        self.double_support = s.double_support > 0.5
        self.support = int(round(s.support))
        self.swing = int(round(s.swing))
        self._speed = [s.speed_left, s.speed_right]
        self.phase_start_t, self.ss_duration, self._t_now = s.phase_start_t, s.ss_duration, s.t_now
        self._anchor = [s.anchor_lx, s.anchor_ly, s.anchor_rx, s.anchor_ry]
        self._displacement = [s.displacement_left, s.displacement_right]
        self._settled_n = [s.settled_n_left, s.settled_n_right]
        self._fast = [s.fast_left > 0.5, s.fast_right > 0.5]
        self._swing_t0 = [s.swing_t0_left, s.swing_t0_right]
        self._mode = [int(round(s.mode_left)), int(round(s.mode_right))]
        self._fit = [[s.fit_t_left, s.fit_d_left], [s.fit_t_right, s.fit_d_right]]
        self._t_land = s.t_land
        self._prior_used = s.prior_used > 0.5
        self.ds_duration = s.ds_duration
        self._confirm_t = s.confirm_t

    @property
    def phase(self) -> np.ndarray:
        """[double_support 0/1, support foot], the layout of the `phase` ports."""
        return np.array([float(self.double_support), float(self.support)])


def detect_phases(t, feet, on_mps: float, off_mps: float, cutoff_hz: float, initial_support: int = LEFT,
                  order: int = DETECTOR_ORDER, lift_off_m: float = 0.0, rhythm_lift_off: bool = False):
    """Runs a PhaseDetector over a measurement stream, the feet's velocities from a
    `FilteredDifferentiator` of cut-off `cutoff_hz` and `order` stages.

    Args:
        t: (M,) sample times.
        feet: (M, 4) measured (lx, ly, rx, ry).

    Returns:
        (double_support (M,) bool, support (M,) int).
    """
    det = PhaseDetector(on_mps, off_mps, initial_support, lift_off_m, rhythm_lift_off)
    diff = FilteredDifferentiator(4, cutoff_hz, order)
    ds = np.empty(len(t), dtype=bool)
    sup = np.empty(len(t), dtype=int)
    for k in range(len(t)):
        p = as_floats(feet[k])
        det.update(t[k], p, diff.push(t[k], p))
        ds[k] = det.double_support
        sup[k] = det.support
    return ds, sup


def agreement(double_support, support, truth_double_support, truth_support) -> float:
    """Share of samples where the detected phase equals the truth: same single/double state
    and, in single support, the same stance foot."""
    ds = np.asarray(double_support, dtype=bool)
    tds = np.asarray(truth_double_support, dtype=bool)
    same = ds == tds
    ss = ~tds
    same[ss] &= np.asarray(support)[ss] == np.asarray(truth_support)[ss]
    return float(np.mean(same))
