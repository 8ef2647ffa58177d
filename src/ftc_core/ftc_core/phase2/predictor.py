"""The one-cycle predictor of the predictive phase-2 law, and what it learns on line.

The predictor maps a decision state (q_B, qdot_B), a coast tau and a peak driving velocity v
to (q_B, qdot_B) one cycle later (the 2R reduction, eq. 27).  Two corrections are learnt
from the run itself: the coupling gain (model error makes every cycle change qdot_B by some
percent more or less than predicted) and the viscous decay of the free joint (unmodelled
friction, measured over a coast).
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np

from ..profiles import CYCLE_PATTERN, _segment_starts, cyclic_profile
from . import fast_drive
from .coupling import Coupling, cycle_map_2r

_PATTERN = np.array(CYCLE_PATTERN, dtype=float)


@functools.lru_cache(maxsize=256)
def _segment_arrays(v_max: float, T: float) -> tuple[np.ndarray, np.ndarray]:
    """profiles._segment_starts as two arrays, for the compiled drive."""
    starts = _segment_starts(v_max, T)
    return (np.array([x for x, _ in starts]), np.array([v for _, v in starts]))


@dataclasses.dataclass(frozen=True)
class LearningTuning:
    """The on-line learning's constants, each with its reason."""

    # a cycle whose predicted effect on qdot_B is below this [rad/s] says nothing of the gain
    min_predicted_change: float = 1e-3
    # new gain = (1 - w) old + w measured: one noisy cycle moves it half way, not all the way
    gain_filter: float = 0.5
    # the model is off by tens of percent at most: a measured gain outside this is an outlier
    gain_bounds: tuple[float, float] = (0.5, 2.0)
    # decay from a coast of at least this many samples (a shorter fit is noise)
    decay_min_samples: int = 20
    # ... while the link moves faster than this [rad/s] (-dw/w of a crawl is noise)
    decay_min_velocity: float = 1e-3
    decay_filter: float = 0.3
    decay_bounds: tuple[float, float] = (0.0, 2.0)
    # the free state at a decision is fitted over at most this many samples at rest ...
    fit_max_samples: int = 30
    # ... and at least this many (fewer: the raw sample is used)
    fit_min_samples: int = 5


LEARNING = LearningTuning()


def fit_coast(samples: list[tuple[float, float, float]], t: float,
              tuning: LearningTuning = LEARNING,
              max_samples: int | None = None) -> tuple[float, float, float, int] | None:
    """Fit (q_B, qdot_B) at t and the velocity slope from (t_i, q_i, w_i) samples of a coast
    (driving joint at rest): qdot_B(t) ~ w0 + dw (t - t_k), q_B ~ q0 + w0 s + dw s^2 / 2.
    Averages out sensor noise (over max_samples, default tuning.fit_max_samples).  None when
    there are too few samples."""
    rest = samples[-(max_samples or tuning.fit_max_samples):]
    if len(rest) < tuning.fit_min_samples:
        return None
    ts = np.array([r[0] for r in rest]) - t
    qs = np.array([r[1] for r in rest])
    ws = np.array([r[2] for r in rest])
    A = np.column_stack([np.ones_like(ts), ts])
    (w0, dw), *_ = np.linalg.lstsq(A, ws, rcond=None)
    (q0, _), *_ = np.linalg.lstsq(A, qs - 0.5 * dw * ts**2, rcond=None)
    return float(q0), float(w0), float(dw), len(rest)


class CyclePredictor:
    """Interface: ``predictor(qB, wB, v, tau) -> (q_B, qdot_B)`` after coast tau + one cycle."""

    learns = False
    beta = 0.0   # the free joint's viscous decay it predicts with [1/s] (0: none)
    coulomb = 0.0   # ... and its Coulomb deceleration F_c / M_BB [rad/s^2] (0: none)
    identified = False   # predicts with a coupling identified from the motion

    def __call__(self, qB: float, wB: float, v: float, tau: float = 0.0) -> tuple[float, float]:
        raise NotImplementedError

    def coast(self, q: float, w: float, t: float) -> tuple[float, float]:
        """(q_B, qdot_B) after t of coasting (the driving joint at rest) under the decay and
        friction it predicts with."""
        if self.coulomb > 0.0:
            return coast_with_friction(q, w, t, self.beta, self.coulomb)
        if self.beta <= 1e-9:
            return q + w * t, w
        e = math.exp(-self.beta * t)
        return q + w * (1 - e) / self.beta, w * e

    def rest(self, qB: float, wB: float, v: float) -> tuple[float, float]:
        """(q_B at the cycle's end, q_B where Coulomb friction brings the link to rest in the
        coast after it) for one cycle of peak v started now (v = 0: a coast) (:mod:`.stepping`)."""
        if self.coulomb <= 0.0:
            raise ValueError("a rest point needs the free joint's Coulomb friction")
        q, w = self(qB, wB, v)
        return q, coast_with_friction(q, w, math.inf, self.beta, self.coulomb)[0]

    def learn_gain(self, w_coast: float, w_pred: float, w_meas: float) -> None:
        """The cycle just driven was predicted to end at w_pred (w_coast without it)."""

    def learn_decay(self, w0: float, dw: float, n_samples: int) -> None:
        """A coast measured qdot_B ~ w0 with slope dw over n_samples."""


