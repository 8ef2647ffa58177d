"""Failures of the system over DDS: a node killed and restarted, a second actuator failure,
no /joint_states.  Each test injects the failure and checks what the system does."""

from __future__ import annotations

import contextlib

import numpy as np
import pytest

from ftc_core.detector import Detection
from ftc_core.params import load
from ftc_core.scenario import run_offline
from ftc_ros.collect import report

from ros_graph import CONFIG, Graph


def _spin_to(g, t_sim, timeout=240.0):
    """Until the monitor has the state at t_sim and a /diagnostics heartbeat of every running
    node (its reader may match a node's publisher late on a busy machine)."""
    running = {name for name, p in g.procs.items() if p.poll() is None}
    ok = g.mon.spin_until(lambda: g.mon.last_time() >= t_sim - 1e-9
                          and running <= set(g.mon.diag), timeout)
    assert ok, f"run stalled at {g.mon.last_time()} s, diagnostics of {sorted(g.mon.diag)}" \
               f"\n{g.logs()}"


def _messages(g, node):
    return "\n".join(g.mon.messages.get(node, []))


def test_controller_killed_in_phase2_resyncs_and_still_lands(tmp_path):
    # a restart runs phase 1 again: the task is given until 45 s (test_system_faults).  The
    # run is judged from its bag (recorded in the sim): a monitor of every state lags the
    # lockstep sim by up to 10 s of its time, and phase 2 lasts 1.6 s of wall time, so the
    # monitor here reads only /diagnostics and the faults, matched before the sim starts
    bag = tmp_path / "run.mcap"
    over = {"scenario.t_final": 45.0, "sim.record": str(bag)}
    g = Graph(tmp_path, over, which=(("ftc_supervisor_node", "ftc_supervisor"),
                                     ("ftc_controller_node", "ftc_controller")),
              streams=("fault", "diag"))
    try:
        assert g.mon.spin_until(lambda: {"ftc_supervisor", "ftc_controller"} <= set(g.mon.diag),
                                30.0), g.logs()
        g.start("ftc_sim_node", "ftc_sim", "ftc_sim.log")
        # phase 2 (from 5 s; landed at 13.42 s), as soon as the controller says it is in it
        assert g.mon.spin_until(lambda: g.mon.diag.get("ftc_controller", {}).get(
            "phase", "").startswith("phase2"), 240.0), f"{g.mon.diag}\n{g.logs()}"
        g.kill("ftc_controller")
        # the lockstep sim waits, and says why; its own step count stands still while the
        # controller is gone
        assert g.mon.spin_until(lambda: "controller missing" in _messages(g, "ftc_sim"), 30), \
            g.logs()
        g.mon.spin_until(lambda: False, 1.2)       # a heartbeat with the sim's step now
        step_held = g.mon.diag["ftc_sim"]["step"]
        g.mon.spin_until(lambda: False, 2.5)       # two heartbeats later: the same step
        assert g.mon.diag["ftc_sim"]["step"] == step_held, (step_held, g.mon.diag["ftc_sim"])
        g.start("ftc_controller_node", "ftc_controller", "ftc_controller.restarted.log",
                restart=True)
        assert g.mon.spin_until(lambda: g.mon.diag["ftc_sim"].get("finished") == "True",
                                240.0), g.logs()
        assert g.mon.spin_until(lambda: g.mon.diag["ftc_controller"].get("landed_at"), 10.0), \
            g.mon.diag["ftc_controller"]
    finally:
        codes = g.close()
    assert codes["ftc_controller"] == 0 and "Traceback" not in g.logs()
    log = open(tmp_path / "ftc_controller.restarted.log").read()
    assert "joined mid-run" in log and "re-planning from the arm's state" in log
    from ftc_core.build import joint_names
    from ftc_ros.bag.reader import read_bag
    from ftc_ros.bag.report import collect
    p = load(CONFIG).updated(over)
    run, bad = collect(read_bag(str(bag)), joint_names(p))
    res, _ = report(p, run)
    # the whole run is there, no step missed across the restart
    assert bad == 0 and len(run.states) == 4501
    assert res["recovered"], res.get("errors")
    assert res["errors"]["qB"] <= 2e-3 and res["errors"]["qB_dot"] <= 5e-5
    assert res["errors"]["p_mm"] <= 0.5


