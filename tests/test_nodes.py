"""The three nodes over DDS (separate processes, own domain id, loopback only)."""

from __future__ import annotations

import contextlib

import numpy as np
import pytest

from ftc_core.params import load
from ftc_core.scenario import run_offline

from ros_graph import CONFIG, Graph, assert_states_equal

NODES = {"ftc_sim", "ftc_supervisor", "ftc_controller"}
T_FULL = 35.0   # the whole paper scenario: nominal, failure, phase 1, phase 2, landing


def _late_fault(g):
    """A subscription created after the failure still receives the latched /ftc/fault."""
    from diagnostic_msgs.msg import DiagnosticStatus
    from ftc_ros import qos
    got = []
    g.mon.node.create_subscription(DiagnosticStatus, qos.TOPIC_FAULT, got.append, qos.FAULT)
    g.mon.spin_until(lambda: bool(got), 10.0)
    return got


def _run(tmp_path, overrides, t_wall=300.0, late_join=False):
    overrides = {"sim.expected_subscribers": 3, **overrides}
    g = Graph(tmp_path, overrides)
    t_f = overrides.get("scenario.t_final", 35.0)
    try:
        ok = g.mon.spin_until(lambda: g.mon.last_time() >= t_f - 1e-9, t_wall)
        assert ok, f"run stalled at {g.mon.last_time()} s\n{g.logs()}"
        # every node's status (its 1 Hz heartbeat reaches a reader that matched late), every
        # failure the supervisor counts also received on /ftc/fault, and after a failure the
        # supervisor's account of the re-plan
        def settled():
            if not NODES <= set(g.mon.diag):
                return False
            sup = g.mon.diag["ftc_supervisor"]
            return int(sup.get("failures", -1)) == len(g.mon.faults) and (
                not g.mon.faults or "replan" in sup)
        assert g.mon.spin_until(settled, 10.0), (g.mon.diag, g.mon.faults)
        g.late = _late_fault(g) if late_join else None
    except BaseException:
        g.close()
        raise
    codes = g.close()
    return g, codes


@pytest.fixture(scope="module")
def lockstep_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("lockstep")
    return _run(tmp, {"scenario.t_final": T_FULL}, late_join=True)


def test_streams_flow_and_nodes_exit_cleanly(lockstep_run):
    g, codes = lockstep_run
    n = int(round(T_FULL / 0.01)) + 1
    assert len(g.mon.states) == n                    # every step, none missed (the sim waits)
    # every state answered: the commands the monitor saw, from the moment its reader matched
    # the controller's writer (discovery can lag under load), are gap-free to the end
    ks = sorted(int(round(k / 0.01)) for k in g.mon.cmds)
    assert ks and ks[-1] >= n - 2 and ks == list(range(ks[0], ks[-1] + 1))
    assert len(ks) >= 0.5 * n
    assert codes == {"ftc_sim": 0, "ftc_supervisor": 0, "ftc_controller": 0}
    assert "Traceback" not in g.logs()


def test_fault_published_once_latched_with_joint(lockstep_run):
    g, _ = lockstep_run
    assert len(g.mon.faults) == 1
    d = g.mon.faults[0]
    assert d.joint == 4 and d.mode == "free_swinging"
    assert d.time == pytest.approx(2.51, abs=1e-9) and abs(d.residual) > 1e-3
    assert d.threshold > 0                                   # the whole record crossed DDS


def test_replan_service_answers_success(lockstep_run):
    g, _ = lockstep_run
    sup = g.mon.diag["ftc_supervisor"]
    assert sup["replan"].startswith("success"), sup
    ctl = g.mon.diag["ftc_controller"]
    assert ctl["replan_success"] == "True" and ctl["phase"] == "landed"


def test_lockstep_equals_offline(lockstep_run):
    g, _ = lockstep_run
    p = load(CONFIG).updated({"scenario.t_final": T_FULL})
    off = run_offline(p)
    assert_states_equal(g.mon, off.traj, 1e-9)


