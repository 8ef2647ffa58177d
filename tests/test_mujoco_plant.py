"""MuJoCo as the plant's optional integrator (sim.integrator: mujoco) agrees with Pinocchio."""

import numpy as np
import pytest

from ftc_core import build
from ftc_core.params import ParameterError, Params, load
from ftc_core.robot import Robot, RobotConfig
from ftc_core.scenario import run_offline

pytest.importorskip("mujoco")
from ftc_core.mujoco_plant import MujocoEngine  # noqa: E402

PAPER = "config/paper_puma600.yaml"


@pytest.mark.parametrize("config", [
    RobotConfig(),
    # a payload off the axis, scaled masses, COMs moved, rotor inertias, viscous friction
    RobotConfig(tool_mass=0.7, tool_com=(0.05, 0.01, 0.1), mass_scale=(1.1, 0.9, 1.2, 0.8, 1.0, 1.3),
                com_offsets=tuple(np.linspace(-0.01, 0.01, 18)), armature=True,
                viscous=(0.0, 0.1, 0.0, 0.0, 1e-4, 0.0)),
], ids=["paper", "payload-scaled-armature-viscous"])
def test_forward_dynamics_equal_pinocchios(config):
    """The compiled model is the plant's own Pinocchio model (not the URDF again): its
    accelerations are pin.aba's, friction included, to ~1e-12 relative."""
    robot = Robot(config)
    engine = MujocoEngine(robot)
    rng = np.random.default_rng(3)
    for _ in range(20):
        q, v, tau = rng.uniform(-3, 3, 6), rng.uniform(-2, 2, 6), rng.uniform(-20, 20, 6)
        want = robot.aba(q, v, tau + robot.friction(v))
        got = engine.accel(q, v, tau)
        assert np.max(np.abs(got - want)) <= 1e-10 * max(1.0, np.max(np.abs(want)))


def _q(over: dict, t_final: float) -> np.ndarray:
    p = load(PAPER).updated({**over, "scenario.t_final": t_final})
    return run_offline(p).traj.q


def test_the_paper_scenario_runs_the_same_on_either_plant():
    """Joint 5 free-swinging at 2.5 s, phase 1 and the start of phase 2: the closed loop on
    MuJoCo's RK4 at 1 ms stays within 1e-8 rad of Pinocchio's RK4 at 1 ms (6.1e-10 over
    the whole 35 s), and at 5 ms within the 1e-6 the speed goal allows."""
    ref = _q({"sim.integrator": "rk4", "sim.dt": 1e-3}, 8.0)
    one = _q({"sim.integrator": "mujoco", "sim.dt": 1e-3}, 8.0)
    five = _q({"sim.integrator": "mujoco", "sim.dt": 5e-3}, 8.0)
    assert np.max(np.abs(one - ref)) <= 1e-8
    assert np.max(np.abs(five - ref)) <= 1e-6
    assert np.max(np.abs(five - ref)) > 0        # a different integrator, not a copy


def test_a_locked_joint_is_integrated_by_pinocchio():
    """MuJoCo has no brake here: while a joint is locked the plant integrates Pinocchio's
    reduced system, so the held joint stays exactly at rest."""
    p = load(PAPER).updated({"sim.integrator": "mujoco", "fault.mode": "locked",
                             "scenario.t_final": 4.0})
    out = run_offline(p)
    after = out.traj.t >= 2.5 + 0.011
    q5 = out.traj.q[after, 4]
    assert np.all(q5 == q5[0]) and np.all(out.traj.v[after, 4] == 0.0)


def test_coulomb_friction_is_refused_with_the_reason():
    with pytest.raises(ParameterError, match="Coulomb"):
        Params.defaults().updated({"sim.integrator": "mujoco",
                                   "robot.coulomb": [0, 0, 0, 0, 0.01, 0]})
    with pytest.raises(ValueError, match="Coulomb"):
        MujocoEngine(Robot(RobotConfig(coulomb=(0, 0, 0, 0, 0.01, 0))))


def test_the_plant_built_from_params_uses_it():
    p = Params.defaults().updated({"sim.integrator": "mujoco"})
    arm = build.simulated_arm(p)
    arm.step(np.zeros(6))
    assert arm.plant.evaluations == 40     # 10 MuJoCo RK4 steps of 1 ms in the 10 ms hold
