"""A free link that friction holds (issue 10, Coulomb friction): the re-plan around it, the
transfer's timing, the watch that finds it held, and a Coulomb run that lands."""

from __future__ import annotations

import os

import numpy as np
import pytest

from ftc_core import build
from ftc_core.params import load
from ftc_core.phase2.held import HELD, HoldWatch, torque_demand, transfer_duration
from ftc_core.profiles import quintic_shape
from ftc_core.replan import UnreachableTarget, plan_final_configuration, plan_held_configuration
from ftc_core.robot import Robot
from ftc_core.scenario import run_offline

P_D = np.array([0.594, 0.288, -0.393])
Q_FAIL = np.array([-0.69, 0.01, 0.745, 0.655, 2.32, 0.61])
B = 4


@pytest.fixture(scope="module")
def robot():
    return Robot()


@pytest.fixture(scope="module")
def stuck(robot):
    """The paper's q^d with the free link held 1.2 rad away from q_B^d (and past its limit,
    where a swinging link can end): the paper's q^d then misses p^d."""
    q = plan_final_configuration(robot, P_D, B, Q_FAIL).q_desired.copy()
    q[B] += 1.2
    return q


def test_a_held_link_gets_a_plan_that_reaches_the_target_with_no_gravity_on_it(robot, stuck):
    assert np.linalg.norm(robot.fk(stuck) - P_D) > 0.05           # the old q^d misses now
    plan = plan_held_configuration(robot, P_D, B, stuck)
    q = plan.q_desired
    assert q[B] == stuck[B]                                       # the link stays where it is
    assert np.linalg.norm(robot.fk(q) - P_D) <= 1e-10
    assert abs(robot.gravity(q)[B]) <= 1e-9 * 0.03                # 0.03 N m: its full weight
    others = [j for j in range(6) if j != B]
    assert np.all(q[others] >= robot.lower[others]) and np.all(q[others] <= robot.upper[others])
    # the nearest: no other start found one closer
    assert plan.candidates >= 1


def test_a_held_plan_refuses_a_target_out_of_reach(robot, stuck):
    with pytest.raises(UnreachableTarget, match="not reached with joint_5 held at"):
        plan_held_configuration(robot, np.array([1.5, 0.0, 0.0]), B, stuck)


def _peak_demand(robot, q0, q1, D, n=201):
    dq = q1 - q0
    peak = 0.0
    for tau in np.linspace(0, 1, n):
        s, ds, dds = quintic_shape(float(tau))
        peak = max(peak, abs(torque_demand(robot, q0 + s * dq, ds / D * dq, dds / D**2 * dq, B)))
    return peak


def test_the_transfer_keeps_the_demand_on_the_held_link_within_what_is_allowed(robot, stuck):
    q1 = plan_held_configuration(robot, P_D, B, stuck).q_desired
    allowed = 2e-4
    tr = transfer_duration(robot, stuck, q1, B, allowed)
    assert tr is not None and tr.duration >= HELD.min_duration
    # checked on a 5x denser grid than the one it was timed on
    assert _peak_demand(robot, stuck, q1, tr.duration) <= allowed
    # and it is not needlessly slow: at half the duration the demand is over
    assert _peak_demand(robot, stuck, q1, tr.duration / 2) > allowed
    # a demand below the gravity the straight path puts on the link has no duration
    if tr.peak_gravity > 0:
        assert transfer_duration(robot, stuck, q1, B, 0.5 * tr.peak_gravity) is None