T_KILLED = 35.0


def test_supervisor_killed_keeps_failure_state_and_reports_it_once(tmp_path):
    # t_f well after the kill: the in-process monitor may lag the sim by over a second of
    # wall time on a busy machine, ~10 s of a lockstep run (with t_f = 8 s, and once with
    # 14 s, the run ended before the kill)
    over = {"sim.expected_subscribers": 3, "scenario.t_final": T_KILLED}
    g = Graph(tmp_path, over)
    try:
        _spin_to(g, 4.0)                          # after the failure (2.51 s)
        g.kill("ftc_supervisor")
        assert g.mon.spin_until(lambda: "supervisor verdict" in _messages(g, "ftc_sim"), 30), \
            g.logs()
        g.start("ftc_supervisor_node", "ftc_supervisor", "ftc_supervisor.restarted.log",
                restart=True)
        _spin_to(g, T_KILLED)
        assert g.mon.spin_until(
            lambda: "restored" in g.mon.diag["ftc_supervisor"].get("replan", ""), 10.0), \
            g.mon.diag["ftc_supervisor"]
        sup = dict(g.mon.diag["ftc_supervisor"])
    finally:
        codes = g.close()
    assert codes["ftc_supervisor"] == 0 and "Traceback" not in g.logs()
    log = open(tmp_path / "ftc_supervisor.restarted.log").read()
    assert "restored failure state: joint_5" in log
    # not forgotten: the new supervisor reports joint_5 failed at 2.51 s
    assert sup["fault"] == "joint_5" and abs(float(sup["detected_at"]) - 2.51) < 1e-9
    # not reported twice: one failure on /ftc/fault, one re-plan by the controller
    assert [(f.joint, round(f.time, 6)) for f in g.mon.faults] == [(4, 2.51)]
    ctrl_log = open(tmp_path / "ftc_controller.log").read()
    assert ctrl_log.count("supervisor reports joint_5 failed") == 1
    # one re-plan (from the controller's log: the monitor's /diagnostics reader may match
    # the controller's publisher after its phase1 change and miss it)
    assert ctrl_log.count("re-planned for free joint_5") == 1
    # and the run is the offline run: the restart changed no command
    off = run_offline(load(CONFIG).updated({"scenario.t_final": T_KILLED}))
    q = np.array([g.mon.states[k][1] for k in sorted(g.mon.states)])
    assert q.shape == off.traj.q.shape and np.max(np.abs(q - off.traj.q)) <= 1e-9


def test_a_stale_state_file_from_another_run_is_ignored(tmp_path):
    """A record left by an earlier run (last sample at 30 s) must not fake a failure now."""
    from ftc_ros import persist
    from ros_graph import fresh_domain_id
    dom = fresh_domain_id()
    # the record is on disk before the supervisor starts (Graph's ROS_HOME and domain id)
    path = persist.default_state_path("auto", {"ROS_HOME": str(tmp_path / "ros_home"),
                                               "ROS_DOMAIN_ID": str(dom)})
    persist.save(path, [Detection(4, 2.51, 4e-3, 2e-3, "free_swinging")], 30.0)
    g = Graph(tmp_path, {"sim.expected_subscribers": 3, "scenario.t_final": 8.0,
                         "fault.joint": 0}, domain_id=dom)
    try:
        assert persist.default_state_path("auto", g.env) == path
        _spin_to(g, 8.0)
        # the supervisor's status (its 1 Hz heartbeat reaches a late /diagnostics reader too)
        assert g.mon.spin_until(lambda: "fault" in g.mon.diag.get("ftc_supervisor", {}), 10.0), \
            g.mon.diag
        sup = dict(g.mon.diag["ftc_supervisor"])
    finally:
        g.close()
    assert sup["fault"] == "none" and not g.mon.faults
    assert "is from another run" in g.logs()


