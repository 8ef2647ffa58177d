"""The gravity hold (issue 10): a landed free link held by tilting its axis in the task's null
space, with the response measured first (COM error flips its sign), and COM-error and
encoder-noise runs that land with it and not without."""

from __future__ import annotations

import dataclasses
import functools
import math
import os

import numpy as np
import pytest

from ftc_core import controller
from ftc_core.params import load
from ftc_core.phase2.gravity_hold import GRAVITY_HOLD, GravityHold, tilt_direction
from ftc_core.replan import plan_final_configuration
from ftc_core.robot import Robot
from ftc_core.scenario import run_offline

ROOT_DIR = os.path.join(os.path.dirname(__file__), "..")
CONFIG = os.path.join(ROOT_DIR, "config", "paper_puma600.yaml")
P_D = np.array([0.594, 0.288, -0.393])
Q_FAIL = np.array([-0.69, 0.01, 0.745, 0.655, 2.32, 0.61])
B = 4
ACTIVE = np.array([0, 1, 2, 3, 5])


@pytest.fixture(scope="module")
def robot():
    return Robot()


@pytest.fixture(scope="module")
def q_d(robot):
    return plan_final_configuration(robot, P_D, B, Q_FAIL).q_desired


def test_the_tilt_puts_the_asked_gravity_torque_on_the_free_joint_and_keeps_p(robot, q_d):
    assert abs(robot.gravity(q_d)[B]) < 1e-12               # axis vertical: no torque
    d, authority = tilt_direction(robot, q_d, B, ACTIVE)
    assert authority > GRAVITY_HOLD.min_authority
    for u in (1e-6, 1e-4):
        q = q_d.copy()
        q[ACTIVE] += d * u
        assert abs(robot.gravity(q)[B] - u) <= 1e-3 * u     # first order
        assert np.linalg.norm(robot.fk(q) - robot.fk(q_d)) <= 1e-8 * (u / 1e-6) ** 2 + 1e-12


@pytest.mark.parametrize("response", [-1.8, 0.45, 4.2])
def test_the_doublet_measures_the_response_and_the_pid_lands_the_link(robot, q_d, response):
    """A free link whose true response to the tilt is ``response`` times the model's (the
    range COM error of 1 cm gave) and a constant unseen torque: the doublet measures the
    response, the PID then brings 1e-2 rad of error to rest at q_B^d."""
    h = 0.01
    gh = GravityHold(robot, q_d, B, ACTIVE, h)
    m_bb = gh.m_bb
    bias = 2e-7                                               # N m: a tilt nobody sees
    qB, wB = float(q_d[B]) + 1e-2, 0.0
    gh.engage(0.0)
    t = 0.0
    for _ in range(int(14.0 / h)):
        off = gh.offset(t, qB, wB, np.zeros(len(ACTIVE)))
        u = float(off @ gh.d) / float(gh.d @ gh.d)            # the torque the tilt asks
        acc = (-response * u + bias) / m_bb
        wB += acc * h
        qB += wB * h
        t += h
    assert gh.response == pytest.approx(response, rel=0.05)
    assert abs(qB - q_d[B]) < 1e-5 and abs(wB) < 1e-5
    assert "measured" in gh.note()
    gh.release(14.0)                                          # knocked out of its reach
    assert "let go at 14.00 s" in gh.note() and gh.engaged_at is None


