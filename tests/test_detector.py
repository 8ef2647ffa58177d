"""The momentum residual: no false alarm fault-free, fast isolation of the failed joint."""

from pathlib import Path

import numpy as np
import pytest

from ftc_core.controller import Phase
from ftc_core.params import Params
from ftc_core.scenario import run_offline

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def fault_free():
    p = Params.defaults().updated({"fault.joint": 0, "fault.mode": "none",
                                   "scenario.t_final": 6.0})
    return run_offline(p)


def test_no_false_alarm_fault_free(fault_free):
    assert fault_free.detection is None
    r = np.abs(fault_free.traj.residual)
    assert r[:, 4].max() < 5e-4      # errata: ~2e-4 on joint 5
    assert r.max() < 1e-2            # errata: ~2e-3 elsewhere
    assert fault_free.controller.phase is Phase.NOMINAL


@pytest.mark.parametrize("t_fault", [1.2, 2.5, 3.7])
def test_detects_and_isolates_joint5(t_fault):
    p = Params.defaults().updated({"fault.time": t_fault, "scenario.t_final": t_fault + 0.2})
    out = run_offline(p)
    assert out.detection is not None
    assert out.detection.joint == 4
    assert 0 < out.detection.time - t_fault <= 0.030 + 1e-9
    assert out.detection.mode == "free_swinging"
    assert out.controller.phase is Phase.PHASE1  # re-planned on the detection, not the injection


def test_torque_loss_is_isolated_on_joint2():
    p = Params.defaults().updated({"fault.joint": 2, "fault.mode": "torque_loss",
                                   "fault.scale": 0.5, "scenario.t_final": 3.0})
    out = run_offline(p)
    assert out.detection is not None and out.detection.joint == 1
    assert out.detection.mode == "torque_loss"
    assert not out.result["replan"]["success"]  # not a free-swinging failure: safe hold


def _isolate(offset: float, delivered: float, tau_after: float = -0.11) -> tuple:
    """A synthetic joint-0 residual: ``offset`` (model error) for 1 s, then an actuator that
    delivers ``delivered`` x the command while the command grows to ``tau_after``."""
    from ftc_core.detector import FaultIsolator
    iso = FaultIsolator(np.array([0.05]), relative=0.2)
    d, k = None, 0
    while d is None and k < 200:
        t = 0.01 * k
        tau = -0.004 if t < 1.0 else -0.004 + (tau_after + 0.004) * min(1.0, (t - 1.0) / 0.08)
        r = offset + (0.0 if t < 1.0 else -(1.0 - delivered) * tau)
        d = iso.update(t, np.array([r]), np.array([tau]))
        k += 1
    return d, -d.residual / tau


@pytest.mark.parametrize("offset", [-0.026, 0.0, 0.026])
def test_the_mode_is_judged_off_the_residuals_offset_before_the_failure(offset):
    """Model error leaves an offset in r before any failure (a campaign draw with masses
    20 % and COMs 1 cm off: -0.026 N m); -r/tau with it in read a free-swinging joint as
    torque_loss (0.77) and stopped the arm.  Judged on r's departure from its level 0.2-0.3 s
    before the trip it is free-swinging; a torque loss (half the command) stays one."""
    d, raw = _isolate(offset, delivered=0.0)
    assert d.mode == "free_swinging"
    if offset < 0:
        assert raw < 0.8          # what the raw ratio alone would have called torque_loss
    d, _ = _isolate(offset, delivered=0.5, tau_after=-0.3)
    assert d.mode == "torque_loss"


def test_a_free_swinging_failure_under_mass_and_com_error_is_not_taken_for_torque_loss():
    """The campaign draw itself (masses 20 % and COMs 1 cm off, seed 709835): joint 5 alone,
    free-swinging (before: torque_loss at 3.14 s, then a second 'failure' of joint 4)."""
    from ftc_core.params import load
    p = load("config/paper_puma600.yaml").updated({
        "fault.time": 3.06, "model.com_error": 0.01, "model.com_error_seed": 709835,
        "model.mass_scale": [1.089, 0.927, 1.177, 1.033, 1.013, 1.141],
        "scenario.p_desired": [0.481168, 0.470949, -0.388096], "scenario.t_final": 3.5})
    out = run_offline(p)
    assert [(d["joint"], d["mode"]) for d in out.result["detections"]] == [
        ("joint_5", "free_swinging")]
    assert out.controller.phase is Phase.PHASE1