def test_the_detection_step_is_answered_twice_and_the_second_answer_applied(lockstep_run):
    # two hops a step: the controller answered state 2.51 s before the supervisor's verdict
    # on it (nominal control), the verdict reported the failure, the controller answered
    # again knowing it -- and that is the answer the sim applied (the states equal offline's)
    import os
    g, _ = lockstep_run
    with open(os.path.join(g.tmp, "ftc_controller.log")) as fh:
        log = fh.read()
    assert log.count("answering again") == 1
    assert "step 251: the verdict reports a new failure; answering again" in log
    if min(g.mon.cmds) <= 2.5:
        # (the monitor's command reader matched before the failure: discovery can lag)
        assert g.mon.answered_again == [(2.51, 1)]
        off = run_offline(load(CONFIG).updated({"scenario.t_final": 2.6}))
        assert np.array_equal(g.mon.cmds[2.51], off.traj.tau_cmd[251])


def test_late_joiner_learns_latched_fault(lockstep_run):
    g, _ = lockstep_run
    assert len(g.late) == 1 and g.late[0].hardware_id == "joint_5"


def test_dds_run_converges_like_offline(lockstep_run):
    from ftc_ros.collect import report
    g, _ = lockstep_run
    res, _ = report(load(CONFIG), g.mon)
    assert res["recovered"] is True
    assert res["errors"]["qB"] <= 2e-3 and res["errors"]["qB_dot"] <= 5e-5


def test_replan_reports_unreachable_target(tmp_path):
    g, codes = _run(tmp_path, {"scenario.t_final": 2.7, "scenario.p_desired": [1.5, 0.0, 0.0]})
    sup = g.mon.diag["ftc_supervisor"]
    assert sup["replan"].startswith("failed"), sup
    assert "out of reach by" in sup["replan"] and "mm" in sup["replan"]
    assert g.mon.diag["ftc_controller"]["phase"] == "holding"
    assert codes["ftc_controller"] == 0


@pytest.mark.realtime
def test_realtime_mode_holds_100hz_and_reports_late_steps(tmp_path):
    g = Graph(tmp_path, {"sim.mode": "realtime", "scenario.t_final": 3.0, "fault.joint": 0,
                         "sim.early_step": True})
    try:
        assert g.mon.spin_until(lambda: g.mon.last_time() >= 2.0, 30.0), g.logs()
        assert g.mon.spin_until(lambda: float(g.mon.diag.get("ftc_sim", {}).get(
            "achieved_hz", 0) or 0) > 0, 10.0), g.mon.diag
        sim = dict(g.mon.diag["ftc_sim"])
    finally:
        g.close()
    stamps = sorted(g.mon.states)
    assert np.allclose(np.diff(stamps), 0.01, atol=1e-9)     # one 10 ms step per tick
    # sim time follows the wall clock (absolute deadlines: a late tick runs the steps that
    # are due and counts them as late, and the clock slips past what a command holds): the
    # sim's own rate is 100 Hz, and whatever it falls short by (a stall on a loaded machine)
    # shows as late or slipped steps -- the report is the truth
    hz, k, late = float(sim["achieved_hz"]), int(sim["step"]), int(sim["late_steps"])
    assert hz <= 101.0 and 0 <= late <= k, sim
    missing = k / hz * 100.0 - k          # steps due in the wall time taken, not run on time
    # ... run late, slipped, or not run yet by the report (one in the middle of a stall: a
    # CI run reported 19.6 missing, 14 late; the rest was still to be caught up)
    assert late + int(sim["slipped_steps"]) + int(sim["behind_steps"]) >= missing - 2, \
        (missing, sim)
    assert sim["mode"] == "realtime" and "stale_steps" in sim
    # the steps integrated when their command came in (sim.early_step) are taken by the
    # ticks; how late each tick's state went out is reported
    assert 0 < int(sim["early_steps"]) <= k, sim
    assert 0 <= float(sim["state_delay_p50_ms"]) <= float(sim["state_delay_p99_ms"]), sim