@pytest.mark.parametrize("noisy", [False, True])
def test_the_doublet_is_shorter_with_exact_sensors(robot, q_d, noisy):
    """Exact sensors: 2 x 0.5 s of doublet (a hold engaged at the settle time has ~5 s
    left); noisy ones: 2 x 1 s, the slope fits need it.  Both measure the response to 5 %,
    and move the held joints' reference without a step."""
    h = 0.01
    t_measured = None
    gh = GravityHold(robot, q_d, B, ACTIVE, h, noisy=noisy)
    qB, wB, t = float(q_d[B]), 0.0, 0.0
    gh.engage(0.0)
    us = [0.0]
    while gh.response is None or t < 4.0:
        off = gh.offset(t, qB, wB, np.zeros(len(ACTIVE)))
        wB += -0.7 * float(off @ gh.d) / float(gh.d @ gh.d) / gh.m_bb * h
        qB += wB * h
        t += h
        us.append(gh.u)
        if gh.response is not None and t_measured is None:
            t_measured = t
    # no step of the held joints' reference: +-u_p and into the PID along raised cosines
    # (a step rang the joint-6 draws' wrist); a step would be 2 u_p at the doublet's middle,
    # and the whole change from -u_p to the PID's output at its start
    k = int(round(t_measured / h))
    n = int(round(GRAVITY_HOLD.probe_skip / h))
    assert np.max(np.abs(np.diff(us[:k + 1]))) <= 0.2 * 2 * gh.u_probe
    # (the approach, planned once the link is at rest or coming in and that blend is done,
    # blends in from where the output is: two blends, each of at most pi / 2n = 0.16 of its
    # move a sample; a step: all of a move)
    entry = np.ptp(us[k:k + 2 * n + 1])
    assert entry > 0.5 * gh.u_probe      # from -u_p to the approach's start (~0): a step to see
    assert np.max(np.abs(np.diff(us[k:k + 2 * n + 1]))) <= 0.2 * entry
    assert np.max(np.abs(np.diff(us[k + 2 * n:]))) <= 0.2 * 2 * gh.u_probe
    half = GRAVITY_HOLD.probe_half_noisy if noisy else GRAVITY_HOLD.probe_half
    assert half == (1.0 if noisy else 0.5)
    assert t_measured == pytest.approx(2 * half + h, abs=1.5 * h)
    assert gh.response == pytest.approx(0.7, rel=0.05)


def test_no_authority_gives_up_with_the_reason(robot, q_d):
    h = 0.01
    gh = GravityHold(robot, q_d, B, ACTIVE, h)
    gh.engage(0.0)
    t = 0.0
    while gh.response is None and not gh.failed:
        gh.offset(t, float(q_d[B]), 0.0, np.zeros(len(ACTIVE)))   # the link never answers
        t += h
    assert gh.failed and "no gravity hold" in gh.note() and not gh.available


def test_a_hold_that_does_not_move_the_link_gives_up(robot, q_d):
    """Friction the hold does not know: 5 s after its response was measured the link is as
    far off as it was, so the hold says so and hands the link back to the law."""
    gh = GravityHold(robot, q_d, B, ACTIVE, 0.01)
    gh.engage(0.0)
    gh.response = 0.14                      # measured (a friction-held link reads small)
    far = float(q_d[B]) + 0.42
    for t in np.arange(0.0, 5.01, 0.01):
        gh.check_progress(float(t), far)
    assert gh.failed and "friction holds it" in gh.failed and not gh.available
    # the same 5 s taking a third of the error out, or a link held within 0.05 rad: kept
    for start, end in ((0.42, 0.28), (0.04, 0.04)):
        ok = GravityHold(robot, q_d, B, ACTIVE, 0.01)
        ok.engage(0.0)
        ok.response = 1.0
        for t in np.arange(0.0, 5.01, 0.01):
            ok.check_progress(float(t), float(q_d[B]) + start + (end - start) * t / 5.0)
        assert not ok.failed and ok.available


# a COM-error campaign draw (robustness.yaml, seed 11, index 9): the law's cycles miss it;
# without the hold it settles 1.3e-3 rad off, still at 1.1e-4 rad/s
COM_DRAW = {"fault.time": 3.12, "model.com_error": 0.01, "model.com_error_seed": 894680,
            "scenario.p_desired": [0.532811, 0.390672, -0.396782]}


@pytest.mark.parametrize("hold", [True, False])
def test_a_com_error_draw_lands_with_the_gravity_hold_and_not_without(hold, monkeypatch):
    """(Without the law's braking cycles started after a part-period coast, with which the
    law alone lands this draw.)"""
    from ftc_core.phase2 import laws
    monkeypatch.setattr(laws.PredictiveLaw, "_brake_later", lambda self, *a: None)
    res = run_offline(load(CONFIG).updated({**COM_DRAW, "phase2.gravity_hold": hold})).result
    e = res["errors"]
    if hold:
        assert res["recovered"], res["phase2"]["note"]
        assert e["qB"] <= 1e-6 and e["qB_dot"] <= 1e-6 and e["p_mm"] <= 1e-3 and e["qA"] <= 1e-6
        assert "gravity hold from" in res["phase2"]["note"]
    else:
        assert not res["converged"] and e["qB"] > 1e-3


