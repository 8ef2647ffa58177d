"""The compiled drive of :mod:`.fast_drive` (imported only where numba is installed)."""

import math

import numba


@numba.njit(cache=True, nogil=True)
def _ref(t, tau, T, v, starts_x, starts_v, pattern):
    """(x, v) of the cycle's reference at t (profiles.cyclic_profile, its arithmetic)."""
    s = t - tau
    if s <= 0.0 or s >= T:
        return 0.0, 0.0
    seg = T / 8
    a = v / seg
    k = min(int(s / seg), 7)
    x0 = starts_x[k]
    v0 = starts_v[k]
    r = s - k * seg
    sign = pattern[k]
    return x0 + v0 * r + 0.5 * sign * a * r * r, v0 + sign * a * r


@numba.njit(cache=True, nogil=True)
def _f(q, v1, a1, a3, a2, mbb, off, sign, gain):
    qb = q + off
    return gain * (-((a3 + a2 * math.cos(qb)) * a1 + sign * a2 * math.sin(qb) * v1 * v1)
                   / mbb)


@numba.njit(cache=True, nogil=True)
def _slide_step(q, w, v1, a, hs, beta, c, a3, a2, mbb, off, sign, gain):
    """predictor.slide_step, its arithmetic."""
    if w == 0.0:
        pull = _f(q, v1, a, a3, a2, mbb, off, sign, gain)
        if abs(pull) <= c:
            return q, 0.0
        s = math.copysign(1.0, pull)
    else:
        s = math.copysign(1.0, w)
    vm, vb = v1 + a * hs / 2, v1 + a * hs
    k1q = w
    k1w = _f(q, v1, a, a3, a2, mbb, off, sign, gain) - beta * w - c * s
    k2q = w + hs / 2 * k1w
    k2w = _f(q + hs / 2 * k1q, vm, a, a3, a2, mbb, off, sign, gain) \
        - beta * (w + hs / 2 * k1w) - c * s
    k3q = w + hs / 2 * k2w
    k3w = _f(q + hs / 2 * k2q, vm, a, a3, a2, mbb, off, sign, gain) \
        - beta * (w + hs / 2 * k2w) - c * s
    k4q = w + hs * k3w
    k4w = _f(q + hs * k3q, vb, a, a3, a2, mbb, off, sign, gain) \
        - beta * (w + hs * k3w) - c * s
    q1 = q + hs / 6 * (k1q + 2 * k2q + 2 * k3q + k4q)
    w1 = w + hs / 6 * (k1w + 2 * k2w + 2 * k3w + k4w)
    if w1 * s < 0.0:
        frac = w / (w - w1) if w != 0.0 else 0.0
        return q + 0.5 * w * frac * hs, 0.0
    return q1, w1


@numba.njit(cache=True, nogil=True)
def _rk4_substep(q, w, v1, a, hs, beta, a3, a2, mbb, off, sign, gain):
    """One frictionless RK4 substep, SampledCyclePredictor.__call__'s arithmetic."""
    half, sixth = hs / 2, hs / 6
    v1m = v1 + a * hs / 2
    v1b = v1 + a * hs
    k1w = _f(q, v1, a, a3, a2, mbb, off, sign, gain) - beta * w
    k2q = w + half * k1w
    k2w = _f(q + half * w, v1m, a, a3, a2, mbb, off, sign, gain) - beta * k2q
    k3q = w + half * k2w
    k3w = _f(q + half * k2q, v1m, a, a3, a2, mbb, off, sign, gain) - beta * k3q
    k4q = w + hs * k3w
    k4w = _f(q + hs * k3q, v1b, a, a3, a2, mbb, off, sign, gain) - beta * k4q
    return (q + sixth * (w + 2 * k2q + 2 * k3q + k4q),
            w + sixth * (k1w + 2 * k2w + 2 * k3w + k4w))


@numba.njit(cache=True, nogil=True)
def drive(q, w, k_start, n_end, h, m, tau, T, v, starts_x, starts_v, pattern,
          a3, a2, mbb, off, sign, gain, beta, k1, k2, c):
    """SampledCyclePredictor.__call__'s loop, (q_B, qdot_B) at sample n_end: frictionless
    (c = 0) or under the free joint's Coulomb deceleration c (its _drive_with_friction)."""
    hs = h / m
    x = xd = 0.0
    xr0, vr0 = _ref(k_start * h, tau, T, v, starts_x, starts_v, pattern)
    for k in range(k_start, n_end):
        xr1, vr1 = _ref((k + 1) * h, tau, T, v, starts_x, starts_v, pattern)
        a = (vr1 - vr0) / h - k1 * (x - xr0) - k2 * (xd - vr0)
        for i in range(m):
            v1 = xd + a * i * hs
            if c == 0.0:
                q, w = _rk4_substep(q, w, v1, a, hs, beta, a3, a2, mbb, off, sign, gain)
            else:
                q, w = _slide_step(q, w, v1, a, hs, beta, c, a3, a2, mbb, off, sign, gain)
        x += xd * h + 0.5 * a * h * h
        xd += a * h
        xr0, vr0 = xr1, vr1
    return q, w
