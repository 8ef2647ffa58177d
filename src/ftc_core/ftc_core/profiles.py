"""Reference profiles: Fig. 2 (phase-1 / nominal), quintic re-plan, a quintic along a path of
waypoints, Fig. 3 cyclic profile.

Every profile gives position, velocity and acceleration at t and the exact mean acceleration
over a sampling interval (what a zero-order-hold controller must realise).
"""

from __future__ import annotations

import dataclasses
import enum
import functools

import numpy as np

# Fig. 3 / Appendix I: 8 segments of T/8, accel sign pattern with zero mean displacement.
CYCLE_PATTERN = (1, -1, -1, 1, -1, 1, 1, -1)


class Profile:
    t0: float
    t1: float

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        raise NotImplementedError

    def mean_accel(self, t: float, h: float) -> np.ndarray:
        """(qdot(t+h) - qdot(t)) / h: the acceleration a ZOH step must produce."""
        return (self.sample(t + h)[1] - self.sample(t)[1]) / h


@dataclasses.dataclass
class Fig2Profile(Profile):
    """Trapezoid velocity of Fig. 2: ramps 0.2 T1, cruise 0.6 T1, h_i = dq_i / (0.8 T1)."""

    q_start: np.ndarray
    q_goal: np.ndarray
    t0: float
    duration: float

    def __post_init__(self) -> None:
        self.t1 = self.t0 + self.duration
        self.h = (self.q_goal - self.q_start) / (0.8 * self.duration)

    def sample(self, t: float):
        T = self.duration
        tr = 0.2 * T
        s = min(max(t - self.t0, 0.0), T)
        a0 = self.h / tr
        if s < tr:
            return self.q_start + 0.5 * a0 * s * s, a0 * s, a0.copy()
        if s < T - tr:
            return self.q_start + self.h * (0.5 * tr + (s - tr)), self.h.copy(), 0 * self.h
        r = T - s
        if t - self.t0 >= T:
            return self.q_goal.copy(), 0 * self.h, 0 * self.h
        return self.q_goal - 0.5 * a0 * r * r, a0 * r, -a0


@dataclasses.dataclass
class QuinticProfile(Profile):
    """Quintic from (q0, v0, a0) at t0 to (q1, 0, 0) at t1: the re-planned phase-1 motion."""

    q0: np.ndarray
    v0: np.ndarray
    a0: np.ndarray
    q1: np.ndarray
    t0: float
    t1: float

    def __post_init__(self) -> None:
        T = self.t1 - self.t0
        if T <= 0:
            raise ValueError("quintic profile needs t1 > t0")
        d = self.q1 - self.q0
        self.c = np.array([
            self.q0, self.v0, self.a0 / 2,
            (20 * d - (12 * self.v0) * T - (3 * self.a0) * T * T) / (2 * T**3),
            (-30 * d + (16 * self.v0) * T + (3 * self.a0) * T * T) / (2 * T**4),
            (12 * d - (6 * self.v0) * T - self.a0 * T * T) / (2 * T**5),
        ])

    def sample(self, t: float):
        if t >= self.t1:
            return self.q1.copy(), 0 * self.q1, 0 * self.q1
        s = max(t - self.t0, 0.0)
        c = self.c
        q = c[0] + s * (c[1] + s * (c[2] + s * (c[3] + s * (c[4] + s * c[5]))))
        v = c[1] + s * (2 * c[2] + s * (3 * c[3] + s * (4 * c[4] + s * 5 * c[5])))
        a = 2 * c[2] + s * (6 * c[3] + s * (12 * c[4] + s * 20 * c[5]))
        return q, v, a


def quintic_shape(tau: float) -> tuple[float, float, float]:
    """s, ds/dtau, d2s/dtau2 of the rest-to-rest quintic on tau in [0, 1]."""
    t2, t3 = tau * tau, tau * tau * tau
    return (10 * t3 - 15 * t3 * tau + 6 * t3 * t2,
            30 * t2 - 60 * t3 + 30 * t2 * t2,
            60 * tau - 180 * t2 + 120 * t3)