def test_the_dither_puts_no_torque_on_the_free_joint_and_stays_within_its_peak(robot, q_d):
    """Quantized encoder: the hold dithers the held joints along directions where neither
    gravity nor inertia reaches the free joint, at most ``dither`` on any joint."""
    import pinocchio as pin
    from ftc_core.phase2.gravity_hold import dither_directions
    D = dither_directions(robot, q_d, B, ACTIVE)
    assert D.shape == (3, len(ACTIVE))                         # 5 held joints, 2 constraints
    dg = pin.computeGeneralizedGravityDerivatives(robot.model, robot.data, q_d)[B, ACTIVE]
    m_ba = robot.mass_matrix(q_d)[B, ACTIVE]
    assert np.max(np.abs(D @ dg)) <= 1e-12 * np.linalg.norm(dg)
    assert np.max(np.abs(D @ m_ba)) <= 1e-12 * np.linalg.norm(m_ba)
    assert np.max(np.sum(np.abs(D), axis=0)) == pytest.approx(1.0)
    # an arm with more held joints than sines (a 7-DOF arm) dithers along as many as it has
    two = dither_directions(robot, q_d, B, ACTIVE, count=2)
    assert two.shape == (2, 5) and np.max(np.sum(np.abs(two), axis=0)) == pytest.approx(1.0)
    peak = 3 * 2 * np.pi / 2**18
    h = 0.01
    gh = GravityHold(robot, q_d, B, ACTIVE, h, noisy=True, dither=peak)
    plain = GravityHold(robot, q_d, B, ACTIVE, h, noisy=True)
    for g in (gh, plain):
        g.engage(0.0)
        g.response = 1.0                                       # measured: the PID holds
    offs, torques = [], []
    for k in range(int(6.0 / h)):
        t = k * h
        off, off0 = gh.offset(t, float(q_d[B]), 0.0, np.zeros(5)), \
            plain.offset(t, float(q_d[B]), 0.0, np.zeros(5))
        q = q_d.copy()
        q[ACTIVE] += off - off0                                # the dither alone
        offs.append(off - off0)
        torques.append(robot.gravity(q)[B] - robot.gravity(q_d)[B])
    offs = np.array(offs)
    assert np.max(np.abs(offs[:int(1.0 / h)])) < np.max(np.abs(offs))   # ramped in
    assert np.max(np.abs(offs)) <= peak * (1 + 1e-12)
    # every held joint it moves crosses several encoder steps, none reaches the free link
    moved = np.ptp(offs, axis=0)
    assert np.sum(moved > 2 * np.pi / 2**18) >= 4
    assert np.max(np.abs(torques)) <= 1e-3 * gh.authority * peak
    # no dither while the doublet measures the response (its fits must see the tilt alone)
    g = GravityHold(robot, q_d, B, ACTIVE, h, noisy=True, dither=peak)
    g.engage(0.0)
    assert not g.holding and g._dither(0.5) @ g._dither(0.5) == 0.0


# a COM-error campaign draw (robustness.yaml, seed 11, index 12) that the law brought within
# 0.05 rad and 1e-2 rad/s of q_B^d only at the settle time (29.4 s): held from there it ended
# 7.6e-5 rad off at 1.2e-4 rad/s; taken over 0.5 rad / 0.1 rad/s out it is held from 26.3 s
FAR_DRAW = {"fault.time": 4.1, "model.com_error": 0.01, "model.com_error_seed": 1015,
            "scenario.p_desired": [0.673731, -0.044668, -0.390211]}
NEAR_ONLY = dataclasses.replace(GRAVITY_HOLD, capture_q=0.05, capture_w=1e-2, release_q=0.1,
                                release_w=0.05, approach_error=math.inf)


@pytest.mark.parametrize("tuning", [GRAVITY_HOLD, NEAR_ONLY], ids=["far", "near_only"])
def test_the_hold_takes_over_a_slow_link_far_from_the_target(tuning, monkeypatch):
    """(Without the law's transit, which crosses this draw's way round fast enough to land
    it near the target, and its braking cycles started after a part-period coast, which
    slow it there sooner, the hold's reach is what lands it.)"""
    from ftc_core.phase2 import laws
    monkeypatch.setattr(laws.PredictiveLaw, "_transits", lambda self: False)
    monkeypatch.setattr(laws.PredictiveLaw, "_brake_later", lambda self, *a: None)
    monkeypatch.setattr(controller, "GravityHold", functools.partial(GravityHold, tuning=tuning))
    res = run_offline(load(CONFIG).updated(FAR_DRAW)).result
    note, e = res["phase2"]["note"], res["errors"]
    if tuning is GRAVITY_HOLD:
        assert res["recovered"] and "gravity hold from" in note, (e, note)
        assert e["qB_dot"] < 2e-5 and e["qB"] < 2e-5, e
    else:
        assert not res["recovered"] and "not landed by" in note, (res["parked"], note)


