"""Support-phase detection from measured foot positions (paper Sect. V: "an algorithm based
on velocity thresholds").

Never reads truth: the input is the measured floor positions of the two feet at the sensor's
sample times. Each foot's horizontal velocity comes from a filtered differentiation
(`FilteredDifferentiator`); a foot starts swinging when its speed exceeds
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
from itertools import chain

import numpy as np

LEFT, RIGHT = 0, 1
# Cascaded first-order stages of the feet's differentiator. With the default 3 mm foot noise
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


def as_floats(p) -> list:
    """p as a list of Python floats (a list is taken as it is; numpy arrays through tolist)."""
    if type(p) is list:
        return p
    if isinstance(p, np.ndarray):
        return p.tolist()
    return [float(v) for v in p]


def _remember(cache: dict, key, value):
    """cache[key] = value (a few entries: sample spacings, which differ in their last bits)."""
    if len(cache) >= 64:
        cache.clear()
    cache[key] = value
    return value


def _nan_to_none(t: float):
    return None if math.isnan(t) else t


class FilteredDifferentiator:
    """Causal filtered differentiation of vector samples: the backward difference
    (p_k - p_{k-1}) / h_k through `order` cascaded first-order low-passes of cut-off f_c,
    y_k = a y_{k-1} + (1 - a) u_k with a = exp(-2 pi f_c h_k), h_k the actual sample spacing.
    Order 1 is the classic "dirty derivative" (lag 1 / (2 pi f_c)); order 2 (critically damped
    second order, twice the lag) divides the noise of a 100 Hz differentiation by about 2.5.
    The state is kept in Python floats (a few numbers: numpy calls would cost more than the
    arithmetic); `push` is the allocation-light update the estimator uses.

    Attributes:
        value: (n,) current derivative estimate (zeros until two samples were seen; a copy).
        value_list: the same as a list of floats (read it, do not modify it).
        position: (n,) last sample (a copy).
        ready: True once two samples were seen.
    """

    def __init__(self, n: int, cutoff_hz: float, order: int = 1):
        if not cutoff_hz > 0:
            raise ValueError(f"cutoff must be positive, got {cutoff_hz}")
        if order < 1:
            raise ValueError(f"order must be at least 1, got {order}")
        self.n = int(n)
        self.order = int(order)
        self.cutoff_hz = float(cutoff_hz)
        self._stages = [[0.0] * self.n for _ in range(self.order)]
        self.value_list = self._stages[-1]
        self._pos = [0.0] * self.n
        self._t = None
        self.ready = False
        self._gains = {}  # per sample spacing h: (a, 1 - a)

    @property
    def value(self) -> np.ndarray:
        return np.array(self.value_list)

    @property
    def position(self) -> np.ndarray:
        return np.array(self._pos)

    @property
    def stages(self) -> np.ndarray:
        """(order, n) the low-passes' outputs (a copy; the last is `value`)."""
        return np.array(self._stages)

    @property
    def state_size(self) -> int:
        return (self.order + 1) * self.n + 2

    def state_values(self) -> list:
        """The state `save` writes, as a list of floats."""
        return [*chain.from_iterable(self._stages), *self._pos, math.nan if self._t is None else self._t,
                float(self.ready)]

    def save(self, out) -> None:
        """Writes the filter's state into out (state_size,)."""
        out[:self.state_size] = self.state_values()

    def load(self, v) -> None:
        """Restores the state written by `save`."""
        v = as_floats(v)
        n, k = self.n, self.order * self.n
        self._stages = [v[i * n:(i + 1) * n] for i in range(self.order)]
        self.value_list = self._stages[-1]
        self._pos = v[k:k + n]
        self._t = _nan_to_none(v[k + n])
        self.ready = v[k + n + 1] > 0.5

    def reset(self) -> None:
        self._stages = [[0.0] * self.n for _ in range(self.order)]
        self.value_list = self._stages[-1]
        self._t = None
        self.ready = False

    def update(self, t: float, p) -> np.ndarray:
        """Feeds the sample p (n,) taken at time t; returns the derivative estimate (a copy)."""
        self.push(t, as_floats(p))
        return self.value

    def push(self, t: float, p: list) -> list:
        """`update` for a list of floats p; returns `value_list`."""
        if self._t is None:
            self._pos = p[:self.n]
            self._t = float(t)
            return self.value_list
        h = float(t) - self._t
        if h <= 0.0:
            return self.value_list
        if not self.ready:
            u = [(pi - qi) / h for pi, qi in zip(p, self._pos)]
            self._stages = [u[:] for _ in range(self.order)]
            self.ready = True
        else:
            ab = self._gains.get(h)
            if ab is None:
                a = math.exp(-2.0 * math.pi * self.cutoff_hz * h)
                ab = _remember(self._gains, h, (a, 1.0 - a))
            a, b = ab
            # the first stage takes the backward difference (p - position) / h
            stages = self._stages
            u = [s * a + b * ((pi - qi) / h) for s, pi, qi in zip(stages[0], p, self._pos)]
            out = [u]
            for stage in stages[1:]:
                u = [s * a + b * ui for s, ui in zip(stage, u)]
                out.append(u)
            self._stages = out
        self.value_list = self._stages[-1]
        self._pos = p[:self.n]
        self._t = float(t)
        return self.value_list