class PathProfile(Profile):
    """Rest to rest along waypoints: a natural cubic spline through ``waypoints`` (rows,
    evenly spaced in the path parameter s in [0, 1]) timed by the quintic s(t) over
    [t0, t1] -- continuous acceleration, zero velocity and acceleration at both ends."""

    def __init__(self, waypoints: np.ndarray, t0: float, t1: float) -> None:
        if t1 <= t0:
            raise ValueError("path profile needs t1 > t0")
        self.y = np.asarray(waypoints, dtype=float)
        if self.y.ndim != 2 or len(self.y) < 2:
            raise ValueError("a path needs at least two waypoints")
        self.t0, self.t1 = float(t0), float(t1)
        self.q1 = self.y[-1].copy()
        m = len(self.y)
        self.hs = 1.0 / (m - 1)
        # second derivatives at the knots (natural: zero at the ends)
        self.m2 = np.zeros_like(self.y)
        if m > 2:
            A = (np.diag(np.full(m - 2, 4.0)) + np.diag(np.ones(m - 3), 1)
                 + np.diag(np.ones(m - 3), -1))
            rhs = 6.0 / self.hs ** 2 * (self.y[:-2] - 2 * self.y[1:-1] + self.y[2:])
            self.m2[1:-1] = np.linalg.solve(A, rhs)

    def at(self, s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The path and its first and second derivatives in s."""
        h = self.hs
        i = min(int(s / h), len(self.y) - 2)
        a, b = s - i * h, (i + 1) * h - s
        y0, y1, m0, m1 = self.y[i], self.y[i + 1], self.m2[i], self.m2[i + 1]
        p = (m0 * b ** 3 + m1 * a ** 3) / (6 * h) + (y0 / h - m0 * h / 6) * b \
            + (y1 / h - m1 * h / 6) * a
        dp = (-m0 * b ** 2 + m1 * a ** 2) / (2 * h) + (y1 - y0) / h - (m1 - m0) * h / 6
        ddp = (m0 * b + m1 * a) / h
        return p, dp, ddp

    def sample(self, t: float):
        if t >= self.t1:
            return self.q1.copy(), 0 * self.q1, 0 * self.q1
        D = self.t1 - self.t0
        s, ds, dds = quintic_shape(max(t - self.t0, 0.0) / D)
        p, dp, ddp = self.at(s)
        sd, sdd = ds / D, dds / D ** 2
        return p, dp * sd, ddp * sd * sd + dp * sdd


def cyclic_profile(s: float, v_max: float, T: float) -> tuple[float, float, float]:
    """Fig. 3: (displacement, velocity, acceleration) of the driving joint s after a cycle start.

    Accelerations +-v_max/(T/8) in the pattern + - - + - + + -: the velocity is a chain of
    triangles 0 -> v -> 0 -> -v -> 0 -> -v -> 0 -> v -> 0 and the net displacement is zero.
    """
    if s <= 0.0 or s >= T or v_max == 0.0:
        return 0.0, 0.0, 0.0
    seg = T / 8
    a = v_max / seg
    k = min(int(s / seg), 7)
    x, v = _segment_starts(v_max, T)[k]
    r = s - k * seg
    sign = CYCLE_PATTERN[k]
    return x + v * r + 0.5 * sign * a * r * r, v + sign * a * r, sign * a


@functools.lru_cache(maxsize=256)
def _segment_starts(v_max: float, T: float) -> tuple[tuple[float, float], ...]:
    """(displacement, velocity) at the start of each of Fig. 3's eight segments, summed in
    order over the completed ones (the same sums, so the same bits, as summing them at each
    call: the predictor asks ~100 times per cycle it predicts)."""
    seg = T / 8
    a = v_max / seg
    x = v = 0.0
    out = [(x, v)]
    for j in range(7):  # closed form per completed segment
        sign = CYCLE_PATTERN[j]
        x += v * seg + 0.5 * sign * a * seg * seg
        v += sign * a * seg
        out.append((x, v))
    return tuple(out)


class SegmentKind(enum.StrEnum):
    """What a phase-2 segment is for (its value is the text of the controller's label)."""

    CYCLE = "cycle"          # a Fig. 3 cycle shaping qdot_B
    LANDING = "landing"      # the cycle solved to end at (q_B^d, 0)
    BRAKING = "braking"      # a cycle that only slows the free link
    STEP = "step"            # friction: a cycle that moves the link's rest point
    PROBE = "probe"          # a small cycle that shows whether friction holds the link
    COAST = "coast"          # the driver at rest, the free link coasting
    OBSERVE = "observe"      # the driver just stopped: the free link watched a moment
    HOLD = "hold"            # landed (or held by friction): the final configuration held
    TRANSFER = "transfer"    # the actuated joints moving to a q^d re-planned around a held link
    DECIDE = "deciding"      # the driver at rest while the next decision is computed (ahead.py)


DRIVEN = frozenset({SegmentKind.CYCLE, SegmentKind.LANDING, SegmentKind.BRAKING,
                    SegmentKind.STEP, SegmentKind.PROBE})


@dataclasses.dataclass
class Phase2Segment:
    """One planned piece of phase 2: a cycle of peak v (v = 0: coast) from t0 for T seconds,
    of ``driver`` (None: phase 2's driving joint; a nudge may drive another)."""

    t0: float
    T: float
    v_max: float
    kind: SegmentKind = SegmentKind.CYCLE
    driver: int | None = None

    @property
    def t1(self) -> float:
        return self.t0 + self.T