def test_the_approach_from_afar_is_velocity_limited(robot, q_d):
    """0.4 rad off and at rest: the P term is capped at approach_error, so the hold asks the
    link for at most ~3 w^2 x 0.03 rad/s^2, not 3 w^2 x 0.4 (a tilt past max_tilt)."""
    g = GravityHold(robot, q_d, B, ACTIVE, 0.01)
    g.response = 1.0
    w = g.bandwidth
    u_far = g._pid(float(q_d[B]) + 0.4, 0.0)
    assert u_far == pytest.approx(g.m_bb * 3 * w * w * GRAVITY_HOLD.approach_error)
    assert g.integral == 0.0                      # no windup outside the cap
    g._pid(float(q_d[B]) + 0.01, 0.0)
    # inside: the integral's start on the approach's mode (-e / w) blended in over
    # probe_skip (its first of 10 samples here), and the sample integrated
    n = round(GRAVITY_HOLD.probe_skip / 0.01)
    assert g.integral == pytest.approx(-0.01 / w * 0.5 * (1 - math.cos(math.pi / n))
                                       + 0.01 * 0.01)


def test_a_capped_approach_enters_the_pid_on_its_own_mode_and_does_not_overshoot(robot, q_d):
    """The link coming in at the capped approach's speed (-w e_cap) under the hold's own law
    (M_BB q_ddot_B = -u, the response measured 1): the integral's start at -e / w blended
    in where it enters the cap, it decays on the mode exp(-w t) with no overshoot (5e-8 rad
    at most), within 1e-4 rad and 5e-5 rad/s 4.0 s after (the pure mode from 0.03 rad:
    3.55 s; the blend over probe_skip costs 0.5 s).  Started at zero (as before) it passed
    q_B^d by 5.3e-3 rad, 18 % of the cap, and took 5.5 s."""
    g = GravityHold(robot, q_d, B, ACTIVE, 0.001)
    g.response = 1.0
    w, c = g.bandwidth, GRAVITY_HOLD.approach_error
    e, v = 1.5 * c, -w * c                        # on the capped approach: u = 0
    assert g._pid(float(q_d[B]) + e, v) == pytest.approx(0.0, abs=1e-15)
    lowest, settled, t_in = e, None, None
    for k in range(8000):                            # 8 s at 1 ms
        u = g._pid(float(q_d[B]) + e, v)
        v += -u / g.m_bb * 0.001
        e += v * 0.001
        lowest = min(lowest, e)
        if t_in is None and e < c:
            t_in = k * 0.001
        if abs(e) > 1e-4 or abs(v) > 5e-5:
            settled = None
        elif settled is None:
            settled = k * 0.001
    assert lowest > -1e-6, lowest
    assert settled is not None and settled - t_in < 4.2, (settled, t_in)


# a quantized-encoder campaign draw (robustness.yaml, seed 11, index 14), the hold engaged
# 0.46 rad from q_B^d: with the doublet's response taken where it ran (tilt_response_shape)
# the landed link swings at 3.8e-5 rad/s rms over the last 3 s with the dither, 4.8e-5
# without (measured at q_B^d's scale from there, the gain was off: 5.5e-5 and 1.9e-4)
QUANTIZED_DRAW = {"fault.time": 0.81, "sim.quantization": 2 * np.pi / 2**18,
                  "scenario.p_desired": [0.418967, 0.457149, -0.40551]}


def test_a_quantized_encoder_draw_is_parked_and_the_dither_helps():
    def run(dither):
        out = run_offline(load(CONFIG).updated({**QUANTIZED_DRAW, "control.hold_dither": dither}))
        last = out.traj.t >= out.traj.t[-1] - 3.0
        assert "gravity hold from" in out.result["phase2"]["note"]
        return out.result, float(np.sqrt(np.mean(out.traj.v[last, B] ** 2)))
    (res, rms), (_, rms_bare) = run(3.0), run(0.0)
    e = res["errors"]
    assert res["recovered"], (res["parked"], res["phase2"]["note"])
    assert e["qA"] <= 3.0 * QUANTIZED_DRAW["sim.quantization"] + 2e-5
    assert rms < 5e-5 and rms < rms_bare, (rms, rms_bare)


