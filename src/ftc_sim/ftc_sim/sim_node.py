"""ftc_sim: the plant node.

Publishes /clock and /joint_states (effort = torque the actuators really applied), takes
/ftc/effort_command.  Faults are injected by the ``fault.*`` parameters, also at run time.

sim.mode = lockstep: step k+1 is computed only when the controller has answered state k
(command stamped k) and, with sim.wait_for_supervisor, the supervisor has given its verdict
on state k and the answer knows every failure that verdict reports.  The controller and the
supervisor answer state k in parallel (two hops a step); a verdict that reports a new
failure makes the controller answer again, and that answer is the one applied.  The run is
then deterministic and equals the offline ``ftc_scenario``.
sim.mode = realtime: state 0 is offered until the controller has answered it (and, with
sim.wait_for_supervisor, the supervisor has judged it) or sim.start_timeout has passed;
then a wall timer at control.period; the last command is held; a command
older than sim.command_timeout is lost and the brakes engage (the arm is held where it is,
the industrial answer to a lost controller) until commands resume; late steps are counted.
With sim.early_step the step is integrated when its command arrives and the tick only
publishes it.
A missing controller (no publisher of /ftc/effort_command) is said so on /diagnostics in
both modes.  /ftc_sim/brakes (std_srvs/SetBool) engages the brakes until released: the
controller's safe stop after a second failure.

The plant, its faults, its sensors (``sim.noise_*``) and its brakes are ftc_core's
SimulatedArm, the same object the offline runner steps.  With noisy sensors /joint_states
carries the measurement and /ftc/sim/ground_truth the true state.

sim.record = FILE.mcap: ftc_record's recorder runs in this process (runtime.companions);
the step's topics are handed to it (the bytes published, the bytes taken), the rest it
subscribes itself.
"""

from __future__ import annotations

from collections import deque
import dataclasses
from functools import partial
import sys
import time

import numpy as np
from rclpy.duration import Duration
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Header
from std_srvs.srv import SetBool

from ftc_core import build
from ftc_core.arm import SimulatedArm
from ftc_core.params import ParameterError, RUNTIME_CHANGEABLE
from ftc_ros import qos
from ftc_ros.diagnostics import qos_problems
from ftc_ros.mapping import (effort_command_from_msg, joint_state_to_msg, time_to_msg,
                             verdict_from_msg)
from ftc_ros.node_kit import INF, START_FAST_REOFFERS, START_STEPS, FtcNode
from ftc_ros.parameters import runtime_validator, value_from_ros_args
from ftc_ros.runtime import run

from .plant_io import MAX_CATCHUP, latch_description

# lockstep start: the expected readers must stay matched this long before step 0 goes out,
# so that their own side of the matching (which the sim cannot query) has completed
START_SETTLE_S = 0.2
# ... and step 0's state must have been acknowledged by every matched reader before step 1:
# a reader whose own side matched late (a hand-started recorder on a loaded machine) would
# otherwise miss the first steps once they leave the writer's history (qos.STATE; a 35 s
# hand-started recording lacked its first 0.53 s or 2.25 s in 3 of 7 runs on 2026-12-17,
# although the sim had matched it before step 0); a reader that never acks holds the start
# no longer than this
START_ACK_TIMEOUT_S = 5.0
JOINT_STATE_TYPE = "sensor_msgs/msg/JointState"
START_REPORT_S = 5.0   # lockstep: while step 0 waits, say for what this often
# lockstep: a step that has waited this long is offered again (a lost sample, a restart)
REOFFER_AFTER_S = 1.0
# realtime: state 0 is offered this often until the clock starts (readers that match late);
# lockstep: the first steps too (node_kit.START_STEPS)
START_REOFFER_S = 0.1


