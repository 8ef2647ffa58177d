"""Friction as the brake (issue 36): the free joint's Coulomb friction identified from the
motion, a link that stiction holds broken free by a cycle strong enough, the stepping
planner's choice checked by hand, and a combined-imperfection draw that lands and stays."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from ftc_core.params import load
from ftc_core.phase2 import Coupling, CouplingIdentifier, SampledCyclePredictor
from ftc_core.phase2.predictor import CyclePredictor, coast_with_friction
from ftc_core.phase2.stepping import STEPPING, StepGain, candidate, plan_step, push_direction
from ftc_core.profiles import cyclic_profile
from ftc_core.scenario import run_offline

from campaign_draws import campaign_draw

CONFIG = Path(__file__).resolve().parents[1] / "config"

H = 0.01
MODEL = Coupling(a2bar=2.591, a3bar=1.0, m_bb=1.0, qB_offset=-0.261, a2bar_geometric=2.5,
                 fit_residual=0.0)
TRUE = dataclasses.replace(MODEL, a2bar=1.1 * 2.591, qB_offset=-0.261 + 0.3)


def drive(coupling: Coupling, cycles, c: float, beta: float = 0.0, qB=0.4, wB=0.0,
          driven_misfit: float = 0.0):
    """Samples (qd1, qd1 reference, qB, qdB) every 10 ms of the 2R passive row driven by
    Fig. 3 cycles on a zero-order hold (each sample's mean acceleration), with Coulomb
    deceleration c: explicit stick-slip at 0.1 ms, written apart from the predictor's.
    ``driven_misfit``: a deceleration against the link's motion only while the driver moves
    (what the 2R reduction leaves out reads as friction in the driven rows)."""
    f = coupling.passive_accel
    sub = 100
    hs = H / sub
    out = []
    for v in cycles:
        n = int(round(1.0 / H))
        for k in range(n):
            v0 = cyclic_profile(k * H, v, 1.0)[1] if k else 0.0
            v1 = cyclic_profile((k + 1) * H, v, 1.0)[1] if k + 1 < n else 0.0
            a1 = (v1 - v0) / H
            out.append((v0, v0, qB, wB))
            for i in range(sub):
                vd = v0 + a1 * i * hs
                pull = f(qB, vd, a1) - beta * wB
                if vd != 0.0:
                    pull -= driven_misfit * math.copysign(1.0, wB) if wB else 0.0
                if wB == 0.0 and abs(pull) <= c:
                    continue
                s = math.copysign(1.0, wB if wB != 0.0 else pull)
                w_new = wB + hs * (pull - c * s)
                qB += hs * 0.5 * (wB + (w_new if w_new * s > 0 else 0.0))
                wB = w_new if w_new * s > 0 else 0.0
    return out, (qB, wB)


def identify(samples) -> CouplingIdentifier:
    idf = CouplingIdentifier(MODEL, H)
    for s in samples:
        idf.add(*s)
    return idf


def test_coulomb_friction_is_identified_with_the_coupling():
    samples, _ = drive(TRUE, [1.2, 0.0, 0.9, 0.0, 0.6], c=2.0, beta=0.05)
    idf = identify(samples)
    assert idf.identified
    assert idf.coulomb == pytest.approx(2.0, rel=0.03)
    assert idf.coupling().ratio == pytest.approx(TRUE.ratio, rel=0.02)
    assert idf.coupling().qB_offset == pytest.approx(TRUE.qB_offset, abs=0.02)


def test_a_frictionless_joint_identifies_no_coulomb_friction():
    samples, _ = drive(TRUE, [1.2, 0.0, 0.6, 0.0], c=0.0, beta=0.05)
    idf = identify(samples)
    assert idf.identified and idf.coulomb == 0.0   # not significant: predictions unchanged
    assert idf.beta == pytest.approx(0.05, rel=0.1)


# a Panda joint 6 with a 1 kg tool: a2bar / M_BB ~1, so the misfit floor is ~0.058 rad/s^2,
# over what 5-10 mN m of Coulomb friction gives its link
PANDA_LIKE = Coupling(a2bar=0.1, a3bar=0.1, m_bb=0.1, qB_offset=0.4, a2bar_geometric=0.1,
                      fit_residual=0.0)


@pytest.mark.parametrize("c, misfit, found", [(0.04, 0.0, True), (0.0, 0.05, False),
                                              (0.0, 0.0, False)])
def test_friction_under_the_misfit_floor_is_identified_when_the_coasts_confirm_it(
        c, misfit, found):
    """0.04 rad/s^2 is under the floor 0.058 a2bar / M_BB, but the coasts (driver at rest,
    no coupling, no misfit) slow the link by it: identified.  A deceleration against the
    motion only while the driver moves (a misfit of the 2R reduction: its sliding rows'
    estimate 0.028 at 50 std) is not friction: the coasts, at two speeds, do not confirm it."""
    samples, _ = drive(PANDA_LIKE, [2.0, 1.5, 2.0, 0.0, 1.5, 2.0, 0.0], c=c, beta=0.0,
                       wB=0.3, driven_misfit=misfit)
    idf = CouplingIdentifier(PANDA_LIKE, H)
    for s in samples:
        idf.add(*s)
    assert idf.identified
    floor = 0.058 * PANDA_LIKE.ratio
    full = np.linalg.solve(idf._info, idf._rhs)
    if c or misfit:
        # the sliding rows' estimate: significant, but under the floor
        std_c = math.sqrt(np.linalg.inv(idf._info)[4, 4])
        assert 4.0 * std_c < full[4] < floor, (full[4], std_c, floor)
    if found:
        assert idf.coulomb == pytest.approx(c, rel=0.05)
    else:
        assert idf.coulomb == 0.0


def test_a_panda_lab_arm_draw_whose_coasts_show_its_friction_lands():
    """Panda campaign (seed 11), lab arm draw 4: 6.6 mN m of Coulomb friction on joint 6
    with a 0.77 kg tool, identified only through the coasts; unseen, the link coasted to
    rest 0.4 rad short of q_B^d and stayed there."""
    draw = campaign_draw("lab arm", 4, spec_path=CONFIG / "campaigns" / "panda.yaml")
    res = run_offline(load(str(CONFIG / "panda.yaml")).updated(draw)).result
    assert res["recovered"], (res["parked"], res["phase2"]["note"])


# a UR5 wrist_2 carrying a 2 kg tool: a weak coupling on a heavy link (a2bar / M_BB 0.67,
# M_BB ~0.36 kg m^2), so 45 mN m of Coulomb friction is only 0.12 rad/s^2
WEAK = Coupling(a2bar=0.67 * 0.36, a3bar=0.36, m_bb=0.36, qB_offset=-1.37,
                a2bar_geometric=0.24, fit_residual=0.0)


@pytest.mark.parametrize("c", [0.0, 0.12])
def test_friction_on_a_weakly_coupled_heavy_link_is_identified(c):
    """The misfit floor scales with the coupling on an arm weaker than the PUMA: 0.12
    rad/s^2 is under the PUMA's 0.15 floor, yet 0.67 x 0.058 = 0.039 here."""
    samples, _ = drive(WEAK, [3.0, 0.0, 3.0, 0.0, 2.0], c=c, beta=0.0)
    idf = CouplingIdentifier(WEAK, H)
    for s in samples:
        idf.add(*s)
    assert idf.identified
    if c:
        assert idf.coulomb == pytest.approx(c, rel=0.05)
    else:
        assert idf.coulomb == 0.0


def test_a_ur5_link_friction_stops_far_from_q_B_d_lands_and_stays_parked():
    """UR5 campaign, Coulomb 45 mN m on wrist_2: identified, the link is stepped in and
    re-planned around where friction holds it (with the PUMA's absolute floor the friction
    went unseen, and the link sat 1.32 rad off from 13 s to t_f, where the coupling's
    cycles hardly move it)."""
    draw = campaign_draw("coulomb friction on the failed joint", 15,
                         spec_path=CONFIG / "campaigns" / "ur5.yaml")
    run = run_offline(load(CONFIG / "ur5.yaml").updated(draw))
    res = run.result
    assert res["fault"]["detected_joint"] == "wrist_2_joint"
    assert run.controller.law.predict.coulomb == pytest.approx(
        draw["robot.coulomb"][4] / run.controller.law.c.m_bb, rel=0.1)
    assert res["recovered"], (res["parked"], res["phase2"]["note"])


def _predictor(c: float) -> SampledCyclePredictor:
    p = SampledCyclePredictor(TRUE, 1.0, H, 0.0, 0.0)
    p.use_identified(TRUE, 0.0, c)
    return p


def test_a_link_stiction_holds_is_broken_free_only_by_a_strong_enough_cycle():
    # at rest, the cycle's pull is ~(1 + ratio cos) 8 v / T: under c = 3 rad/s^2 a cycle of
    # 0.1 rad/s (pull < 1.2 rad/s^2 at most... the whole row below c) leaves it where it is
    pred = _predictor(3.0)
    q_end, q_rest = pred.rest(0.4, 0.0, 0.1)
    assert (q_end, q_rest) == (0.4, 0.4)
    _, (q_true, w_true) = drive(TRUE, [0.1], c=3.0)
    assert (q_true, w_true) == (0.4, 0.0)
    # a full-speed cycle slips it, and the predicted rest point is where the independent
    # stick-slip integration comes to rest
    _, (q_true, w_true) = drive(TRUE, [1.2, 0.0], c=3.0)
    assert w_true == 0.0 and abs(q_true - 0.4) > 0.01
    assert pred.rest(0.4, 0.0, 1.2)[1] == pytest.approx(q_true, abs=0.02 * abs(q_true - 0.4))


def test_a_coast_under_friction_stops_where_hand_computation_puts_it():
    # w0 = 0.8 rad/s, c = 2 rad/s^2: at rest after 0.4 s, 0.8^2 / (2 * 2) = 0.16 rad on
    assert coast_with_friction(0.0, 0.8, math.inf, 0.0, 2.0) == pytest.approx((0.16, 0.0))
    assert coast_with_friction(0.0, -0.8, 0.1, 0.0, 2.0) == pytest.approx((-0.07, -0.6))
    # with viscous decay 0.5 /s too: t* = ln(1 + 0.5 * 0.8 / 2) / 0.5, q = ((0.8 + 4)(1 - e)
    # - 2 t*) / 0.5 with e = exp(-0.5 t*)
    ts = math.log(1.2) / 0.5
    q = ((0.8 + 4.0) * (1 - math.exp(-0.5 * ts)) / 0.5 - 4.0 * ts)
    assert coast_with_friction(0.0, 0.8, 5.0, 0.5, 2.0) == pytest.approx((q, 0.0))


class QuadraticSteps(CyclePredictor):
    """A hand-computable plant: a cycle of peak v moves the rest point by k v^2."""

    def __init__(self, k: float) -> None:
        self.k = k

    def rest(self, qB, wB, v):
        return qB + self.k * v * v, qB + self.k * v * v


def test_the_planner_picks_the_step_a_hand_computation_gives():
    # 0.05 rad to go, k = 0.2 rad / (rad/s)^2: v = sqrt(0.05 / 0.2) = 0.5 rad/s
    step, coast = plan_step(QuadraticSteps(0.2), 1.0, 0.0, 1.05, 1.5)
    assert step.v == pytest.approx(0.5, rel=1e-3) and abs(step.error) < 1e-4
    assert coast.error == pytest.approx(-0.05) and step.score < coast.score
    # a learnt gain of 0.5 (steps move half what is predicted): v = sqrt(0.05 / 0.1)
    step, _ = plan_step(QuadraticSteps(0.2), 1.0, 0.0, 1.05, 1.5, gain=0.5)
    assert step.v == pytest.approx(math.sqrt(0.5), rel=1e-3)
    # the target behind the only way a step moves: no step beats staying
    step, coast = plan_step(QuadraticSteps(0.2), 1.0, 0.0, 0.95, 1.5)
    assert step.score >= coast.score


def test_a_rest_point_past_the_target_costs_the_way_round():
    # every step moves the link +: a rest point past q_B^d on that side is not stepped back
    # from, so landing there costs 2 pi of travel in the score; short of it, nothing extra
    steps = QuadraticSteps(0.2)
    assert push_direction(steps, 1.05, 1.5) == 1.0
    over = candidate(steps, 1.0, 0.0, math.sqrt(0.06 / 0.2), 1.05, past=1.0)
    short = candidate(steps, 1.0, 0.0, math.sqrt(0.04 / 0.2), 1.05, past=1.0)
    assert over.error == pytest.approx(0.01) and short.error == pytest.approx(-0.01)
    tr = STEPPING.travel_error
    assert over.score == pytest.approx(0.01 + tr * (0.06 + 2 * math.pi))
    assert short.score == pytest.approx(0.01 + tr * 0.04)
    # a link already past: coast and every step alike are the way round, so no extra cost
    step, coast = plan_step(steps, 1.1, 0.0, 1.05, 1.5, past=1.0)
    assert coast.score == pytest.approx(0.05) and step.score > coast.score


def test_the_step_gain_learns_measured_over_predicted_moves():
    g = StepGain()
    g.started(1.0, 1.1)       # predicted +0.1
    g.observe(1.05)           # moved +0.05: ratio 0.5, filtered half way
    assert g.value == pytest.approx(0.75)
    g.started(1.05, 1.05 + 0.75 * 0.02)   # predicted with the gain: 0.015
    g.observe(1.05 + 0.01)                # moved 0.01 of the 0.02 unscaled: 0.5 again
    assert g.value == pytest.approx(0.625)
    g.started(2.0, 2.0 + 1e-3)            # too small a move to say anything
    g.observe(2.0)
    assert g.value == pytest.approx(0.625)


# two "lab arm" draws of the robustness campaign (seed 11): noise, masses and COMs off,
# viscous friction on every joint, Coulomb friction on q5 and a tool.  Index 1 (3.5 mN m,
# 0.36 kg) is stepped in; before friction was identified and stepped it ended 2.06 rad off
# q_B^d.  Index 18 (2.0 mN m, 0.30 kg): phase 2 finds the link at rest 0.29 rad off, where a
# step moves it ~2 mrad, and re-plans around where friction holds it; before, it stepped a
# few mrad a cycle and ended 0.25 rad off.
LAB_ARM = campaign_draw("lab arm", 1)
LAB_ARM_HELD = campaign_draw("lab arm", 18)


@pytest.mark.parametrize("draw", [LAB_ARM, LAB_ARM_HELD], ids=["stepped", "held"])
def test_a_lab_arm_draw_lands_and_stays_parked(draw):
    res = run_offline(load(CONFIG / "paper_puma600.yaml").updated(draw)).result
    assert res["fault"]["detected_joint"] == "joint_5"
    pk = res["parked"]
    assert res["recovered"], (pk, res["phase2"]["note"])
    assert pk["qB_max"] <= 2e-3 and pk["qB_dot_rms"] <= 5e-5 and pk["qA_max"] <= 1e-4
    assert (res["phase2"]["held_replans"] > 0) == (draw is LAB_ARM_HELD), res["phase2"]["note"]