@pytest.mark.parametrize("arm", ["puma600", "ur5"])
def test_the_tilts_response_is_a_sinusoid_in_q_B(arm):
    """The tilt's gravity torque on the free joint with the link turned e from q_B^d is
    cos e + C sin e (C from tilt_response_shape), checked against Pinocchio's derivative."""
    import pinocchio as pin
    from ftc_core import build
    from ftc_core.phase2.gravity_hold import tilt_response_shape
    p = load(CONFIG if arm == "puma600" else os.path.join(ROOT_DIR, "config", "ur5.yaml"))
    rob = build.plant_robot(p)
    joint = p["fault.joint"] - 1
    act = np.array([j for j in range(rob.nv) if j != joint])
    qd = plan_final_configuration(rob, np.array(p["scenario.p_desired"]), joint,
                                  np.array(p["scenario.q0"])).q_desired
    d, _ = tilt_direction(rob, qd, joint, act)
    c = tilt_response_shape(rob, qd, joint, act, d)
    for e in (-0.5, -0.2, 0.3, 1.0, 2.5):
        q = qd.copy()
        q[joint] += e
        k = pin.computeGeneralizedGravityDerivatives(rob.model, rob.data, q)[joint, act] @ d
        assert k == pytest.approx(math.cos(e) + c * math.sin(e), abs=1e-9)


def test_a_ur5_failure_the_hold_takes_far_from_q_B_d_is_parked():
    """config/ur5.yaml with the failure 0.7 s later (exact model): the hold takes the link
    0.45 rad from q_B^d, where the tilt's response is 0.22 of q_B^d's.  Taken as the
    response at q_B^d, the PID's gain was 4.5x too high and the held joints rang at
    +-0.02 rad to t_f (|qdot_B| 2.5e-3 rad/s); scheduled on q_B it lands and stays."""
    res = run_offline(load(os.path.join(ROOT_DIR, "config", "ur5.yaml")).updated(
        {"fault.time": 3.2})).result
    assert "gravity hold from" in res["phase2"]["note"]
    assert res["recovered"], (res["parked"], res["phase2"]["note"])


def _ur5_hold():
    from ftc_core import build
    p = load(os.path.join(ROOT_DIR, "config", "ur5.yaml"))
    rob = build.model_robot(p)
    joint = p["fault.joint"] - 1
    act = np.array([j for j in range(rob.nv) if j != joint])
    qd = plan_final_configuration(rob, np.array(p["scenario.p_desired"]), joint,
                                  np.array(p["scenario.q0"])).q_desired
    return GravityHold(rob, qd, joint, act, 0.01)


def test_the_tilt_limit_gives_the_link_the_same_acceleration_on_a_heavy_wrist(robot, q_d):
    """The PUMA's wrist link: 0.02 rad (the floor) already gives 0.64 rad/s^2.  The UR5's
    wrist with its 2 kg tool would get only ~0.07 rad/s^2 from 0.02 rad, less than the PID
    asks at its approach cap (3 w^2 x 0.03 = 0.36): its tilt limit is the one giving
    tilt_accel, here capped at tilt_range's top (0.15 rad: 0.35 rad/s^2)."""
    lo, hi = GRAVITY_HOLD.tilt_range
    puma = GravityHold(robot, q_d, B, ACTIVE, 0.01)
    assert puma.max_tilt == lo
    assert puma.u_max / puma.m_bb > GRAVITY_HOLD.tilt_accel       # already strong enough
    ur5 = _ur5_hold()
    wanted = GRAVITY_HOLD.tilt_accel * ur5.m_bb / ur5.authority
    assert ur5.max_tilt == pytest.approx(min(max(wanted, lo), hi), rel=1e-12)
    assert ur5.max_tilt > 5 * lo
    assert ur5.u_max / ur5.m_bb == pytest.approx(
        min(GRAVITY_HOLD.tilt_accel, hi * ur5.authority / ur5.m_bb), rel=1e-9)
    assert lo * ur5.authority / ur5.m_bb < 3 * ur5.bandwidth ** 2 * GRAVITY_HOLD.approach_error


