"""The gravity hold's approach reference (phase2/approach.py): bounded, starting on the link,
ending at rest on q_B^d, and a hold that tracks it lands sooner than its capped approach."""

from __future__ import annotations

import math

import numpy as np
import pytest

from campaign_draws import campaign_result
from ftc_core.phase2.approach import HoldReach, plan_approach, tilt_shape
from ftc_core.phase2.gravity_hold import GRAVITY_HOLD, GravityHold
from ftc_core.replan import plan_final_configuration
from ftc_core.robot import Robot

P_D = np.array([0.594, 0.288, -0.393])
Q_FAIL = np.array([-0.69, 0.01, 0.745, 0.655, 2.32, 0.61])
B = 4
ACTIVE = np.array([0, 1, 2, 3, 5])


def _profile(ref, n=2000):
    s = np.linspace(0.0, ref.duration, n)
    return s, np.array([ref.at(float(x)) for x in s])


@pytest.mark.parametrize("e0, w0", [(0.5, 0.0), (0.5, -0.1), (0.3, 0.1), (-0.2, 0.05),
                                    (0.003, 0.0024)])
def test_the_reference_starts_on_the_link_ends_at_rest_and_keeps_its_bounds(e0, w0):
    v_max, a_max = 0.15, 0.1
    ref = plan_approach(e0, w0, v_max, a_max, shortest=1.5)
    assert ref.at(0.0) == pytest.approx((e0, w0, 0.0), abs=1e-12)
    assert ref.at(ref.duration) == (0.0, 0.0, 0.0)
    assert np.allclose(ref.at(ref.duration * (1 - 1e-9)), 0.0, atol=1e-9)
    _, (r, rd, rdd) = _profile(ref)[0], _profile(ref)[1].T
    assert np.max(np.abs(rd)) <= max(v_max, abs(w0)) * 1.001
    assert np.max(np.abs(rdd)) <= a_max * 1.02            # checked on 62 samples
    inner = np.sign(r[1:-1][np.abs(r[1:-1]) > 1e-12])
    assert np.all(inner == inner[0])                       # never past q_B^d before its end
    assert ref.duration >= 1.5
    # the shortest that fits: 5 % shorter breaks a bound or crosses q_B^d
    if ref.duration > 1.5 * 1.05:
        shorter = plan_approach(e0, w0, v_max, a_max, shortest=1.5, longest=ref.duration / 1.05)
        _, prof = _profile(shorter)
        r2, rd2, rdd2 = prof.T
        side = np.sign(r2[1:-1][np.abs(r2[1:-1]) > 1e-12])
        assert (np.max(np.abs(rd2)) > max(v_max, abs(w0)) or np.max(np.abs(rdd2)) > a_max * 0.99
                or np.any(side != side[0]))


def test_a_link_too_fast_to_stop_short_crosses_q_B_d_once():
    fast = plan_approach(0.01, -0.4, 0.15, 0.1, shortest=1.5)     # stops 0.8 rad on
    _, prof = _profile(fast)
    r = prof[:, 0]
    sides = np.sign(r[1:-1][np.abs(r[1:-1]) > 1e-12])
    assert int(np.sum(sides[1:] != sides[:-1])) == 1
    assert np.max(np.abs(prof[:, 2])) <= 0.1 * 1.02


