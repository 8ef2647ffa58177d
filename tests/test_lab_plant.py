"""ftc's controller and supervisor driving a plant written apart from ftc (tests/lab_plant.py):
ros2_control's state conventions, no step marks, no handshake, commands applied late, and
the whole paper run to a recovery.

Marked ``lab``, run by ``make test-lab``, not by ``make test``: realtime runs on the wall
clock, whose pass rate over many runs of a loaded machine is not measured enough yet to
gate a merge (the runs measured: docs/ros2_control.md)."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from ftc_core.build import joint_names
from ftc_core.params import load
from ftc_ros.procs import NODES
from ros_graph import CONFIG, Graph

PLANT = os.path.join(os.path.dirname(__file__), "lab_plant.py")


def run_plant(g: Graph, args: list[str], timeout: float, then, then_timeout: float) -> None:
    """The lab plant (joint_5 failing at 2.5 s) run to its end beside the graph's nodes
    (its states stop at --t-final), the graph spun until ``then()`` or ``then_timeout``
    more, and closed: the plant and every node exit 0, no traceback."""
    log = open(os.path.join(g.tmp, "lab_plant.log"), "w")
    plant = subprocess.Popen([sys.executable, PLANT, "--fault-time", "2.5",
                              "--subscribers", "2"] + args,
                             env=g.env, stdout=log, stderr=subprocess.STDOUT)
    try:
        assert g.mon.spin_until(lambda: plant.poll() is not None, timeout), g.logs()
        g.mon.spin_until(then, then_timeout)
    finally:
        if plant.poll() is None:
            plant.kill()
        codes = g.close()
    assert plant.returncode == 0 and set(codes.values()) == {0}, g.logs()
    assert "Traceback" not in g.logs()


@pytest.mark.lab
@pytest.mark.parametrize("delay, commands, judged_with", [
    (0, "ftc", "ftc"), (1, "ftc", "ftc"), (1, "ros2_control", "ftc"),
    (1, "ros2_control", "ros2_control")])
def test_a_foreign_plant_with_a_command_delay_is_judged_without_a_false_failure(
        tmp_path, delay, commands, judged_with):
    """Each command reaches the plant's actuators 1-2 periods after the state it answers (the
    plant steps on the command it holds at its tick: one period, plus ``delay``), and
    nothing says which one was applied.  Judged with the answer to
    the state before, that read as a failure within the first periods; the supervisor's
    thresholds cover the spread of the commands that may be in effect
    (supervisor.command_delay), so before the failure nothing trips and after it joint_5
    is isolated free-swinging -- also when the supervisor reads only the effort
    controller's unstamped arrays (supervisor.commands ros2_control).  (The recovery is
    not asked here: the run ends 0.5 s after the failure; tests/test_stack_plant.py runs
    one to the end.)"""
    which = tuple(n for n in NODES if n[1] != "ftc_sim")
    over = {"sim.mode": "realtime", "interface.sim_node": "lab_arm",
            "control.command_delay": 1 + delay, "scenario.t_final": 3.5,
            "interface.commands": commands, "supervisor.commands": judged_with}
    if commands == "ros2_control":
        # the effort controller's joints, as a controllers.yaml might list them
        over["interface.command_joints"] = sorted(joint_names(load(CONFIG)))
    g = Graph(tmp_path, over, which=which, streams=("fault", "diag"))
    run_plant(g, ["--delay", str(delay), "--t-final", "3.0"]
              + (["--effort-controller"] if commands == "ros2_control" else []), 90,
              lambda: bool(g.mon.faults), 5)
    assert g.mon.faults, g.logs()
    first = g.mon.faults[0]
    assert (first.joint, first.mode) == (4, "free_swinging"), g.mon.faults
    assert 2.5 < first.time <= 2.55, first.time


@pytest.mark.lab
def test_a_foreign_plant_is_driven_to_a_recovery(tmp_path):
    """The whole paper scenario on the lab plant, in realtime, the controller commanding it
    as a JointGroupEffortController and holding the arm itself on a safe stop (the plant
    has no brakes): joint_5 isolated free-swinging, and the arm parked over the last 3 s,
    judged on the plant's states (exact sensors: its true state)."""
    import numpy as np
    from ftc_core.build import plant_robot
    from ftc_core.results import Trajectory, parked
    names = joint_names(load(CONFIG))
    which = tuple(n for n in NODES if n[1] != "ftc_sim")
    over = {"sim.mode": "realtime", "interface.sim_node": "lab_arm",
            "control.command_delay": 1, "interface.commands": "ros2_control",
            "interface.command_joints": sorted(names), "interface.safe_stop": "hold"}
    p = load(CONFIG).updated(over)
    g = Graph(tmp_path, over, which=which)
    run_plant(g, ["--t-final", str(p["scenario.t_final"]), "--effort-controller"], 150,
              lambda: False, 1.5)                 # (then the nodes' last reports)
    assert [(d.joint, d.mode) for d in g.mon.faults] == [(4, "free_swinging")], g.mon.faults
    assert 2.5 < g.mon.faults[0].time <= 2.55, g.mon.faults
    keys = sorted(g.mon.states)
    assert keys[-1] == pytest.approx(p["scenario.t_final"]), keys[-1]
    ts = np.array(keys)
    q = np.array([g.mon.states[k][1] for k in keys])
    v = np.array([g.mon.states[k][2] for k in keys])
    qd = np.array([float(x) for x in
                   g.mon.diag["ftc_controller"]["q_desired"].strip("[]").split(",")])
    pk = parked(plant_robot(p), Trajectory(ts, q, v, q, q, q, []), qd, 4,
                np.array([0, 1, 2, 3, 5]), np.array(p["scenario.p_desired"]))
    assert pk["ok"], pk