def test_a_weak_coupling_hands_faster_links_to_the_hold():
    gh = _ur5_hold()
    qB = gh.qB_d + 0.3
    assert not gh.captures(qB, 0.25)
    gh.weak_coupling(True)
    reach = gh.reach()
    assert gh.captures(qB, 0.25) and (reach.capture_q, reach.capture_w) == (
        GRAVITY_HOLD.capture_q, GRAVITY_HOLD.capture_w_weak)
    assert gh.keeps(qB, 0.5) and not gh.keeps(qB, 0.7)
    gh.weak_coupling(False)
    assert not gh.captures(qB, 0.25) and not gh.keeps(qB, 0.5)


def test_a_hold_too_slow_to_land_by_the_settle_time_gives_up(robot, q_d):
    """Friction the hold does not know slows its capped approach (a UR5 Coulomb draw:
    0.027 rad/s for 0.55 rad, landed after t_f - 6 s): at that rate it hands the link back
    to the law, which identifies the friction; the same rate with time enough is kept."""
    for land_by, fails in ((27.0, True), (40.0, False)):
        gh = GravityHold(robot, q_d, B, ACTIVE, 0.01)
        gh.engage(6.0)
        gh.response = 1.0
        for t in np.arange(6.0, 11.05, 0.01):
            gh.check_progress(float(t), float(q_d[B]) + 0.6 - 0.027 * (t - 6.0), land_by)
        assert bool(gh.failed) == fails, gh.failed
        if fails:
            assert "not in by 27.00 s" in gh.failed and not gh.available


# UR5 campaign (config/campaigns/ur5.yaml, seed 11), a 1-3 kg tool: the law approaches at
# 0.14-0.3 rad/s; with the hold taking over only below 0.1 rad/s, at its 0.02 rad tilt
# limit, the link was still 0.05-3 rad off at the settle time
@pytest.mark.parametrize("index", [16, 17])
def test_a_weakly_coupled_ur5_draw_lands_through_the_hold(index):
    from campaign_draws import campaign_result
    res = campaign_result("ur5", "tool mass", index)
    assert "gravity hold from" in res["phase2"]["note"]
    assert res["recovered"], (res["parked"], res["phase2"]["note"])


def test_the_holds_bandwidth_follows_the_sensors(robot, q_d):
    tn = GRAVITY_HOLD
    assert GravityHold(robot, q_d, B, ACTIVE, 0.01).bandwidth == tn.bandwidth
    assert GravityHold(robot, q_d, B, ACTIVE, 0.01, noisy=True).bandwidth == tn.bandwidth_noisy
    assert GravityHold(robot, q_d, B, ACTIVE, 0.01, noisy=True,
                       quantized=True).bandwidth == tn.bandwidth_quantized
    assert tn.bandwidth_quantized < tn.bandwidth_noisy < tn.bandwidth


def test_a_noisy_panda_draw_the_hold_brings_in_is_parked():
    """Panda campaign (seed 11), sensor noise 1e-6 rad / 1e-5 rad/s: the hold takes the link
    0.14 rad out at 23.3 s; with the triple pole at 1 rad/s (t^2 e^-t from 1e-2 rad takes
    6 s to 6e-4) it was 3e-4 rad off and turning at 1e-4 rad/s over the last 3 s."""
    from campaign_draws import campaign_result
    res = campaign_result("panda", "sensor noise 1e-6", 5)
    assert "gravity hold from" in res["phase2"]["note"]
    assert res["recovered"], (res["parked"], res["phase2"]["note"])


def test_a_late_hold_runs_as_fast_as_its_tilt_limit_allows(robot, q_d):
    """With exact sensors, a hold whose approach (its reference's duration) and tail
    (tail_poles / bandwidth) would land the link after land_by runs its PID at up to
    bandwidth_late, no faster than 3 w^2 approach_error = the link's acceleration at the
    tilt limit; in time, or with noisy sensors, it keeps its bandwidth."""
    tn = GRAVITY_HOLD
    g = GravityHold(robot, q_d, B, ACTIVE, 0.01)
    g.response, g.land_by = 1.0, 32.0
    w, cap = tn.bandwidth, tn.approach_error
    approach = g._plan_approach(0.0, float(q_d[B]) + 0.13, 0.0).duration
    on_time = 32.0 - approach - tn.tail_poles / w
    assert g._late_bandwidth(on_time - 0.01, approach) == w
    a_max = g.u_max / g.m_bb
    late = min(tn.bandwidth_late, math.sqrt(a_max / (3 * cap)))
    assert late > w
    assert g._late_bandwidth(on_time + 0.01, approach) == pytest.approx(late)
    # chosen at the PID's first sample, and back to the base at the next engagement
    g.engage(0.0)
    assert not g._late_checked
    g.bandwidth, g._late_checked = late, True
    g.release(1.0)
    g.engage(2.0)
    assert g.bandwidth == w and not g._late_checked
    noisy = GravityHold(robot, q_d, B, ACTIVE, 0.01, noisy=True)
    noisy.engage(0.0)
    assert noisy._late_checked and noisy.bandwidth == tn.bandwidth_noisy