class PolynomialDifferentiator:
    """Causal low-lag differentiation: a least-squares polynomial of degree `degree` through
    the last `window` samples (their actual times), evaluated at the newest sample (a causal
    Savitzky-Golay filter). Exact, without lag, for polynomials up to that degree (degree 2:
    constant acceleration), where a cascade of first-order low-passes lags by order / (2 pi f_c).
    Until `window` samples were seen it fits the samples it has (a line through two, a
    parabola from three). Same interface as `FilteredDifferentiator`; allocation-free
    `update` apart from the small least-squares solve.

    Attributes:
        value: (n,) current derivative estimate.
        smoothed: (n,) the fitted value at the newest sample (a low-noise, lag-free position).
        value_list, smoothed_list: `value` and `smoothed` as lists of floats (read only).
        position: (n,) last sample.
        ready: True once two samples were seen.
    """

    def __init__(self, n: int, window: int, degree: int = 2):
        if window < degree + 1 or window < 2:
            raise ValueError(f"window must exceed the degree, got window {window}, degree {degree}")
        self.n = int(n)
        self.window = int(window)
        self.degree = int(degree)
        self._times = np.full(self.window, np.nan)
        self._samples = np.zeros((self.window, self.n))
        self._count = 0
        self.value = np.zeros(self.n)
        self.smoothed = np.zeros(self.n)
        self.position = np.zeros(self.n)
        self._t = None
        self.ready = False
        self._lists()

    def _lists(self) -> None:
        self.value_list = self.value.tolist()
        self.smoothed_list = self.smoothed.tolist()

    @property
    def state_size(self) -> int:
        return self.window * (self.n + 1) + 3 * self.n + 3

    def state_values(self) -> list:
        """The state `save` writes, as a list of floats."""
        out = np.empty(self.state_size)
        self.save(out)
        return out.tolist()

    def save(self, out) -> None:
        w, n = self.window, self.n
        out[:w] = self._times
        out[w:w + w * n] = self._samples.ravel()
        k = w + w * n
        out[k:k + n] = self.value
        out[k + n:k + 2 * n] = self.smoothed
        out[k + 2 * n:k + 3 * n] = self.position
        out[k + 3 * n] = self._count
        out[k + 3 * n + 1] = np.nan if self._t is None else self._t
        out[k + 3 * n + 2] = float(self.ready)

    def load(self, v) -> None:
        w, n = self.window, self.n
        self._times[:] = v[:w]
        self._samples.ravel()[:] = v[w:w + w * n]
        k = w + w * n
        self.value[:] = v[k:k + n]
        self.smoothed[:] = v[k + n:k + 2 * n]
        self.position[:] = v[k + 2 * n:k + 3 * n]
        self._count = int(v[k + 3 * n])
        t = v[k + 3 * n + 1]
        self._t = None if np.isnan(t) else float(t)
        self.ready = bool(v[k + 3 * n + 2] > 0.5)
        self._lists()

    def reset(self) -> None:
        self._times.fill(np.nan)
        self._samples.fill(0.0)
        self._count = 0
        self.value.fill(0.0)
        self.smoothed.fill(0.0)
        self._t = None
        self.ready = False
        self._lists()

    def update(self, t: float, p) -> np.ndarray:
        """Feeds the sample p (n,) taken at time t; returns the derivative estimate (a view)."""
        self._fit(t, p)
        self._lists()
        return self.value

    def push(self, t: float, p: list) -> list:
        """`update` for a list of floats p; returns `value_list`."""
        self.update(t, p)
        return self.value_list

    def _fit(self, t: float, p) -> None:
        if self._t is not None and float(t) - self._t <= 0.0:
            return
        # shift the window (newest last)
        self._times[:-1] = self._times[1:]
        self._samples[:-1] = self._samples[1:]
        self._times[-1] = float(t)
        self._samples[-1] = p
        self._count = min(self._count + 1, self.window)
        self.position[:] = p
        self._t = float(t)
        m = self._count
        if m < 2:
            self.smoothed[:] = p
            return
        deg = min(self.degree, m - 1)
        x = self._times[-m:] - float(t)
        V = np.vander(x, deg + 1, increasing=True)
        coef, *_ = np.linalg.lstsq(V, self._samples[-m:], rcond=None)
        self.smoothed[:] = coef[0]
        self.value[:] = coef[1]
        self.ready = True


