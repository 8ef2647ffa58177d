"""Failures beyond the first actuator, in the core: a second failure, a controller restart,
saturated commands.  (The same cases over DDS are in test_restart.py.)"""

import numpy as np
import pytest

from ftc_core.controller import Phase
from ftc_core.detector import FaultIsolator, MomentumObserver
from ftc_core.plant import Plant
from ftc_core.robot import Robot
from ftc_core.scenario import run_offline


@pytest.mark.parametrize("joint, t2", [(1, 10.0), (2, 8.0), (6, 4.0)])
def test_second_failure_is_isolated_and_stops_safely(paper_params, joint, t2):
    p = paper_params.updated({"fault.second_joint": joint, "fault.second_time": t2,
                              "scenario.t_final": t2 + 3.0})
    out = run_offline(p)
    dets = out.result["detections"]
    # both failures isolated, in order, and nothing else (the brakes make no third "failure")
    assert [d["joint"] for d in dets] == ["joint_5", f"joint_{joint}"]
    assert 0 < dets[1]["time"] - t2 <= 0.5
    c = out.controller
    assert c.phase is Phase.STOPPED and c.brakes_requested
    assert c.replan_result.reason == "second_failure"
    assert f"joint_{joint}" in c.replan_result.message
    # a safe stop: the whole arm is at rest, not falling
    # ... from the next step on: the brakes are on before the step after the detection
    k = int(np.searchsorted(out.traj.t, dets[1]["time"] + 0.01 - 1e-9))
    assert np.abs(out.traj.v[k:]).max() == 0.0


@pytest.mark.parametrize("t_restart", [12.0, 14.5, 16.0])
def test_restarted_controller_resyncs_and_still_lands(paper_params, t_restart):
    """A fresh controller at t_restart (phase 2: mid-cycle, in a coast, mid-landing), told
    only the known failure, re-plans from where the arm is and lands the free joint.

    It runs phase 1 again (2 s) and then needs the staged landing's ~17 s of phase 2: by the
    paper's t_f = 35 s it has not landed (it settles: the next test), so the task is given
    until 45 s (landed at 31.9, 37.1 and 36.9 s on 2026-12-15)."""
    out = run_offline(paper_params.updated({"scenario.t_final": 45.0}),
                      restart_controller_at=t_restart)
    c = out.controller
    assert c.events[1] == (t_restart, "phase1")          # re-planned at the restart
    r = out.result
    assert r["recovered"], r["errors"]
    assert r["errors"]["qB"] <= 2e-3 and r["errors"]["qB_dot"] <= 5e-5


@pytest.mark.parametrize("t_restart", [12.0, 13.0])
def test_a_restart_too_late_to_land_by_t_f_settles_instead(paper_params, t_restart):
    """With t_f = 22 s the restarted run cannot land (phase 1 again until 14-15 s, settle at
    16 s): from settle_at on the law only brakes, and the free link ends slower than phase 2
    found it, with the reason in result.json.  (At t_f = 35 s restarts at 12-16 s now land
    or end within the goals.)  After the restart at 13 s the gravity hold, engaged at 15 s
    and late, lands the link only after the parked window has begun (its approach at the
    late speed): within the goals at the t_f sample, not parked over the last 3 s."""
    p = paper_params.updated({"scenario.t_final": 22.0})
    r = run_offline(p, restart_controller_at=t_restart).result
    p2 = r["phase2"]
    assert not r["recovered"] and "not landed by" in p2["note"]
    assert p2["landed_at"] is None or p2["landed_at"] > 22.0 - 3.0, p2
    assert r["errors"]["qB_dot"] < p2["qdot_B_at_start"], (r["errors"], p2)


def test_saturated_command_is_not_a_fault():
    """The actuators clamp at their known limits; the observer does too, so a command 1.5x
    the limit on joint 1 leaves no residual (unclamped it would read ~49 N m)."""
    robot = Robot()
    plant = Plant(robot, np.zeros(6), dt=1e-3)
    obs = MomentumObserver(robot, 200.0)
    r_max = 0.0
    for k in range(10):
        tau = robot.gravity(plant.q)
        tau[0] = 1.5 * robot.effort_limit[0]
        r = obs.update(k * 0.01, plant.q, plant.v, tau)
        r_max = max(r_max, abs(r[0]))
        plant.step(tau, 0.01)
    assert r_max < 1e-3                  # joint 1's residual; its threshold is 0.05 N m
    assert plant.v[0] > 1.0              # it did move, at the clamped torque


def test_isolator_reports_each_joint_once_and_at_most_two():
    iso = FaultIsolator(np.full(6, 0.1))
    tau = np.zeros(6)
    big = np.zeros(6); big[4] = 1.0
    assert iso.update(0.0, big, tau).joint == 4
    assert iso.update(0.01, big, tau) is None            # joint 5 is known
    big[1] = 1.0
    assert iso.update(0.02, big, tau).joint == 1         # a second failure
    assert iso.update(0.03, np.ones(6), tau) is None     # the safe stop: no third
    assert [d.joint for d in iso.detections] == [4, 1]