def test_a_panda_draw_the_hold_takes_late_is_parked():
    """Panda campaign (seed 11), tool mass draw 2: the hold took the link 0.14 rad out at
    26.9 s; at 2 rad/s it landed at 34.3 s, after the parked window began."""
    from campaign_draws import campaign_result
    res = campaign_result("panda", "tool mass", 2)
    assert "gravity hold from" in res["phase2"]["note"]
    assert res["recovered"], (res["parked"], res["phase2"]["note"])


def test_the_tilt_changes_by_at_most_its_limit_in_tilt_slew(robot, q_d):
    """A PID that saturates one way, then the other (its D term on a link kicked by the held
    joints' own motion) swings the tilt from one limit to the other no faster than 2
    tilt_slew: the held joints' inertial torque on the link stays bounded."""
    h = 0.01
    g = GravityHold(robot, q_d, B, ACTIVE, h)
    g.engage(0.0)
    g.response = 1.0
    us = []
    for k, w in enumerate([5.0] * 50 + [-5.0] * 150):     # moving away: no approach yet
        g.offset(1.0 + k * h, float(q_d[B]) + math.copysign(0.01, w), w,
                 np.zeros(len(ACTIVE)))
        us.append(g.u)
    assert max(us) == pytest.approx(g.u_max) and us[-1] == pytest.approx(-g.u_max)
    assert np.max(np.abs(np.diff(us))) <= g.u_max * h / GRAVITY_HOLD.tilt_slew * (1 + 1e-9)
    swing = [k for k, u in enumerate(us) if abs(u) < g.u_max * (1 - 1e-9)]
    assert (swing[-1] - swing[0] + 1) * h >= 2 * GRAVITY_HOLD.tilt_slew - 2 * h


def test_a_ur5_draw_whose_hold_saturated_back_and_forth_is_parked():
    """UR5 campaign (seed 11), time and target draw 8: the hold's PID flipped between its
    tilt limits for seconds, the held joints' motion kicking the link by
    +-0.2 rad/s, until the link left the hold's reach (let go at 8.65 s and 13.76 s); with
    the tilt's slew bounded it lands at 13.5 s."""
    from campaign_draws import campaign_result
    res = campaign_result("ur5", "time and target", 8)
    assert "let go" not in res["phase2"]["note"], res["phase2"]["note"]
    assert res["recovered"], (res["parked"], res["phase2"]["note"])


def test_a_link_coming_against_the_laws_landing_is_taken_over_faster():
    """The law's cycles brake a link near q_B^d only coming its landing's way (s_a): one
    coming the other way at 0.25 rad/s is taken over (capture_w_weak) and kept up to
    release_w_weak; coming the landing's way it is left to the law (capture_w)."""
    gh = _ur5_hold()
    qB = gh.qB_d + 0.3
    gh.weak_coupling(False, landing_way=1.0)
    assert gh.captures(qB, -0.25) and not gh.captures(qB, 0.25)
    reach = gh.reach()
    assert (reach.capture_w, reach.capture_w_against) == (
        GRAVITY_HOLD.capture_w, GRAVITY_HOLD.capture_w_weak)
    gh.engage(0.0, -0.25)
    assert gh.keeps(qB, -0.5) and not gh.keeps(qB, -0.7)
    gh.weak_coupling(False)
    assert not gh.captures(qB, -0.25)


