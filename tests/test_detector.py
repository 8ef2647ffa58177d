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