def test_second_failure_stops_safely_over_dds(tmp_path):
    over = {"sim.expected_subscribers": 3, "scenario.t_final": 12.0,
            "fault.second_joint": 1, "fault.second_time": 10.0}
    g = Graph(tmp_path, over)
    try:
        _spin_to(g, 12.0)
        assert g.mon.spin_until(
            lambda: g.mon.diag.get("ftc_controller", {}).get("phase") == "stopped", 10.0), \
            g.mon.diag
        ctrl = dict(g.mon.diag["ftc_controller"])
        sup = dict(g.mon.diag["ftc_supervisor"])
    finally:
        codes = g.close()
    assert set(codes.values()) == {0}, codes            # -9: killed, it ignored SIGINT
    assert "Traceback" not in g.logs()
    assert [f.joint for f in g.mon.faults] == [4, 0]            # joint_5, then joint_1
    assert sup["second_fault"] == "joint_1"
    assert ctrl["phase"] == "stopped" and ctrl["replan_reason"] == "second_failure"
    assert "brakes engaged" in g.logs()
    # the same safe stop as offline, to the step: brakes before the next step everywhere
    off = run_offline(load(CONFIG).updated({k: v for k, v in over.items()
                                            if k != "sim.expected_subscribers"}))
    v = np.array([g.mon.states[k][2] for k in sorted(g.mon.states)])
    q = np.array([g.mon.states[k][1] for k in sorted(g.mon.states)])
    assert np.max(np.abs(q - off.traj.q)) <= 1e-9
    assert np.abs(v[-100:]).max() == 0.0                     # the arm is at rest


@pytest.mark.realtime
def test_controller_without_joint_states_commands_nothing_and_says_so(tmp_path):
    from sensor_msgs.msg import JointState
    from ftc_ros import qos
    from ftc_ros.mapping import joint_state_to_msg
    g = Graph(tmp_path, {"sim.mode": "realtime", "fault.joint": 0},
              which=(("ftc_controller_node", "ftc_controller"),))
    q0 = np.array(load(CONFIG)["scenario.q0"])
    try:
        import rclpy
        sim = rclpy.create_node("ftc_sim", context=g.context)   # the test is the sim
        g.mon.executor.add_node(sim)
        pub = sim.create_publisher(JointState, qos.TOPIC_STATE, qos.STATE)
        assert g.mon.spin_until(lambda: pub.get_subscription_count() >= 2, 30), g.logs()

        def answered():
            # the controller drops states from a publisher it cannot name yet: offer state 0
            # until it answers
            pub.publish(joint_state_to_msg(0.0, q0, np.zeros(6), np.zeros(6)))
            g.mon.spin_until(lambda: False, 0.05)
            return len(g.mon.cmds) > 0
        assert g.mon.spin_until(answered, 15), g.logs()

        def feed(k0, n):
            for k in range(k0, k0 + n):
                pub.publish(joint_state_to_msg(k * 0.01, q0, np.zeros(6), np.zeros(6)))
                g.mon.spin_until(lambda: False, 0.01)

        feed(0, 50)
        assert g.mon.spin_until(lambda: len(g.mon.cmds) >= 45, 10), g.logs()
        # silence: the controller warns and sends nothing (counted once the answers to the
        # states fed are all in: a loaded machine delivers the last of them after the 45th)
        stale: dict = {}

        def stale_report() -> bool:
            d = g.mon.diag.get("ftc_controller", {})
            if "state_age" in d:
                stale.update(d)
            return bool(stale)
        assert g.mon.spin_until(stale_report, 10), g.logs()
        assert "no /joint_states" in _messages(g, "ftc_controller")
        # the warning is the controller's whole report, not its phase alone: a reader keeps a
        # node's last report (ftc_report takes the plan from it)
        assert {"phase", "cycles", "failed_joint", "periods_without_command"} <= set(stale), stale
        n_before = len(g.mon.cmds)
        g.mon.spin_until(lambda: False, 0.5)
        assert len(g.mon.cmds) == n_before
        feed(50, 20)                              # states resume: so do the commands
        assert g.mon.spin_until(lambda: len(g.mon.cmds) >= n_before + 15, 10)
    finally:
        codes = g.close()
    assert codes["ftc_controller"] == 0 and "Traceback" not in g.logs()