def test_the_watch_counts_what_the_link_withstood_while_held():
    w = HoldWatch(velocity_std=0.0)
    assert not w.held_after(0.0)                   # no cycle driven yet
    w.cycle_started(0.4)
    # held, held, slipping, slipping, held (stopped again), held; then a free link turning
    # round: one sample near zero between fast ones is not held
    for demand, vel in [(1e-3, 0.0), (3e-3, 1e-6), (5e-3, 0.5), (6e-3, 0.2), (2e-3, 0.0),
                        (4e-3, 0.0), (9e-3, 0.3), (9e-3, 1e-5), (9e-3, -0.3)]:
        w.driven_sample(vel, lambda d=demand: d)
    assert w.withstood == 4e-3
    assert w.held_after(1e-6)                      # at rest where 0.4 rad/s was predicted
    w.cycle_started(0.4)
    assert not w.held_after(0.3)                   # it moves: not held
    w.cycle_started(1e-3)
    assert not w.held_after(0.0)                   # predicted to stay slow: says nothing
    # sensor noise raises the rest band: 1e-4 rad/s of it puts rest at 5e-4
    assert HoldWatch(velocity_std=1e-4).rest == pytest.approx(5e-4)


COULOMB = {"fault.time": 2.17, "robot.viscous": [0, 0, 0, 0, 3.4e-05, 0],
           "robot.coulomb": [0, 0, 0, 0, 0.0188, 0],
           "detector.thresholds": [0.05, 0.05, 0.05, 0.01, 0.03, 0.001],
           "scenario.p_desired": [0.603572, 0.131888, -0.404263]}    # the whole 35 s


def test_a_link_held_by_coulomb_friction_is_recovered_by_a_replan_around_it(paper_params):
    """A robustness-campaign draw (Coulomb 0.0188 N m on joint 5): phase 2's cycles cannot
    walk a link that stops within milliseconds of each; re-planned around it, it lands."""
    p = paper_params.updated(COULOMB)
    out = run_offline(p)
    r = out.result
    assert r["recovered"], (r["errors"], r["phase2"]["note"])
    assert out.controller.held_replans >= 1
    assert "held by friction" in r["phase2"]["note"]
    qd = np.array(r["q_desired"])
    model = build.model_robot(p)
    assert abs(model.gravity(qd)[B]) < 1e-9                # the plan's own promise
    assert r["errors"]["p_mm"] <= 0.5 and r["errors"]["qA"] <= 1e-4
    # landed, the link stays held at q_B^d
    k = np.searchsorted(out.traj.t, out.controller.landed_at)
    assert np.max(np.abs(out.traj.q[k:, B] - qd[B])) <= 2e-3


def test_the_replan_around_a_held_link_is_computed_beside_the_loop(paper_params, monkeypatch):
    """Realtime computes that re-plan (0.2-0.4 s) in the worker process, not in the control
    step: the step holds the actuated joints (and the held link with them) until it is in,
    then starts the transfer.  Offline, control.replan_latency plays the worker: the plan
    lands 0.3 s after it was asked, and the draw still lands and stays held."""
    import ftc_core.controller as controller

    def in_the_step(*_a, **_k):
        raise AssertionError("re-planned around the held link in the control step")
    monkeypatch.setattr(controller, "plan_held_configuration", in_the_step)
    p = paper_params.updated({**COULOMB, "control.replan_latency": 0.3})
    out = run_offline(p)
    r = out.result
    assert r["recovered"] and out.controller.held_replans == 1, r["phase2"]["note"]
    ph, t = np.array(out.traj.phase), out.traj.t
    waiting = t[ph == "phase2 cycle 1 (held: re-planning)"]
    transfer = t[ph == "phase2 cycle 1 (transfer)"]
    assert len(waiting) == 30 and transfer[0] == pytest.approx(waiting[-1] + 0.01), \
        (waiting[:1], waiting[-1:], transfer[:1])
    k0, k1 = np.searchsorted(t, [waiting[0], transfer[0]])
    # held meanwhile: the actuated joints still (no more than the hold's settling)
    act = [0, 1, 2, 3, 5]
    assert np.max(np.abs(out.traj.q[k0:k1][:, act] - out.traj.q[k0][act])) < 1e-4
    assert np.max(np.abs(out.traj.q[k0:k1, B] - out.traj.q[k0, B])) < 1e-9   # the link held
    assert abs(r["errors"]["qB"]) <= 2e-3 and r["errors"]["p_mm"] <= 0.5