def start_missing(matched_readers: int, expected_readers: int, compatible_readers: int,
                  command: tuple[int, int], verdict: tuple[int, int] | None) -> list[str]:
    """What lockstep step 0 still waits for: the expected /joint_states readers, and every
    other compatible reader the graph shows (a recorder started by hand), matched; and a
    controller and (``verdict`` not None) a supervisor publishing, *matched* with this
    node's readers -- ``command`` and ``verdict`` are (publishers in the graph, matched).
    The graph lists a writer before this node's reader has matched it, and a reader drops
    the samples of a writer it has not matched (the other side's lag, which this node
    cannot see, is what START_STEPS covers)."""
    need = max(expected_readers, compatible_readers)
    missing = []
    if matched_readers < need:
        missing.append(f"{qos.TOPIC_STATE} readers: {matched_readers} matched of {need} "
                       f"({compatible_readers} in the graph, {expected_readers} expected)")
    for counts, topic, who in ((command, qos.TOPIC_COMMAND, "the controller"),
                               (verdict, qos.TOPIC_VERDICT, "the supervisor")):
        if counts is None:
            continue
        in_graph, matched = counts
        if in_graph < 1:
            missing.append(f"a {topic} publisher ({who})")
        elif matched < 1:
            missing.append(f"{topic}: {in_graph} publisher(s) in the graph, none matched yet")
    return missing


def composed_recorder(p):
    """ftc_record's node for ``sim.record``, to run in the sim's process: the same bag, with
    the run's parameters in it; a path that cannot be written is a configuration error."""
    from ftc_ros.bag.recorder import RecorderNode, output_problem
    path = p["sim.record"]
    problem = output_problem(path)
    if problem:
        raise ValueError(f"sim.record: {problem}")
    return RecorderNode(path, [], dict(p), tapped=(
        qos.TOPIC_STATE, qos.TOPIC_TRUTH, qos.TOPIC_CLOCK, qos.TOPIC_COMMAND, qos.TOPIC_VERDICT))


