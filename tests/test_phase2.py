"""Phase-2 science: cyclic profile, Appendix II constants, the eq. 32 finding, the laws."""

import math

import numpy as np
import pytest

from ftc_core.phase2 import (Coupling, PaperLaw, Phase2Config, PredictiveLaw, coupling_constants,
                             cycle_map_2r, eq32_delta)
from ftc_core.phase2.approach import HoldReach
from ftc_core.phase2.predictor import ContinuousCyclePredictor
from ftc_core.profiles import CYCLE_PATTERN, Phase2Segment, cyclic_profile
from ftc_core.robot import Robot, wrap_angle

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
    assert r["recovered"], r["errors"]      # ... and the landing used it


def _after(law, qB, wB):
    """The law's decision at (q_B, qdot_B) and the predicted state after its first cycle
    (or its coast of one period)."""
    segs = law.decide(0.0, qB, wB)
    drive = [s for s in segs if s.v_max > 0]
    q1, w1 = law.predict(qB, wB, drive[0].v_max, drive[0].t0) if drive else \
        law.predict(qB, wB, 0.0)
    return segs, float(wrap_angle(q1 - law.qB_d)), w1


# (q_B - q_B^d along the approach, |qdot_B|) where the law alone leaves the link past the
# target, on the side it cannot be landed from: coasting on at 0.6 rad/s 0.2 rad before it,
# a cycle that slows 0.8 rad/s only to w_app, a link just past it moving away
PAST_TARGET = [(0.20, 0.60), (0.30, 0.80), (-0.11, 0.40), (-0.05, 0.30)]


def _reach(capture_q: float, capture_w: float) -> HoldReach:
    """A gravity hold's reach with the capture region given (its approach: a PUMA wrist's)."""
    return HoldReach(capture_q, capture_w, capture_w, shape=0.0, floor=0.2, a_full=0.5, speed=0.15,
                     accel=0.5, shortest=1.5, tail=4.0)


@pytest.mark.parametrize("ahead,speed", PAST_TARGET)
def test_predictive_law_brakes_into_the_gravity_holds_reach(coupling, ahead, speed):
    cap = _reach(0.5, 0.1)
    plain = PredictiveLaw(coupling, Q_D[4], Phase2Config())
    qB, wB = Q_D[4] - plain.s_a * ahead, plain.s_a * speed
    segs, e1, _ = _after(plain, qB, wB)
    assert "landing" not in [s.kind for s in segs] and e1 * plain.s_a > 0   # past it
    law = PredictiveLaw(coupling, Q_D[4], Phase2Config())
    law.capture = cap
    segs, e1, w1 = _after(law, qB, wB)
    assert [s.kind for s in segs] == ["braking"]
    tn = law.tuning
    assert abs(e1) < tn.capture_margin_q * cap.capture_q and \
        abs(w1) < tn.capture_margin_w * cap.capture_w


def test_where_the_law_has_a_way_in_the_hold_does_not_change_it(coupling):
    """0.42 rad before the target at 0.6 rad/s the law slows the link to a landable speed
    short of the target: faster than the hold's ~0.03 rad/s approach, so it stays."""
    plain = PredictiveLaw(coupling, Q_D[4], Phase2Config())
    law = PredictiveLaw(coupling, Q_D[4], Phase2Config())
    law.capture = _reach(0.5, 0.1)
    qB, wB = Q_D[4] - law.s_a * 0.42, law.s_a * 0.6
    assert law.decide(0.0, qB, wB) == plain.decide(0.0, qB, wB)
    assert _after(law, qB, wB)[1] * law.s_a < 0                 # short of the target


def test_a_slow_link_far_from_the_target_speeds_up_first(coupling):
    """0.23 rad/s with 4.95 rad to go (a quantized draw's reversal undershot w_app = 0.4):
    coasting on takes 21.5 s; one cycle up to w_app and a coast take 13.4 s."""
    law = PredictiveLaw(coupling, Q_D[4], Phase2Config())
    far = Q_D[4] + law.s_a * (2 * math.pi - 4.95)
    segs, _, w1 = _after(law, far, law.s_a * 0.23)
    assert [s.kind for s in segs] == ["cycle"] and w1 == pytest.approx(law.s_a * law.w_app,
                                                                       rel=1e-6)
    # 1 rad to go: one cycle saves less than speed_up_saving_cycles; it coasts on
    near = Q_D[4] - law.s_a * 1.0
    segs, _, w1 = _after(law, near, law.s_a * 0.23)
    assert all(s.v_max == 0 for s in segs[:1]) and w1 == pytest.approx(law.s_a * 0.23)