@pytest.mark.realtime
def test_a_failure_is_detected_in_realtime_mode(tmp_path):
    """The README's realtime mode is not lockstep-only: joint_5 fails at 1.0 s and the
    supervisor isolates it first, free-swinging.  (A false second failure during the recovery
    is still possible in realtime on a loaded machine: README, Limitations.)"""
    g = Graph(tmp_path, {"sim.mode": "realtime", "scenario.t_final": 3.0, "fault.time": 1.0})
    try:
        assert g.mon.spin_until(lambda: bool(g.mon.faults), 30.0), g.logs()
        g.mon.spin_until(lambda: g.mon.last_time() >= 2.0, 10.0)
    finally:
        codes = g.close()
    assert set(codes.values()) == {0} and "Traceback" not in g.logs()
    # the clock started when state 0 had been answered and judged, not on the timeout
    assert "realtime: state 0 answered after" in g.logs(), g.logs()
    d = g.mon.faults[0]
    assert (d.joint, d.mode) == (4, "free_swinging"), g.mon.faults
    # realtime: the supervisor does not judge while the commands are stale, so the delay
    # grows with the load (10-160 ms measured); what must hold is one, right, isolation
    assert 1.0 < d.time <= 1.5, d.time


@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
def test_node_ends_cleanly_on_signal(tmp_path, sig):
    import signal
    import subprocess
    import time
    from ftc_ros.procs import executable, ros_args, ros_env
    from ros_graph import fresh_domain_id
    env = ros_env(fresh_domain_id())
    proc = subprocess.Popen([executable("ftc_controller_node")] + ros_args(CONFIG),
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + 30
        line = ""
        while "ftc_controller:" not in line and time.monotonic() < deadline:
            line = proc.stdout.readline()
        proc.send_signal(getattr(signal, sig))
        out, _ = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, out
    assert "Traceback" not in out


def test_node_bad_parameter_exits_2_without_traceback(tmp_path):
    import subprocess
    from ftc_ros.procs import executable, ros_args, ros_env
    from ros_graph import fresh_domain_id
    env = ros_env(fresh_domain_id())
    res = subprocess.run([executable("ftc_supervisor_node")] + ros_args(CONFIG, {"fault.mode": "melted"}),
                         env=env, capture_output=True, text=True, timeout=60)
    assert res.returncode == 2
    assert "fault.mode" in res.stderr and "Traceback" not in res.stderr


def test_sim_record_into_a_missing_directory_exits_2_without_traceback(tmp_path):
    import subprocess
    from ftc_ros.procs import executable, ros_args, ros_env
    from ros_graph import fresh_domain_id
    bag = tmp_path / "no" / "run.mcap"
    res = subprocess.run([executable("ftc_sim_node")] + ros_args(CONFIG, {"sim.record": str(bag)}),
                         env=ros_env(fresh_domain_id()), capture_output=True, text=True, timeout=60)
    assert res.returncode == 2, res.stderr
    assert "sim.record: no such directory" in res.stderr and "Traceback" not in res.stderr
    assert not bag.parent.exists()


def test_start_missing_wants_this_nodes_readers_matched_not_just_the_graph():
    """Step 0 waits until the sim's own command and verdict readers have matched a writer:
    the graph lists a writer before then, and what it writes meanwhile is dropped."""
    from ftc_sim.start import start_missing
    assert start_missing(2, 2, 2, (1, 1), (1, 1)) == []
    assert start_missing(2, 2, 2, (1, 1), None) == []             # no supervisor waited for
    missing = start_missing(2, 2, 2, (1, 0), (1, 1))
    assert len(missing) == 1 and "/ftc/effort_command" in missing[0] and "none matched" in missing[0]
    missing = start_missing(2, 2, 2, (1, 1), (0, 0))
    assert missing == ["a /ftc/supervisor/step publisher (the supervisor)"]
    missing = start_missing(1, 2, 3, (1, 1), (1, 1))               # a third reader in the graph
    assert len(missing) == 1 and "1 matched of 3" in missing[0]


def test_lockstep_start_offers_a_state_again_fast_then_warns(monkeypatch):
    """Lockstep: in the first steps an unanswered state is offered again after
    START_REOFFER_S, logged as the start's matching race, not warned about (a start lost
    1 s to REOFFER_AFTER_S in half the runs); after START_FAST_REOFFERS of them, or past
    step START_STEPS, a state waits REOFFER_AFTER_S and the wait is a warning again."""
    import rclpy
    from ftc_sim import clocks, sim_node
    from ftc_sim.start import Phase
    from ros_graph import fresh_domain_id
    rclpy.init(args=["ftc_sim", "--ros-args", "-p", "sim.mode:=lockstep"],
               domain_id=fresh_domain_id())
    try:
        node = sim_node.SimNode()
        wall = [1000.0]
        monkeypatch.setattr(clocks.time, "monotonic", lambda: wall[0])
        offers, infos = [], []
        orig = node.publish_state
        monkeypatch.setattr(node, "publish_state", lambda *a: (offers.append(node.k), orig(*a)))
        monkeypatch.setattr(node.get_logger(), "info", lambda m, **kw: infos.append(m))
        node.clock.start.phase, node.clock.ack.acked = Phase.RUNNING, True
        node.last_progress = node.clock.t_wall0 = wall[0]
        for i in range(1, 8 * clocks.START_FAST_REOFFERS):   # nobody answers, 20 ms ticks
            wall[0] = 1000.0 + 0.02 * i
            node.clock.tick()
        fast = len(offers)
        warned_early = node.diag.counts.get("waiting", 0)
        wall[0] += clocks.REOFFER_AFTER_S + 0.01
        node.clock.tick()
        monkeypatch.undo()
        node.destroy_node()
    finally:
        rclpy.shutdown()
    assert fast == clocks.START_FAST_REOFFERS, offers        # no more than that, then...
    assert warned_early == 0
    assert len(offers) == fast + 1                              # ... the 1 s re-offer, warned
    assert node.diag.counts.get("waiting", 0) == 1
    assert sum("at the start" in m and "controller command" in m for m in infos) == fast


@contextlib.contextmanager
def _realtime_sim_node(monkeypatch, start_timeout: float, *params: str):
    """An in-process realtime ftc_sim on a domain of its own, its wall clock the test's
    (``wall[0]``); ``params``: more ``name:=value``."""
    import rclpy
    from ftc_sim import clocks, sim_node
    from ros_graph import fresh_domain_id
    rclpy.init(args=["ftc_sim", "--ros-args", "-p", "sim.mode:=realtime",
                     "-p", f"sim.start_timeout:={start_timeout}"]
               + [a for p in params for a in ("-p", p)], domain_id=fresh_domain_id())
    try:
        node = sim_node.SimNode()
        wall = [1000.0]
        monkeypatch.setattr(clocks.time, "monotonic", lambda: wall[0])
        yield node, wall
        node.destroy_node()
    finally:
        rclpy.shutdown()


@pytest.mark.parametrize("answered", [True, False])
def test_a_realtime_sim_that_stalls_itself_slips_rather_than_run_the_arm_open_loop(
        monkeypatch, answered):
    """A stall of the sim's own tick (a DDS publish blocked 330 ms): the steps it missed are
    not run on the held command -- ten at a time, with the controller's answers arriving in
    bursts, that threw the PUMA's wrist to 93 rad/s and made the supervisor report two false
    failures -- the clock slips and the arm waits: one step, counted as slipped, not late.
    A controller that had answered the newest state is not taken for lost (no brakes); one
    that had not answered for longer than sim.command_timeout is (brakes, reported with the
    slip that explains the rate).  A short lag (40 ms) is still caught up."""
    from ftc_ros.mapping import effort_command_to_msg
    with _realtime_sim_node(monkeypatch, 0.0) as (node, wall):
        reports = []
        orig = node.report
        clock = node.clock

        def report(message, level=None):
            if node.k > 0:                     # (no rate before the first step)
                reports.append((message, clock.achieved_hz(), clock.slipped_steps))
            orig(message, level)
        monkeypatch.setattr(node, "report", report)

        def answer(k):
            node._on_command(effort_command_to_msg(k * node.h, np.zeros(node.robot.nv),
                                                   names=node.names))
        clock.tick()                                           # start: step 0 out
        for k in range(1, 6):                                  # five steps on time
            if answered or k < 3:
                answer(k - 1)
            wall[0] = 1000.0 + 0.01 * k
            clock.tick()
        assert node.k == 5 and clock.late_steps == 0
        if answered:
            answer(5)
        wall[0] = 1000.0 + 0.38                                # the stall
        clock.tick()
        after_stall = (node.k, clock.slipped_steps, clock.late_steps, node.arm.brakes_engaged)
        for k in range(6, 10):                                 # on time again
            if answered:
                answer(k)
            wall[0] = 1000.0 + 0.38 + 0.01 * (k - 5)
            clock.tick()
        assert node.k == 10
        if answered:
            answer(10)
        wall[0] += 0.04                                        # a short lag: caught up
        clock.tick()
        monkeypatch.undo()
    assert after_stall == (6, 32, 0, not answered), after_stall
    assert node.k == 14 and clock.late_steps == 4 and clock.slipped_steps == 32
    assert node.diag.counts.get("slipped") == 1
    assert any("stale command" in m for m, _, _ in reports) is not answered, reports
    assert (clock.stale_steps > 0) is not answered
    for message, hz, slipped in reports:      # a rate short of 100 Hz says why
        assert 90.0 <= hz <= 110.0 or slipped > 0, (message, hz, slipped)


def test_a_realtime_clock_catches_up_what_a_command_holds_and_slips_the_rest():
    """plant_io.slip_steps, both plants' rule: the steps due beyond the current one are run
    (late, on the held command) up to the hold time; past it all but one are slipped."""
    from ftc_sim.plant_io import slip_steps
    assert [slip_steps(d, 0.05, 0.01) for d in (1, 2, 6, 7, 34)] == [0, 0, 0, 6, 33]
    assert slip_steps(26, 0.05, 0.002) == 0 and slip_steps(27, 0.05, 0.002) == 26   # 500 Hz
    assert slip_steps(3, 0.001, 0.01) == 2          # (a hold under a period: one step late)


def _realtime_run(monkeypatch, early: bool) -> tuple[list, int, int]:
    """A scripted realtime run of an in-process sim: 60 ticks; the controller's answer 4 ms
    after each state, but none to some states, two to others (the second before the tick),
    some 2 ms after the state and so stale at the tick (sim.command_timeout 7 ms), none at
    all for 70 ms, the brake service on and off, a second failure set at run time.
    Returns what the sim published (topic, message), its early steps and its last step."""
    from rclpy.parameter import Parameter
    from rclpy.serialization import deserialize_message
    from std_srvs.srv import SetBool
    from ftc_ros.mapping import effort_command_to_msg
    with _realtime_sim_node(monkeypatch, 0.0, f"sim.early_step:={str(early).lower()}",
                            "sim.noise_position:=1e-4", "sim.noise_velocity:=1e-3",
                            "fault.time:=0.2", "sim.command_timeout:=0.007") as (node, wall):
        sent = []        # (the bytes' CDR padding is not set: compared as messages)
        monkeypatch.setattr(node, "_send", lambda pub, msg: sent.append((pub.topic_name, (
            deserialize_message(msg, pub.msg_type) if isinstance(msg, bytes) else msg))))

        def answer(k: int, again: int = 0) -> None:
            tau = np.random.default_rng(100 * k + again).normal(0, 3, node.robot.nv)
            node._on_command(effort_command_to_msg(k * node.h, tau, names=node.names))
        node.clock.tick()                                       # the clock starts, state 0 out
        for k in range(1, 61):
            wall[0] = 1000.0 + 0.01 * (k - 1) + (0.002 if k % 13 == 0 else 0.004)
            if k % 7 != 3 and not 30 <= k < 37:
                answer(k - 1)
            if k % 11 == 5:
                wall[0] += 0.001
                answer(k - 1, again=1)                          # replaces the first
            if k in (24, 28):                                   # (k = 26: stale, braked)
                node._on_brakes(SetBool.Request(data=k == 24), SetBool.Response())
            if k == 40:                       # joint_2 fails too, at 0.43 s
                assert node.set_parameters([Parameter("fault.second_joint", value=2),
                                            Parameter("fault.second_time", value=0.43)]
                                           )[0].successful
            wall[0] = 1000.0 + 0.01 * k
            node.clock.tick()
        return sent, node.clock.early_steps, node.k


def test_realtime_early_step_publishes_what_the_tick_would_have(monkeypatch):
    """sim.early_step integrates a step when its command arrives and the tick only publishes
    it (the integration, mapping and serializing after the 10 ms sleep were 0.4-0.7 ms, p99
    up to 2.7 ms, between the tick and the state): the same bytes go out as when the tick
    integrates, through replaced answers, a stale command, the brakes, noisy sensors, a fault
    onset and a fault set at run time; the tick took most steps from the early ones.  (Every published field
    compared exactly.)"""
    at_tick, none, k_tick = _realtime_run(monkeypatch, early=False)
    early, used, k_early = _realtime_run(monkeypatch, early=True)
    assert none == 0 and k_tick == k_early == 60
    assert len(at_tick) == len(early) > 3 * 60
    assert at_tick == early
    # (no early step where no answer came, where it went stale, after the brake service)
    assert 40 <= used < 60, used


def test_realtime_clock_waits_for_state_0_to_be_answered(monkeypatch):
    """Realtime: the clock does not start while nothing has answered state 0 (CI: a clock
    started at once ran a whole 3 s run on the brakes while discovery was still matching the
    command path); state 0 is offered again meanwhile, and after sim.start_timeout the clock
    starts anyway, brakes on, saying what it went without."""
    with _realtime_sim_node(monkeypatch, 0.5) as (node, wall):
        offers = []
        orig = node.publish_state
        monkeypatch.setattr(node, "publish_state", lambda *a: (offers.append(node.k), orig(*a)))
        warnings = []
        monkeypatch.setattr(node.get_logger(), "warning", lambda m, **kw: warnings.append(m))
        for i in range(45):                                   # 0.45 s: nobody answers
            wall[0] = 1000.0 + 0.01 * i
            node.clock.tick()
        waiting = (node.clock.started, node.k, len(offers))
        for i in range(45, 80):                               # past the timeout
            wall[0] = 1000.0 + 0.01 * i
            node.clock.tick()
        monkeypatch.undo()
        assert waiting[:2] == (False, 0) and waiting[2] >= 4, waiting   # offered again
        assert node.clock.started and node.k >= 20 and node.arm.brakes_engaged
        assert any(m.startswith("realtime: the clock starts without")
                   and "the controller's answer to state 0" in m
                   and "the supervisor's verdict on state 0" in m for m in warnings), warnings


@pytest.mark.parametrize("over", [
    {"sim.noise_position": 1e-6, "sim.noise_velocity": 1e-5, "sim.noise_seed": 7},
    {"sim.quantization": 2 * np.pi / 2**18},
    # the campaign's hardest plant and model at once: friction on the free joint (its
    # threshold above the Coulomb torque, as the campaign sets it), masses off by up to
    # 20 %, COMs off by up to 1 cm, encoder-class noise
    {"sim.noise_position": 1e-5, "sim.noise_velocity": 1e-4, "sim.noise_seed": 11,
     "robot.viscous": [0, 0, 0, 0, 5e-5, 0], "robot.coulomb": [0, 0, 0, 0, 0.01, 0],
     "detector.thresholds": [0.05, 0.05, 0.05, 0.01, 0.03, 1e-3],
     "model.mass_scale": [1.2, 0.85, 1.1, 0.9, 1.15, 0.8], "model.com_error": 0.01,
     "model.com_error_seed": 3}], ids=["noise", "quantized", "friction+model error"])
def test_lockstep_with_sensor_noise_equals_offline_with_the_same_seed(tmp_path, over):
    """One simulated arm for both runners: the sim node reads sim.noise_*, sim.quantization,
    the plant's friction and the model's errors as ftc_scenario does, so the noisy (or
    quantized and differenced) measurements, the true state and the detection agree to
    1e-9."""
    over = {"scenario.t_final": 6.0, **over}
    g, codes = _run(tmp_path, over)
    assert codes == {"ftc_sim": 0, "ftc_supervisor": 0, "ftc_controller": 0}
    off = run_offline(load(CONFIG).updated(over))
    keys = sorted(g.mon.states)
    assert len(keys) == len(off.traj.t) and sorted(g.mon.truth) == keys
    q_m = np.array([g.mon.states[k][1] for k in keys])
    v_m = np.array([g.mon.states[k][2] for k in keys])
    q = np.array([g.mon.truth[k][1] for k in keys])
    v = np.array([g.mon.truth[k][2] for k in keys])
    assert np.max(np.abs(q_m - off.traj.q)) > 1e-7          # the noise is really there
    assert np.max(np.abs(q_m - off.traj.q_measured)) <= 1e-9
    assert np.max(np.abs(v_m - off.traj.v_measured)) <= 1e-9
    assert np.max(np.abs(q - off.traj.q)) <= 1e-9
    assert np.max(np.abs(v - off.traj.v)) <= 1e-9
    assert [(d.joint, d.time) for d in g.mon.faults] == [
        (d.joint, d.time) for d in [off.detection]]


def test_a_controller_on_a_clock_past_the_scenario_commands_nothing_and_says_why():
    """A hardware arm's joint_state_broadcaster stamps with the system clock (~1.8e9 s), a
    simulator started long before has its /clock far on: a first state past
    scenario.t_final cannot be this run's time.  Taken as one (a controller that joined
    mid-run), the scenario would start at its end; it is refused, every status an error
    naming the stamp, until a state comes on a clock that starts with the run."""
    import rclpy
    from ftc_controller import controller_node
    from ftc_ros.mapping import joint_state_to_msg
    from ros_graph import fresh_domain_id
    rclpy.init(args=["ftc_controller", "--ros-args", "--params-file", CONFIG],
               domain_id=fresh_domain_id())
    try:
        node = controller_node.ControllerNode()
        q = np.array(load(CONFIG)["scenario.q0"])
        z = np.zeros(6)
        for t in (1798180000.0, 1798180000.01, 35.02):
            node._on_state(joint_state_to_msg(t, q, z, z))
        assert node.first_k is None and not node.states
        assert node.diag.counts["clock_beyond_scenario"] == 3
        alarm = node.diag.alarms["clock"]
        assert "stamped 1798180000.000 s, past scenario.t_final (35 s)" in alarm
        node._on_state(joint_state_to_msg(0.0, q, z, z))        # the run's clock
        assert node.first_k == 0 and 0 in node.states
        assert "clock" not in node.diag.alarms
        node.destroy_node()
    finally:
        rclpy.shutdown()


def test_a_replan_call_that_overtakes_the_failure_is_told_to_retry():
    """The supervisor calls /ftc_controller/replan right after publishing /ftc/fault; the
    call can reach the controller first (CI: the re-plan reported failed, "no actuator
    failure has been reported").  It is answered "pending" -- the supervisor's retry rule --
    and succeeds once the failure is known."""
    import rclpy
    from std_srvs.srv import Trigger
    from ftc_controller import controller_node
    from ftc_core.detector import Detection
    from ros_graph import fresh_domain_id
    rclpy.init(args=["ftc_controller", "--ros-args", "--params-file", CONFIG],
               domain_id=fresh_domain_id())
    try:
        node = controller_node.ControllerNode()
        res = node._on_replan(Trigger.Request(), Trigger.Response())
        assert not res.success and res.message.startswith("pending")
        q = np.array(load(CONFIG)["scenario.q0"])
        node.states[251] = (2.51, q, np.zeros(6))
        node._learn_fault(Detection(4, 2.51, mode="free_swinging"))
        res = node._on_replan(Trigger.Request(), Trigger.Response())
        assert res.success, res.message
        node.destroy_node()
    finally:
        rclpy.shutdown()


def test_a_realtime_controller_stops_reading_verdicts_once_in_sync_and_still_learns_failures():
    """Realtime: a verdict a period is read only to re-sync a controller that joined
    mid-run; started with the run it lets them go at its first watchdog (a delivery a
    period saved), and a failure still comes on the latched /ftc/fault."""
    import rclpy
    from ftc_controller import controller_node
    from ftc_core.detector import Detection
    from ftc_ros.mapping import fault_to_msg, joint_state_to_msg
    from ros_graph import fresh_domain_id
    rclpy.init(args=["ftc_controller", "--ros-args", "--params-file", CONFIG,
                     "-p", "sim.mode:=realtime", "-p", "control.async_replan:=false"],
               domain_id=fresh_domain_id())
    try:
        node = controller_node.ControllerNode()
        q = np.array(load(CONFIG)["scenario.q0"])
        z = np.zeros(6)
        node._watchdog()
        assert node.sub_verdict is not None          # no state yet: nothing to sync to
        node._on_state(joint_state_to_msg(0.0, q, z, z))
        node._watchdog()
        assert node.sub_verdict is None
        assert "/ftc/supervisor/step" not in {s.topic_name for s in node.subscriptions}
        node._on_fault(fault_to_msg(Detection(4, 0.0, mode="free_swinging")))
        assert [d.joint for d in node.faults] == [4]
        node.destroy_node()
    finally:
        rclpy.shutdown()