class ContinuousCyclePredictor(CyclePredictor):
    """Continuous-profile prediction (no sampling): coast tau, then one Fig. 3 cycle."""

    def __init__(self, coupling: Coupling, T: float) -> None:
        self.c, self.T = coupling, T

    def __call__(self, qB, wB, v, tau=0.0):
        return cycle_map_2r(self.c, qB + wB * tau, wB, v, self.T)


class SampledCyclePredictor(CyclePredictor):
    """Exact one-cycle map of the 2R reduction *as the sampled controller will drive it*.

    The driving joint does not follow Fig. 3 exactly: the ZOH controller realises a constant
    acceleration per sample, a_k = mean ref accel - k1 e_k - k2 de_k, and a cycle that starts
    between samples is seen one sample late.  Simulating that discrete drive (and the 2R
    passive row, eq. 27, under it) removes the ~1% bias of the continuous-profile map.
    """

    learns = True
    friction_substeps = 8     # per control period, with Coulomb friction (stick-slip)

    def __init__(self, coupling: Coupling, T: float, period: float, k1: float, k2: float,
                 substeps: int = 2, tuning: LearningTuning = LEARNING) -> None:
        self.c, self.T, self.h, self.k1, self.k2 = coupling, T, period, k1, k2
        self.substeps = substeps
        self.tuning = tuning
        self.beta = 0.0   # viscous decay of the free joint, estimated on line from coasts
        self.gain = 1.0   # measured / modelled coupling, estimated on line from each cycle
        self.identified = False
        self.coulomb = 0.0

    def use_identified(self, coupling: Coupling, beta: float, coulomb: float = 0.0) -> None:
        """The coupling, decay and Coulomb friction identified from the motion
        (:mod:`.identify`) replace the model's and what learn_gain / learn_decay would learn,
        from now on."""
        self.c, self.beta, self.gain, self.identified = coupling, beta, 1.0, True
        self.coulomb = coulomb

    def learn_gain(self, w_coast: float, w_pred: float, w_meas: float) -> None:
        """A model off by some percent of the masses makes every cycle change qdot_B by
        that much more or less than predicted: measure the ratio and use it from then on
        (a filtered, bounded estimate; no change while the predicted effect is small)."""
        if self.identified:
            # the identified coupling replaces the gain: learnt from the landing's small
            # cycles as well it made 3 of 20 tool-mass and viscous runs miss (the per-cycle
            # ratio of those is noise of the decision states, 0.93-1.2, not a bias)
            return
        tn = self.tuning
        d_pred = w_pred - w_coast
        if abs(d_pred) < tn.min_predicted_change:
            return
        g_meas = self.gain * (w_meas - w_coast) / d_pred
        if not math.isfinite(g_meas):
            return
        a = tn.gain_filter
        self.gain = float(np.clip((1 - a) * self.gain + a * g_meas, *tn.gain_bounds))

    def learn_decay(self, w0: float, dw: float, n_samples: int) -> None:
        """Viscous decay beta = -dw / w0 of a long enough coast, filtered and bounded."""
        tn = self.tuning
        if self.identified or n_samples < tn.decay_min_samples or abs(w0) <= tn.decay_min_velocity:
            return
        beta = float(np.clip(-dw / w0, *tn.decay_bounds))
        a = tn.decay_filter
        self.beta = (1 - a) * self.beta + a * beta

    def __call__(self, qB: float, wB: float, v: float, tau: float = 0.0):
        """State (q_B, qdot_B) at the first sample >= tau + T after a decision at sample 0."""
        h, T = self.h, self.T
        k_start = int(math.floor(tau / h + 1e-9))
        n_end = int(math.ceil((tau + T) / h - 1e-9))
        q, w = self.coast(qB, wB, k_start * h)             # coast: no coupling torque
        if v == 0.0:
            return self.coast(qB, wB, n_end * h)
        m = self.substeps
        drive = fast_drive.kernel()           # (the same bits as the loop below)
        if drive is not None:
            xs, vs = _segment_arrays(v, T)
            c = self.c
            friction = self.coulomb > 0.0          # (as the Python loop chooses)
            return drive(q, w, k_start, n_end, h,
                         max(m, self.friction_substeps) if friction else m,
                         tau, T, v, xs, vs, _PATTERN, c.a3bar, c.a2bar, c.m_bb, c.qB_offset,
                         float(c.sign), self.gain, self.beta, self.k1, self.k2,
                         self.coulomb if friction else 0.0)
        x = xd = 0.0                                         # drive displacement from q^d
        hs = h / m

        def ref(t):
            s = t - tau
            if s <= 0.0 or s >= T:
                return 0.0, 0.0
            xr, vr, _ = cyclic_profile(s, v, T)
            return xr, vr

        f = self.c.accel_fn(self.gain)
        xr0, vr0 = ref(k_start * h)
        if self.coulomb > 0.0:
            return self._drive_with_friction(f, ref, q, w, k_start, n_end)
        beta, k1, k2 = self.beta, self.k1, self.k2
        half, sixth = hs / 2, hs / 6
        for k in range(k_start, n_end):
            xr1, vr1 = ref((k + 1) * h)
            a = (vr1 - vr0) / h - k1 * (x - xr0) - k2 * (xd - vr0)
            for i in range(m):
                # rk4_free written out (the call was a fifth of an offline run): the same
                # arithmetic in the same order, so the same bits
                v1 = xd + a * i * hs
                v1m = v1 + a * hs / 2
                v1b = v1 + a * hs
                k1w = f(q, v1, a) - beta * w
                k2q = w + half * k1w
                k2w = f(q + half * w, v1m, a) - beta * k2q
                k3q = w + half * k2w
                k3w = f(q + half * k2q, v1m, a) - beta * k3q
                k4q = w + hs * k3w
                k4w = f(q + hs * k3q, v1b, a) - beta * k4q
                q, w = (q + sixth * (w + 2 * k2q + 2 * k3q + k4q),
                        w + sixth * (k1w + 2 * k2w + 2 * k3w + k4w))
            x += xd * h + 0.5 * a * h * h
            xd += a * h
            xr0, vr0 = xr1, vr1
        return q, w

    def _drive_with_friction(self, f, ref, q: float, w: float, k_start: int,
                             n_end: int) -> tuple[float, float]:
        """The sampled drive of :meth:`__call__` with the free joint's Coulomb friction:
        each substep either sticks (at rest, and the coupling's pull within F_c / M_BB) or
        slides with -c sign(w); a substep that would carry w through zero ends at rest
        (operator splitting: the knee of the plant's law is far below what RK4 resolves)."""
        # stick and slip switch within a substep: at the frictionless law's 5 ms a full-speed
        # cycle's rest point came out 13 % short of a 0.1 ms integration, at 1.25 ms 0.3 %
        h, m = self.h, max(self.substeps, self.friction_substeps)
        hs = h / m
        beta, c, k1, k2 = self.beta, self.coulomb, self.k1, self.k2
        x = xd = 0.0
        xr0, vr0 = ref(k_start * h)
        for k in range(k_start, n_end):
            xr1, vr1 = ref((k + 1) * h)
            a = (vr1 - vr0) / h - k1 * (x - xr0) - k2 * (xd - vr0)
            for i in range(m):
                v1 = xd + a * i * hs
                q, w = slide_step(f, q, w, v1, a, hs, beta, c)
            x += xd * h + 0.5 * a * h * h
            xd += a * h
            xr0, vr0 = xr1, vr1
        return q, w