def test_the_hold_tracking_its_approach_lands_sooner_than_its_capped_approach():
    """The hold's own law (M_BB q_ddot_B = -u, the response measured 1) from 0.4 rad off at
    rest: tracking the reference it lands (1e-4 rad, 5e-5 rad/s) within 1 s of the
    reference's end (5.1 s) and passes q_B^d by at most 5 % of phase2.tol_q (1.2e-5 rad);
    regulating to q_B^d with its error capped (the approach at bandwidth x approach_error)
    it lands at 10.4 s."""
    robot = Robot()
    q_d = plan_final_configuration(robot, P_D, B, Q_FAIL).q_desired
    h = 0.001

    def land(track: bool):
        g = GravityHold(robot, q_d, B, ACTIVE, h)
        g.response = 1.0
        e, v = 0.4, 0.0
        ref = g._plan_approach(0.0, float(q_d[B]) + e, v)
        lowest, landed = e, None
        for k in range(int(30 / h)):
            t = k * h
            u = g._pid(float(q_d[B]) + e, v, ref.at(t) if track else (0.0, 0.0, 0.0))
            u = min(max(u / g._k(float(q_d[B]) + e), -g.u_max), g.u_max) * g._k(
                float(q_d[B]) + e)
            v += -u / g.m_bb * h
            e += v * h
            lowest = min(lowest, e)
            if abs(e) > 1e-4 or abs(v) > 5e-5:
                landed = None
            elif landed is None:
                landed = t
        return landed, lowest, ref.duration

    tracked, low, duration = land(True)
    capped, _, _ = land(False)
    assert tracked is not None and capped is not None
    assert tracked <= duration + 1.0, (tracked, duration)
    assert low > -0.05 * 5e-4
    assert capped - tracked > 2.0, (capped, tracked)
    assert duration >= 3.0 / GRAVITY_HOLD.bandwidth


@pytest.mark.parametrize("arm, index", [("ur5", 0), ("panda", 2)])
def test_a_noisy_draw_the_hold_takes_late_is_parked(arm, index, monkeypatch):
    """Seed 11, sensor noise 1e-6 rad / 1e-5 rad/s: the hold takes the link at 24-26 s; its
    capped approach (1.5 rad/s x 0.03 rad) and the triple pole's tail landed it at 33.8 s
    (UR5 0) and 33.6 s (Panda 2), after the parked window began.  (Without the law's braking
    cycles started after a part-period coast, which bring the Panda's link to the hold at
    14 s, and its coast on where a reversal would leave a crawl, at 18.85 s.)"""
    from ftc_core.phase2 import laws
    monkeypatch.setattr(laws.PredictiveLaw, "_brake_later", lambda self, *a: None)
    monkeypatch.setattr(laws.PredictiveLaw, "_turns_to_a_crawl", lambda self, *a: False)
    res = campaign_result(arm, "sensor noise 1e-6", index)
    note = res["phase2"]["note"]
    assert "gravity hold from 2" in note, note
    assert res["recovered"], (res["parked"], note)


def test_an_approach_against_friction_the_model_does_not_know_lands_on_q_A_d():
    """UR5 lab arm (seed 11, draw 13: Coulomb friction on wrist_2): the link lags its
    reference while it slides; an integral that ran meanwhile wound up, passed q_B^d by
    2.6e-3 rad where friction held it, and tilted the held joints 0.02 rad off q_A^d."""
    res = campaign_result("ur5", "lab arm", 13)
    note = res["phase2"]["note"]
    assert res["recovered"], (res["parked"], note)
    assert res["parked"]["qA_max"] < 1e-4 and "left to friction" in note


def test_a_link_braked_from_moving_away_is_judged_from_where_its_approach_began():
    """UR5, seed 11, time and target draw 10: the hold took the link 0.32 rad out and moving
    away at 0.17 rad/s, braked it at the tilt limit to rest 0.48 rad out and tracked its
    approach from there; judged from where it was taken, the link was still 90 % of that
    error 5 s later, and the hold gave up on it as held by friction (there is none)."""
    res = campaign_result("ur5", "time and target", 10)
    note = res["phase2"]["note"]
    assert "friction holds it" not in note, note
    assert res["recovered"], (res["parked"], note)


def test_a_reference_s_way_left_is_its_path_length():
    """|e0| for a reference that comes straight in; past q_B^d and back, twice the way
    past added (a link braked from 0.4 rad/s 0.01 rad out stops ~0.8 rad on)."""
    straight = plan_approach(0.4, 0.0, 0.15, 0.1, shortest=1.5)
    assert straight.way_left(0.0) == pytest.approx(0.4, rel=1e-3)
    assert straight.way_left(straight.duration) == 0.0
    fast = plan_approach(0.01, -0.4, 0.15, 0.1, shortest=1.5)
    _, prof = _profile(fast)
    past = -float(np.min(prof[:, 0]))
    assert past > 0.3
    assert fast.way_left(0.0) == pytest.approx(0.01 + 2 * past, rel=1e-3)