# the configuration a robustness draw's wrist was held in (seed 12, Coulomb 13: 0.0178 N m),
# where no configuration with the link held there reaches p^d inside the limits
HELD_Q = np.array([0.234, 1.22, 0.351, 1.571, 1.917, 0.664])


def test_a_cycles_demand_on_a_held_link_is_eq_1_along_it(robot):
    """With the driver alone on Fig. 3's profile, the demand at each sample is row B of
    M qdd + C qdot + g there; at rest it is the gravity torque."""
    from ftc_core.phase2.held import cycle_demand
    from ftc_core.profiles import cyclic_profile
    d = cycle_demand(robot, HELD_Q, B, 1, 1.5, 1.0, samples=64)
    by_hand = 0.0
    for s in (np.arange(64) + 0.5) / 64:
        x, vel, acc = cyclic_profile(s, 1.5, 1.0)
        q, v, a = HELD_Q.copy(), np.zeros(6), np.zeros(6)
        q[1] += x
        v[1], a[1] = vel, acc
        by_hand = max(by_hand, abs(robot.mass_matrix(q)[B] @ a + robot.nle(q, v)[B]))
    assert d == pytest.approx(by_hand, rel=1e-12)
    assert cycle_demand(robot, HELD_Q, B, 1, 0.0, 1.0) == pytest.approx(
        abs(robot.gravity(HELD_Q)[B]), abs=1e-12)


def test_a_nudge_takes_the_gentlest_cycle_that_out_pulls_the_friction(robot):
    """Phase 2's driver (joint_1) at full speed and T demands 0.0136 N m of a link that
    withstood 0.0137: the nudge takes a joint and period that demand 1.5 x that, within the
    drivers' effort limits, and nothing gentler (a longer period) would."""
    from ftc_core.phase2.held import cycle_demand, nudge_cycle
    active = [0, 1, 2, 3, 5]
    withstood = 0.0137
    assert cycle_demand(robot, HELD_Q, B, 0, 1.5, 1.0) < HELD.nudge_margin * withstood
    n = nudge_cycle(robot, HELD_Q, B, active, 1.5, 1.0, withstood)
    d, T = n.driver, n.period
    assert n.enough and n.demand == pytest.approx(cycle_demand(robot, HELD_Q, B, d, 1.5, T))
    assert cycle_demand(robot, HELD_Q, B, d, 1.5, T) >= HELD.nudge_margin * withstood
    M = robot.mass_matrix(HELD_Q)
    assert M[d, d] * 8 * 1.5 / T <= HELD.nudge_torque_fraction * robot.effort_limit[d]
    longer = [f for f in HELD.nudge_periods if f > T]
    assert all(cycle_demand(robot, HELD_Q, B, j, 1.5, f) < HELD.nudge_margin * withstood
               for f in longer for j in active
               if M[j, j] * 8 * 1.5 / f <= HELD.nudge_torque_fraction * robot.effort_limit[j])


def test_a_link_held_where_no_replan_keeps_it_is_broken_free_and_lands(paper_params):
    """The robustness draw above: held at 1.917 rad from phase 2's start, no re-plan around
    it; a full-speed cycle of joint_1 (0.0150 N m on it) never moved it, 20 times. The
    nudge's cycle (0.018 N m) frees it, it slips to 1.66 rad, is held again where a re-plan
    keeps it, and lands (it ended 1.31 rad off)."""
    from campaign_draws import campaign_draw
    out = run_offline(paper_params.updated(campaign_draw("coulomb friction q5", 13, seed=12)))
    r = out.result
    assert r["recovered"], (r["parked"], r["phase2"]["note"])
    assert out.controller.held_replans >= 1
    assert "held by friction at 1.6" in r["phase2"]["note"]


