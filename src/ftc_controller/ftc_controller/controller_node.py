"""ftc_controller: nominal control, then the two-phase fault-tolerant controller.

Answers every /joint_states sample with /ftc/effort_command stamped like the state, saying
how many failures the answer accounts for.  In lockstep it answers at once, in parallel with
the supervisor's verdict on the same sample (two hops a step: sim -> controller and
supervisor -> sim); when the verdict on step k reports a failure the answer did not know,
the step is taken back (ftc_core.rewind) and answered again knowing it, and the sim applies
only that answer -- so a failure detected at step k changes the command of step k in every
run, as offline.  It learns of a failure only from the
supervisor (the verdict, the latched /ftc/fault, or /ftc_controller/replan), never from the
sim.  The re-plan uses the state stamped ``detected_at``, so its outcome does not depend on
which of those messages arrives first.

A controller that joins mid-run (a restart) re-syncs: it answers nothing until it knows the
failure state (the verdict lists every known failure; realtime: at most
control.resync_timeout), then re-plans from where the arm is now.  A second failure stops
safely: the actuated joints are held and the sim's brakes are requested (/ftc_sim/brakes).
Without /joint_states it commands nothing (a torque from a stale state is worse than none;
the sim brakes after sim.command_timeout) and says so on /diagnostics; nor on a clock that
does not start with the run (a first state stamped past scenario.t_final), unless
``interface.time_origin`` first_state starts the run at the first state it answers
(ftc_ros.run_origin).
"""

from __future__ import annotations

from concurrent.futures import Future
from functools import partial
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, Header
from std_srvs.srv import SetBool, Trigger

from ftc_core import build
from ftc_core.phase2 import fast_drive
from ftc_core.plan_worker import PlanWorker
from ftc_core.detector import Detection
from ftc_core.replan import PlanningError
from ftc_core.rewind import Rewindable
from ftc_ros import qos
from ftc_ros.mapping import (MessageError, effort_array_to_msg,
                             effort_command_to_msg, fault_from_msg, faults_known_from_msg,
                             joint_state_from_msg, step_of, summary_to_values,
                             verdict_from_msg)
from ftc_ros.node_kit import INF, FtcNode, RetryingCall, StepBuffer, effort_controller_order
from ftc_ros.runtime import run, wall_timer

# no /joint_states for this long means the sim is gone (lockstep: it re-offers a waiting
# state every second, so three missed re-offers; realtime: 20 periods, at least 0.5 s)
STALE_STATE_LOCKSTEP_S = 3.0
STALE_STATE_PERIODS = 20
# a safe stop's service not there at the second failure is called again this often, this
# many times (2 s)
STOP_RETRY_S = 0.05
STOP_RETRIES = 40
STALE_STATE_MIN_S = 0.5
PLAN_RETRIES = 2          # new workers tried for one re-plan whose worker died
# interface.time_origin first_state: how long after every publisher of /ftc/run_origin has
# matched a latched origin (a run under way: this controller restarted) is waited for
ORIGIN_GRACE_S = 0.2
WATCHDOG_S = 0.25
STATUS_EVERY = 50       # steps between status reports on /diagnostics (and on every change)
# two-hop lockstep: steps between the controller's checkpoints (ftc_core.rewind).  A copy
# costs 0.3-0.9 ms in the paper run, on the step that takes it; a step taken back replays
# the calls since (at most this many, ~0.17 ms each, once per failure, beside a 0.15 s
# re-plan).  At 50 the copies were 18 us a step on average (26 before AppendLog)
CHECKPOINT_EVERY = 200