class SimNode(FtcNode):
    def __init__(self) -> None:
        super().__init__("ftc_sim", RUNTIME_CHANGEABLE)
        self.add_on_set_parameters_callback(runtime_validator(self, self.p, self._on_params))
        p = self.p
        if p["sim.interface"] != "ftc":
            raise ParameterError("sim.interface", "a ros2_control stack is ftc_sim_node's "
                                 "stack_node.StackNode, chosen from its --ros-args (-p, "
                                 "--params-file): give it there")
        if p["sim.command_delay_steps"]:
            raise ParameterError("sim.command_delay_steps", "is for offline runs: ftc_sim "
                                 "applies the answer to each state and says so")
        self.arm = build.simulated_arm(p)
        self.robot = self.arm.robot
        self.n_final = int(round(p["scenario.t_final"] / self.h))
        self.wait_sup = p["sim.wait_for_supervisor"]
        self.started = False
        self.ready_since: float | None = None
        self.t_wall0: float | None = None
        self.t_offered: float | None = None     # realtime: state 0 first offered (wall)
        self.t_reoffered = 0.0
        self.start_acked = False
        self.t_wall_end: float | None = None
        self.t_wall_steady: float | None = None   # lockstep: when step START_STEPS was reached
        self.braked_step = False
        self.applied_step: int | None = None
        self.last_report: tuple = ("waiting for the controller and the supervisor", None)
        self.finished = False
        self.cmds: dict[int, tuple[np.ndarray, int | None]] = {}   # tau, failures known
        self.verdicts: dict[int, int] = {}                          # step -> failures
        self.last_cmd = np.zeros(self.robot.nv)
        self.last_cmd_wall = None
        self.late_steps = 0
        self.stale_steps = 0
        self.held_steps = 0      # realtime: on-time steps run without their state's answer
        self.clamped = 0
        self.brake_hold = False
        self.last_cmd_k = -1
        # realtime, sim.early_step: the next step integrated when its command came in
        self.early: EarlyStep | None = None
        self.early_steps = 0        # ... and taken by the tick
        # realtime: how long after its tick's time on the timer each tick's state was out [s]
        self.state_delays: deque[float] = deque(maxlen=STATE_DELAY_WINDOW)
        self.t_state_out = 0.0
        self.last_progress = time.monotonic()
        self.start_reoffers = 0
        self.pub_state = self.create_publisher(JointState, qos.TOPIC_STATE, qos.STATE)
        self.pub_truth = (None if self.arm.sensor.exact else
                          self.create_publisher(JointState, qos.TOPIC_TRUTH, qos.STATE))
        self.pub_clock = self.create_publisher(Clock, qos.TOPIC_CLOCK, qos.CLOCK)
        self.pub_description = latch_description(self, self.arm.robot.arm.urdf_path)
        # sim.record: the recorder composed into this process (runtime.companions), before
        # the first state goes out; its readers of the step's topics are in-process ones
        self.companions = [] if not p["sim.record"] else [composed_recorder(p)]
        self.rec = self.companions[0] if self.companions else None
        tap = (lambda topic: None) if self.rec is None else (
            lambda topic: partial(self.rec.tap, topic))
        self.sub_cmd = self.subscribe(JointState, qos.TOPIC_COMMAND, self._on_command,
                                      qos.READER, tap(qos.TOPIC_COMMAND))
        self.sub_verdict = self.subscribe(Header, qos.TOPIC_VERDICT, self._on_verdict,
                                          qos.READER, tap(qos.TOPIC_VERDICT))
        self.create_service(SetBool, qos.SERVICE_BRAKES, self._on_brakes)
        if self.lockstep:
            self.create_timer(0.02, self._lockstep_watchdog)
        else:
            self.tick_timer = self.create_timer(self.h, self._realtime_tick)
        self.get_logger().info(
            f"ftc_sim: {p['sim.mode']}, {self.n_final} steps of {self.h * 1e3:.0f} ms, fault "
            f"{self.arm.faults[0].mode} on {self.arm.robot.joint_names[p['fault.joint'] - 1]} at {p['fault.time']} s"
            + ("" if self.arm.sensor.exact else
               f"; sensor noise {p['sim.noise_position']} rad, {p['sim.noise_velocity']} rad/s "
               f"(seed {p['sim.noise_seed']})"))

    # ------------------------------------------------------------ parameters
    @property
    def k(self) -> int:
        return self.arm.k

    def _on_params(self, new) -> None:
        self.early = None            # (integrated with the faults before)
        self.arm.faults = build.plant_faults(new)
        self.get_logger().info(f"faults set at run time: {self.arm.faults}")

    def _on_brakes(self, request, response):
        self.brake_hold = bool(request.data)
        self.arm.brakes_engaged = self.brake_hold
        response.success = True
        response.message = (f"brakes {'engaged' if self.brake_hold else 'released'} at "
                            f"t = {self.k * self.h:.3f} s")
        self.get_logger().warn(response.message)
        self._report(response.message, self.diag.WARN if self.brake_hold else None)
        return response

    def _controller_missing(self) -> str:
        # a SIGKILLed controller stays matched until its DDS lease runs out (Fast DDS: 20 s)
        n = self.count_publishers(qos.TOPIC_COMMAND)
        return ("controller missing: nothing publishes " + qos.TOPIC_COMMAND if n == 0 else
                f"controller missing: {n} {qos.TOPIC_COMMAND} publisher(s) matched, none answers")

    # -------------------------------------------------------------- helpers
    def _state_out(self, arm: SimulatedArm, braked: bool, command_step: int | None,
                   serialized: bool = False) -> list:
        """The state messages of ``arm``'s reading in the order they go out: (publisher,
        message, or its bytes if ``serialized``)."""
        m = arm.measure()        # a re-offer publishes the same reading again
        out = []
        # the ground truth before the state: an observer that stops at the last state (a
        # report judged on the true state at t_f) has the truth of it too
        if self.pub_truth is not None:
            out.append((self.pub_truth, joint_state_to_msg(m.t, arm.q, arm.v, m.effort,
                                                           names=self.names)))
        out.append((self.pub_state, joint_state_to_msg(m.t, m.q, m.v, m.effort, names=self.names,
                                                       braked=braked, command_step=command_step)))
        return [(pub, serialize_message(msg)) for pub, msg in out] if serialized else out

    def _publish_state(self, out: list | None = None) -> None:
        """Publish the state (``out``: its messages made beforehand, by an early step)."""
        for pub, data in out or self._state_out(self.arm, self.braked_step, self.applied_step):
            self._send(pub, data)
        # /clock after it: the controller and the supervisor wait for the state (lockstep's
        # critical path), /clock is ROS time for the nodes and observers
        self._send(self.pub_clock, Clock(clock=time_to_msg(self.arm.t)))
        if self.rec is not None:
            self.rec.flush()        # while the controller and the supervisor answer

    def _send(self, pub, msg) -> None:
        """Publish a message or its bytes; with sim.record serialized once, the same bytes
        to DDS and the bag (a message published as such costs ~3 us less)."""
        if self.rec is None:
            pub.publish(msg)
            return
        data = msg if isinstance(msg, bytes) else serialize_message(msg)
        pub.publish(data)
        self.rec.tap(pub.topic_name, data)

    def heartbeat(self) -> None:
        self._report(*self.last_report)

    def _report(self, message: str, level=None) -> None:
        self.last_report = (message, level)
        self.diag.publish(self.diag.OK if level is None else level, message,
                          {"mode": self.p["sim.mode"], "step": self.k, "t": self.k * self.h,
                           "finished": self.finished, "late_steps": self.late_steps,
                           "stale_steps": self.stale_steps, "held_steps": self.held_steps,
                           "early_steps": self.early_steps,
                           "clamped_commands": self.clamped,
                           "brakes": self.arm.brakes_engaged,
                           "achieved_hz": self._achieved_hz(),
                           "steady_hz": self._achieved_hz(steady=True),
                           "behind_steps": self._behind_steps(),
                           **self._state_delay()},
                          stamp=time_to_msg(self.k * self.h))

    def _advance(self, tau: np.ndarray, command_step: int | None,
                 early: "EarlyStep | None" = None) -> None:
        """One step holding tau, the command that answered state ``command_step`` (None:
        no command); the next state says which (and whether the brakes were on).  ``early``:
        this step already integrated (the same tau and brakes), its arm taken as it is."""
        self.braked_step = self.arm.brakes_engaged     # the step to the next state is braked
        self.applied_step = command_step
        if early is None:
            clamped = self.arm.step(tau)
        else:
            self.arm, clamped = early.arm, early.clamped
        if clamped:
            self.clamped += 1
            self.diag.warn("clamped", f"effort beyond the actuator limits on "
                           f"{[self.names[i] for i in clamped]}: clamped")
        self.last_progress = time.monotonic()
        if self.k == START_STEPS and self.lockstep:
            self.t_wall_steady = self.last_progress
        if self.k >= self.n_final:
            self.finished = True
            self.t_wall_end = time.monotonic()
        self._publish_state(None if early is None else early.out)
        self.t_state_out = time.monotonic()
        if self.finished:
            self._report(f"finished at t = {self.k * self.h:.3f} s")
            self.get_logger().info(f"run finished at t = {self.k * self.h:.3f} s")
        elif self.k % 100 == 0:
            self._report("running")

    # ------------------------------------------------------------- inputs
    def _on_command(self, msg: JointState) -> None:
        got = self.stamped(partial(effort_command_from_msg, names=self.names), msg, "effort command")
        if got is None:
            return
        k, (_, tau, known) = got
        if self.lockstep:
            # lockstep: the command of the current step only (an older one is a re-send
            # of an answer already applied, a newer one cannot be the controller's answer)
            if k >= self.k and self.stamp_ok(k, self.k, 0, "command"):
                self.cmds[k] = (tau, known)      # an answer again replaces the first
                self.last_cmd, self.last_cmd_wall = tau, time.monotonic()
                self._try_step()
            return
        if not self.stamp_ok(k, self.last_cmd_k, INF, "command"):
            return
        self.last_cmd_k = k
        self.last_cmd, self.last_cmd_wall = tau, time.monotonic()
        self._step_early()

    def _step_early(self) -> None:
        """sim.early_step: integrate the next step under the command just in, so that the
        tick only publishes it.  The tick takes it if it holds the same command with the
        same brakes (no newer command, none timed out, no stray publisher)."""
        self.early = None
        if (not self.p["sim.early_step"] or not self.started or self.finished
                or self.guard.intruded(qos.TOPIC_COMMAND)):
            return
        tau, brakes, command_step = self.last_cmd, self.brake_hold, self.last_cmd_k
        arm, clamped = self.arm.ahead(tau, brakes)
        # the state's messages made now too: mapping and serializing them after the 10 ms
        # sleep took 0.3 ms (p99 2 ms; 50 us in a loop), between the tick and the state
        self.early = EarlyStep(self.k, tau, brakes, arm, clamped,
                               self._state_out(arm, brakes, command_step, serialized=True))

    def _on_verdict(self, msg: Header) -> None:
        got = self.stamped(partial(verdict_from_msg, names=self.names), msg, "verdict")
        if got is None:
            return
        k, (_, faults) = got
        if (self.lockstep or not self.started) and k == self.k:
            self.verdicts[k] = len(faults)
            self._try_step()

    def _try_step(self) -> None:
        # a stray publisher on an input: no step until it has gone (its samples are dropped,
        # and one that slipped in before the graph showed it must not be applied now)
        while (self.started and not self.finished and self._answered(self.k)
               and not self.guard.intruded() and self._start_acked()):
            tau, _ = self.cmds.pop(self.k)
            self.verdicts.pop(self.k, None)
            self._advance(tau, self.k)

    def _start_acked(self, since: float | None = None) -> bool:
        """Step 0's state acknowledged by every matched /joint_states reader (or given up
        on START_ACK_TIMEOUT_S after ``since``, default the start): then no reader can have
        matched too late to see it."""
        if self.start_acked:
            return True
        if self.pub_state.wait_for_all_acked(Duration(seconds=0)):
            self.start_acked = True
        elif time.monotonic() - (self.t_wall0 if since is None else since) > START_ACK_TIMEOUT_S:
            self.start_acked = True
            self.get_logger().warning(
                f"lockstep: step 0 not acknowledged by every {qos.TOPIC_STATE} reader within "
                f"{START_ACK_TIMEOUT_S:.0f} s; going on (a reader may miss the first steps)")
        return self.start_acked

    def _answered(self, k: int) -> bool:
        """Step k may go: a command for it and (wait_for_supervisor) the verdict on it, the
        command knowing every failure the verdict reports (or not saying: another
        controller's)."""
        if k not in self.cmds:
            return False
        if not self.wait_sup:
            return True
        known = self.cmds[k][1]
        return k in self.verdicts and (known is None or known >= self.verdicts[k])

    # ------------------------------------------------------------ lockstep
    def _missing_participants(self) -> list[str]:
        """What step 0 still waits for (see :func:`start_missing`)."""
        need_subs = self.p["sim.expected_subscribers"] or (2 if self.wait_sup else 1)
        readers = self.get_subscriptions_info_by_topic(qos.TOPIC_STATE)
        compatible = len(readers) - len(qos_problems(qos.STATE, JOINT_STATE_TYPE, readers, True))
        return start_missing(
            self.pub_state.get_subscription_count(), need_subs, compatible,
            (self.count_publishers(qos.TOPIC_COMMAND), self.sub_cmd.get_publisher_count()),
            (self.count_publishers(qos.TOPIC_VERDICT), self.sub_verdict.get_publisher_count())
            if self.wait_sup else None)

    def _lockstep_watchdog(self) -> None:
        if not self.started:
            now = time.monotonic()
            missing = self._missing_participants()
            if missing:
                self.ready_since = None
                if now - self.last_progress > START_REPORT_S:
                    self.last_progress = now
                    self.get_logger().info("lockstep: step 0 waits for " + "; ".join(missing))
            elif self.ready_since is None:
                self.ready_since = now
            elif now - self.ready_since >= START_SETTLE_S:
                self.started = True
                self.last_progress = self.t_wall0 = now
                self.get_logger().info(
                    f"lockstep: step 0 with {self.pub_state.get_subscription_count()} "
                    f"{qos.TOPIC_STATE} readers matched "
                    f"({len(self.get_subscriptions_info_by_topic(qos.TOPIC_STATE))} in the graph)")
                self._publish_state()
                self._report("started")
            return
        if self.rec is not None:
            self.rec.flush()
        if self.finished:
            return
        self._try_step()                # a stray publisher that held the step has left
        waited = time.monotonic() - self.last_progress
        fast = self.k < START_STEPS and self.start_reoffers < START_FAST_REOFFERS
        if waited <= (START_REOFFER_S if fast else REOFFER_AFTER_S):
            return
        # a lost sample or a restarted participant: offer the current state again
        self.last_progress = time.monotonic()
        missing = ", ".join(self._waiting_for())
        if fast:
            # the start's matching race (START_STEPS): not a fault, no warning
            self.start_reoffers += 1
            self.get_logger().info(f"step {self.k}: waiting for {missing} at the start (a "
                                   "writer that matched late): offering the state again")
        else:
            self.diag.warn("waiting", f"step {self.k}: still waiting for {missing}; "
                           "re-publishing the state")
            self._report(f"waiting for {missing}", self.diag.WARN)
        self._publish_state()

    def _waiting_for(self) -> list[str]:
        """What the current lockstep step waits for."""
        return [n for n, ok in ((f"controller command ({self._controller_missing()})",
                                 self.k in self.cmds),
                                ("supervisor verdict", not self.wait_sup or self.k in self.verdicts),
                                ("a controller answer that knows the verdict's "
                                 f"{self.verdicts.get(self.k)} failure(s)",
                                 self._answered(self.k) or self.k not in self.cmds
                                 or self.k not in self.verdicts),
                                (f"every {qos.TOPIC_STATE} reader to acknowledge step 0",
                                 self.start_acked)) if not ok]

    def _state_delay(self) -> dict[str, float]:
        """Realtime: the median and p99 of how long after its tick's time on the timer each
        tick's state was out (the wake-up, the step's work, the publish), last 1000 ticks."""
        if not self.state_delays:
            return {}
        p50, p99 = np.percentile(self.state_delays, (50, 99)) * 1e3
        return {"state_delay_p50_ms": round(float(p50), 3), "state_delay_p99_ms": round(float(p99), 3)}

    def _behind_steps(self) -> int:
        """Realtime: the steps the wall clock has made due that are not run yet (a report
        in the middle of a stall: they are run, and counted late, by the next ticks), so
        that late_steps + behind_steps is the whole shortfall of achieved_hz."""
        if self.p["sim.mode"] != "realtime" or self.t_wall0 is None or self.finished:
            return 0
        return max(0, int((time.monotonic() - self.t_wall0) / self.h) - self.k)

    def _achieved_hz(self, steady: bool = False) -> float:
        """Steps per wall second since step 0 (lockstep: the protocol's throughput), or
        (``steady``, lockstep) since step START_STEPS: the rate without the start (matching,
        the acknowledgement of step 0), which costs a run a fixed time whatever its length."""
        t0, k0 = self.t_wall0, 0
        if steady:
            t0, k0 = self.t_wall_steady, START_STEPS
        if t0 is None or self.k <= k0:
            return 0.0
        # (a report after the end -- the heartbeat -- keeps the rate of the run)
        t1 = self.t_wall_end if self.t_wall_end is not None else time.monotonic()
        return (self.k - k0) / max(t1 - t0, 1e-9)

    # ------------------------------------------------------------ realtime
    def _realtime_missing(self) -> list[str]:
        """What the realtime clock still waits for: the lockstep start's participants, the
        controller's answer to state 0 (its command path matched), the supervisor's verdict
        on it (wait_for_supervisor), every reader's acknowledgement of it."""
        missing = self._missing_participants()
        if self.last_cmd_k < 0:
            missing.append(f"the controller's answer to state 0 ({self._controller_missing()})"
                           if self.count_publishers(qos.TOPIC_COMMAND) else
                           "the controller's answer to state 0")
        if self.wait_sup and 0 not in self.verdicts:
            missing.append("the supervisor's verdict on state 0")
        if not self._start_acked(since=self.t_offered):
            missing.append(f"every {qos.TOPIC_STATE} reader to acknowledge state 0")
        return missing

    def _realtime_start(self, now: float) -> None:
        """Realtime: offer state 0 (again every START_REOFFER_S) until everything the run
        needs has answered it, then start the wall clock.  A clock started at once ran the
        scenario on the brakes while discovery was still matching the command path (CI: no
        command reached the sim in the whole 3 s run, and the failure at 1.0 s went unseen)."""
        if self.t_offered is None:
            self.t_offered = self.t_reoffered = now
            self._publish_state()
        timeout = self.p["sim.start_timeout"]
        missing = self._realtime_missing() if timeout > 0 else []
        if missing and now - self.t_offered < timeout:
            if now - self.t_reoffered >= START_REOFFER_S:
                self.t_reoffered = now
                self._publish_state()
            if now - self.last_progress > START_REPORT_S:
                self.last_progress = now
                self.get_logger().info("realtime: the clock waits for " + "; ".join(missing))
            self.last_report = ("waiting for " + "; ".join(missing), None)
            return
        if missing:
            self.get_logger().warning(
                f"realtime: the clock starts without {'; '.join(missing)} (sim.start_timeout "
                f"{timeout:g} s): the brakes hold the arm until commands come")
        else:
            self.get_logger().info(f"realtime: state 0 answered after {now - self.t_offered:.2f}"
                                   " s; the clock starts")
        self.started = True
        self.t_wall0 = now
        if self.last_cmd_k == 0:
            self.last_cmd_wall = now      # the answer to state 0 holds while the arm is there
        self._report("started")

    def _realtime_tick(self) -> None:
        now = time.monotonic()
        # this tick's time on the timer: the callback runs later by the wake-up
        until = self.tick_timer.time_until_next_call()
        t_tick = now if until is None else now + until * 1e-9 - self.h
        if not self.started:
            self._realtime_start(now)
            return
        if self.finished:
            return
        # absolute deadlines: sim time k*h follows the wall clock; a late timer tick runs the
        # steps that are due (holding the last command) and counts them as late
        n_due = int(round((now - self.t_wall0) / self.h))   # the tick nearest to now
        if n_due <= self.k:
            return
        late = n_due - self.k > 1          # a whole period was missed: catch up, and say so
        # a stray publisher on the command topic: brake, as on a lost controller
        fresh = (self.last_cmd_wall is not None and not self.guard.intruded(qos.TOPIC_COMMAND)
                 and now - self.last_cmd_wall <= self.p["sim.command_timeout"])
        stale_why = None
        if fresh:
            if self.arm.brakes_engaged and not self.brake_hold:
                self.get_logger().info("commands resumed: brakes released")
            self.arm.brakes_engaged = self.brake_hold
            tau = self.last_cmd
        else:
            if not self.arm.brakes_engaged and self.k > 0:
                stale_why = ("unexpected publisher on " + qos.TOPIC_COMMAND
                             if self.guard.intruded(qos.TOPIC_COMMAND)
                             else self._controller_missing())
                self.diag.warn("stale_command", f"no fresh effort command ({stale_why}): brakes engaged")
            self.arm.brakes_engaged = self.k > 0 or self.last_cmd_wall is None
            tau = np.zeros(self.robot.nv)
        # at most MAX_CATCHUP steps a tick: a plant that integrates slower than real time (a
        # flailing arm under dopri5) made one tick catch up for seconds, and the node missed
        # SIGINT (killed after 10 s); what is not run now is run late by the next ticks
        for i in range(MAX_CATCHUP):
            if self.k >= n_due or self.finished:
                break
            if late:
                self.late_steps += 1
            if not fresh:
                self.stale_steps += 1
            if 0 <= self.last_cmd_k < self.k and not late:
                self.held_steps += 1
            early, self.early = self.early, None
            command_step = self.last_cmd_k if fresh else None
            if early is not None and early.fits(self.k, tau, self.arm.brakes_engaged):
                self.early_steps += 1
            else:
                early = None
            self._advance(tau, command_step, early)
            if i == 0:
                self.state_delays.append(self.t_state_out - t_tick)
        if stale_why is not None:
            # after the catch-up: a report of achieved_hz must carry the late steps behind it
            self._report(f"stale command ({stale_why}): brakes engaged", self.diag.WARN)