def test_a_hold_tracking_a_reference_that_passes_q_B_d_is_not_judged_stalled():
    """The link following its approach exactly past q_B^d and back is farther from it
    5 s on than where it was taken (the check on |q_B - q_B^d| alone gave such a UR5 hold
    up as held by friction, 0.3 rad off, with no friction in the draw); a link that does
    not move while its reference does is judged held."""
    robot = Robot()
    q_d = plan_final_configuration(robot, P_D, B, Q_FAIL).q_desired

    def hold(follow: bool) -> GravityHold:
        g = GravityHold(robot, q_d, B, ACTIVE, 0.01)
        g.engage(0.0)
        g.response = 0.2                         # a weak tilt: a long way past and back
        e0, w0 = -0.05, 0.2
        g._ref = (0.0, g._plan_approach(0.0, g.qB_d + e0, w0))
        assert g._ref[1].duration > 8.0
        g._measured_at = (0.0, g._to_go(0.0, g.qB_d + e0))
        for t in np.arange(0.0, 8.0, 0.01):
            r = g._ref[1].at(float(t))[0] if follow else e0
            g.check_progress(float(t), g.qB_d + r)
        return g
    tracked = hold(True)
    assert abs(tracked._ref[1].at(5.0)[0]) > 0.05      # |e| grew past where it was taken
    assert not tracked.failed, tracked.failed
    assert "friction holds it" in hold(False).failed


def test_the_holds_reach_is_shorter_past_its_tilt_response_s_zero():
    """The tilt's response k(e) = cos e + shape sin e crosses zero at e = -atan(1 / shape)
    (shape 4.25: -0.232 rad); planned across it, the approach's acceleration is bounded at
    each point by 0.5 a_full max(|k|, floor) there, so from 0.4 rad on that side it takes
    longer than from 0.4 rad on the other -- but not as long as with the floor's bound on
    its whole way (a quintic from rest accelerates least mid-way, where it crosses the
    zero)."""
    reach = HoldReach(0.5, 0.1, 0.4, shape=4.25, floor=0.2, a_full=0.28, speed=0.15,
                      accel=0.5, shortest=1.5, tail=4.0)
    assert tilt_shape(-math.atan(1 / 4.25) + 1e-3, 4.25, 0.2) == pytest.approx(0.2)
    weak, strong = reach.plan(-0.4, 0.0), reach.plan(0.4, 0.0).duration

    def bound(e):
        return 0.5 * 0.28 * max(abs(math.cos(e) + 4.25 * math.sin(e)), 0.2)
    # within the bound at every point of its way (checked finer than it was planned), and
    # the shortest such quintic: 5 % shorter, one exceeds it somewhere
    for ref, ok in ((weak, True), (plan_approach(-0.4, 0.0, 0.15, reach.accel_bound,
                                                 shortest=weak.duration / 1.05,
                                                 longest=weak.duration / 1.05), False)):
        samples = [ref.at(s) for s in np.linspace(0.0, ref.duration, 2001)]
        assert all(abs(a) <= bound(r) * 1.01 for r, _, a in samples) is ok
    # a quintic from rest: peak acceleration 5.77 |e0| / D^2; with the floor's bound on its
    # whole way it would take 9.1 s
    floor_only = math.sqrt(5.7735 * 0.4 / (0.5 * 0.28 * 0.2))
    assert strong < weak.duration < 0.8 * floor_only
    # on the strong side the speed binds: peak speed 1.875 |e0| / D within 0.15
    assert strong == pytest.approx(1.875 * 0.4 / 0.15, rel=0.06)
    assert reach.landing_time(0.4, 0.0) == pytest.approx(strong + 4.0)
