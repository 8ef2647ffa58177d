"""Phase-2 science: cyclic profile, Appendix II constants, the eq. 32 finding, the laws."""

import math

import numpy as np
import pytest

from ftc_core.phase2 import (Coupling, PaperLaw, Phase2Config, PredictiveLaw, coupling_constants,
                             cycle_map_2r, eq32_delta)
from ftc_core.profiles import CYCLE_PATTERN, cyclic_profile
from ftc_core.robot import Robot

Q_D = np.array([0.09869343, 1.27701618, 0.29378015, np.pi / 2, 0.91031575, 0.61])


def test_cyclic_profile_fig3():
    T, v = 1.0, 0.7
    assert CYCLE_PATTERN == (1, -1, -1, 1, -1, 1, 1, -1)
    xs = [cyclic_profile(s, v, T) for s in np.linspace(0, T, 801)]
    assert max(abs(x[1]) for x in xs) == pytest.approx(v, rel=1e-2)
    # zero net displacement and velocity: the arm returns to q^d at rest each cycle
    x_end = cyclic_profile(T - 1e-12, v, T)
    assert abs(x_end[0]) < 1e-9 and abs(x_end[1]) < 1e-9
    assert cyclic_profile(T / 8, v, T)[1] == pytest.approx(v)
    assert cyclic_profile(3 * T / 8, v, T)[1] == pytest.approx(-v)


@pytest.fixture(scope="module")
def coupling():
    return coupling_constants(Robot(), Q_D, 4, 0)


def test_appendix2_constants_cross_checked(coupling):
    # identified from M_{nz,B} = a3bar + a2bar cos(qB + offset); exact fit
    assert coupling.fit_residual < 1e-12
    # a3bar equals M_BB when both axes are vertical
    assert coupling.a3bar == pytest.approx(coupling.m_bb, rel=1e-9)
    # Appendix II geometric formula (with the masses restored) agrees
    assert coupling.a2bar == pytest.approx(coupling.a2bar_geometric, rel=1e-6)
    r = Robot()
    for qb in (-2.0, 0.3, 1.7):
        q = Q_D.copy()
        q[4] = qb
        M = r.mass_matrix(q)
        assert M[0, 4] == pytest.approx(coupling.a3bar + coupling.a2bar * math.cos(qb + coupling.qB_offset), abs=1e-12)


def test_eq32_is_not_the_true_one_cycle_map():
    """Errata: the true change is (b^2/3) sin cos v^2 T; eq. 32 is off, even in sign."""
    c = Coupling(a2bar=1.0, a3bar=0.5, m_bb=0.5, qB_offset=0.0, a2bar_geometric=1.0,
                 fit_residual=0.0)
    b = c.ratio
    T, v = 1.0, 0.05
    ratios = []
    for q2 in np.linspace(0.2, 2.9, 12):
        if abs(math.sin(2 * q2)) < 0.2:
            continue
        true = cycle_map_2r(c, q2, 0.0, v, T, substeps=40)[1]
        closed = (b * b / 3) * math.sin(q2) * math.cos(q2) * v * v * T
        assert true == pytest.approx(closed, rel=2e-3)
        ratios.append(eq32_delta(c, q2, v, T) / true)
    assert min(ratios) < 0.6 or max(ratios) > 1.6
    # wrong sign where cos q2 in (0, 1/(3b))
    q2 = math.acos(0.5 / (3 * b))
    assert eq32_delta(c, q2, v, T) * cycle_map_2r(c, q2, 0.0, v, T, 40)[1] < 0


def test_predictive_landing_solve_hits_target(coupling):
    cfg = Phase2Config()
    law = PredictiveLaw(coupling, Q_D[4], cfg)
    q0, w0 = Q_D[4] + 0.8, law.s_a * 0.1
    tau, v = law.solve_landing(q0, w0, Q_D[4])
    q1, w1 = law.predict(q0, w0, v, tau)
    assert abs(q1 - Q_D[4]) < 1e-8 and abs(w1) < 1e-9
    assert 0 < v <= cfg.v_max and tau >= 0


def test_paper_law_coasts_when_sign_forbids(coupling):
    law = PaperLaw(coupling, Q_D[4], Phase2Config())
    seg = law.decide(0.0, Q_D[4] + 0.3, 0.0)[0]
    want = -0.5 * 2 * 0.3  # sign of the eq. 23 request
    if eq32_delta(coupling, Q_D[4] + 0.3, 1.0, 1.0) * want < 0:
        assert seg.v_max == 0.0
    else:
        assert seg.v_max > 0.0


# Two campaign scenarios with a wrong model (masses/inertias off by up to 10 %): without the
# on-line coupling gain neither landed (at t_f: 0.70 rad / 0.44 rad/s, and 0.022 rad /
# 0.12 rad/s off).
MODEL_ERROR_CASES = [
    {"fault.time": 1.88, "scenario.p_desired": [0.4726, 0.3999, -0.4039],
     "model.mass_scale": [0.943, 0.963, 0.952, 1.096, 1.088, 0.968]},
    {"fault.time": 3.33, "scenario.p_desired": [0.7124, 0.0456, -0.3724],
     "model.mass_scale": [1.06, 1.044, 1.061, 1.052, 0.953, 1.058]},
]


@pytest.mark.parametrize("case", MODEL_ERROR_CASES)
def test_predictive_law_learns_the_coupling_gain_under_model_error(paper_params, case):
    """Without the identifier (phase2.identify false) the law learns a gain instead."""
    from ftc_core.scenario import run_offline
    out = run_offline(paper_params.updated({**case, "phase2.identify": False}))
    gain = out.controller.law.predict.gain
    assert abs(gain - 1.0) > 0.01            # the wrong model was measured ...
    r = out.result
    assert r["converged"], r["errors"]      # ... and the landing used it