@dataclasses.dataclass(frozen=True)
class EarlyStep:
    """A realtime step integrated when its command came in (sim.early_step)."""

    k: int                  # the step it starts from
    tau: np.ndarray         # the command held (the object: a newer command is another)
    brakes: bool
    arm: SimulatedArm       # the arm one step on, its reading taken
    clamped: list[int]
    out: list               # the next state's messages: (publisher, bytes)

    def fits(self, k: int, tau: np.ndarray, brakes: bool) -> bool:
        """Whether the tick's step from k is this one (the same command object: it answered
        the same state)."""
        return k == self.k and tau is self.tau and brakes == self.brakes


# ticks the reported state delay is taken over (10 s at 10 ms)
STATE_DELAY_WINDOW = 1000

def make_plant(argv: list[str]):
    """The plant ``sim.interface`` names: ftc's own (SimNode) or a ros2_control stack
    (stack_node.StackNode), read from the ROS arguments before any node exists (a node made
    and destroyed only to read it can hang in destroy_node).  Each refuses the other's
    sim.interface."""
    if value_from_ros_args(argv, "sim.interface", "ftc_sim", "ftc") == "ros2_control":
        from .stack_node import StackNode
        return StackNode()
    return SimNode()


def main(argv=None) -> int:
    return run(partial(make_plant, sys.argv if argv is None else argv), argv)


if __name__ == "__main__":
    raise SystemExit(main())