@pytest.mark.parametrize("over, t_final, second", [
    # masses 20 % off: a healthy joint_1 read 0.071 N m on a 0.014 N m command in phase 1
    ({"fault.time": 3.04, "model.mass_scale": [1.152, 1.152, 0.804, 1.01, 1.018, 0.808],
      "scenario.p_desired": [0.371139, 0.473421, -0.404627]}, 3.9, "joint_1"),
    # exact model, joint 6 failed with an off-axis payload, spinning at 17 rad/s: joint_5
    ({"fault.joint": 6, "fault.time": 4.16, "robot.tool_com": [0.05, 0.0, 0.1],
      "robot.tool_mass": 0.5, "scenario.p_desired": [0.379532, 0.091104, 0.329925]},
     5.0, "joint_5"),
], ids=["masses-20%", "joint6-spinning"])
def test_the_recoverys_motion_makes_no_false_second_failure(over, t_final, second):
    """Two campaign draws (robustness.yaml, seed 12) whose recovery the isolator stopped with
    a false second failure: after the first detection the other joints' thresholds add a
    fraction of their momentum balance's terms (detector.dynamic_threshold)."""
    from ftc_core.params import load
    p = load("config/paper_puma600.yaml").updated({**over, "scenario.t_final": t_final})
    assert [d["joint"] for d in run_offline(p).result["detections"]] == [
        f"joint_{over.get('fault.joint', 5)}"]
    off = run_offline(p.updated({"detector.dynamic_threshold": 0.0})).result["detections"]
    assert [d["joint"] for d in off][1:] == [second]      # what it did without


def test_the_gravity_spread_is_each_links_part_in_magnitude():
    """Robot.gravity_spread: the links' parts J_com^T m g, whose signed sum is g(q), counted
    in magnitude (the Panda's joint 2 at this pose: g 16.4 N m, spread 23.1)."""
    import pinocchio as pin
    from ftc_core import build
    from ftc_core.params import load
    p = load("config/panda.yaml")
    rob = build.model_robot(p)
    q = np.array(p["scenario.q0"], float) + 0.3
    parts = []
    for k in range(1, rob.model.njoints):
        one = rob.model.copy()
        for j in range(1, one.njoints):
            if j != k:
                one.inertias[j] = pin.Inertia.Zero()
        parts.append(pin.computeGeneralizedGravity(one, one.createData(), q))
    np.testing.assert_allclose(sum(parts), rob.gravity(q), atol=1e-9)
    np.testing.assert_allclose(np.abs(parts).sum(axis=0), rob.gravity_spread(q), atol=1e-9)
    assert rob.gravity_spread(q)[1] > 1.3 * abs(rob.gravity(q)[1])


# Panda campaign (config/campaigns/panda.yaml, seed 11, masses 10 %): with beta's margin
# on the net gravity, panda_joint5 read 0.065 N m over its 0.052 at 12.12 s
@pytest.mark.parametrize("index", [1, 16])
def test_a_panda_with_masses_off_makes_no_false_second_failure(index):
    from campaign_draws import campaign_draw
    from ftc_core.params import load
    draw = campaign_draw("model masses 10 %", index, spec_path=ROOT / "config" / "campaigns"
                         / "panda.yaml")
    res = run_offline(load(ROOT / "config" / "panda.yaml").updated(draw)).result
    assert [(d["joint"], d["mode"]) for d in res["detections"]] == [
        ("panda_joint6", "free_swinging")]


@pytest.mark.parametrize("t_fault", [2.503, 3.0038, 3.4840, 1.2345, 0.9876])
def test_a_failure_between_samples_is_free_swinging(t_fault):
    """A failure f into a 10 ms interval shows as f of the lost torque at the next sample
    (-r/tau 0.7 at 2.503 s, read as torque_loss); judged again over the observer's settling
    window it is free-swinging, within two samples."""
    p = Params.defaults().updated({"fault.time": t_fault, "scenario.t_final": t_fault + 0.2})
    out = run_offline(p)
    assert [(d["joint"], d["mode"]) for d in out.result["detections"]] == [
        ("joint_5", "free_swinging")]
    assert 0 < out.detection.time - t_fault <= 0.020 + 1e-9
    assert out.controller.phase is Phase.PHASE1


def test_a_torque_loss_between_samples_stays_torque_loss():
    p = Params.defaults().updated({"fault.joint": 2, "fault.mode": "torque_loss",
                                   "fault.scale": 0.5, "fault.time": 2.5037,
                                   "scenario.t_final": 3.0})
    out = run_offline(p)
    assert [(d["joint"], d["mode"]) for d in out.result["detections"]] == [
        ("joint_2", "torque_loss")]


