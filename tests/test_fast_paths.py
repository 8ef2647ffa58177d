"""The offline loop's fast paths give the bits of the plain code they replace (issue 16).

Each was written for speed (the closed loop is to beat the bare plant loop) and is claimed
to change no result: the trajectories, hence every campaign outcome, stay bitwise the same.
These pin that claim on each path's own inputs, edge cases included."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ftc_core.phase2 import Coupling, SampledCyclePredictor, rk4_free
from ftc_core.hold_prediction import rk4_hold
from ftc_core.integrators import rk4_step
from ftc_core.profiles import cyclic_profile
from ftc_core.robot import Robot, RobotConfig, wrap_angle


def test_the_held_prediction_is_the_stacked_rk4_bit_for_bit():
    robot = Robot()
    rng = np.random.default_rng(3)
    for n_sub in (1, 2, 10):
        q, v, tau = rng.normal(0, 1, 6), rng.normal(0, 2, 6), rng.normal(0, 5, 6)
        q_ref, v_ref = q, v
        for _ in range(n_sub):
            q_ref, v_ref = rk4_step(lambda a, b: robot.aba(a, b, tau), q_ref, v_ref,
                                    0.01 / n_sub)
        q0, v0 = q.copy(), v.copy()
        q_f, v_f = rk4_hold(robot, q, v, tau, 0.01, n_sub)
        assert np.array_equal(q_f, q_ref) and np.array_equal(v_f, v_ref)
        assert np.array_equal(q, q0) and np.array_equal(v, v0)     # inputs untouched
        robot.aba(q_f, v_f, -tau)       # Pinocchio's buffer moves on; the result does not
        assert np.array_equal(v_f, v_ref)


def test_a_scalar_angle_wraps_to_the_bits_of_the_array_path():
    rng = np.random.default_rng(0)
    xs = np.concatenate([rng.normal(0, 1, 20000), rng.normal(0, 300, 20000),
                         [0.0, -0.0, math.pi, -math.pi, 2 * math.pi, -3 * math.pi,
                          np.nextafter(math.pi, 0.0), np.nextafter(-math.pi, 0.0),
                          1e16, -1e16, 5e-324]])
    array_path = wrap_angle(xs)                         # the numpy path, element-wise
    for x, a in zip(xs.tolist(), array_path.tolist()):
        s = wrap_angle(x)
        assert s == a and math.copysign(1.0, s) == math.copysign(1.0, a), x
    assert math.isnan(wrap_angle(float("nan"))) and math.isnan(wrap_angle(math.inf))


def _predict_plain(p: SampledCyclePredictor, qB, wB, v, tau=0.0):
    """The sampled predictor spelt plainly: rk4_free over Coupling.passive_accel (the
    predictor runs the same steps inline, over Coupling.accel_fn's closure)."""
    h, T, m = p.h, p.T, p.substeps
    hs = h / m
    k_start = int(math.floor(tau / h + 1e-9))
    n_end = int(math.ceil((tau + T) / h - 1e-9))
    q, w = p.coast(qB, wB, k_start * h)
    x = xd = 0.0

    def ref(t):
        s = t - tau
        return (0.0, 0.0) if s <= 0.0 or s >= T else cyclic_profile(s, v, T)[:2]

    def f(qq, v1, a1):
        return p.gain * p.c.passive_accel(qq, v1, a1)

    xr0, vr0 = ref(k_start * h)
    for k in range(k_start, n_end):
        xr1, vr1 = ref((k + 1) * h)
        a = (vr1 - vr0) / h - p.k1 * (x - xr0) - p.k2 * (xd - vr0)
        for i in range(m):
            q, w = rk4_free(f, q, w, xd + a * i * hs, a, hs, p.beta)
        x += xd * h + 0.5 * a * h * h
        xd += a * h
        xr0, vr0 = xr1, vr1
    return q, w


@pytest.mark.parametrize("compiled", [True, False])     # numba's loop, and Python's
@pytest.mark.parametrize("a3bar", [1.0, -0.7])           # parallel and opposite axes
def test_the_cycle_prediction_is_rk4_over_the_passive_row_bit_for_bit(a3bar, compiled,
                                                                      monkeypatch):
    from ftc_core.phase2 import fast_drive
    assert fast_drive.kernel() is not None              # numba is installed with ftc
    if not compiled:
        monkeypatch.setattr(fast_drive, "kernel", lambda: None)
    c = Coupling(a2bar=2.591, a3bar=a3bar, m_bb=1.0, qB_offset=-0.261,
                 a2bar_geometric=2.5, fit_residual=0.0)
    p = SampledCyclePredictor(c, 1.0, 0.01, 2500.0, 87.5)
    rng = np.random.default_rng(7)
    cases = [(0.4, 0.3, 0.8, 0.0), (-2.0, -0.05, 1.3, 0.37), (3.0, 1.2, -0.6, 0.004)] + [
        (float(rng.uniform(-4, 4)), float(rng.normal(0, 1)), float(rng.uniform(-3, 3)),
         float(rng.uniform(0, 2))) for _ in range(20)]
    for gain, beta in ((1.0, 0.0), (1.37, 0.02), (0.81, 0.3)):
        p.gain, p.beta = gain, beta
        for qB, wB, v, tau in cases:
            assert p(qB, wB, v, tau) == _predict_plain(p, qB, wB, v, tau)


def test_the_shared_mass_matrix_is_the_fresh_one_and_read_only():
    a, b = Robot(), Robot(RobotConfig(tool_mass=1.0))
    q = np.array([0.1, -0.4, 0.3, 0.2, -0.5, 0.6])
    Ma = a.mass_matrix(q)
    assert not Ma.flags.writeable
    with pytest.raises(ValueError):
        Ma[0, 0] = 1.0                    # a caller cannot spoil what others share
    Mb = b.mass_matrix(q)                 # same q, another model: its own matrix
    assert not np.array_equal(Ma, Mb)
    assert a.mass_matrix(q) is not Ma     # the entry is the last model's only
    assert np.array_equal(a.mass_matrix(q), Ma)
    twin = a.with_own_data()              # the same model: the shared entry
    assert twin.mass_matrix(q.copy()) is a.mass_matrix(q)
    import pinocchio as pin
    U = pin.crba(a.model, a.model.createData(), q)
    fresh = np.triu(U) + np.triu(U, 1).T
    assert np.array_equal(Ma, fresh) and np.array_equal(Ma, Ma.T)
    q2 = q.copy()
    q2[1] += 1e-3
    assert not np.array_equal(a.mass_matrix(q2), Ma)   # a new q: recomputed


def _cyclic_plain(s, v_max, T):
    """Fig. 3 as first written: the completed segments summed at each call."""
    from ftc_core.profiles import CYCLE_PATTERN
    if s <= 0.0 or s >= T or v_max == 0.0:
        return 0.0, 0.0, 0.0
    seg = T / 8
    a = v_max / seg
    k = min(int(s / seg), 7)
    x = v = 0.0
    for j in range(k):
        sign = CYCLE_PATTERN[j]
        x += v * seg + 0.5 * sign * a * seg * seg
        v += sign * a * seg
    r = s - k * seg
    sign = CYCLE_PATTERN[k]
    return x + v * r + 0.5 * sign * a * r * r, v + sign * a * r, sign * a


def test_the_cycle_profile_from_its_segment_table_is_the_summed_one_bit_for_bit():
    for v_max, T in ((0.8, 1.0), (-1.3, 0.7), (2.5e-3, 1.0), (0.0, 1.0)):
        for s in np.linspace(-0.01, T + 0.01, 977).tolist() + [T / 8, 7 * T / 8, T]:
            assert cyclic_profile(s, v_max, T) == _cyclic_plain(s, v_max, T), (s, v_max, T)


@pytest.mark.parametrize("friction", [False, True])
def test_the_plants_written_out_dynamics_are_its_accel_bit_for_bit(friction):
    from ftc_core.plant import Plant
    cfg = RobotConfig(viscous=[0, 0, 0, 0, 1e-4, 0], coulomb=[0, 0, 0, 0, 0.01, 0]) \
        if friction else RobotConfig()
    plant = Plant(Robot(cfg), np.zeros(6), integrator="dopri5")
    rng = np.random.default_rng(5)
    tau = rng.normal(0, 1, 6)
    f = plant._rhs(tau, [])
    for y in rng.normal(0, 1e-3, (20, 12)):         # slow joints: the Coulomb knee
        want = np.concatenate((y[6:], plant._accel(y[:6], y[6:], tau, [])))
        assert np.array_equal(f(y), want)


def test_the_compiled_drive_under_coulomb_friction_is_the_python_one_bit_for_bit(monkeypatch):
    """The stick-slip drive (a link that friction holds, slides, stops within a substep):
    numba's loop gives the Python loop's bits."""
    from ftc_core.phase2 import fast_drive
    assert fast_drive.kernel() is not None
    c = Coupling(a2bar=2.591, a3bar=1.0, m_bb=1.0, qB_offset=-0.261,
                 a2bar_geometric=2.5, fit_residual=0.0)
    p = SampledCyclePredictor(c, 1.0, 0.01, 2500.0, 87.5)
    rng = np.random.default_rng(11)
    cases = [(0.4, 0.0, 0.3, 0.0), (1.0, 0.02, 1.5, 0.2)] + [
        (float(rng.uniform(-4, 4)), float(rng.choice([0.0, rng.normal(0, 0.5)])),
         float(rng.uniform(-3, 3)), float(rng.uniform(0, 1.5))) for _ in range(20)]
    for coulomb, beta in ((0.5, 0.0), (3.0, 0.05), (12.0, 0.0)):
        p.coulomb, p.beta = coulomb, beta
        got = [p(*case) for case in cases]
        with monkeypatch.context() as m:
            m.setattr(fast_drive, "kernel", lambda: None)
            want = [p(*case) for case in cases]
        assert got == want
        assert any(w == 0.0 for _, w in got)          # (some held or stopped by friction)
