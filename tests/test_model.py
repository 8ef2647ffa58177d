"""The robot model: FK against an independent DH product, dynamics identities, data mapping."""

import math

import numpy as np
import pytest

from ftc_core import puma600 as P
from ftc_core.plant import Plant
from ftc_core.robot import Robot, RobotConfig

RNG = np.random.default_rng(3)
QS = [RNG.uniform(P.JOINT_LOWER, P.JOINT_UPPER) for _ in range(20)]


@pytest.fixture(scope="module")
def robot():
    return Robot()


@pytest.mark.parametrize("q", QS[:10])
def test_fk_matches_independent_dh_product(robot, q):
    A = P.dh_frames(q)
    expected = A[6][:3, 3] + 0.10 * A[6][:3, 2]
    assert np.allclose(robot.fk(q), expected, atol=1e-12)
    axes = robot.joint_axes(q)
    for i in range(6):
        assert np.allclose(axes[i], A[i][:3, 2], atol=1e-12)


def test_paper_initial_pose_is_47mm_from_paper_p0(robot):
    # errata: with these data FK(q(0)) is ~47 mm from the paper's p(0) (wrist centre)
    q0 = np.array([-1.57, -1.05, 1.05, 0.20, 3.00, 0.52])
    wc = P.dh_frames(q0)[6][:3, 3]
    d = np.linalg.norm(wc - np.array([0.125, -0.235, 0.806]))
    assert 0.040 < d < 0.055


@pytest.mark.parametrize("q", QS[:8])
def test_mass_matrix_spd_and_rnea_aba_consistent(robot, q):
    M = robot.mass_matrix(q)
    assert np.allclose(M, M.T, atol=1e-14)
    assert np.linalg.eigvalsh(M).min() > 0
    v = RNG.normal(size=6)
    tau = RNG.normal(size=6)
    a = robot.aba(q, v, tau)
    assert np.allclose(M @ a + robot.nle(q, v), tau, atol=1e-9)


def test_energy_conserved_unforced_gravity_free():
    r = Robot()
    r.model.gravity.linear = np.zeros(3)
    q0 = np.array([0.3, 0.4, -0.2, 0.5, 0.9, 0.1])
    plant = Plant(r, q0, dt=1e-3)
    plant.v = np.array([0.5, -0.4, 0.6, 1.0, -1.5, 2.0])
    e0 = r.kinetic_energy(plant.q, plant.v)
    for _ in range(200):
        plant.step(np.zeros(6), 0.01)
    e1 = r.kinetic_energy(plant.q, plant.v)
    assert abs(e1 - e0) / e0 < 1e-6


def _corke_dh():
    # Corke mdl_puma560.m standard DH (independent of the Paul re-expression)
    alpha = [math.pi / 2, 0, -math.pi / 2, math.pi / 2, -math.pi / 2, 0]
    a = [0, 0.4318, 0.0203, 0, 0, 0]
    d = [0, 0, 0.15005, 0.4318, 0, 0]
    return alpha, a, d


def test_paul_inertial_mapping_matches_corke_frames(robot):
    """World COM heights/radii of every link agree between Corke's model and ours."""
    alpha, a, d = _corke_dh()
    for q in QS[:6]:
        qc = q - P.Q_OFFSET_PAUL_MINUS_CORKE
        T = np.eye(4)
        ours = P.dh_frames(q)
        com_paul = P.com_paul()
        for i in range(6):
            T = T @ P.dh_transform(qc[i], d[i], a[i], alpha[i])
            if P.MASS[i] == 0:
                continue
            c_corke = T[:3, :3] @ P.COM_CORKE[i] + T[:3, 3]
            c_ours = ours[i + 1][:3, :3] @ com_paul[i] + ours[i + 1][:3, 3]
            # the two base frames may differ by a turn about z: compare z and radius
            assert abs(c_corke[2] - c_ours[2]) < 3e-3
            assert abs(np.hypot(*c_corke[:2]) - np.hypot(*c_ours[:2])) < 3e-3


def test_tool_mass_changes_dynamics_and_armature_option():
    q = QS[0]
    base = Robot().mass_matrix(q)
    heavy = Robot(RobotConfig(tool_mass=1.0)).mass_matrix(q)
    assert heavy[0, 0] > base[0, 0]
    arm = Robot(RobotConfig(armature=True)).mass_matrix(q)
    assert np.allclose(np.diag(arm - base), P.reflected_armature(), atol=1e-12)
    assert P.reflected_armature()[4] == pytest.approx(0.17, rel=0.03)  # errata figure