def test_a_re_engaged_hold_starts_its_tilt_from_none(robot, q_d):
    """Released on its tilt limit, the hold hands the held joints back to q_A^d; taken over
    again, its tilt grows from zero at most its limit in tilt_slew (it had started on the
    old tilt: the held joints stepped by it, and the supervisor read a PUMA wrist's step
    as a failure of joint 6)."""
    h = 0.01
    g = GravityHold(robot, q_d, B, ACTIVE, h)
    g.engage(0.0)
    g.response = 1.0
    for k in range(100):                                  # moving away: at the limit
        g.offset(1.0 + k * h, float(q_d[B]) + 0.01, 5.0, np.zeros(len(ACTIVE)))
    assert g.u == pytest.approx(g.u_max)
    g.release(2.0)
    g.engage(3.0)
    offset = g.offset(3.0, float(q_d[B]) + 0.01, 5.0, np.zeros(len(ACTIVE)))
    assert abs(g.u) <= g.u_max * h / GRAVITY_HOLD.tilt_slew * (1 + 1e-9)
    assert np.max(np.abs(offset)) <= np.max(np.abs(g.d)) * abs(g.u) + 1e-15


def test_an_approach_that_would_land_late_is_planned_faster(robot, q_d):
    """At approach_speed the reference and its tail would end after land_by: the approach
    runs up to approach_speed_late instead (the tilt's acceleration bound kept); in time
    it keeps approach_speed."""
    tn = GRAVITY_HOLD
    g = GravityHold(robot, q_d, B, ACTIVE, 0.01)
    g.response, g.land_by = 1.0, 32.0
    qB, tail = float(q_d[B]) + 0.7, tn.tail_poles / g.bandwidth
    slow = g._plan_approach(0.0, qB, 0.0)
    late_t = 32.0 - slow.duration - tail + 0.5
    fast = g._plan_approach(late_t, qB, 0.0)
    assert fast.duration < slow.duration
    for ref, speed in ((slow, tn.approach_speed), (fast, tn.approach_speed_late)):
        s = np.linspace(0.0, ref.duration, 400)
        v = np.array([ref.at(x)[1] for x in s])
        assert np.max(np.abs(v)) <= speed * (1 + 1e-6)
    assert np.max(np.abs([fast.at(x)[1] for x in np.linspace(0, fast.duration, 400)])) \
        > tn.approach_speed


def test_a_com_error_draw_taken_late_lands_on_a_faster_approach():
    """Robustness campaign, seed 13, COM 1 cm, draw 3: the hold took the link moving away at
    21.05 s and braked it 0.76 rad out at 23 s; at 0.15 rad/s its approach and tail would
    have ended after t_f, and its progress check let it go at 28.2 s.  Faster, it lands at
    32.2 s and is parked."""
    from campaign_draws import campaign_result
    res = campaign_result("robustness", "model COM 1 cm", 3, seed=13)
    assert "gravity hold from 21.05 s" in res["phase2"]["note"]
    assert res["recovered"], (res["parked"], res["phase2"]["note"])


def test_a_link_coming_in_on_the_tilts_weak_side_is_braked_past_q_B_d_and_parked():
    """UR5 campaign (seed 12), tool mass, draw 19: the hold took the link 0.4 rad short at
    0.14 rad/s, where the tilt's response is near its zero.  Planned with the acceleration
    of that weakest point on its whole way, its approach ran 9.5 s, passed q_B^d by 0.07 rad
    and landed at 32.48 s, after the parked window began.  Bounded where the reference is,
    it is braked past q_B^d, where the response is strong, and lands before 30 s."""
    from campaign_draws import campaign_result
    res = campaign_result("ur5", "tool mass", 19, seed=12)
    assert "gravity hold from" in res["phase2"]["note"]
    assert res["phase2"]["landed_at"] < 30.0
    assert res["recovered"], (res["parked"], res["phase2"]["note"])


def test_a_released_holds_tilt_is_eased_out_not_dropped():
    """Robustness campaign (seed 11), masses 20 % and COM 1 cm, draw 11: the hold let its
    link go at 29.71 s (out of its reach).  Its tilt dropped in one sample stepped the held
    joints' reference, and 0.02 s later the supervisor read joint_6 as `torque_loss`, a
    false second failure; eased out over the slew time, joint_5 stays the only failure."""
    from campaign_draws import campaign_result
    res = campaign_result("robustness", "model masses 20 % and COM 1 cm", 11)
    assert "let go at" in res["phase2"]["note"], res["phase2"]["note"]
    assert [(d["joint"], d["mode"]) for d in res["detections"]] == \
        [("joint_5", "free_swinging")], res["detections"]