def test_a_link_the_strongest_nudge_leaves_held_is_nudged_no_more(paper_params):
    """A draw held at 2.70 rad (seed 13, Coulomb 13: 0.0196 N m): no driver within its
    effort limits demands more than 0.0171 N m of it there. After the strongest nudge
    left it held the arm rests (it was nudged every 0.45 s to t_f), and the note says so."""
    from campaign_draws import campaign_draw
    out = run_offline(paper_params.updated(campaign_draw("coulomb friction q5", 11, seed=13)))
    r = out.result
    assert not r["recovered"]
    note = r["phase2"]["note"]
    assert "the strongest nudge (joint_2 at full speed" in note and "did not free it" in note
    assert r["phase2"]["cycles"] <= 5


# a Panda campaign draw (panda.yaml, Coulomb friction, seed 11, draw 1): panda_joint6 held at
# -1.8277 rad after phase 1 (its axis vertical: g_B ~ 0), and its re-plan (g_B = 0); the
# straight line between tilts the link, up to 0.108 N m, where it withstood 0.0245
PANDA_HELD_FROM = [0.662743, -0.503411, 0.783569, -1.942776, -1.223359, -1.827651, 0.723134]
PANDA_HELD_TO = [0.297609, 0.013666, 0.404593, -1.510381, -1.695443, -1.827651, 0.724895]
PANDA_B = 5
PANDA_CONFIG = os.path.join(os.path.dirname(__file__), "..", "config", "panda.yaml")


@pytest.fixture(scope="module")
def panda():
    return build.model_robot(load(PANDA_CONFIG))


def test_a_path_profile_runs_through_its_waypoints_at_rest_at_both_ends():
    from ftc_core.profiles import PathProfile, QuinticProfile
    W = np.array([[0.0, 0.0], [0.3, 1.0], [0.9, 0.4], [1.0, -0.2]])
    P = PathProfile(W, 2.0, 5.0)
    for i, y in enumerate(W):                         # the spline meets each knot
        assert np.allclose(P.at(i / 3)[0], y, atol=1e-12)
    for t in (2.0, 5.0, 6.0):
        q, v, a = P.sample(t)
        assert np.allclose(v, 0) and np.allclose(a, 0, atol=1e-9)
    e = 1e-6
    for t in (2.4, 3.1, 4.77):                        # v and a are the derivatives of q
        q0, v0, a0 = P.sample(t)
        q1, v1, a1 = P.sample(t + e)
        assert np.allclose((q1 - q0) / e, v0, atol=1e-5)
        assert np.allclose((v1 - v0) / e, a0, atol=1e-4)
    # two waypoints: the straight quintic
    Q = QuinticProfile(np.zeros(2), np.zeros(2), np.zeros(2), np.array([1.0, -2.0]), 0.0, 2.0)
    S = PathProfile(np.array([[0.0, 0.0], [1.0, -2.0]]), 0.0, 2.0)
    for t in np.linspace(0, 2, 9):
        assert np.allclose(np.array(S.sample(t)), np.array(Q.sample(t)), atol=1e-12)


def test_a_held_link_whose_straight_transfer_tilts_it_goes_along_a_balanced_path(panda):
    from ftc_core.phase2.held import gravity_balanced_path
    q0, q1 = np.array(PANDA_HELD_FROM), np.array(PANDA_HELD_TO)
    allowed = 0.3 * 0.0245
    assert transfer_duration(panda, q0, q1, PANDA_B, allowed) is None     # straight: tilted
    via = gravity_balanced_path(panda, q0, q1, PANDA_B)
    assert via is not None and np.allclose(via[0], q0) and np.allclose(via[-1], q1)
    g0, g1 = panda.gravity(q0)[PANDA_B], panda.gravity(q1)[PANDA_B]
    for s, q in zip(np.linspace(0, 1, len(via)), via):
        assert q[PANDA_B] == q0[PANDA_B]                                   # the link held
        assert abs(panda.gravity(q)[PANDA_B] - ((1 - s) * g0 + s * g1)) <= HELD.path_tol
    tr = transfer_duration(panda, q0, q1, PANDA_B, allowed, via=via)
    assert tr is not None and tr.via is not None and tr.peak_gravity < 0.01 * allowed
    # between the waypoints too, over the timed transfer (a 5x denser grid)
    from ftc_core.profiles import PathProfile
    path = PathProfile(via, 0.0, tr.duration)
    peak = 0.0
    for t in np.linspace(0.0, tr.duration, 5 * HELD.samples):
        q, v, a = path.sample(float(t))
        peak = max(peak, abs(torque_demand(panda, q, v, a, PANDA_B)))
    assert peak <= allowed * 1.01, peak