def test_the_long_way_round_is_crossed_at_the_transit_speed(coupling):
    """A link 1 rad past the target at w_app = 0.4 rad/s, moving the way it can be landed:
    5.28 rad the long way round, 13.2 s of coasting.  With the coupling identified the law
    crosses it at the fastest speed one cycle brakes back to w_app near the target (where
    the coupling brakes that way) with a cycle at w_app left before it: not 1, 0.9 or 0.8
    rad/s here, 0.7.  By hand (T = 1 s, braked within 0.7 + 4 * 0.4 = 2.3 rad of the
    target): a cycle up to 0.7 (0.55 rad), 2.43 s across, a cycle back to 0.4 (0.55 rad),
    1.75 rad at w_app: 9.8 s, 3.4 s sooner.  Not before the coupling is identified, and not
    just past the target, where the coupling brakes."""
    def law(identified):
        out = PredictiveLaw(coupling, Q_D[4], Phase2Config())
        out.predict.identified = identified
        return out
    w_app, s_a = law(True).w_app, law(True).s_a
    assert w_app == pytest.approx(0.4) and law(True).w_transit == pytest.approx(1.0)
    assert [law(True)._brakes_from(w) for w in (1.0, 0.9, 0.8, 0.7)] == [False] * 3 + [True]
    past = Q_D[4] + s_a * 1.0
    segs, _, w1 = _after(law(False), past, s_a * w_app)
    assert [s.kind for s in segs] == ["coast"] and w1 == pytest.approx(s_a * w_app)
    segs, _, _ = _after(law(True), Q_D[4] + s_a * 0.1, s_a * w_app)
    assert [s.kind for s in segs] == ["coast"]
    segs, _, w1 = _after(law(True), past, s_a * w_app)
    assert [s.kind for s in segs] == ["cycle"] and w1 == pytest.approx(s_a * 0.7, rel=1e-6)
    # across: 3 rad to go at 0.7 rad/s coasts on; within the way, a coast timed so that
    # the braking cycle after it leaves the link at w_app a cycle's way short of the target
    segs, _, w1 = _after(law(True), Q_D[4] - s_a * 3.0, s_a * 0.7)
    assert [s.kind for s in segs] == ["coast"] and w1 == pytest.approx(s_a * 0.7)
    for ahead in (2.3, 2.0, 1.5, 1.0):
        segs, e1, w1 = _after(law(True), Q_D[4] - s_a * ahead, s_a * 0.7)
        assert [s.kind for s in segs][-1] == "cycle" and len(segs) <= 2, ahead
        assert w1 == pytest.approx(s_a * w_app, rel=1e-6), ahead
        assert -e1 * s_a >= w_app * 1.0, (ahead, e1)


def test_a_reversal_left_slow_the_long_way_round_is_sped_up_and_lands(paper_params):
    """A joint-6 campaign draw (seed 11, #8; a 0.5 kg tool 5 cm off the axis): its second
    reversal left the link at 0.26 rad/s, 5 rad the long way round; coasting on it landed at
    ~27 s and was still at 8.7e-5 rad/s at t_f.  Sped up to w_app first, it lands by ~20 s."""
    from ftc_core.scenario import run_offline
    out = run_offline(paper_params.updated({
        "fault.joint": 6, "fault.time": 2.42, "robot.tool_com": [0.05, 0.0, 0.1],
        "robot.tool_mass": 0.5, "scenario.p_desired": [0.207704, 0.21547, -0.847328]}))
    r = out.result
    assert r["recovered"], r["errors"]
    ctl = out.controller
    # the law knew where the gravity hold would take over
    reach = ctl.law.capture
    held = ctl.gravity_hold.reach()
    assert (reach.capture_q, reach.capture_w) == (held.capture_q, held.capture_w)


def test_settling_does_not_gamble_on_an_unmeasured_cycle(coupling):
    """Never worse: a masses-and-COM draw (seed 13) coasted all of phase 2 at 2.3e-3 rad/s
    (no cycle helped); the first cycle of its phase 2, a braking one at the settle time,
    left it at 4.3e-2 rad/s.  With no cycle measured the law leaves a link alone that is no
    faster than phase 2 found it, and brakes one that is faster."""
    law = PredictiveLaw(coupling, Q_D[4], Phase2Config(), settle_at=0.0)
    assert law.decide(0.0, Q_D[4] + 1.2, 0.002)[0].v_max == 0.0
    assert "no cycle driven in phase 2" in law.note
    assert law.decide(1.0, Q_D[4] + 1.2, 0.003)[0].kind == "braking"