class KalmanDifferentiator:
    """Causal filtered differentiation by a Kalman filter on a constant-acceleration model per
    axis (state: position, velocity, acceleration; white jerk of spectral density jerk_std^2;
    the measured position with white noise noise_std). Unbiased, without lag, for constant
    acceleration; the gains follow the actual sample spacing. Same interface as
    `FilteredDifferentiator`, plus `smoothed` (the filtered position) and `acceleration`.

    Per axis the filter is three numbers and a symmetric 3x3 covariance: `push` runs the time
    and measurement updates in closed form on Python floats (F P F^T + q G and the scalar
    innovation's gain written out), the same equations as the matrix form
    x <- F x, P <- F P F^T + q G, K = P[:, 0] / (P[0, 0] + r), x += K (p - x[0]), P -= K P[0, :].

    Args:
        jerk_std: (n,) process jerk per axis [unit/s^3] (the bandwidth: larger follows faster).
        noise_std: (n,) measurement noise per axis [unit].
    """

    def __init__(self, n: int, jerk_std, noise_std):
        self.n = int(n)
        self.q = np.broadcast_to(np.asarray(jerk_std, dtype=float), (self.n,)).copy() ** 2
        self.r = np.broadcast_to(np.asarray(noise_std, dtype=float), (self.n,)).copy() ** 2
        if not (np.all(self.q > 0) and np.all(self.r > 0)):
            raise ValueError("jerk_std and noise_std must be positive")
        self._q = self.q.tolist()
        self._r = self.r.tolist()
        self._pos = [0.0] * self.n
        self._constants = {}  # per sample spacing h: h^2 / 2 and per axis q G, see `push`
        self.reset()

    # per axis: _x[i] = (position, velocity, acceleration), _P[i] = its covariance, the 9
    # entries of the symmetric 3x3 row by row (the layout `save` writes)

    @property
    def x(self) -> np.ndarray:
        """(n, 3) per-axis state (a copy)."""
        return np.array(self._x)

    @property
    def P(self) -> np.ndarray:
        """(n, 3, 3) per-axis covariance (a copy)."""
        return np.array(self._P).reshape(self.n, 3, 3)

    @property
    def value(self) -> np.ndarray:
        return np.array(self.value_list)

    @property
    def smoothed(self) -> np.ndarray:
        return np.array(self.smoothed_list)

    @property
    def acceleration(self) -> np.ndarray:
        return np.array(self._acc)

    @property
    def position(self) -> np.ndarray:
        return np.array(self._pos)

    @property
    def state_size(self) -> int:
        return 3 * self.n + 9 * self.n + 4 * self.n + 2

    def state_values(self) -> list:
        """The state `save` writes, as a list of floats."""
        return [*chain.from_iterable(self._x), *chain.from_iterable(self._P), *self.value_list, *self.smoothed_list,
                *self._acc, *self._pos, math.nan if self._t is None else self._t, float(self.ready)]

    def save(self, out) -> None:
        out[:self.state_size] = self.state_values()

    def load(self, v) -> None:
        v = as_floats(v)
        n = self.n
        self._x = [tuple(v[3 * i:3 * i + 3]) for i in range(n)]
        self._P = [tuple(v[k:k + 9]) for k in range(3 * n, 12 * n, 9)]
        k = 12 * n
        self.value_list = v[k:k + n]
        self.smoothed_list = v[k + n:k + 2 * n]
        self._acc = v[k + 2 * n:k + 3 * n]
        self._pos = v[k + 3 * n:k + 4 * n]
        self._t = _nan_to_none(v[k + 4 * n])
        self.ready = v[k + 4 * n + 1] > 0.5

    def reset(self) -> None:
        n = self.n
        self._x = [(0.0, 0.0, 0.0)] * n
        self._P = [(0.0,) * 9] * n
        self.value_list = [0.0] * n
        self.smoothed_list = [0.0] * n
        self._acc = [0.0] * n
        self._t = None
        self.ready = False

    def update(self, t: float, p) -> np.ndarray:
        """Feeds the sample p (n,) taken at time t; returns the derivative estimate (a copy)."""
        self.push(t, as_floats(p))
        return self.value

    def push(self, t: float, p: list) -> list:
        """`update` for a list of floats p; returns `value_list`."""
        n = self.n
        if self._t is None:
            if len(p) != n:
                raise ValueError(f"expected {n} values, got {len(p)}")
            # at rest to start with, a generous prior on velocity and acceleration
            self._x = [(pi, 0.0, 0.0) for pi in p]
            self._P = [(r, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 10.0) for r in self._r]
            self._pos = p[:n]
            self.smoothed_list = p[:n]
            self._t = float(t)
            return self.value_list
        h = float(t) - self._t
        if h <= 0.0:
            return self.value_list
        constants = self._constants.get(h)
        if constants is None:
            # F = [[1, h, h^2/2], [0, 1, h], [0, 0, 1]]; q G the white jerk's covariance over h
            g = (h**5 / 20, h**4 / 8, h**3 / 6, h**3 / 3, h**2 / 2, h)
            constants = _remember(self._constants, h, (0.5 * h * h, [tuple(q * gi for gi in g) for q in self._q]))
        hh, qG = constants
        xs, Ps = [], []
        for (x0, x1, x2), (p00, p01, p02, _, p11, p12, _, _, p22), (g00, g01, g02, g11, g12, g22), r, z in zip(
                self._x, self._P, qG, self._r, p):
            # time update: x <- F x, P <- F P F^T + q G (M = F P, then M F^T)
            x0 = x0 + h * x1 + hh * x2
            x1 = x1 + h * x2
            m00 = p00 + h * p01 + hh * p02
            m01 = p01 + h * p11 + hh * p12
            m02 = p02 + h * p12 + hh * p22
            m11 = p11 + h * p12
            m12 = p12 + h * p22
            p00 = m00 + h * m01 + hh * m02 + g00
            p01 = m01 + h * m02 + g01
            p02 = m02 + g02
            p11 = m11 + h * m12 + g11
            p12 = m12 + g12
            p22 = p22 + g22
            # measurement update of the position: K = P[:, 0] / S, P -= K P[0, :]
            s = p00 + r
            k0, k1, k2 = p00 / s, p01 / s, p02 / s
            e = z - x0
            xs.append((x0 + k0 * e, x1 + k1 * e, x2 + k2 * e))
            n01, n02, n12 = p01 - k0 * p01, p02 - k0 * p02, p12 - k1 * p02
            Ps.append((p00 - k0 * p00, n01, n02, n01, p11 - k1 * p01, n12, n02, n12, p22 - k2 * p02))
        self._x, self._P = xs, Ps
        self.smoothed_list, self.value_list, self._acc = map(list, zip(*xs))
        self._pos = p[:n]
        self._t = float(t)
        self.ready = True
        return self.value_list