def test_a_panda_link_held_where_the_straight_transfer_tilts_it_lands(panda):
    """That draw, offline: re-planned around the held link, moved there along the balanced
    path, it lands (it was held at t_f, 2.45 rad off)."""
    p = load(PANDA_CONFIG).updated({
        "fault.time": 1.3477813096693025, "robot.coulomb": [0, 0, 0, 0, 0, 0.03502942825357129, 0],
        "detector.thresholds": [0.5, 0.5, 0.5, 0.5, 0.05, 0.075, 0.01],
        "scenario.p_desired": [0.169637, 0.492941, 0.715561]})
    r = run_offline(p).result
    assert r["parked"]["ok"], (r["parked"], r["phase2"]["note"])
    assert "balanced transfer" in r["phase2"]["note"], r["phase2"]["note"]


def test_a_held_plan_keeps_the_gravity_torque_the_link_is_held_under(robot, stuck):
    """g_B(q^d) is the one asked for (the controller asks for the model's g_B where the
    link is held now, which the plant's friction is holding), and a transfer is judged by
    what it adds to it."""
    g_now = robot.gravity(stuck)[B]
    plan = plan_held_configuration(robot, P_D, B, stuck, g_target=0.5 * g_now)
    q = plan.q_desired
    assert abs(robot.gravity(q)[B] - 0.5 * g_now) <= 1e-9 * max(abs(g_now), 0.03)
    assert np.linalg.norm(robot.fk(q) - P_D) <= 1e-10 and q[B] == stuck[B]
    tr = transfer_duration(robot, stuck, q, B, 1.0)
    assert tr.peak_gravity >= 0.5 * abs(g_now) - 1e-12     # the change, not g_B itself


def test_a_link_held_where_the_model_is_off_is_re_planned_under_the_torque_it_holds(
        paper_params):
    """A lab-arm draw (robustness.yaml, seed 12, index 16: COMs 2 mm off, masses within
    5 %, Coulomb 0.0026 N m on joint 5).  Its first re-plan ended at g_B = 0 in the model,
    which put 0.0042 N m on the link in the plant: it slipped and came to rest where the
    model's g_B is -0.0024 N m, over any transfer's allowance, and ended there 1.9 rad off.
    Re-planned with the g_B it is held under kept, it lands."""
    p = paper_params.updated({
        "fault.time": 4.288692924433888, "sim.noise_position": 1e-06,
        "sim.noise_velocity": 1e-05, "sim.noise_seed": 776060,
        "model.mass_scale": [1.02378053676034, 0.9883175702869404, 1.027260624470765,
                             1.0141665370239028, 1.0123395216905258, 0.9877653147393028],
        "model.com_error": 0.002, "model.com_error_seed": 408349,
        "robot.viscous": [2.5070513035480837e-05, 4.39574952069216e-05,
                          2.7987961011334558e-05, 4.8481345930841066e-05,
                          2.7516234207989668e-05, 4.168096221807387e-05],
        "robot.coulomb": [0, 0, 0, 0, 0.0026001192692826445, 0],
        "robot.tool_mass": 0.14044811906896643,
        "detector.thresholds": [0.05, 0.05, 0.05, 0.01, 0.006, 0.001],
        "scenario.p_desired": [0.670684, 0.083492, -0.389583]})
    r = run_offline(p).result
    assert r["parked"]["ok"], (r["parked"], r["phase2"]["note"])
    assert "held by friction" in r["phase2"]["note"], r["phase2"]["note"]