class _Identified(ContinuousCyclePredictor):
    identified = True     # as after the coupling was identified from the motion


def test_cycles_that_sped_a_fast_link_up_are_not_driven_again_at_that_speed(coupling):
    """Never worse: a joint-6 wrist (seed 13) was sped from 7.3 to 14.6 rad/s by twelve
    cycles each predicted to slow it (10.5 rad/s at t_f).  After two in a row with the
    coupling identified, no cycle meant to slow the link is driven from 0.9 of the slowest
    speed they began at; below that the law drives them again."""
    cfg = Phase2Config()
    law = PredictiveLaw(coupling, Q_D[4], cfg, predictor=_Identified(coupling, cfg.T))
    qB, fast = Q_D[4] + 1.0, -law.s_a * 3.0
    segs = law.decide(0.0, qB, fast)
    assert segs[0].v_max > 0 and abs(law.predict(qB, fast, segs[0].v_max)[1]) < abs(fast)
    assert law.decide(1.1, qB, 1.1 * fast)[0].v_max > 0        # one: still driven
    assert [s.v_max for s in law.decide(2.2, qB, 1.2 * fast)] == [0.0]
    assert "2 cycles in a row meant to slow the free link sped it up" in law.note
    assert law.decide(3.2, qB, 0.85 * fast)[0].v_max > 0       # below 0.9 x 3 rad/s
    # with the model's coupling (not identified: under COM error the first cycles often do
    # this, and the identification puts it right) the law goes on
    law = PredictiveLaw(coupling, Q_D[4], cfg)
    law.decide(0.0, qB, fast)
    law.decide(1.1, qB, 1.1 * fast)
    assert law.decide(2.2, qB, 1.2 * fast)[0].v_max > 0 and "sped" not in law.note


def test_a_panda_link_reversed_to_a_crawl_crosses_the_way_round_in_time():
    """Panda campaign (seed 11), time and target, draw 1: a cycle reversed the link to
    0.076 rad/s, 4.5 rad the long way from q_B^d, at 18.5 s.  The transit at 0.9 rad/s
    comes in by the settle time, but the law judged the speed-up late by the way in at
    w_app (0.4 rad/s: 30.8 s) and coasted to t_f, 2.6 rad off."""
    import os
    from campaign_draws import campaign_draw
    from ftc_core.params import load
    from ftc_core.scenario import run_offline
    root = os.path.join(os.path.dirname(__file__), "..")
    draw = campaign_draw("time and target", 1, spec_path=os.path.join(
        root, "config", "campaigns", "panda.yaml"))
    res = run_offline(load(os.path.join(root, "config", "panda.yaml")).updated(draw)).result
    assert res["recovered"], (res["parked"], res["phase2"]["note"])


def test_a_fast_link_no_cycle_slows_now_is_braked_by_one_started_later(coupling):
    """A PUMA wrist link at 2 rad/s the wrong way turns a third of a turn a cycle: met at
    decisions a cycle apart it is seen at three angles only, and where no cycle started
    there slows it the law used to coast on (a Panda wrist coasted at 2.07 rad/s for 14 s).
    At every such angle of a 24-angle grid (9 of them) a cycle started after a coast of a
    fraction of T slows it, and the law drives that one: a coast, then the braking cycle
    it predicts to bring qdot_B closer to w_app the landing's way -- from phase 2's second
    decision on (at its first no coast of the link has been measured yet)."""
    cfg = Phase2Config()
    law = PredictiveLaw(coupling, Q_D[4], cfg, predictor=_Identified(coupling, cfg.T),
                        settle_at=30.0, deadline=35.0)
    w_goal, fast = law.s_a * law.w_app, -law.s_a * 2.0
    stuck = [qB for qB in np.linspace(-math.pi, math.pi, 24, endpoint=False)
             if law.solve_velocity(qB, fast, w_goal) is None]
    assert len(stuck) >= 6
    for qB in stuck:
        plan = law._brake_later(0.0, qB, fast, w_goal)
        assert plan is not None, qB
        coast, brake = plan
        assert coast.kind == "coast" and brake.kind == "braking"
        assert brake.t0 == coast.t1 < cfg.T
        assert abs(law.predict(qB, fast, brake.v_max, coast.t1)[1] - w_goal) < \
            abs(fast - w_goal)
        law.decisions_made = 0       # phase 2's first decision: coast and measure first
        assert law._decide_alone(0.0, qB, fast) == [Phase2Segment(0.0, cfg.T, 0.0, "coast")]
        law.decisions_made = 1
        assert law._decide_alone(0.0, qB, fast) == plan


