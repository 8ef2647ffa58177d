"""On-line identification of the phase-2 coupling (issue 10): the identifier recovers a
coupling the model gets wrong from the sampled motion alone, keeps the model's until the
driver has moved, and the controller uses it; decisions use the free joint's momentum."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from ftc_core.phase2 import Coupling, CouplingIdentifier, rk4_free
from ftc_core.profiles import cyclic_profile
from ftc_core.scenario import run_offline

H = 0.01
MODEL = Coupling(a2bar=2.591, a3bar=1.0, m_bb=1.0, qB_offset=-0.261, a2bar_geometric=2.5,
                 fit_residual=0.0)
# what a COM off by 1 cm and masses off by 20 % do to it: ratio x1.2, phase +0.6 rad
TRUE = dataclasses.replace(MODEL, a2bar=1.2 * 2.591, qB_offset=-0.261 + 0.6)
BETA = 0.02


def drive(coupling: Coupling, cycles, qB=0.4, wB=0.3, beta=BETA, noise=0.0, seed=0):
    """Samples (qd1 filtered, qd1 reference, qB, qdB) every 10 ms of the 2R passive row (eq. 27) driven by Fig. 3
    cycles of the given peaks (0: a coast), integrated at 1.25 ms (segments on the grid)."""
    rng = np.random.default_rng(seed)
    f = coupling.passive_accel
    sub, hs = 8, H / 8
    out = []
    for v in cycles:
        n = int(round(1.0 / H))
        for k in range(n):
            _, v1, _ = cyclic_profile(k * H, v, 1.0)
            out.append((v1 + 0.1 * noise * rng.standard_normal(), v1,
                        qB + 0.1 * noise * rng.standard_normal(),
                        wB + noise * rng.standard_normal()))
            for i in range(sub):
                s = k * H + i * hs
                _, v1s, a1 = cyclic_profile(s + 0.5 * hs, v, 1.0)   # constant on the substep
                v1s -= a1 * 0.5 * hs
                qB, wB = rk4_free(f, qB, wB, v1s, a1, hs, beta)
    return out


def identify(samples, velocity_std=0.0) -> CouplingIdentifier:
    idf = CouplingIdentifier(MODEL, H, velocity_std)
    for s in samples:
        idf.add(*s)
    return idf


def test_the_identifier_recovers_ratio_phase_and_decay_the_model_gets_wrong():
    idf = identify(drive(TRUE, [1.2, 0.0, 0.6, 0.0]))
    c = idf.coupling()
    assert idf.identified
    assert c.ratio == pytest.approx(TRUE.ratio, rel=2e-3)          # the model: 20 % off
    assert c.qB_offset == pytest.approx(TRUE.qB_offset, abs=2e-3)  # the model: 0.6 rad off
    assert c.a3bar / c.m_bb == pytest.approx(1.0, abs=2e-3)
    assert c.sign == MODEL.sign
    assert idf.beta == pytest.approx(BETA, rel=0.05)


def test_the_identifier_averages_encoder_class_velocity_noise():
    idf = identify(drive(TRUE, [1.2, 0.0, 0.6, 0.0], noise=1e-4, seed=3), velocity_std=1e-4)
    c = idf.coupling()
    assert c.ratio == pytest.approx(TRUE.ratio, rel=5e-3)
    assert c.qB_offset == pytest.approx(TRUE.qB_offset, abs=5e-3)


def test_the_identifier_keeps_the_model_until_the_driver_has_moved():
    idf = identify(drive(TRUE, [0.0, 0.0]))
    assert not idf.identified
    assert idf.coupling() is MODEL and idf.beta == 0.0
    # one small cycle is excitation enough: ratio and phase from one pass (a3bar is pinned)
    idf2 = identify(drive(TRUE, [0.0, 0.3]))
    assert idf2.identified
    assert idf2.coupling().ratio == pytest.approx(TRUE.ratio, rel=2e-2)


def test_a_coast_alone_does_not_move_the_coupling_off_the_model():
    idf = identify(drive(TRUE, [0.0, 0.0, 0.0], beta=0.05))
    t = idf.theta()
    m = np.array([1.0, MODEL.a2bar * math.cos(MODEL.qB_offset),
                  -MODEL.a2bar * math.sin(MODEL.qB_offset)])
    np.testing.assert_allclose(t[:3], m, atol=1e-6)   # no driver motion: nothing to say
    assert t[3] == pytest.approx(0.05, rel=1e-2)        # but the decay is measured


# campaign draws (robustness.yaml, seed 11) that no run landed before the identifier
COM_CASE = {"fault.time": 3.9, "model.com_error": 0.01, "model.com_error_seed": 382398,
            "scenario.p_desired": [0.502543, 0.275425, -0.405766]}
MASS_20_CASE = {"fault.time": 2.78, "scenario.p_desired": [0.574749, 0.260414, -0.402129],
                "model.mass_scale": [0.975, 0.919, 0.863, 0.963, 1.079, 1.177]}


@pytest.mark.parametrize("identify", [True, False])
def test_a_com_error_run_identifies_the_plants_coupling_and_lands(paper_params, identify):
    from ftc_core import build
    from ftc_core.phase2 import coupling_constants
    p = paper_params.updated({**COM_CASE, "phase2.identify": identify})
    out = run_offline(p)
    qd = np.array(out.result["q_desired"])
    truth = coupling_constants(build.plant_robot(p), qd, 4, 0)
    model = coupling_constants(build.model_robot(p), qd, 4, 0)
    used = out.controller.law.c
    assert abs(model.qB_offset - truth.qB_offset) > 0.1     # the model's phase is off
    if identify:
        # the plant is not exactly its 2R reduction (the held joints give a little under
        # the COM error): the identified coupling is the effective one, within a few
        # percent of the 2R truth, where the model's phase is off by more than 0.1 rad
        assert used.ratio == pytest.approx(truth.ratio, rel=2.5e-2)
        assert used.qB_offset == pytest.approx(truth.qB_offset, abs=1e-2)
        assert out.result["recovered"], out.result["errors"]
    else:
        assert used.qB_offset == pytest.approx(model.qB_offset, abs=1e-12)
        assert not out.result["converged"]


def test_a_model_off_by_20_percent_lands(paper_params):
    out = run_offline(paper_params.updated(MASS_20_CASE))
    assert out.result["recovered"], out.result["errors"]
    assert out.controller.law.predict.identified


def test_the_free_state_is_the_one_the_link_keeps_once_the_others_stop(paper_params):
    """_momentum_state from a moving arm equals what the free link really does after the
    actuated joints have been brought to rest (exact model, PFL hold at q^d)."""
    from ftc_core import build
    from ftc_core.recovery import plan_recovery
    from ftc_core.hold_prediction import rk4_hold
    robot = build.model_robot(paper_params)
    ctrl = build.controller(paper_params, robot)
    plan = plan_recovery(robot, np.array(paper_params["scenario.p_desired"]), 4,
                         np.array(paper_params["scenario.q0"]))
    qd = plan.final.q_desired
    ctrl.failed, ctrl.q_desired = 4, qd
    ctrl.active, ctrl.passive = np.array([0, 1, 2, 3, 5]), np.array([4])
    # a driver's tail after a cycle under model error: the others at ~1e-3 rad/s
    q0 = qd + np.array([2e-4, -1e-4, 1.5e-4, 1e-4, 0.3, -2e-4])
    v0 = np.array([2e-3, -1e-3, 1.5e-3, 1e-3, 0.05, -2e-3])
    qB_pred, wB_pred = ctrl._momentum_state(q0, v0)
    q, v = q0.copy(), v0.copy()
    h, t_end = 0.01, 2.0
    for _ in range(int(t_end / h)):
        tau = ctrl.pfl.torque(q, v, ctrl.active, ctrl.passive, qd[ctrl.active],
                              np.zeros(5), np.zeros(5))
        q, v = rk4_hold(robot, q, v, tau, h, 4)
    assert np.abs(v[ctrl.active]).max() < 1e-5         # the others are at rest
    naive_w, naive_q = abs(v[4] - v0[4]), abs(q[4] - (q0[4] + v0[4] * t_end))
    assert naive_w > 2e-3 and naive_q > 1e-4           # the raw reading would be this off
    assert abs(v[4] - wB_pred) < 0.02 * naive_w        # 1.3 % left: terms quadratic in qdot
    assert abs(q[4] - (qB_pred + wB_pred * t_end)) < 0.05 * naive_q


def test_an_identified_coupling_replaces_the_learnt_gain():
    from ftc_core.phase2 import SampledCyclePredictor
    pred = SampledCyclePredictor(MODEL, 1.0, H, 2500.0, 87.5)
    pred.learn_gain(0.0, 0.5, 0.6)                    # the model's: a cycle teaches a gain
    assert pred.gain > 1.0
    pred.use_identified(TRUE, 0.01)
    assert pred.gain == 1.0 and pred.c is TRUE and pred.beta == 0.01
    pred.learn_gain(-4e-3, 0.0, 4e-5)
    pred.learn_decay(0.3, -0.3, 50)
    assert pred.gain == 1.0 and pred.beta == 0.01


def test_noise_on_a_resting_driver_is_no_excitation():
    """A quantized encoder's differenced velocity jitters by ~2e-3 rad/s at rest; the
    reference does not move, so the model stays."""
    rng = np.random.default_rng(1)
    idf = CouplingIdentifier(MODEL, H, 2e-3)
    for k in range(300):
        idf.add(2e-3 * rng.standard_normal(), 0.0, 0.4 + 0.3 * k * H,
                0.3 + 2e-3 * rng.standard_normal())
    assert not idf.identified and idf.coupling() is MODEL


def test_the_disturbance_observer_holds_the_wrist_against_com_error(paper_params):
    """COMs off by 1 cm: the gravity load of the swinging free link on the held wrist joint
    is wrong in the model; the integral action alone lets joint_4 give (tilting the free
    axis, so gravity speeds the link up and slows it down on every coast)."""
    def held_error(gain):
        # without the gravity hold, which tilts the wrist on purpose once the link is close
        out = run_offline(paper_params.updated({**COM_CASE, "phase2.gravity_hold": False,
                                                "control.disturbance_gain": gain}))
        tr, qd = out.traj, np.array(out.result["q_desired"])
        rest = (tr.t > 6.0) & (np.abs(tr.v[:, 0]) < 1e-3)      # phase 2, driver at rest
        return float(np.percentile(np.abs(tr.q[rest, 3] - qd[3]), 90)), out.result
    without, _ = held_error(0.0)
    with_dob, r = held_error(50.0)
    assert with_dob < without / 5, (with_dob, without)      # measured: 3.3e-6 vs 6.3e-5
    assert r["recovered"], r["errors"]



def test_a_quantized_encoders_run_identifies_the_coupling_its_exact_model_has():
    """Under a quantized encoder (2^18 steps a turn) every velocity is a differenced
    reading.  The free joint's, regressed on the driver's filtered velocity, identified this
    campaign draw's coupling (its model exact) 18 % and 0.41 rad off, and its landings
    missed; both taken as read, in blocks of 14 samples, it is the model's to 2 %."""
    from pathlib import Path
    from campaign_draws import campaign_draw
    from ftc_core.params import load
    p = load(Path(__file__).resolve().parents[1] / "config" / "paper_puma600.yaml")
    run = run_offline(p.updated(campaign_draw("quantized encoder 2^18", 3, 11)))
    idf = run.controller.identifier
    assert idf.differenced and idf.block == 14 and idf.identified
    c, model = idf.coupling(), idf.model
    assert c.ratio == pytest.approx(model.ratio, rel=2e-2)
    assert c.qB_offset == pytest.approx(model.qB_offset, abs=3e-2)