def slide_step(f, q: float, w: float, v1: float, a: float, hs: float, beta: float,
               c: float) -> tuple[float, float]:
    """One RK4 substep of the free joint under coupling f(q, v1, a), viscous decay beta and
    Coulomb deceleration c, the friction's direction frozen over the substep."""
    if w == 0.0:
        pull = f(q, v1, a)
        if abs(pull) <= c:
            return q, 0.0              # stiction holds it
        s = math.copysign(1.0, pull)
    else:
        s = math.copysign(1.0, w)

    def acc(q_, w_, v_):
        return f(q_, v_, a) - beta * w_ - c * s

    vm, vb = v1 + a * hs / 2, v1 + a * hs
    k1q, k1w = w, acc(q, w, v1)
    k2q, k2w = w + hs / 2 * k1w, acc(q + hs / 2 * k1q, w + hs / 2 * k1w, vm)
    k3q, k3w = w + hs / 2 * k2w, acc(q + hs / 2 * k2q, w + hs / 2 * k2w, vm)
    k4q, k4w = w + hs * k3w, acc(q + hs * k3q, w + hs * k3w, vb)
    q1 = q + hs / 6 * (k1q + 2 * k2q + 2 * k3q + k4q)
    w1 = w + hs / 6 * (k1w + 2 * k2w + 2 * k3w + k4w)
    if w1 * s < 0.0:
        # friction reversed it: it stopped within the substep (at the linear crossing)
        frac = w / (w - w1) if w != 0.0 else 0.0
        return q + 0.5 * w * frac * hs, 0.0
    return q1, w1


def coast_with_friction(q: float, w: float, t: float, beta: float,
                        c: float) -> tuple[float, float]:
    """(q, w) after a coast of t under qdd = -beta qd - c sign(qd): closed form, at rest
    once friction has stopped it."""
    if w == 0.0 or t <= 0.0:
        return q, w
    s, w0 = math.copysign(1.0, w), abs(w)
    if beta <= 1e-9:
        t_stop = w0 / c
        tt = min(t, t_stop)
        w1 = w0 - c * tt if t < t_stop else 0.0
        return q + s * (w0 * tt - 0.5 * c * tt * tt), s * w1
    r = c / beta
    t_stop = math.log(1.0 + w0 / r) / beta
    tt = min(t, t_stop)
    e = math.exp(-beta * tt)
    dq = (w0 + r) * (1.0 - e) / beta - r * tt
    w1 = (w0 + r) * e - r if t < t_stop else 0.0
    return q + s * dq, s * max(w1, 0.0)