# ---------------------------------------------------------------- the plant's integrators
def _hold_run(integrator: str, fault_time: float, dt: float = 1e-3, steps: int = 120,
              tol: float = 1e-9):
    """The PUMA under a fixed torque profile (gravity held, a push on joints 1 and 5),
    joint 5 failing free-swinging at ``fault_time``; (q, qdot) every 10 ms."""
    from ftc_core.faults import Fault
    r = Robot()
    q0 = np.array([0.1, -0.4, 0.3, 0.2, 0.5, 0.1])
    plant = Plant(r, q0, dt=dt, faults=[Fault(4, fault_time, "free_swinging")],
                  integrator=integrator, tolerance=tol)
    tau0 = r.gravity(q0)
    out = []
    for k in range(steps):
        tau = tau0 + np.array([0.5, 0, 0, 0, 0.02, 0]) * math.sin(0.3 * k)
        plant.step(tau, 0.01)
        out.append(np.concatenate((plant.q, plant.v)))
    return np.array(out), plant


def _close(got, ref):
    # the free link swings up to 11 rad/s: positions to 1e-8 rad, velocities to 5e-8 rad/s
    assert np.max(np.abs(got[:, :6] - ref[:, :6])) < 1e-8
    assert np.max(np.abs(got[:, 6:] - ref[:, 6:])) < 5e-8


def test_dopri5_matches_fine_rk4_and_takes_one_step_per_period_when_smooth():
    ref, _ = _hold_run("rk4", 0.5, dt=2.5e-4)
    got, plant = _hold_run("dopri5", 0.5)
    _close(got, ref)
    # smooth held-torque dynamics: one Dormand-Prince step (7 evaluations) per 10 ms
    assert plant.evaluations <= 8 * 120


def test_dopri5_cuts_the_interval_at_a_fault_onset():
    # the failure at 0.505 s, inside a control period: integrated up to it with the
    # actuator's torque, then without (rk4 at 0.5 ms lands on 0.505 exactly)
    ref, _ = _hold_run("rk4", 0.505, dt=5e-4)
    got, _ = _hold_run("dopri5", 0.505)
    _close(got, ref)
    late, _ = _hold_run("dopri5", 0.51)      # the onset a period later: measurably different
    assert np.max(np.abs(late - ref)) > 1e-5


def _friction_run(coulomb: float, stiff: bool, tol: float, steps: int = 60,
                  knee: float = 1e-3):
    """Joint 5 failing free-swinging at 0.1 s against Coulomb friction (gravity pulls it
    with 0.011 N m here: 0.005 lets it swing through the knee at each reversal, 0.05 holds
    it stuck) while joint 1 is pushed to and fro; (q, qdot) every 10 ms.  The knee is a
    1 mrad/s one by default: at the plant's default (1e-5 rad/s) a 1e-12 dopri5 reference
    of the stuck link takes 8.4 million evaluations."""
    from ftc_core.faults import Fault
    r = Robot(RobotConfig(viscous=[0, 0, 0, 0, 5e-5, 0], coulomb=[0, 0, 0, 0, coulomb, 0],
                          coulomb_knee=knee))
    q0 = np.array([0.1, -0.4, 0.3, 0.2, 0.5, 0.1])
    plant = Plant(r, q0, faults=[Fault(4, 0.1, "free_swinging")], integrator="dopri5",
                  tolerance=tol, stiff=stiff)
    tau0 = r.gravity(q0)
    out = []
    for k in range(steps):
        plant.step(tau0 + np.array([0.5, 0, 0, 0, 0, 0]) * math.sin(0.3 * k), 0.01)
        out.append(np.concatenate((plant.q, plant.v)))
    return np.array(out), plant


@pytest.mark.parametrize("coulomb", [0.005, 0.05], ids=["swinging", "stuck"])
def test_a_stiff_coulomb_knee_is_stepped_implicitly_as_accurately_as_dopri5(coulomb):
    """Where the knee is stiff, the extrapolated linearly implicit Euler step: as close to a
    1e-12 dopri5 reference as dopri5 at the same tolerance, in a fraction of the model
    evaluations (dopri5's steps there are cut by stability, not accuracy)."""
    ref, _ = _friction_run(coulomb, False, 1e-12)
    old, p_old = _friction_run(coulomb, False, 1e-9)
    new, p_new = _friction_run(coulomb, True, 1e-9)
    assert p_new.stiff_steps > 0 and p_old.stiff_steps == 0
    for got in (old, new):
        _close(got, ref)
    # swinging (up to 11 rad/s): fewer evaluations; stuck: dopri5 needs ~160 times as many
    assert p_new.evaluations < (p_old.evaluations / 2 if coulomb < 0.01
                                else p_old.evaluations / 50)


def test_at_the_default_knee_the_implicit_step_is_as_accurate_as_dopri5_for_far_less():
    """The 1e-5 rad/s knee turns each reversal of the swinging link into a near-kink: at
    1e-9 both methods are a few 1e-7 rad from the 1e-12 reference (dopri5 1.5e-7, the
    implicit step 2.8e-7), the implicit one in 1/170 of the evaluations."""
    ref, _ = _friction_run(0.005, False, 1e-12, knee=1e-5)
    old, p_old = _friction_run(0.005, False, 1e-9, knee=1e-5)
    new, p_new = _friction_run(0.005, True, 1e-9, knee=1e-5)
    e_old = np.max(np.abs(old[:, :6] - ref[:, :6]))
    e_new = np.max(np.abs(new[:, :6] - ref[:, :6]))
    assert e_new < 1e-6 and e_new < 3 * e_old
    assert np.max(np.abs(new[:, 6:] - ref[:, 6:])) < 3e-6
    assert p_new.evaluations < p_old.evaluations / 50


