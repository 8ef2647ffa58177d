"""The gravity hold's approach: a reference from where the hold found the link to q_B^d.

A PID that regulates the free link to q_B^d straight from afar either asks a tilt past its
limit or, with its error capped, approaches at bandwidth x cap (0.045 rad/s with noisy
sensors: 0.5 rad took 11 s).  Tracking a reference instead -- a quintic in time from the
link's own (e, qdot_B, 0) to (0, 0, 0), its speed and acceleration bounded -- keeps the
PID's error at the size of the model's error all the way in, so the approach is as fast as
the tilt limit allows and lands with no tail from an initial error (the reference starts
on the link).  The PID adds the reference's acceleration as a feedforward.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Callable

import numpy as np


@dataclasses.dataclass(frozen=True)
class ApproachReference:
    """r(s) = e0 + w0 s + a3 s^3 + a4 s^4 + a5 s^5 for 0 <= s <= duration, then 0."""

    coeffs: tuple[float, float, float, float, float, float]   # of s^0 .. s^5
    duration: float

    def at(self, s: float) -> tuple[float, float, float]:
        """(r, r_dot, r_ddot) at s [s] after the start."""
        if s >= self.duration:
            return 0.0, 0.0, 0.0
        r, rd, rdd = _evaluate(self.coeffs, max(s, 0.0))
        return float(r), float(rd), float(rdd)

    def way_left(self, s: float, samples: int = 64) -> float:
        """[rad] the path length of r from s [s] after the start to its end."""
        if s >= self.duration:
            return 0.0
        r = _evaluate(self.coeffs, np.linspace(max(s, 0.0), self.duration, samples))[0]
        return float(np.sum(np.abs(np.diff(r))))


def _evaluate(c, s):
    """(p, p', p'') of the quintic with coefficients c at s (a float or an array)."""
    c0, c1, c2, c3, c4, c5 = c
    p = c0 + s * (c1 + s * (c2 + s * (c3 + s * (c4 + s * c5))))
    pd = c1 + s * (2 * c2 + s * (3 * c3 + s * (4 * c4 + s * 5 * c5)))
    pdd = 2 * c2 + s * (6 * c3 + s * (12 * c4 + s * 20 * c5))
    return p, pd, pdd


def _quintic(e0: float, w0: float, D: float) -> tuple[float, ...]:
    """Coefficients of the quintic from (e0, w0, 0) at 0 to (0, 0, 0) at D."""
    A = np.array([[D ** 3, D ** 4, D ** 5],
                  [3 * D ** 2, 4 * D ** 3, 5 * D ** 4],
                  [6 * D, 12 * D ** 2, 20 * D ** 3]])
    a = np.linalg.solve(A, np.array([-e0 - w0 * D, -w0, 0.0]))
    return float(e0), float(w0), 0.0, float(a[0]), float(a[1]), float(a[2])


def plan_approach(e0: float, w0: float, v_max: float,
                  a_max: float | Callable[[np.ndarray], np.ndarray], shortest: float,
                  longest: float = 120.0, samples: int = 64) -> ApproachReference:
    """The shortest quintic from (e0, w0) (durations a factor 1.05 apart from ``shortest``
    [s]: no faster than the PID's own response, whose feedback it is) whose speed stays
    within max(v_max, |w0|), whose acceleration stays within a_max (a number, or a function
    of the reference's value: the bound where the reference is), and which crosses q_B^d
    before its end at most once, and only coming in (a quintic stops a link far less
    sharply than a_max could: the shortest may pass the target and come back; the hold's
    tilt pushes either way); the longest tried if none fits."""
    x = np.linspace(0.0, 1.0, samples)[1:-1]
    v_lim = max(v_max, abs(w0)) * (1 + 1e-9)
    crossings = int(e0 * w0 < 0)
    D = shortest
    while True:
        c = _quintic(e0, w0, D)
        r, rd, rdd = _evaluate(c, x * D)
        a_lim = (a_max(r) if callable(a_max) else a_max) * (1 + 1e-9)
        sides = np.sign(r[r != 0.0])
        if D >= longest or (np.max(np.abs(rd)) <= v_lim and np.all(np.abs(rdd) <= a_lim)
                            and int(np.sum(sides[1:] != sides[:-1])) <= crossings):
            return ApproachReference(c, D)
        D = min(D * 1.05, longest)


def tilt_shape(e: float, shape: float, floor: float) -> float:
    """The model's tilt response at q_B - q_B^d = e relative to q_B^d, cos e + shape sin e,
    kept at least ``floor`` in magnitude: where it crosses zero the link's COM lies on the
    tilt's axis and no tilt moves it."""
    k = math.cos(e) + shape * math.sin(e)
    return k if abs(k) >= floor else math.copysign(floor, k)


@dataclasses.dataclass(frozen=True)
class HoldReach:
    """What the gravity hold can do from a state: the region it takes the link over in, and
    the approach it plans from there.  Plain data, so a decision computed in a worker
    process can judge a hand-over."""

    capture_q: float          # [rad] |q_B - q_B^d| below which it takes over ...
    capture_w: float          # [rad/s] ... at |qdot_B| below this, coming the law's landing way
    capture_w_against: float  # [rad/s] ... or this, coming the other way
    shape: float              # the tilt response's shape (tilt_shape)
    floor: float              # ... kept at least this
    a_full: float             # [rad/s^2] the tilt limit's acceleration where the response is 1
    speed: float              # [rad/s] the approach's speed ...
    accel: float              # ... and fraction of a_full x the response where the reference is
    shortest: float           # [s] no approach shorter (the PID's own response)
    tail: float               # [s] the PID's settling after the reference ends

    def plan(self, e: float, w: float, speed: float | None = None) -> ApproachReference:
        """The approach from (e, w) (at rest or coming in): at most ``speed`` (the reach's
        unless given) and, at each point of its way, ``accel`` of the acceleration the tilt
        limit gives there (:func:`plan_approach`).  Not the weakest response between the
        link and q_B^d everywhere: the response is lopsided about q_B^d, and a link coming
        in on its weak side is braked past q_B^d, where it is strong."""
        return plan_approach(e, w, speed or self.speed, self.accel_bound,
                             shortest=self.shortest)

    def accel_bound(self, e: np.ndarray) -> np.ndarray:
        """[rad/s^2] ``accel`` of the tilt limit's acceleration at q_B - q_B^d = e."""
        k = np.abs(np.cos(e) + self.shape * np.sin(e))
        return self.accel * self.a_full * np.maximum(k, self.floor)

    def landing_time(self, e: float, w: float) -> float:
        """[s] from (e, w) to landed: the approach and the PID's tail."""
        return self.plan(e, w).duration + self.tail