class ControllerNode(FtcNode):
    def __init__(self) -> None:
        super().__init__("ftc_controller")
        p = self.p
        # two-hop lockstep: an answer may be taken back (a verdict reporting a new failure);
        # otherwise nothing is recorded (no checkpoint copies on the realtime step)
        two_hop = self.lockstep and not p["control.wait_for_verdict"]
        self.rew = Rewindable(build.controller(p, build.model_robot(p)),
                              checkpoint_every=CHECKPOINT_EVERY if two_hop else None)
        fast_drive.warm_up()      # a decision in the step does not load the compiled predictor
        self.states: StepBuffer[tuple[float, np.ndarray, np.ndarray]] = StepBuffer()
        self.verdicts: StepBuffer[list[Detection]] = StepBuffer()   # step -> known faults
        self.answers: StepBuffer[JointState] = StepBuffer()
        self.pending: set[int] = set()
        self.faults: list[Detection] = []
        self.handled = 0                                    # how many re-planned for
        self.last_phase = None
        self.first_k: int | None = None
        self.first_wall = 0.0
        self.verdict_seen = False
        self.last_state_wall: float | None = None
        self.stale_reported = False
        self.brakes_called = False
        # realtime: the re-plan runs in a worker process while every state is answered
        self.async_replan = not self.lockstep and p["control.async_replan"]
        self._worker = PlanWorker() if self.async_replan else None
        self._plan: Future | None = None
        self._plan_retries = 0
        if self._worker is not None:
            self._worker.ready.add_done_callback(partial(self._worker_ready, time.monotonic()))
            self.rew.obj.decide_beside(self._submit_decision)
            self.rew.obj.plan_held_beside(self._worker.plan_held)
        self.unanswered = 0          # realtime: periods a callback kept the loop from answering
        self.stale_after = (STALE_STATE_LOCKSTEP_S if self.lockstep
                            else max(STALE_STATE_MIN_S, STALE_STATE_PERIODS * self.h))
        self.pub_cmd = self.create_publisher(JointState, qos.TOPIC_COMMAND, qos.COMMAND)
        self.pub_array, self.array_order = self._ros2_control_commands()
        self.subscribe(JointState, qos.TOPIC_STATE, self._timed(self._on_state), qos.READER)
        self.sub_verdict = self.subscribe(Header, qos.TOPIC_VERDICT,
                                          self._timed(self._on_verdict), qos.READER)
        self.subscribe(DiagnosticStatus, qos.TOPIC_FAULT, self._timed(self._on_fault), qos.FAULT)
        self.run_origin_topic()
        self.origin_matched: float | None = None
        self.create_service(Trigger, qos.SERVICE_REPLAN,
                            self.watched(self._timed(self._on_replan)))
        stop = p["interface.safe_stop"]
        self.brake_client = None if stop == "hold" else self.create_client(
            SetBool if stop == "brakes" else Trigger, p["interface.brakes_service"])
        wall_timer(self, WATCHDOG_S, self._watchdog)
        self.get_logger().info(f"ftc_controller: {p['sim.mode']}, phase-2 law {p['phase2.law']}")

    def _ros2_control_commands(self):
        """interface.commands ros2_control: the effort controller's publisher and joint
        order (ParameterError, the node does not start, on joints that are not the arm's)."""
        p = self.p
        if p["interface.commands"] != "ros2_control":
            return None, None
        order = effort_controller_order(p, self.names)
        topic = p["interface.command_topic"]
        self.get_logger().info(f"commanding {topic} (std_msgs/Float64MultiArray, joints "
                               f"{[self.names[i] for i in order]})")
        return self.create_publisher(Float64MultiArray, topic, qos.ROS2_CONTROL_COMMAND), order

    @property
    def ctrl(self):
        return self.rew.obj

    @property
    def fault(self) -> Detection | None:
        return self.faults[0] if self.faults else None

    # ---------------------------------------------------------------- faults
    def _learn_fault(self, d: Detection) -> None:
        if any(f.joint == d.joint for f in self.faults):
            return
        self.faults.append(d)
        self.get_logger().error(f"supervisor reports {self.names[d.joint]} failed ({d.mode}) "
                                f"at {d.time:.3f} s")

    def _timed(self, callback):
        """callback, counting the control periods it keeps the executor from answering: a
        state that comes in meanwhile waits, and the plant holds the last torque for it (a
        re-plan run in the callback, a phase-2 decision)."""
        if self.lockstep:
            return callback

        def timed(*args):
            t0 = time.monotonic()
            try:
                return callback(*args)
            finally:
                self.unanswered += int((time.monotonic() - t0) / self.h)
        return timed

    def _handle_faults(self, k_now: int | None = None) -> bool:
        """Re-plan for every known failure, from the state stamped detected_at (or, for a
        failure older than anything this controller has seen -- it joined mid-run -- from the
        state it is answering now); True once all are handled."""
        while self.handled < len(self.faults):
            if self._plan is not None:
                return False                            # one plan at a time, in order
            d = self.faults[self.handled]
            joint, mode, t_d = d.joint, d.mode, d.time
            k = step_of(t_d, self.h)
            if k not in self.states:
                if not self.states:
                    return False
                if k < min(self.states):
                    k = k_now if k_now in self.states else max(self.states)
                    self.get_logger().warn(
                        f"joined mid-run: {self.names[joint]} failed at {t_d:.3f} s, before my "
                        f"first sample; re-planning from the arm's state at {k * self.h:.3f} s")
                elif self.lockstep:
                    return False
                else:
                    k = max(self.states)  # realtime: re-plan from where the arm is now
            t, q, v = self.states[k]
            if self.async_replan:
                if self.rew.call("begin_fault", joint, t, q, v, mode) is None:
                    self._plan = self._worker.submit(self.ctrl.plan_inputs())
                    self.get_logger().info(f"re-planning for {self.names[joint]} beside the "
                                           "control loop")
                    return False
            else:
                self.rew.call("on_fault", joint, t, q, v, mode)
            self.handled += 1
            self._report_replan()
        return True

    def _collect_plan(self, k: int) -> None:
        """A plan computed beside the loop has come in: the recovery starts from state k."""
        fut = self._plan
        if fut is None or not fut.done():
            return
        self._plan = None
        rp = self._worker.result(fut)
        if (isinstance(rp, PlanningError) and rp.reason == "worker_died"
                and self.ctrl.planning is not None and self._plan_retries < PLAN_RETRIES):
            # a worker lost (killed, out of memory) is not a reason to give up the arm:
            # the same plan in a new one, the actuated joints held meanwhile
            self._plan_retries += 1
            self.get_logger().warn(f"{rp}: re-planning in a new worker")
            self._plan = self._worker.submit(self.ctrl.plan_inputs())
            return
        self._plan_retries = 0
        if self.ctrl.planning is not None:    # not stopped meanwhile (a second failure)
            t, q, v = self.states[k]
            self.rew.call("finish_fault", t, q, v, rp)
        self.handled += 1
        self._report_replan()

    def _worker_ready(self, t_made: float, fut: Future) -> None:
        """(In the pool's thread.) Its warm-up shares the machine with the first periods:
        when it ended is logged."""
        if fut.cancelled():
            return
        exc = fut.exception()
        self.get_logger().info(
            f"re-plan worker ready {time.monotonic() - t_made:.2f} s after it was started"
            if exc is None else f"re-plan worker failed to start: {exc}")

    def _submit_decision(self, law, t: float, qB: float, wB: float) -> Future:
        """A phase-2 decision to the worker; its wall time sets how far ahead the next one
        is asked."""
        t0, ahead = time.monotonic(), self.ctrl.ahead
        fut = self._worker.decide(law, t, qB, wB)
        fut.add_done_callback(lambda _f: ahead.took(time.monotonic() - t0))
        return fut

    def _report_replan(self) -> None:
        rr = self.ctrl.replan_result
        if rr is None:
            return
        if rr.success:
            self.get_logger().info(rr.message)
        else:
            self.get_logger().error(f"re-plan failed ({rr.reason}): {rr.message}")
        self._publish_status(force=True)

    def _on_fault(self, msg: DiagnosticStatus) -> None:
        d = self.diag.parse(partial(fault_from_msg, names=self.names), msg, "/ftc/fault")
        if d is None:
            return
        self._learn_fault(d)
        if not self.lockstep:
            self._handle_faults()

    def _on_replan(self, request, response):
        if self.fault is None:
            # the supervisor calls right after publishing /ftc/fault, but the call can
            # overtake the sample (a resent datagram): "pending" makes it retry (seen once in
            # a CI run: the re-plan reported failed with the failure on its way)
            response.success = False
            response.message = ("pending: no actuator failure has been reported to this "
                                "controller yet (/ftc/fault, the verdict); retry")
            return response
        if not self._handle_faults():
            response.success = False
            response.message = "pending: the state at detected_at has not arrived yet; retry"
            return response
        rr = self.ctrl.replan_result
        response.success = bool(rr.success)
        response.message = rr.message if rr.success else f"{rr.reason}: {rr.message}"
        return response

    # ---------------------------------------------------------------- states
    def _on_state(self, msg: JointState) -> None:
        got = self.stamped(partial(joint_state_from_msg, names=self.names), msg,
                           "/joint_states sample", stack_clock=True)
        if got is None:
            return
        k, (t, q, v, _) = got
        if self.first_k is None and not self._on_run_clock(t):
            return
        if k in self.answers or k in self.states:
            # the sim offers this state again (a sample was lost): send the answer again, and
            # the one before it, which the supervisor needs to judge this state
            for j in (k - 1, k):
                if j in self.answers:
                    self.pub_cmd.publish(self.answers[j])
            if k in self.answers:
                return
        if self.states:
            last = max(self.states)
            # lockstep offers one step at a time (a stamp ahead is not the sim's); realtime
            # answers the newest state, whatever was lost before it
            if k != last and not self.stamp_ok(k, last + 1, 0 if self.lockstep else INF,
                                               "state"):
                return
            if k > last + 1:
                self.diag.warn("samples_missing", f"{k - last - 1} samples missing before "
                               f"{t:.3f} s: answering the newest")
        if self.first_k is None:
            self.first_k, self.first_wall = k, time.monotonic()
            if k > 0:
                self.get_logger().warn(f"joined mid-run at t = {t:.3f} s: waiting for the "
                                       "supervisor's failure state before commanding")
        self.last_state_wall = time.monotonic()
        self.states[k] = (t, q, v)
        self._try_answer(k)

    def origin_missing(self, stamp: float) -> bool:
        """interface.time_origin first_state: the run starts at this state -- once a run
        under way could have handed its latched origin over (every publisher of
        /ftc/run_origin matched, ORIGIN_GRACE_S since): a restarted controller joins its
        supervisor's run instead of starting one."""
        now = time.monotonic()
        if self.sub_origin.get_publisher_count() < self.count_publishers(qos.TOPIC_RUN_ORIGIN):
            self.origin_matched = None
        elif self.origin_matched is None:
            self.origin_matched = now
        if self.origin_matched is None or now - self.origin_matched < ORIGIN_GRACE_S:
            return super().origin_missing(stamp)
        self.fix_run_origin(stamp)
        return True

    def _on_run_clock(self, t: float) -> bool:
        """Whether a first state's time can be this run's.  Past scenario.t_final it
        cannot (with interface.time_origin zero: a hardware arm's system-clock stamps, a
        simulator started long before ftc; first_state: a latched origin whose run is over):
        the scenario would start at its end, so nothing is commanded and every status is an
        error saying why, until a state comes on a clock that starts with the run."""
        t_final = self.p["scenario.t_final"]
        if -0.5 * self.h <= t <= t_final + 0.5 * self.h:
            if "clock" in self.diag.alarms:
                self.diag.set_alarm("clock", "")
                self.get_logger().info(f"/joint_states at {t:.3f} s: on the run's clock")
            return True
        self.diag.count("clock_beyond_scenario")
        if "clock" not in self.diag.alarms:
            where = "before the run's start" if t < 0 else f"past scenario.t_final ({t_final:g} s)"
            text = (f"/joint_states stamped {t:.3f} s, {where}: "
                    "the scenario runs on a clock that starts with the run (a simulator's "
                    "/clock under use_sim_time, or interface.time_origin first_state); not "
                    "commanding")
            self.diag.set_alarm("clock", text)
            self.get_logger().error(text)
            self._publish_status(force=True)
        return False

    def _on_verdict(self, msg: Header) -> None:
        got = self.stamped(partial(verdict_from_msg, names=self.names), msg, "verdict")
        if got is None:
            return
        k, (_, faults) = got
        self.verdict_seen = True
        self.verdicts[k] = faults
        for d in faults:
            self._learn_fault(d)
        if (self.lockstep and k in self.answers
                and (faults_known_from_msg(self.answers[k]) or 0) < len(faults)):
            self._answer_again(k)
        self._try_answer(k)

    def _answer_again(self, k: int) -> None:
        """The verdict on step k reports a failure the answer to k did not know: take the
        step back and answer again (below) knowing it, as the offline runner would have."""
        last = self.rew.last_call
        if last is None or last[0] != "step" or step_of(last[1][0], self.h) != k:
            # not the last step answered (the sim went on without the verdict:
            # sim.wait_for_supervisor false): the failure is handled at the next state
            return
        self.rew.undo()
        del self.answers[k]
        self.get_logger().info(f"step {k}: the verdict reports a new failure; answering "
                               "again knowing it")

    def _resynced(self) -> bool:
        """A controller that joined mid-run commands only once it knows the failure state."""
        if self.first_k is None or self.first_k == 0 or self.verdict_seen:
            return True
        waited = time.monotonic() - self.first_wall
        if not self.lockstep and waited > self.p["control.resync_timeout"]:
            self.diag.warn("resync_timeout", "joined mid-run and no supervisor verdict within "
                           f"{self.p['control.resync_timeout']} s: commanding without failure "
                           "information")
            self.verdict_seen = True
            return True
        return False

    def _watchdog(self) -> None:
        if self.last_state_wall is None:
            return
        self._drop_verdicts()
        age = time.monotonic() - self.last_state_wall
        limit = self.stale_after
        if age > limit and not self.stale_reported:
            self.stale_reported = True
            self.diag.warn("stale_state", f"no /joint_states for {age:.2f} s: not commanding "
                           "(the sim brakes on a stale command)")
            # the whole report with it: a reader keeps a node's last report (ftc_report
            # takes the plan from it)
            self.diag.publish(self.diag.WARN, f"no /joint_states for {age:.2f} s",
                              {**self._status_values(self.ctrl.summary()), "state_age": age})
        elif age <= limit and self.stale_reported:
            self.stale_reported = False
            self.get_logger().info("/joint_states resumed")
        if self.states:                 # a re-sync that timed out answers the newest state
            self._try_answer(max(self.states))

    def _drop_verdicts(self) -> None:
        """Realtime: once re-synced (or started with the run) the verdicts are not read:
        a failure comes on the latched /ftc/fault and the re-plan call as soon, and a
        verdict a period was a delivery a period (0.15 ms of CPU at 500 Hz)."""
        if self.lockstep or self.sub_verdict is None or self.first_k is None:
            return
        if self._resynced():
            self.destroy_subscription(self.sub_verdict)
            self.sub_verdict = None

    def _try_answer(self, k: int) -> None:
        if k in self.answers or k not in self.states or k in self.pending:
            return
        if self.lockstep and self.p["control.wait_for_verdict"] and k not in self.verdicts:
            return
        if not self._resynced():
            return
        self._collect_plan(k)
        if self.handled < len(self.faults):
            self._handle_faults(k)
        t, q, v = self.states[k]
        tau = self.rew.call("step", t, q, v)
        msg = effort_command_to_msg(t, tau, names=self.names, faults_known=self.handled)
        if self.ctrl.brakes_requested and not self.brakes_called:
            self._request_brakes(k, msg)
            return
        self._publish_answer(k, msg)

    def _publish_answer(self, k: int, msg: JointState) -> None:
        self.pending.discard(k)
        if self.pub_array is not None:
            # the plant's first: the record on /ftc/effort_command is what the supervisor
            # judges the next state with
            tau = np.asarray(msg.effort, dtype=float)
            if self.p["interface.gravity_compensated"] and k in self.states:
                tau = tau - self.ctrl.robot.gravity(self.states[k][1])
            try:
                self.pub_array.publish(effort_array_to_msg(tau, self.array_order))
            except MessageError as exc:
                # the effort controller would drop it and hold the last command
                self.diag.warn(exc.kind, f"command for {k * self.h:.3f} s not sent: {exc}")
        self.pub_cmd.publish(msg)
        self.answers[k] = msg
        for buf in (self.states, self.verdicts, self.answers):
            buf.prune(k)
        if self.ctrl.label != self.last_phase or k % STATUS_EVERY == 0:
            self._publish_status(stamp=msg.header.stamp)

    def _request_brakes(self, k: int, msg: JointState) -> None:
        """Safe stop: brakes on before this step's command goes out (lockstep: before the
        sim computes the next step), so the stop is the same in every run."""
        self.brakes_called = True
        if self.brake_client is None:
            self.get_logger().error("safe stop: holding the actuated joints "
                                    "(interface.safe_stop hold)")
            self._publish_answer(k, msg)
            return
        answered = []

        def answer():
            if not answered:
                answered.append(k)
                self._publish_answer(k, msg)

        def done(res):
            self.get_logger().error(f"safe stop: brakes {'on' if res.success else 'refused'}"
                                    f": {res.message}")
            answer()

        def give_up(why):
            self.diag.warn("no_brakes", f"no brakes ({why}): holding the actuated joints only")
            answer()

        # a stop must not wait: with the service there the answer goes out once it took the
        # call (lockstep: before the sim's next step); not there yet (a service discovered
        # late on a loaded machine), the holding answer goes out now and the call is tried
        # again for STOP_RETRIES * STOP_RETRY_S -- without brakes the actuated joints hold
        if self.brake_client.service_is_ready():
            self.pending.add(k)
        else:
            answer()
        request = (lambda: SetBool.Request(data=True)) if self.p["interface.safe_stop"] == \
            "brakes" else Trigger.Request
        RetryingCall(self, self.brake_client, request, done, give_up,
                     retry_delay=STOP_RETRY_S, max_attempts=1 + STOP_RETRIES).start()

    def heartbeat(self) -> None:
        self._publish_status(force=True)

    def close(self) -> None:
        """At shutdown (ftc_ros.runtime.run): stop the re-plan's worker process."""
        if self._worker is not None:
            self._worker.close()

    def _publish_status(self, force: bool = False, stamp=None) -> None:
        s = self.ctrl.summary()
        changed = s.label != self.last_phase
        self.last_phase = s.label
        rr = s.replan
        level = self.diag.OK
        if rr is not None and not rr.success:
            level = self.diag.ERROR
        elif s.failed is not None:
            level = self.diag.WARN
        if changed or force or stamp is not None:
            message = f"phase: {s.label}" + (f"; {s.note}" if s.note else "")
            self.diag.publish(level, message, self._status_values(s), stamp=stamp)

    def _status_values(self, s) -> dict:
        """The report's key-values: the controller's summary ``s`` and the loop's counters."""
        values = summary_to_values(s, names=self.names)
        values["periods_without_command"] = self.unanswered
        if self._worker is not None:
            values["worker_respawns"] = self._worker.respawns
        ahead = self.ctrl.ahead
        if ahead is not None:
            values.update(decisions_ahead=ahead.answered, decisions_late=ahead.late,
                          decision_waits=ahead.waited, decision_lead=ahead.lead)
        return values


def main(argv=None) -> int:
    return run(ControllerNode, argv)


if __name__ == "__main__":
    raise SystemExit(main())