def test_where_both_would_do_the_plant_takes_the_method_cheaper_lately():
    """Near dopri5's stability limit the dynamics may be stuck (the implicit step crosses
    a period in one) or fast anyway (a UR10 with friction on every joint slipping through its
    knees: ~0.1 ms a step either way, where the implicit one costs more a step): each method
    is tried once, then the one that advanced more per evaluation lately, the other every
    PROBE_EVERY-th time so its rate stays current."""
    from ftc_core.plant import PROBE_EVERY
    plant = Plant(Robot(RobotConfig(coulomb=[0, 0, 0, 0, 0.01, 0])), np.zeros(6),
                  integrator="dopri5")
    assert plant._prefer_implicit()                        # nothing measured: implicit first
    plant._rate_lie = 1e-4
    assert not plant._prefer_implicit()                    # then dopri5 once
    plant._rate_dop = 1e-5                                 # the implicit step 10x cheaper
    picks = [plant._prefer_implicit() for _ in range(3 * PROBE_EVERY)]
    assert picks.count(False) == 3 and all(picks[i] != ((i + 1) % PROBE_EVERY == 0)
                                           for i in range(len(picks)))
    plant._rate_dop = 1e-3                                 # dopri5 cheaper: the reverse
    picks = [plant._prefer_implicit() for _ in range(2 * PROBE_EVERY)]
    assert picks.count(True) == 2


def test_the_stiff_step_is_off_without_coulomb_friction():
    """Viscous friction alone (or none) is never stiff here: dopri5 as before, bit for bit."""
    for cfg in (RobotConfig(), RobotConfig(viscous=[0, 0, 0, 0, 1e-4, 0])):
        assert not Plant(Robot(cfg), np.zeros(6), integrator="dopri5", stiff=True).stiff
    assert not Plant(Robot(RobotConfig(coulomb=[0, 0, 0, 0, 0.01, 0])), np.zeros(6),
                     integrator="rk4", stiff=True).stiff


def test_integrator_parameters_are_checked():
    from ftc_core.params import ParameterError, load
    import os
    cfg = os.path.join(os.path.dirname(__file__), "..", "config", "paper_puma600.yaml")
    with pytest.raises(ParameterError):
        load(cfg).updated({"sim.integrator": "euler"})
    # dopri5 has no fixed step: sim.dt need not divide the control period
    assert load(cfg).updated({"sim.integrator": "dopri5", "sim.dt": 0.003})["sim.dt"] == 0.003
    with pytest.raises(ValueError):
        Plant(Robot(), np.zeros(6), integrator="euler")


@pytest.mark.parametrize("overrides", [
    {"sim.integrator": "dopri5"}, {"sim.integrator": "rk4"}, {"sim.integrator": "mujoco"},
    # the stiff step's chooser and the sensor's noise draws carry over from step to step
    {"robot.coulomb": [0, 0, 0, 0, 0.5, 0], "sim.noise_position": 1e-4,
     "sim.noise_velocity": 1e-3}], ids=["dopri5", "rk4", "mujoco", "coulomb+noise"])
def test_an_arm_ahead_is_the_arm_stepped_and_leaves_it_as_it_was(overrides):
    """SimulatedArm.ahead (the realtime sim integrates a step when its command arrives):
    bit for bit what stepping the arm itself gives, reading included, over 200 steps that
    start and stop the free link; the arm it was taken from does not move."""
    import os
    if overrides.get("sim.integrator") == "mujoco":
        pytest.importorskip("mujoco")
    from ftc_core import build
    from ftc_core.params import load
    p = load(os.path.join(os.path.dirname(__file__), "..", "config", "paper_puma600.yaml")
             ).updated({"fault.time": 0.5, **overrides})
    a, b = build.simulated_arm(p), build.simulated_arm(p)
    rng = np.random.default_rng(5)
    for _ in range(200):
        tau = rng.normal(0, 5, 6)
        before = (a.k, a.q.copy(), a.v.copy(), a.measure())
        b.measure()                  # (each state is read once, as the sim publishes it)
        ahead, clamped = a.ahead(tau, brakes=False)
        assert (a.k, a.measure()) == (before[0], before[3])
        assert np.array_equal(a.q, before[1]) and np.array_equal(a.v, before[2])
        assert clamped == b.step(tau)
        m, mb = ahead.measure(), b.measure()
        assert ahead.k == b.k and np.array_equal(ahead.q, b.q) and np.array_equal(ahead.v, b.v)
        assert all(np.array_equal(x, y) for x, y in ((m.q, mb.q), (m.v, mb.v), (m.effort, mb.effort)))
        a = ahead
    braked, _ = a.ahead(np.zeros(6), brakes=True)
    assert braked.brakes_engaged and not a.brakes_engaged