class PhaseDetector:
    """Stateful support-phase detector with speed thresholds and hysteresis, and optional
    lift-offs from the rhythm (`rhythm_lift_off`) and on displacement (`lift_off_m` > 0), see
    the module's docstring and the constants above. The per-foot state is kept in Python
    lists (two numbers each); the array attributes below are copies.

    Attributes (after each `update`):
        swinging: (2,) bool, per foot (0 left, 1 right).
        double_support: bool.
        support: 0 left / 1 right (stance foot in single support; in double support the foot
            that landed last).
        swing: the swinging foot in single support, else -1.
        foot_velocity: (4,) filtered (vlx, vly, vrx, vry).
        speed: (2,) foot speeds.
        displacement: (2,) distance of each foot from its settled position.
        ds_duration: learned length of a double support (last landing seen to swing start).
        swing_confirmed: single support whose swing foot has reached swing speed.
    """

    def __init__(self, on_mps: float, off_mps: float, cutoff_hz: float, initial_support: int = LEFT,
                 order: int = DETECTOR_ORDER, lift_off_m: float = 0.0, rhythm_lift_off: bool = False):
        if not (on_mps > off_mps >= 0):
            raise ValueError(f"need swing_speed_on > swing_speed_off >= 0, got {on_mps}, {off_mps}")
        if not lift_off_m >= 0:
            raise ValueError(f"need lift_off_m >= 0 (0: off), got {lift_off_m}")
        self.on = float(on_mps)
        self.off = float(off_mps)
        self.lift_off = float(lift_off_m)
        self.rhythm_lift_off = bool(rhythm_lift_off)
        self._diff = FilteredDifferentiator(4, cutoff_hz, order)
        self._initial_support = int(initial_support)
        self.reset()

    @classmethod
    def from_config(cls, estimator_config, initial_support: int = LEFT) -> "PhaseDetector":
        cutoff = getattr(estimator_config, "phase_cutoff_hz", estimator_config.velocity_cutoff_hz)
        return cls(estimator_config.swing_speed_on_mps, estimator_config.swing_speed_off_mps,
                   cutoff, initial_support, lift_off_m=getattr(estimator_config, "lift_off_displacement_m", 0.0),
                   rhythm_lift_off=getattr(estimator_config, "lift_off_from_rhythm", False))

    def reset(self) -> None:
        self._diff.reset()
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

    @property
    def foot_velocity(self) -> np.ndarray:
        return self._diff.value

    def update(self, t: float, feet) -> None:
        """Feeds one measurement of the feet (lx, ly, rx, ry) taken at time t."""
        feet = as_floats(feet)
        v = self._diff.push(t, feet)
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
        return self._diff.state_size + 31

    def state_values(self) -> list:
        """The state `save` writes, as a list of floats."""
        swinging, fast, mode, fit = self._swinging, self._fast, self._mode, self._fit
        return [*self._diff.state_values(), float(swinging[0]), float(swinging[1]), float(self.double_support),
                float(self.support), float(self.swing), *self._speed, self.phase_start_t, self.ss_duration,
                self._t_now, *self._anchor, *self._displacement, *self._settled_n,
                float(fast[0]) + 2.0 * float(fast[1]), *self._swing_t0, float(mode[0]), float(mode[1]),
                *fit[0], *fit[1], self._t_land, float(self._prior_used), self.ds_duration, self._confirm_t]

    def save(self, out) -> None:
        """Writes the detector's state into out (state_size,)."""
        out[:self.state_size] = self.state_values()

    def load(self, v) -> None:
        """Restores the state written by `save`."""
        k = self._diff.state_size
        self._diff.load(v[:k])
        v = as_floats(v[k:k + 31])
        self._swinging = [v[0] > 0.5, v[1] > 0.5]
        self.double_support = v[2] > 0.5
        self.support = int(round(v[3]))
        self.swing = int(round(v[4]))
        self._speed = v[5:7]
        self.phase_start_t, self.ss_duration, self._t_now = v[7], v[8], v[9]
        self._anchor = v[10:14]
        self._displacement = v[14:16]
        self._settled_n = v[16:18]
        fast = int(round(v[18]))
        self._fast = [bool(fast & 1), bool(fast & 2)]
        self._swing_t0 = v[19:21]
        self._mode = [int(round(v[21])), int(round(v[22]))]
        self._fit = [v[23:25], v[25:27]]
        self._t_land = v[27]
        self._prior_used = v[28] > 0.5
        self.ds_duration = v[29]
        self._confirm_t = v[30]

    @property
    def phase(self) -> np.ndarray:
        """[double_support 0/1, support foot], the layout of the `phase` ports."""
        return np.array([float(self.double_support), float(self.support)])


def detect_phases(t, feet, on_mps: float, off_mps: float, cutoff_hz: float, initial_support: int = LEFT,
                  order: int = DETECTOR_ORDER, lift_off_m: float = 0.0, rhythm_lift_off: bool = False):
    """Runs a PhaseDetector over a measurement stream.

    Args:
        t: (M,) sample times.
        feet: (M, 4) measured (lx, ly, rx, ry).

    Returns:
        (double_support (M,) bool, support (M,) int).
    """
    det = PhaseDetector(on_mps, off_mps, cutoff_hz, initial_support, order, lift_off_m, rhythm_lift_off)
    ds = np.empty(len(t), dtype=bool)
    sup = np.empty(len(t), dtype=int)
    for k in range(len(t)):
        det.update(t[k], feet[k])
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
