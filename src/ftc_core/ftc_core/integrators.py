"""The plant's integration steps: Dormand-Prince 5(4), the extrapolated linearly implicit
Euler method (for a stiff Coulomb knee) and classical RK4, each one step of y' = f(y)."""

from __future__ import annotations

import math

import numpy as np


def error_norm(err: np.ndarray, y: np.ndarray, y_new: np.ndarray, tol: float) -> float:
    """The RMS of a step's error estimate, each component over tol (1 + its size)."""
    x = err / (tol + tol * np.maximum(np.abs(y), np.abs(y_new)))
    return math.sqrt(x @ x / x.shape[0])          # (IEEE sqrt: np.sqrt's bits)


LIE_COLUMNS = 8      # the extrapolation tableau's columns at most (the order reached)


def lie_extrapolated(f, y: np.ndarray, f0: np.ndarray, H: float, M: np.ndarray,
                      D: np.ndarray, tol: float) -> tuple[np.ndarray | None, int, int]:
    """One step of H: the linearly implicit Euler method (I - hJ)(y_i+1 - y_i) = h f(y_i) on
    j = 1, 2, ... substeps, extrapolated to order j (Aitken-Neville in h, the harmonic
    sequence; Hairer & Wanner, Solving ODEs II, IV.9: SEULEX without its order control).

    J is the friction's part of the Jacobian only, [[0, I], [0, -M^-1 D]] at the step's start
    (a W-method: any J keeps the order; this one holds the stiff decay, so the steps need
    not resolve it).  (I - hJ) x = r is then (M + h D) x_v = M r_v, x_q = r_q + h x_v.
    Returns (y_new, the column it converged at, evaluations) once two columns agree to
    ``tol`` (:func:`error_norm`, dopri5's), or (None, LIE_COLUMNS, evaluations)."""
    n = M.shape[0]
    T: list[list[np.ndarray]] = []
    evals = 0
    for j in range(1, LIE_COLUMNS + 1):
        h = H / j
        P = np.linalg.solve(M + h * np.diag(D), M)
        yi, fi = y, f0
        for i in range(j):
            if i:
                fi = f(yi)
                evals += 1
            r = h * fi
            xv = P @ r[n:]
            yi = yi + np.concatenate((r[:n] + h * xv, xv))
        row = [yi]
        for k in range(1, j):
            row.append(row[k - 1] + (row[k - 1] - T[j - 2][k - 1]) / (j / (j - k) - 1))
        T.append(row)
        if j >= 2 and error_norm(row[-1] - row[-2], y, row[-1], tol) <= 1.0:
            return row[-1], j, evals
    return None, LIE_COLUMNS, evals


# Dormand-Prince 5(4) (Hairer, Norsett & Wanner, Solving ODEs I, table 5.2)
_A = ((1 / 5,),
      (3 / 40, 9 / 40),
      (44 / 45, -56 / 15, 32 / 9),
      (19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729),
      (9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656),
      (35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84))
_E = (71 / 57600, 0.0, -71 / 16695, 71 / 1920, -17253 / 339200, 22 / 525, -1 / 40)


# the tableau as arrays: a stage's combination is one small matrix product instead of a
# Python sum of scaled vectors (that sum was most of the plant's time)
_AM = np.zeros((6, 6))
for _i, _row in enumerate(_A):
    _AM[_i, :len(_row)] = _row
_EV = np.array(_E)


def dopri5_step(f, y: np.ndarray, k1: np.ndarray, h: float
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One Dormand-Prince step: (5th-order y_new, f(y_new), local error estimate)."""
    K = np.empty((7, y.shape[0]))
    K[0] = k1
    for i in range(5):
        K[i + 1] = f(y + h * (_AM[i, :i + 1] @ K[:i + 1]))
    y_new = y + h * (_AM[5] @ K[:6])
    k7 = K[6] = f(y_new)
    return y_new, k7, h * (_EV @ K)


def rk4_step(accel, q: np.ndarray, v: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """One classical RK4 step of q'' = accel(q, v), on the stacked state y = [q, v]: 16 numpy
    calls instead of 32 on 6-vectors (their call overhead, not the arithmetic, was 2/3 of
    the plant's time).  Returns fresh arrays (views into one new y)."""
    n = q.shape[0]
    cat = np.concatenate
    y = cat((q, v))
    k1 = cat((v, accel(q, v)))
    y2 = y + (0.5 * h) * k1
    k2 = cat((y2[n:], accel(y2[:n], y2[n:])))
    y3 = y + (0.5 * h) * k2
    k3 = cat((y3[n:], accel(y3[:n], y3[n:])))
    y4 = y + h * k3
    k4 = cat((y4[n:], accel(y4[:n], y4[n:])))
    y = y + (h / 6) * (k1 + k4 + 2 * (k2 + k3))
    return y[:n], y[n:]
