"""ftc's controller and supervisor driving a plant written apart from ftc (tests/lab_plant.py):
ros2_control's state conventions, no step marks, no handshake, commands applied late.

Marked ``lab``, run by ``make test-lab``, not by ``make test``: it once failed now and then
(an answer held up longer than supervisor.command_delay read as a failure); since the
supervisor widens its candidate commands for answers that came late
(ftc_core.detector.oldest_in_effect) it passed 21 of 21 on an idle machine, too few yet to
call it reliable."""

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
    g = Graph(tmp_path, over, which=which)
    log = open(tmp_path / "lab_plant.log", "w")
    plant = subprocess.Popen([sys.executable, PLANT, "--delay", str(delay), "--fault-time",
                              "2.5", "--t-final", "3.0", "--subscribers", "2"]
                             + (["--effort-controller"] if commands == "ros2_control" else []),
                             env=g.env, stdout=log, stderr=subprocess.STDOUT)
    try:
        # (the monitor reads /joint_states transient_local, which the plant's volatile writer,
        # as joint_state_broadcaster's, does not offer: it goes by the plant's end)
        assert g.mon.spin_until(lambda: plant.poll() is not None, 90), g.logs()
        g.mon.spin_until(lambda: bool(g.mon.faults), 5)
    finally:
        if plant.poll() is None:
            plant.kill()
        codes = g.close()
    assert plant.returncode == 0 and set(codes.values()) == {0}, g.logs()
    assert "Traceback" not in g.logs()
    assert g.mon.faults, g.logs()
    first = g.mon.faults[0]
    assert (first.joint, first.mode) == (4, "free_swinging"), g.mon.faults
    assert 2.5 < first.time <= 2.55, first.time