@pytest.mark.realtime
def test_braked_arm_without_controller_is_not_a_failure(tmp_path):
    """Realtime sim and supervisor, no controller: the sim holds the arm on its brakes, whose
    torque the momentum residual would read as a failure (it reported joint_2 at 0.09 s)."""
    g = Graph(tmp_path, {"sim.mode": "realtime", "scenario.t_final": 60.0, "fault.joint": 0,
                         "sim.start_timeout": 0.0},      # no controller to wait for
              which=(("ftc_sim_node", "ftc_sim"), ("ftc_supervisor_node", "ftc_supervisor")))
    try:
        _spin_to(g, 2.0)
        assert g.mon.spin_until(lambda: "fault" in g.mon.diag.get("ftc_supervisor", {}), 10)
        sup = dict(g.mon.diag["ftc_supervisor"])
    finally:
        codes = g.close()
    assert set(codes.values()) == {0} and "Traceback" not in g.logs()
    assert sup["fault"] == "none" and not g.mon.faults, (sup, g.mon.faults)


def test_supervisor_never_judges_a_step_with_a_guessed_command(tmp_path, monkeypatch):
    """A replay (or a busy reader) gets commands behind the states, or loses one.  Judging a
    step with a guessed torque (the last one, or none) made false failures -- CI once saw a
    replay report joint_1 'torque_loss'.  The supervisor waits for a command that is only
    behind, restarts its residual after one that is lost, and still finds joint_5 at 2.51 s."""
    import rclpy
    from ftc_ros.mapping import effort_command_to_msg, joint_state_to_msg
    from ftc_supervisor import supervisor_node
    from ros_graph import fresh_domain_id
    p = load(CONFIG, ["scenario.t_final=4.0"])
    tr = run_offline(p).traj
    n = len(tr.t)
    monkeypatch.setenv("ROS_HOME", str(tmp_path))
    rclpy.init(args=["ftc_supervisor", "--ros-args", "--params-file", CONFIG],
               domain_id=fresh_domain_id())
    try:
        node = supervisor_node.SupervisorNode()
        state = lambda k: joint_state_to_msg(tr.t[k], tr.q[k], tr.v[k], tr.tau_applied[k])  # noqa: E731
        command = lambda k: effort_command_to_msg(tr.t[k], tr.tau_cmd[k])               # noqa: E731
        behind = 40                  # the first 40 states arrive before any command
        for k in range(behind):
            node._on_state(state(k))
        for k in range(behind):
            node._on_command(command(k))
        lost = {100, 101}            # two commands never arrive; later ones do
        for k in range(behind, n):
            node._on_state(state(k))
            if k not in lost and k < n - 1:
                node._on_command(command(k))
        found = [(d.joint, d.mode, round(d.time, 3)) for d in node.isolator.detections]
        lost_count = node.diag.counts.get("lost_command", 0)
        judged = len(node.verdicts)
        node.destroy_node()
    finally:
        rclpy.shutdown()
    assert found == [(4, "free_swinging", 2.51)], found
    assert lost_count == 2           # states 101 and 102, each restarting the residual
    assert judged >= 200             # a verdict for every step (the last 200 are kept)