@pytest.mark.parametrize("gain, period, n", [(200.0, 0.01, 1), (200.0, 0.002, 8),
                                             (200.0, 0.001, 15), (50.0, 0.01, 6)])
def test_the_settling_window_follows_the_observers_pole(gain, period, n):
    from ftc_core.detector import settle_samples
    assert settle_samples(gain, period) == n
    x = 0.5 * gain * period
    a = abs((1 - x) / (1 + x))
    assert a ** n <= 0.05 and (n == 1 or a ** (n - 1) > 0.05)


def test_a_lagging_residual_is_judged_against_the_filtered_command():
    """At 2 ms the residual's filter lags a command that grows after the failure: against
    the raw command -r/tau is ~0.3 at the trip; against the command through the same filter
    it is 1, and the isolator waits out the window before calling anything torque_loss."""
    from ftc_core.detector import FaultIsolator, settle_samples
    K, h = 200.0, 0.002
    x = 0.5 * K * h
    a, b = (1 - x) / (1 + x), 2 * x / (1 + x)
    n = settle_samples(K, h)
    for delivered, mode in ((0.0, "free_swinging"), (0.5, "torque_loss")):
        iso = FaultIsolator(np.array([0.01]), settle_samples=n)
        r = tf = 0.0
        d, k, trip = None, 0, None
        while d is None:
            t = 1.0 + h * k
            tau = -0.02 - 2.0 * (t - 1.0)             # grows as the free link falls away
            r = a * r + b * (-(1.0 - delivered) * tau)
            tf = a * tf + b * tau
            if trip is None and abs(r) > 0.01:
                trip = k
            d = iso.update(t, np.array([r]), np.array([tau]), tau_filtered=np.array([tf]))
            k += 1
        assert d.mode == mode
        assert k - 1 - trip == (0 if mode == "free_swinging" else n)


@pytest.mark.parametrize("period", [0.002, 0.001])
def test_the_paper_failure_is_free_swinging_at_faster_control_periods(period):
    """A 500 Hz / 1 kHz arm: the paper's failure (before: torque_loss at 2 ms, residual
    3.5e-3 over 3.0e-3 N m, nothing recovered)."""
    from ftc_core.params import load
    p = load("config/paper_puma600.yaml").updated({"control.period": period,
                                                    "scenario.t_final": 2.8})
    out = run_offline(p)
    assert [(d["joint"], d["mode"]) for d in out.result["detections"]] == [
        ("joint_5", "free_swinging")]
    assert 0 < out.detection.time - 2.5 <= 0.020 + 1e-9


def _delayed_run(delay: int, covered: bool, t_final: float = 3.0) -> list:
    """The paper scenario with every command reaching the actuators ``delay`` periods late
    and nothing saying which was applied (sim.command_delay_steps): the detections, with the
    thresholds covering the spread of the last three answers (supervisor.command_delay 2)
    or of the newest alone (0: no cover)."""
    from ftc_core.params import load
    # a softer joint pole: the uncompensated controller stays stable under the delay
    p = load("config/paper_puma600.yaml").updated({
        "scenario.t_final": t_final, "control.pole": 0.9, "sim.command_delay_steps": delay,
        "supervisor.command_delay": 2 if covered else 0})
    return [(d["joint"], round(d["time"], 2), d["mode"])
            for d in run_offline(p).result["detections"]]


@pytest.mark.parametrize("delay", [0, 1, 2])
def test_an_unknown_command_delay_of_up_to_two_periods_makes_no_false_failure(delay):
    """Judged with the answer to the state before, a 1-2 period delay read as a joint_2
    failure at 0.01 s; with the thresholds covering the candidates' spread, only joint 5."""
    assert _delayed_run(delay, covered=True) == [("joint_5", 2.51, "free_swinging")]
    if delay:
        assert _delayed_run(delay, covered=False)[0][:2] == ("joint_2", 0.01)


def test_late_answers_widen_the_commands_judged_with():
    """A plant that does not mark its steps held, over the interval before state k, one of
    the answers up to command_delay before k - 1 ...; when the answers came late (state
    k - command_delay reached the supervisor while the newest command there answered
    k - 6), back to that one, never further than late_covered."""
    from ftc_core.detector import oldest_in_effect
    assert oldest_in_effect(held=99, command_delay=2, newest_then=97) == 97
    assert oldest_in_effect(held=99, command_delay=2, newest_then=98) == 97
    assert oldest_in_effect(held=99, command_delay=2, newest_then=None) == 97
    assert oldest_in_effect(held=99, command_delay=2, newest_then=94) == 94
    assert oldest_in_effect(held=99, command_delay=2, newest_then=10,
                            late_covered=20) == 79
