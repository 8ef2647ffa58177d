"""The law sends the free link into the gravity hold's reach where its own way in is a
crawl (a weak coupling at q_B^d) or none (too late for an excursion), and the hold, which
pushes either way, lands it (PredictiveLaw._send_to_capture); the hold takes over faster
links coming against the way the law's cycles brake near q_B^d (GravityHold.captures)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from campaign_draws import campaign_result
from ftc_core.phase2 import Phase2Config, PredictiveLaw, coupling_constants
from ftc_core.phase2.approach import HoldReach
from ftc_core.phase2.predictor import ContinuousCyclePredictor
from ftc_core.robot import Robot, wrap_angle

Q_D = np.array([0.09869343, 1.27701618, 0.29378015, np.pi / 2, 0.91031575, 0.61])
# a PUMA wrist's hold: taken over within 0.5 rad, at 0.1 rad/s coming the landing's way and
# 0.4 rad/s coming against it
REACH = HoldReach(0.5, 0.1, 0.4, shape=0.0, floor=0.2, a_full=0.5, speed=0.15, accel=0.5,
                  shortest=1.5, tail=4.0)


@pytest.fixture(scope="module")
def coupling():
    return coupling_constants(Robot(), Q_D, 4, 0)


class _Identified(ContinuousCyclePredictor):
    identified = True     # as after the coupling was identified from the motion


def _eta(law: PredictiveLaw, q1: float, w1: float) -> float:
    """By hand: coasting at w1 from q1 into the region (taken over at the first decision
    inside it, half a cycle's way in on average), then the hold's approach and tail."""
    T = law.cfg.T
    way = abs(float(wrap_angle(law.qB_d - q1)))
    into = way - REACH.capture_q + 0.5 * abs(w1) * T
    e_at = -math.copysign(REACH.capture_q - 0.5 * abs(w1) * T, w1)
    return into / abs(w1) + REACH.plan(e_at, w1).duration + REACH.tail


def _laws(coupling, settle_at: float) -> tuple[PredictiveLaw, PredictiveLaw]:
    """The law alone, and the law with the hold's reach, the coupling identified from the
    motion (the law sends a link only then)."""
    cfg = Phase2Config()
    plain, law = (PredictiveLaw(coupling, Q_D[4], cfg, _Identified(coupling, cfg.T),
                                settle_at=settle_at, deadline=settle_at + 5) for _ in range(2))
    law.set_capture(REACH)
    return plain, law


def test_a_link_coming_in_against_the_landing_too_late_to_go_round_coasts_into_the_hold(
        coupling):
    """1.2 rad short of q_B^d, coming in at 0.2 rad/s against the way the coupling brakes
    it there (s_a), 15 s before the settle time: the law alone reverses it to go the long
    way round at w_app (5.1 rad at 0.4 rad/s: back at q_B^d after 13.7 s, 1.3 s before the
    settle time, its landing still to come); with the hold's reach it coasts on into the
    region (0.8 rad at 0.2 rad/s, taken over 0.4 rad out) and the hold lands it after
    11.4 s."""
    plain, law = _laws(coupling, settle_at=15.0)
    s_a = law.s_a
    qB, wB = Q_D[4] + s_a * 1.2, -s_a * 0.2        # q_B^d ahead, moving toward it
    alone = plain.decide(0.0, qB, wB)[0]
    assert alone.kind == "cycle"
    assert plain.predict(qB, wB, alone.v_max)[1] * s_a > 0       # reversed: the long way
    assert law.decide(0.0, qB, wB)[0].kind == "coast"
    # by hand: 4 s to 0.4 rad out, then the hold's reference from (-0.4 s_a, 0.2 -s_a)
    ref = REACH.plan(s_a * 0.4, wB)
    eta = 0.8 / 0.2 + ref.duration + REACH.tail
    assert _eta(law, qB, wB) == pytest.approx(eta)
    long_way = law.cfg.T + (2 * math.pi - 1.2) / law.w_app
    assert eta == pytest.approx(11.44, abs=0.01) and long_way - eta > 2.0


def test_a_hand_over_that_lands_after_the_settle_time_but_before_the_parked_window_is_made(
        coupling):
    """The same link with the settle time 10 s off: the hold's landing (11.44 s) ends after
    it, and before the parked window (12 s: recovery's test), so the link is sent on into
    the hold; with the window 10.5 s off it is not (the law decides alone)."""
    for deadline, sent in ((15.0, True), (13.5, False)):
        cfg = Phase2Config()
        law = PredictiveLaw(coupling, Q_D[4], cfg, _Identified(coupling, cfg.T),
                            settle_at=10.0, deadline=deadline)
        law.set_capture(REACH)
        qB, wB = Q_D[4] + law.s_a * 1.2, -law.s_a * 0.2
        assert law.settle_at < _eta(law, qB, wB) < 12.0
        segs = law._send_to_capture(0.0, qB, wB)
        assert (segs is not None and segs[0].kind == "coast") if sent else segs is None


@pytest.mark.parametrize("off,w", [(1.2, 0.0), (-1.2, 0.2), (2.0, -0.2), (-2.0, 0.0)])
def test_with_time_for_an_excursion_and_a_strong_coupling_the_law_decides_alone(
        coupling, off, w):
    """A PUMA wrist's coupling (w_app at phase2.approach_velocity) with 30 s to the settle
    time: the law's own way in stands, decision for decision."""
    plain, law = _laws(coupling, settle_at=30.0)
    assert law.w_app >= law.cfg.approach_velocity
    qB = Q_D[4] + off
    assert law.decide(0.0, qB, w) == plain.decide(0.0, qB, w)


@pytest.mark.parametrize("arm, variation, index", [
    ("ur5", "tool mass", 7), ("ur5", "model masses 10 %", 12),
    ("panda", "model masses 10 %", 2)])
def test_campaign_draws_sent_into_the_holds_reach_are_parked(arm, variation, index):
    """Seed 11.  UR5 (w_app 0.01 rad/s at q_B^d), sent into the hold's reach: tool 7 was
    1.64 rad off at the settle time crawling at 0.062 rad/s, masses 12 0.50 rad off at
    0.019 rad/s.  Panda masses 2, taken over coming against the landing's way: the link
    passed q_B^d at 0.3 rad/s at 21 s (the hold's 0.1 rad/s capture let it by), too late
    for a turn, and ended 1.66 rad off."""
    res = campaign_result(arm, variation, index)
    note = res["phase2"]["note"]
    assert "gravity hold from" in note and "let go" not in note, note
    assert res["recovered"], (res["parked"], note)


@pytest.mark.parametrize("arm, variation, index", [
    ("ur5", "sensor noise 1e-6", 9), ("panda", "time and target", 9)])
def test_draws_handed_over_to_land_before_the_parked_window_are_parked(arm, variation, index):
    """Seed 13, links coming in against the landing's way too late to go round, whose
    hand-over the law judged against the settle time: the UR5's was left to the law's
    crawl (1.1 rad off at t_f), the Panda's sent the long way round (taken over at 28 s,
    it landed at 30.8 s, still swinging at 6.4e-5 rad/s rms in the parked window)."""
    res = campaign_result(arm, variation, index, seed=13)
    assert "gravity hold from" in res["phase2"]["note"], res["phase2"]["note"]
    assert res["recovered"], (res["parked"], res["phase2"]["note"])
