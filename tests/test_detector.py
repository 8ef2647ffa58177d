"""The momentum residual: no false alarm fault-free, fast isolation of the failed joint."""

import numpy as np
import pytest

from ftc_core.controller import Phase
from ftc_core.params import Params
from ftc_core.scenario import run_offline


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