def test_realtime_supervisor_waits_for_the_held_command_that_a_state_overtook(tmp_path,
                                                                             monkeypatch):
    """Realtime on a loaded machine: state k (the sim says it held command k-1) reaches the
    supervisor before its copy of command k-1.  Judging it with the last command received
    made false failures (joint_5 "torque_loss", a failure at 0.36 s before the fault); the
    supervisor waits for the command the sim names and finds joint_5 free-swinging at 2.51 s,
    never restarting its residual."""
    import rclpy
    from ftc_ros.mapping import effort_command_to_msg, joint_state_to_msg
    from ftc_supervisor import supervisor_node
    from ros_graph import fresh_domain_id
    p = load(CONFIG, ["scenario.t_final=3.5"])
    tr = run_offline(p).traj
    monkeypatch.setenv("ROS_HOME", str(tmp_path))
    rclpy.init(args=["ftc_supervisor", "--ros-args", "--params-file", CONFIG,
                     "-p", "sim.mode:=realtime"], domain_id=fresh_domain_id())
    try:
        node = supervisor_node.SupervisorNode()
        assert not node.lockstep
        for k in range(len(tr.t)):
            # state k first, then the command that answered k-1 (state 0: none held)
            node._on_state(joint_state_to_msg(tr.t[k], tr.q[k], tr.v[k], tr.tau_applied[k],
                                              command_step=k - 1 if k else None))
            if k:
                node._on_command(effort_command_to_msg(tr.t[k - 1], tr.tau_cmd[k - 1]))
        found = [(d.joint, d.mode, round(d.time, 3)) for d in node.isolator.detections]
        counts = dict(node.diag.counts)
        judged = len(node.verdicts)
        node.destroy_node()
    finally:
        rclpy.shutdown()
    assert found == [(4, "free_swinging", 2.51)], (found, counts, judged)
    assert counts.get("lost_command", 0) == 0, counts
    assert judged >= 200


@contextlib.contextmanager
def _lockstep_supervisor(first: int):
    """An in-process supervisor fed the arm at rest from step ``first`` on: yields (node,
    state(k), command(k))."""
    import rclpy
    from ftc_ros.mapping import effort_command_to_msg, joint_state_to_msg
    from ftc_supervisor import supervisor_node
    from ros_graph import fresh_domain_id
    rclpy.init(args=["ftc_supervisor", "--ros-args", "--params-file", CONFIG,
                     "-p", "supervisor.state_file:=''"], domain_id=fresh_domain_id())
    try:
        node = supervisor_node.SupervisorNode()
        h = node.h
        q0 = np.array(load(CONFIG)["scenario.q0"])
        g = node.observer.robot.gravity(q0)      # the arm held at rest: no residual

        def state(k):
            node._on_state(joint_state_to_msg((first + k) * h, q0, np.zeros(6), np.zeros(6)))

        def command(k):
            node._on_command(effort_command_to_msg((first + k) * h, g, faults_known=0))
        yield node, state, command
        node.destroy_node()
    finally:
        rclpy.shutdown()


def test_a_command_lost_with_a_killed_controller_does_not_deadlock_the_lockstep():
    """CI: the controller was killed after the sim had its answer to step 1199 but before the
    supervisor had it; the sim waited for the verdict on 1200, the supervisor for command
    1199, the restarted controller for the verdict -- forever.  The supervisor waits for a
    re-send at the sim's first re-offer of the state (a live controller re-sends), and
    restarts its residual at the second instead of waiting for a writer that is gone."""
    from ftc_ros.node_kit import START_STEPS
    b = 2 * START_STEPS                            # past the start (see the test below)
    with _lockstep_supervisor(b) as (node, state, command):
        for k in range(3):
            state(k)
            command(k)
        state(3)                                  # command 2 was delivered: judged
        assert b + 3 in node.verdicts and node.diag.counts.get("lost_command", 0) == 0
        state(4)                                  # command 3 never comes
        state(4)                                  # first re-offer: a live writer re-sends
        assert b + 4 not in node.verdicts and node.next_k == b + 4
        command(3)                                # ... and is used, the residual kept
        assert b + 4 in node.verdicts and node.diag.counts.get("lost_command", 0) == 0
        command(4)
        state(5)
        state(5)
        assert b + 5 in node.verdicts             # command 4 had come: no re-offer needed
        state(6)                                  # command 5 is lost with its writer
        state(6)
        assert b + 6 not in node.verdicts
        state(6)                                  # the second re-offer: given up, judged
        assert b + 6 in node.verdicts and node.next_k == b + 7
        assert node.diag.counts["lost_command"] == 1