def test_a_panda_link_spinning_where_no_cycle_brakes_it_now_is_braked_and_lands():
    """Panda campaign (seed 13), tool mass, draw 8: the link left phase 1 at 2.10 rad/s,
    and every decision met it at one of three angles where no cycle then slowed it: it
    coasted at 2.09 rad/s to t_f.  Cycles started after a coast of part of a period brake
    it, and it lands."""
    from campaign_draws import campaign_result
    res = campaign_result("panda", "tool mass", 8, seed=13)
    assert res["recovered"], (res["parked"], res["phase2"]["note"])


def test_a_fast_link_met_at_phase_2s_first_decision_is_measured_before_a_later_brake():
    """UR5 campaign (seed 13), Coulomb friction on wrist_2, draw 12: the link left phase 1
    at 1.39 rad/s just past q_B^d.  Braked by a cycle started after a part-period coast at
    that first decision it came to rest under the friction 2.75 rad out, where no friction
    step moved it (2.7 rad off at t_f); coasted and measured first, it is stepped in and
    lands."""
    from campaign_draws import campaign_result
    res = campaign_result("ur5", "coulomb friction on the failed joint", 12, seed=13)
    assert res["recovered"], (res["parked"], res["phase2"]["note"])


def test_a_reversal_that_would_leave_the_link_crawling_the_other_way_is_not_driven(
        coupling, monkeypatch):
    """A link going the wrong way (the coupling at q_B^d cannot land it from there) is
    turned round toward w_app the landing's way; where the cycle that does it best would
    leave it crawling the other way with more than half a turn to go, the crawl rule's next
    decision sends it back the way the coupling pushes, and the two undo each other.  At
    every such state of a grid on the PUMA coupling the law coasts on instead; with the
    check off it drives that cycle."""
    cfg = Phase2Config()
    law = PredictiveLaw(coupling, Q_D[4], cfg, predictor=_Identified(coupling, cfg.T),
                        settle_at=30.0, deadline=35.0)
    law.decisions_made = 1
    crawl, w_goal = law.tuning.crawl_fraction * law.w_app, law.s_a * law.w_app
    cases = []
    for w in (0.25, 0.3, 0.4, 0.6):
        for qB in np.linspace(-math.pi, math.pi, 48, endpoint=False):
            wB = -law.s_a * w
            v = law.solve_velocity(qB, wB, w_goal)
            if v is None or v <= 0:
                continue
            q1, w1 = law.predict(qB, wB, v)
            if w1 * wB < 0 and abs(w1) < crawl and abs(law._target_ahead(q1, w1) - q1) > math.pi:
                cases.append((qB, wB, v))
    assert len(cases) >= 3
    for qB, wB, _ in cases:
        assert law._decide_alone(0.0, qB, wB) == [Phase2Segment(0.0, cfg.T, 0.0, "coast")]
    monkeypatch.setattr(PredictiveLaw, "_turns_to_a_crawl", lambda self, *a: False)
    for qB, wB, v in cases:
        assert law._decide_alone(0.0, qB, wB) == [Phase2Segment(0.0, cfg.T, v, "cycle")]


def test_a_panda_link_turned_round_into_a_crawl_coasts_on_and_lands():
    """Panda campaign (seed 13), sensor noise, draw 13: at 10 s the link went -0.26 rad/s,
    2.2 rad from q_B^d the way the coupling cannot land it; a cycle turned it to +0.14, the
    next sent it back to -0.33, a third left it at -0.007 rad/s, and it crawled 2.3 rad off
    to t_f.  Coasting on, it is taken by the gravity hold and lands."""
    from campaign_draws import campaign_result
    res = campaign_result("panda", "sensor noise 1e-6", 13, seed=13)
    assert "gravity hold from" in res["phase2"]["note"]
    assert res["recovered"], (res["parked"], res["phase2"]["note"])
