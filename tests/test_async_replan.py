"""The control loop never blocks on the re-plan (issue 37, goal 4): the plan is computed
beside it while every state is answered, the failed joint free and the actuated joints on
their reference; the recovery starts from where the arm is when the plan comes in."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ftc_core.params import load
from ftc_core.scenario import run_offline

from ros_graph import CONFIG, Graph


@pytest.mark.parametrize("latency", [0.2, 0.5])
def test_a_re_plan_that_lands_late_still_recovers_the_paper_run(latency):
    p = load(CONFIG).updated({"control.replan_latency": latency})
    out = run_offline(p)
    res, tr = out.result, out.traj
    assert res["recovered"], res["parked"]
    k_d = int(round(res["fault"]["detected_at"] / 0.01))
    n_lat = int(round(latency / 0.01))
    # while it is on its way: the failed joint gets no torque, the others are commanded
    waiting = tr.phase[k_d:k_d + n_lat]
    assert set(waiting) == {"nominal (re-planning)"}, set(waiting)
    assert tr.phase[k_d + n_lat] == "phase1"
    assert np.all(tr.tau_cmd[k_d:k_d + n_lat, 4] == 0.0)
    assert np.all(np.abs(tr.tau_cmd[k_d:k_d + n_lat, :4]).max(axis=1) > 0)


# the UR5's re-plan (0.24 s, 24 periods; the PUMA's is 45 ms, 4-5 periods) leaves the loop
# blocking long enough to be told from the plant's few held steps of a message come late
UR5 = str(Path(CONFIG).parent / "ur5.yaml")


def _uncommanded(tmp_path, async_replan: bool) -> tuple[int, int, list]:
    """The controller's periods without a command, and the plant's steps held on an older
    state's answer from its first report after 1 s (its reports come every 100 steps and at
    a wall-clock heartbeat) to 1.3 s after the failure: the run's first second, where the
    re-plan worker's interpreter starts beside the loop, is not counted (a stall there is
    not the re-plan's)."""
    tmp_path.mkdir()
    # the failure at 3.2 s: the monitor's first report of the sim can come as late as its
    # third (step 300: the ones before it written before its reader matched); the window
    # ends before phase 2 (at 5 s), whose decisions are another test's subject
    g = Graph(tmp_path, {"sim.mode": "realtime", "scenario.t_final": 4.5, "fault.time": 3.2,
                         "control.async_replan": async_replan}, config=UR5)

    def sim_step() -> int:
        return int(g.mon.diag.get("ftc_sim", {}).get("step", 0))
    try:
        # the sim reports at every 100th step
        assert g.mon.spin_until(lambda: sim_step() >= 100, 30.0), g.logs()
        assert sim_step() < 320, g.mon.diag     # the window opens before the failure
        held_from = int(g.mon.diag["ftc_sim"]["held_steps"])
        assert g.mon.spin_until(lambda: bool(g.mon.faults), 10.0), g.logs()
        assert g.mon.spin_until(
            lambda: "phase1" in g.mon.diag.get("ftc_controller", {}).get("phase", ""), 10.0), \
            g.mon.diag
        assert g.mon.spin_until(lambda: sim_step() >= 450, 10.0), g.logs()
        # (the controller's full status: after the run's end its stale-state warning, which
        # has no counters, can be the last one here until its next heartbeat)
        assert g.mon.spin_until(lambda: "periods_without_command" in g.mon.diag.get(
            "ftc_controller", {}), 5.0), g.mon.diag
        n = int(g.mon.diag["ftc_controller"]["periods_without_command"])
        held = int(g.mon.diag["ftc_sim"]["held_steps"]) - held_from
    finally:
        codes = g.close()
    assert set(codes.values()) == {0} and "Traceback" not in g.logs()
    return n, held, g.mon.faults


@pytest.mark.realtime
def test_in_realtime_every_period_is_commanded_through_the_re_plan(tmp_path):
    n_async, held_async, faults = _uncommanded(tmp_path / "async", True)
    n_block, held_block, _ = _uncommanded(tmp_path / "blocking", False)
    assert [(d.joint, d.mode) for d in faults] == [(4, "free_swinging")]
    # the plant's count (on-time steps run on the answer to an older state) is the truth:
    # blocking, the re-plan leaves its duration's steps on the last torque (35-69 measured,
    # the re-plan's 24 periods and the catch-up behind them); in its worker process only
    # the messages the two shared cores delay past the next tick while the worker computes
    # (0-4 in 17 runs): at most a tenth of the blocked count
    got = (n_async, held_async, n_block, held_block)
    assert held_block >= 20 and held_async <= 0.1 * held_block, got
    # and the controller's own count says so without the plant's help
    assert n_async <= 3 and n_block >= 5, got


