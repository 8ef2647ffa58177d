"""Friction as the brake: a landed link the gravity hold holds by a large tilt is left to
stiction, and taken back by the PID when friction does not hold it (phase2/friction_brake)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ftc_core.phase2.friction_brake import FRICTION_BRAKE, FrictionBrake
from ftc_core.phase2.gravity_hold import GravityHold
from ftc_core.replan import plan_final_configuration
from ftc_core.robot import Robot

P_D = np.array([0.594, 0.288, -0.393])
Q_FAIL = np.array([-0.69, 0.01, 0.745, 0.655, 2.32, 0.61])
B = 4
ACTIVE = np.array([0, 1, 2, 3, 5])
H = 0.01


@pytest.fixture(scope="module")
def hold_setup():
    robot = Robot()
    return robot, plan_final_configuration(robot, P_D, B, Q_FAIL).q_desired


def _run_hold(gh: GravityHold, qB_d: float, coulomb: float, bias: float, seconds: float):
    """The hold's own law on the free link alone (M_BB q_ddot_B = -u + bias - friction, the
    response measured 1), from 1e-2 rad off at rest; Coulomb friction with stiction: a link at
    rest stays while the net torque is under ``coulomb``.  Returns the final (e, w) and the
    tilt's torque u at each sample."""
    gh.engage(0.0)
    e, w, us = 1e-2, 0.0, []
    sub = 10
    for k in range(int(seconds / H)):
        off = gh.offset(k * H, qB_d + e, w, np.zeros(len(ACTIVE)))
        u = float(off @ gh.d) / float(gh.d @ gh.d)
        us.append(u)
        for _ in range(sub):
            net = -u + bias
            if w == 0.0 and abs(net) <= coulomb:
                continue
            s = math.copysign(1.0, w if w != 0.0 else net)
            w_new = w + (net - coulomb * s) / gh.m_bb * H / sub
            w = 0.0 if w_new * s < 0 else w_new          # stops: stiction holds it
            e += w * H / sub
    return e, w, np.array(us)


def test_a_landed_link_friction_holds_is_left_to_it_with_the_tilt_off(hold_setup):
    """Brought in against Coulomb friction, the PID's integral ends up holding a tilt that
    pushes the link with the kinetic friction (here 40 times the brake's tilt threshold);
    once landed the brake eases it off and stiction parks the link: the held joints back on
    q_A^d.  Without the brake the tilt stays."""
    robot, q_d = hold_setup
    qB_d = float(q_d[B])
    tilt_per_u = float(np.max(np.abs(GravityHold(robot, q_d, B, ACTIVE, H).d)))
    coulomb = 40 * FRICTION_BRAKE.tilt / tilt_per_u
    gh = GravityHold(robot, q_d, B, ACTIVE, H)
    gh.response = 1.0                          # skip the doublet: the PID from the start
    gh._ramp = (0.0, 0.0)
    e, w, us = _run_hold(gh, qB_d, coulomb, 0.0, 25.0)
    assert gh.brake.released_at is not None and gh.brake.slipped_at is None
    assert abs(e) < FRICTION_BRAKE.within_q and w == 0.0
    assert us[-1] == 0.0 and "left to friction from" in gh.note()
    # the tilt before the brake began was what the integral held against the friction
    k0 = int(gh.brake._from[0] / H)
    assert abs(us[k0]) * tilt_per_u > 10 * FRICTION_BRAKE.tilt

    without = GravityHold(robot, q_d, B, ACTIVE, H)
    without.response, without._ramp = 1.0, (0.0, 0.0)
    without.brake.wants = lambda *a: False
    _, _, us_kept = _run_hold(without, qB_d, coulomb, 0.0, 25.0)
    assert abs(us_kept[-1]) * tilt_per_u > 10 * FRICTION_BRAKE.tilt


def test_a_frictionless_link_under_a_constant_torque_slips_and_the_pid_takes_it_back(hold_setup):
    """No friction, a constant torque the tilt cancels (10 times the brake's threshold): the
    easing lets the link move, the brake sees it slip and the PID takes it back from the
    torque the easing had reached; the link ends landed again, the tilt cancelling the torque."""
    robot, q_d = hold_setup
    qB_d = float(q_d[B])
    tilt_per_u = float(np.max(np.abs(GravityHold(robot, q_d, B, ACTIVE, H).d)))
    bias = 10 * FRICTION_BRAKE.tilt / tilt_per_u
    gh = GravityHold(robot, q_d, B, ACTIVE, H)
    gh.response, gh._ramp = 1.0, (0.0, 0.0)
    e, w, us = _run_hold(gh, qB_d, 0.0, bias, 30.0)
    assert gh.brake.slipped_at is not None and gh.brake.released_at is None
    k = int(gh.brake.slipped_at / H)
    assert 0.0 < gh.brake.u_slip < bias                 # eased part of the way
    assert abs(us[k] - gh.brake.u_slip) < 1e-3 * bias   # the PID started from there
    assert abs(e) < 1e-5 and abs(w) < 1e-5
    assert us[-1] == pytest.approx(bias, rel=1e-3)
    assert "did not hold" in gh.note()


def test_the_brake_eases_along_a_raised_cosine_and_sees_a_slip():
    fb = FrictionBrake()
    tn = FRICTION_BRAKE
    assert not fb.wants(0.0, 0.0, 0.5 * tn.tilt)                  # a small tilt stays
    assert not fb.wants(2 * tn.within_q, 0.0, 10 * tn.tilt)        # not landed
    assert not fb.wants(0.0, 2 * tn.within_w, 10 * tn.tilt)
    assert fb.wants(0.0, 0.0, 10 * tn.tilt)
    fb.start(1.0, 2.0, 1e-4)
    assert fb.u(1.0, 1e-4) == pytest.approx(2.0)
    assert fb.u(1.0 + tn.ramp / 2, 1e-4) == pytest.approx(1.0)
    assert fb.u(1.0 + tn.ramp / 4, 1e-4) == pytest.approx(1.0 + math.cos(math.pi / 4))
    assert fb.u(1.0 + tn.ramp, 1e-4) == pytest.approx(0.0, abs=1e-15)
    assert fb.released_at == pytest.approx(1.0 + tn.ramp)
    assert not fb.wants(0.0, 0.0, 10 * tn.tilt)                   # one try
    fb2 = FrictionBrake()
    fb2.start(0.0, 2.0, 0.0)
    assert fb2.u(tn.ramp / 2, 0.5 * tn.slip) == pytest.approx(1.0)
    assert fb2.u(tn.ramp / 2 + 0.01, 1.5 * tn.slip) is None
    assert fb2.u_slip == pytest.approx(1.0 + math.cos(math.pi * (0.5 + 0.01 / tn.ramp)))
    assert not fb2.active


def test_a_ur5_lab_arm_draw_landed_against_friction_is_parked_on_q_A_d():
    """UR5 campaign, seed 11, lab arm draw 5 (25 mN m of Coulomb friction on wrist_2 with a
    2.2 kg tool): the hold brought the link in against the friction the model does not
    know and landed it; with the tilt kept the held joints were 0.019 rad off q_A^d."""
    from campaign_draws import campaign_result
    res = campaign_result("ur5", "lab arm", 5)
    assert "left to friction from" in res["phase2"]["note"], res["phase2"]["note"]
    assert res["recovered"], (res["parked"], res["phase2"]["note"])
    assert res["parked"]["qA_max"] < 1e-4
