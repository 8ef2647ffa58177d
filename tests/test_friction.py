"""The plant's Coulomb friction holds a joint below breakaway and lets it go above."""

import numpy as np
import pytest

from ftc_core.plant import Plant
from ftc_core.robot import Robot, RobotConfig

from campaign_draws import campaign_draw

Q0 = np.array([0.1, 1.2, 0.3, 1.5707963, 0.9, 0.6])
COULOMB = 0.004          # [N m] on joint 5: the lab arm's largest


def _drift(knee: float, fraction: float, seconds: float = 5.0) -> tuple[float, float]:
    """Joint 5 at rest under gravity compensation plus ``fraction`` x its Coulomb torque:
    (its mean speed, its final speed) [rad/s]."""
    robot = Robot(RobotConfig(coulomb=(0, 0, 0, 0, COULOMB, 0), coulomb_knee=knee))
    plant = Plant(robot, Q0, integrator="dopri5")
    tau = robot.gravity(Q0)
    tau[4] += fraction * COULOMB
    for _ in range(int(round(seconds / 0.01))):
        plant.step(tau, 0.01)
    return abs(plant.q[4] - Q0[4]) / seconds, abs(plant.v[4])


@pytest.mark.parametrize("fraction", [0.3, 0.7])
def test_a_torque_below_breakaway_leaves_the_joint_parked(fraction):
    """Below breakaway the smooth law lets a joint creep at knee atanh(tau / coulomb): with
    the default knee (1e-5 rad/s) far below a parked link's 5e-5 rad/s; a 1 mrad/s knee
    creeps at 0.3-0.9 mrad/s, which no parking goal survives."""
    mean, final = _drift(1e-5, fraction)
    creep = 1e-5 * np.arctanh(fraction)
    assert mean <= 1.05 * creep and final <= 1.05 * creep
    assert creep < 1e-5
    coarse, _ = _drift(1e-3, fraction)
    assert coarse > 50 * mean and coarse > 5e-5 * 3


def test_a_torque_above_breakaway_frees_the_joint():
    mean, final = _drift(1e-5, 1.5, seconds=1.0)
    assert final > 1e-2                  # accelerating at 0.5 x coulomb / M_55
    assert mean > 1e-3


def test_the_knee_must_be_positive():
    with pytest.raises(ValueError, match="coulomb_knee"):
        Robot(RobotConfig(coulomb_knee=0.0))


# a worn-arm campaign draw (robustness.yaml's worn arm, seed 11, index 0): encoder noise
# 1e-5 rad / 1e-4 rad/s, masses up to 10 % and COMs 5 mm off, viscous friction on every
# joint, 7.2 mN m of Coulomb friction on the free joint, failure between control samples
WORN_DRAW = campaign_draw("worn arm", 0)


def test_a_worn_arm_draw_lands_and_stays_parked(paper_params):
    """Friction holds the free link short of q_B^d; q^d is re-planned around it and the link
    stays where friction holds it through the last 3 s.  With a 1 mrad/s knee the held link
    crept at 1.5e-4 rad/s from 8 s to t_f and the run missed."""
    from ftc_core.scenario import run_offline
    res = run_offline(paper_params.updated(WORN_DRAW)).result
    assert [(d["joint"], d["mode"]) for d in res["detections"]] == [("joint_5", "free_swinging")]
    assert "held by friction" in res["phase2"]["note"]
    pk = res["parked"]
    assert res["recovered"], pk
    assert pk["qB_dot_rms"] < 1e-5 and pk["qB_max"] < 2e-4 and pk["qA_max"] < 1e-4
    coarse = run_offline(paper_params.updated({**WORN_DRAW, "robot.coulomb_knee": 1e-3}))
    assert not coarse.result["recovered"]
    assert coarse.result["parked"]["qB_dot_rms"] > 1e-4