@pytest.mark.realtime
def test_in_realtime_phase_2_decisions_are_computed_beside_the_loop(tmp_path):
    """Each decision of the predictive law (15-45 ms here, some 220-600 ms, ~130 ms under
    Coulomb friction) is asked ahead of its instant and computed in the worker process:
    through four of them the plant runs at most 2 steps on an older state's answer (in the
    callback: 5), and one that came in late was asked again."""
    # the failure after the first seconds, which the re-plan worker's start (a fresh
    # interpreter importing the planner) shares with the run: a stall there is another
    # test's subject (test_in_realtime_every_period_is_commanded_through_the_re_plan)
    g = Graph(tmp_path, {"sim.mode": "realtime", "scenario.t_final": 10.0, "fault.time": 3.5})

    def sim_at(step: int) -> bool:
        return int(g.mon.diag.get("ftc_sim", {}).get("step", 0)) >= step
    try:
        assert g.mon.spin_until(lambda: sim_at(500), 30.0), g.logs()   # phase 2 starts
        held_from = int(g.mon.diag["ftc_sim"]["held_steps"])
        assert g.mon.spin_until(lambda: sim_at(900), 10.0), g.logs()
        held = int(g.mon.diag["ftc_sim"]["held_steps"]) - held_from
        ctl = dict(g.mon.diag["ftc_controller"])
    finally:
        codes = g.close()
    assert set(codes.values()) == {0} and "Traceback" not in g.logs()
    assert [(d.joint, d.mode) for d in g.mon.faults] == [(4, "free_swinging")]
    assert int(ctl["decisions_ahead"]) >= 3, ctl
    # the lead: the measured decisions' time, times 1.5, and a period; at least two periods
    assert float(ctl["decision_lead"]) >= 0.02, ctl
    assert held <= 2, (held, ctl)


def _grandchildren(pid: int) -> list[int]:
    """The processes whose parent's parent is ``pid`` (the re-plan's worker: a child of the
    fork server the controller started)."""
    import os
    parent = {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as fh:
                    parent[int(d)] = int(fh.read().rsplit(")", 1)[1].split()[1])
            except (FileNotFoundError, ProcessLookupError, IndexError):
                pass
    children = {c for c, p in parent.items() if p == pid}
    return [c for c, p in parent.items() if p in children]


@pytest.mark.realtime
def test_a_worker_killed_during_the_re_plan_is_replaced_and_the_arm_recovered(tmp_path):
    """The UR5's re-plan in flight when its worker process is killed: the controller plans
    again in a new worker, and the recovery goes on (it once ended in a safe stop: "re-plan
    failed (worker_died)").  The worker is stopped (SIGSTOP) once it is ready, so the plan
    is surely in flight when it is killed."""
    import os
    import signal
    import time
    g = Graph(tmp_path, {"sim.mode": "realtime", "scenario.t_final": 4.0, "fault.time": 1.0},
              config=UR5)
    killed = []

    def controller_said(text: str, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            g.mon.spin_until(lambda: False, 0.02)
            if text in open(tmp_path / "ftc_controller.log").read():
                return True
        return False
    try:
        assert controller_said("re-plan worker ready", 30.0), g.logs()
        workers = _grandchildren(g.procs["ftc_controller"].pid)
        for pid in workers:
            os.kill(pid, signal.SIGSTOP)
        assert workers and controller_said("re-planning for wrist_2_joint", 30.0), g.logs()
        for pid in workers:
            os.kill(pid, signal.SIGKILL)
            killed.append(pid)
        assert g.mon.spin_until(
            lambda: "phase1" in g.mon.diag.get("ftc_controller", {}).get("phase", ""), 10.0), \
            g.mon.diag
        assert g.mon.spin_until(lambda: int(g.mon.diag.get("ftc_controller", {}).get(
            "worker_respawns", 0)) >= 1, 5.0), g.mon.diag
        # (the latched report: this monitor may take it in after the controller did)
        assert g.mon.spin_until(lambda: bool(g.mon.faults), 10.0), g.logs()
    finally:
        codes = g.close()
    logs = g.logs()
    assert killed and set(codes.values()) == {0} and "Traceback" not in logs
    assert "re-planning in a new worker" in logs, logs
    assert "re-plan failed" not in logs, logs
    assert [(d.joint, d.mode) for d in g.mon.faults] == [(4, "free_swinging")]