def test_in_the_first_steps_a_command_is_waited_for_through_the_fast_re_offers():
    """The sim offers the first START_STEPS steps again every 0.1 s while a side of a match
    lags (the controller's writer not yet matched to this node's reader): those re-offers
    are not a lost controller -- the command that comes after them is used, the residual
    kept; only REOFFERS_LOST more than the fast ones give it up."""
    from ftc_ros.node_kit import START_FAST_REOFFERS
    from ftc_supervisor.supervisor_node import REOFFERS_LOST
    with _lockstep_supervisor(0) as (node, state, command):
        state(0)
        command(0)
        state(1)
        assert 1 in node.verdicts
        state(2)                                  # command 1 lags (its match does)
        for _ in range(START_FAST_REOFFERS):
            state(2)                              # ... through every fast re-offer
        assert 2 not in node.verdicts
        command(1)
        assert 2 in node.verdicts and node.diag.counts.get("lost_command", 0) == 0
        command(2)
        state(3)
        for _ in range(START_FAST_REOFFERS + REOFFERS_LOST - 1):
            state(3)                              # command 2 came: judged at once
        state(4)                                  # command 3 never comes
        for _ in range(START_FAST_REOFFERS + REOFFERS_LOST - 1):
            state(4)
        assert 4 not in node.verdicts
        state(4)                                  # given up only now
        assert 4 in node.verdicts and node.diag.counts["lost_command"] == 1


# a second failure at 10 s, the lab's own stop (std_srvs/Trigger on /lab/stop) configured
LAB_STOP = {"sim.expected_subscribers": 3, "scenario.t_final": 11.0,
            "fault.second_joint": 1, "fault.second_time": 10.0,
            "interface.safe_stop": "trigger", "interface.brakes_service": "/lab/stop"}


def _lab_stop(calls: list[int]):
    """The lab's stop service callback: counts its calls in ``calls``."""
    def stop(request, response):
        calls.append(1)
        response.success, response.message = True, "fallback controller active"
        return response
    return stop


def test_second_failure_calls_the_labs_own_stop_when_configured(tmp_path):
    """interface.safe_stop trigger: a stack with no ftc_sim brakes (issue 37, goal 5) has its
    own stop service called once, and the actuated joints held; ftc_sim's brakes are not."""
    from std_srvs.srv import Trigger
    calls: list[int] = []
    stop = _lab_stop(calls)
    # the lab's stop is there before the controller starts, as a lab's stack is (the
    # controller tries it once, without waiting, when the second failure comes)
    g = Graph(tmp_path, LAB_STOP, before_start=lambda mon: mon.node.create_service(
        Trigger, "/lab/stop", stop))
    try:
        _spin_to(g, 11.0)
        assert g.mon.spin_until(
            lambda: g.mon.diag.get("ftc_controller", {}).get("phase") == "stopped", 10.0), \
            (g.mon.diag, g.logs())
    finally:
        codes = g.close()
    assert set(codes.values()) == {0}, (codes, g.logs())
    assert calls == [1], g.logs()
    assert "brakes engaged" not in g.logs() and "fallback controller active" in g.logs()


def test_a_stop_service_that_comes_late_is_still_called_and_the_arm_held_meanwhile(tmp_path):
    """The lab's stop service is not there when the second failure comes (it is offered
    only once the monitor has seen that failure, as a service discovered late would be):
    the controller answers with the actuated joints held at once, and calls the service
    when it comes (it gave up at once, never calling it, when one attempt was all)."""
    from std_srvs.srv import Trigger
    calls: list[int] = []
    stop = _lab_stop(calls)
    g = Graph(tmp_path, LAB_STOP)
    try:
        assert g.mon.spin_until(lambda: len(g.mon.faults) >= 2, 240.0), g.logs()
        g.mon.node.create_service(Trigger, "/lab/stop", stop)
        assert g.mon.spin_until(lambda: bool(calls), 10.0), g.logs()
        _spin_to(g, 11.0)
    finally:
        codes = g.close()
    assert set(codes.values()) == {0}, (codes, g.logs())
    assert calls == [1] and "fallback controller active" in g.logs(), g.logs()
