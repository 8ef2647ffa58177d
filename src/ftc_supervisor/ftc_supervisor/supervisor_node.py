"""ftc_supervisor: detects and isolates actuator failures from data, publishes them, re-plans.

For every /joint_states sample k it runs the generalized-momentum residual with the command
the controller sent for sample k-1 (matched by stamp; with ``supervisor.commands``
ros2_control, the effort controller's unstamped array in effect then), so only position,
velocity and the *commanded* torque are used.  On a trip it publishes /ftc/fault once per
failed joint (reliable, transient_local: a late joiner still learns of it), gives the
verdict of sample k on /ftc/supervisor/step (every known failure), and calls
/ftc_controller/replan, reporting the answer on /diagnostics.  A second failure during the
recovery is isolated too.

With ``interface.time_origin`` first_state the states are re-based on the controller's
/ftc/run_origin, and dropped until it has come (ftc_ros.run_origin).

The failure state is kept in ``supervisor.state_file``: a restarted supervisor restores it
(same run only, see ftc_ros.persist), re-offers it on the latched /ftc/fault marked
``restored`` and never reports it as new.
"""

from __future__ import annotations

from functools import partial
import math

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, Header
from std_srvs.srv import Trigger

from ftc_core import build
from ftc_core.detector import arrival_steps, command_spread, Detection, judge, oldest_in_effect
from ftc_ros import persist, qos
from ftc_ros.mapping import (effort_array_from_msg, effort_command_from_msg, step_info_from_msg,
                             fault_from_msg, fault_to_msg, joint_state_from_msg, time_to_msg,
                             verdict_to_msg)
from ftc_ros.node_kit import (HISTORY, INF, START_FAST_REOFFERS, START_STEPS, FtcNode,
                              RetryingCall, StepBuffer, effort_controller_order)
from ftc_ros.runtime import run

# /ftc_controller/replan is retried every REPLAN_RETRY_S while it is not there or answers
# "pending", for REPLAN_MAX_ATTEMPTS attempts (5 s): a controller that needs longer is gone
REPLAN_RETRY_S = 0.05
REPLAN_MAX_ATTEMPTS = 100
STATUS_EVERY = 100      # steps between status reports and state-file writes
# lockstep: command k-1 is given up as lost once the sim has re-offered state k this often
# (the first re-offer makes a live controller re-send it)
REOFFERS_LOST = 2


class SupervisorNode(FtcNode):
    def __init__(self) -> None:
        super().__init__("ftc_supervisor")
        p = self.p
        self.observer, self.isolator = build.detector(p, build.model_robot(p))
        self.nv = self.observer.robot.nv
        # step -> t, q, v, braked, step of the command the sim held (from its frame_id)
        self.states: dict[int, tuple] = {}
        self.cmds: StepBuffer[np.ndarray] = StepBuffer()
        self.cmd_known: StepBuffer[int | None] = StepBuffer()   # failures each accounts for
        self.next_k: int | None = None
        self.newest_cmd: int | None = None
        self.stale_steps = int(math.ceil(p["sim.command_timeout"] / self.h))
        self.command_delay = p["supervisor.command_delay"]
        self.first_cmd: int | None = None       # the earliest step a command answered
        # realtime: the newest command here when each state came (a plant that does not
        # mark its steps applies over [t_k, t_k+1] a command it had at one of its cycles
        # k - command_delay + 1 .. k: none older than the newest here at the first)
        self.cmd_at_state: StepBuffer[int | None] = StepBuffer()
        self.replan_outcome: str | None = None
        self.state_path = persist.default_state_path(p["supervisor.state_file"])
        self.restore_checked = False
        # lockstep: how often the sim has re-offered the state it waits on (step -> count)
        self.reoffers: dict[int, int] = {}
        self.pub_fault = self.create_publisher(DiagnosticStatus, qos.TOPIC_FAULT, qos.FAULT)
        self.pub_verdict = self.create_publisher(Header, qos.TOPIC_VERDICT, qos.VERDICT)
        self.subscribe(JointState, qos.TOPIC_STATE, self._on_state, qos.READER)
        self.newest_state: int | None = None
        self.array_gravity = False
        self.q_seen: StepBuffer[np.ndarray] = StepBuffer()   # for g(q) of an array
        self._subscribe_commands()
        # a failure latched by another live publisher of /ftc/fault is known, not new
        self.subscribe(DiagnosticStatus, qos.TOPIC_FAULT, self._on_latched_fault, qos.FAULT)
        self.run_origin_topic()         # first_state: the controller's origin, latched again
        self.replan_client = self.create_client(Trigger, qos.SERVICE_REPLAN)
        self.verdicts: StepBuffer[Header] = StepBuffer()
        self.get_logger().info("ftc_supervisor: momentum residual, thresholds "
                               f"{p['detector.thresholds']} N m; failure state in "
                               f"{self.state_path or '(not kept)'}")

    def _subscribe_commands(self) -> None:
        """supervisor.commands: ftc's stamped answers, or an effort controller's arrays."""
        p = self.p
        if p["supervisor.commands"] == "ftc":
            self.subscribe(JointState, qos.TOPIC_COMMAND, self._on_command, qos.READER)
            return
        self.array_order = effort_controller_order(p, self.names)
        self.array_gravity = p["interface.gravity_compensated"]
        topic = p["interface.command_topic"]
        self.subscribe(Float64MultiArray, topic, self._on_array, qos.ROS2_CONTROL_COMMAND)
        self.get_logger().info(f"judging with the commands on {topic} (each the answer to "
                               "the newest state here)" + (", g(q) added back"
                                                          if self.array_gravity else ""))

    @property
    def detection(self) -> Detection | None:
        return self.isolator.detection

    def _on_latched_fault(self, msg: DiagnosticStatus) -> None:
        d = self.diag.parse(partial(fault_from_msg, names=self.names), msg, "/ftc/fault")
        if d is not None and self.isolator.adopt(d):
            self.get_logger().info(f"known failure from /ftc/fault: {self.names[d.joint]} "
                                   f"({d.mode})")

    # ------------------------------------------------------------ persistence
    def _restore(self, t_first: float) -> None:
        """Before the first sample: take over the failure state of a killed predecessor."""
        self.restore_checked = True
        if self.state_path is None:
            return
        rec = persist.load(self.state_path, names=self.names)
        if rec is None:
            return
        if not persist.restorable(rec, t_first, self.p["supervisor.restore_window"]):
            self.get_logger().info(f"{self.state_path} is from another run (last sample at "
                                   f"{rec.last_t:.2f} s, now {t_first:.2f} s): ignored")
            return
        for d in rec.faults:
            if not self.isolator.adopt(d):
                continue
            self.pub_fault.publish(fault_to_msg(d, names=self.names, restored=True))  # the same, not a new one
            self.get_logger().warn(f"restored failure state: {self.names[d.joint]} ({d.mode}) "
                                   f"detected at {d.time:.3f} s -- not reported as new")
        self.replan_outcome = "restored after a supervisor restart"
        self._publish_status(stamp=time_to_msg(t_first))

    def _save(self, t: float) -> None:
        if self.state_path is None:
            return
        try:
            persist.save(self.state_path, self.isolator.detections, t, names=self.names)
        except OSError as exc:
            self.diag.warn("state_file", f"cannot write {self.state_path}: {exc}")

    def _on_command(self, msg: JointState) -> None:
        got = self.stamped(partial(effort_command_from_msg, names=self.names), msg, "effort command")
        if got is None:
            return
        j, (_, tau, known) = got
        if self.next_k is None:
            return          # state k is judged with command k-1: none is needed before a state
        self._take_command(j, tau, known)

    def _on_array(self, msg: Float64MultiArray) -> None:
        """An effort controller's command: no stamp, so the answer to the newest state here
        (a command that came late is then taken as one period later: the supervisor's
        command_delay spread covers it, as it covers the plant's own delay)."""
        tau = self.diag.parse(partial(effort_array_from_msg, order=self.array_order), msg,
                              "effort command")
        j, held = arrival_steps(self.newest_cmd, self.newest_state)
        if tau is None or j is None or self.next_k is None:
            return
        if self.array_gravity:
            if j not in self.q_seen:
                return          # its state was dropped: g(q) is not known
            tau = tau + self.observer.robot.gravity(self.q_seen[j])
        last = self.cmds.get(self.newest_cmd)
        for i in held:
            if last is not None and i >= self.next_k - 1:   # (older: states judged already)
                self._take_command(i, last, None)
        self._take_command(j, tau, None)

    def _take_command(self, j: int, tau: np.ndarray, known: int | None) -> None:
        if j < self.next_k - 1 and j in self.cmds:
            return          # a re-send of a command already used
        # state k is judged with command k-1; a replayed bag may run a little ahead, a live
        # controller never does: far ahead is not a command of this run
        if not self.stamp_ok(j, self.next_k - 1, HISTORY + 1, "command"):
            return
        self.cmds[j] = tau
        self.cmd_known[j] = known
        self.newest_cmd = j if self.newest_cmd is None else max(self.newest_cmd, j)
        self.first_cmd = j if self.first_cmd is None else min(self.first_cmd, j)
        self._process()

    def _on_state(self, msg: JointState) -> None:
        got = self.stamped(partial(joint_state_from_msg, names=self.names), msg,
                           "/joint_states sample", stack_clock=True)
        if got is None:
            return
        k, (t, q, v, _) = got
        if k in self.verdicts:               # a re-send: repeat the verdict
            self.pub_verdict.publish(self.verdicts[k])
            return
        if not self.restore_checked:
            self._restore(t)
        if self.next_k is None:
            self.next_k = k
        # lockstep (or a replay): states wait for their commands, as deep as the history
        if not self.stamp_ok(k, self.next_k, HISTORY if self.lockstep else INF, "state"):
            return
        if self.lockstep and k == self.next_k and k in self.states:
            self.reoffers[k] = self.reoffers.get(k, 0) + 1
        if not self.lockstep and k > self.next_k and self.next_k not in self.states:
            self.diag.warn("samples_missing", f"{k - self.next_k} samples missing before "
                           f"{t:.3f} s: going on from there")
            self.next_k = k
        self.states[k] = (t, q, v) + step_info_from_msg(msg)
        self.newest_state = k if self.newest_state is None else max(self.newest_state, k)
        if self.array_gravity:
            self.q_seen[k] = q
        self.cmd_at_state[k] = self.newest_cmd
        self._process()

    def _restart_at(self, k: int):
        """Do not judge state k: start the residual again from it."""
        t, q, v, _, _ = self.states.pop(k)
        self.observer.reset()
        self.observer.update(t, q, v, np.zeros(self.nv))
        return t, np.zeros(self.nv), None

    def _judge(self, k: int):
        """(t, residual, new detection) for state k, or None to wait for its command."""
        braked, held = self.states[k][3:5]
        if (not self.lockstep and not braked and held is None
                and (self.newest_cmd is None or k - 1 - self.newest_cmd > self.stale_steps)):
            # realtime, a sim that does not mark its steps (an older bag), no fresh command:
            # it held the arm on its brakes (sim.command_timeout), whose torque the residual
            # would read as a failure.  (Never on a marked step: the first commands reach
            # this node after the states they answered, and the step-count guess then
            # dropped every state, and every command as too old -- nothing was ever judged)
            t = self.states.pop(k)[0]
            self.observer.reset()
            return t, np.zeros(self.nv), None
        if braked:
            # reached with the brakes on (the sim marks it): the held arm says nothing of the
            # actuators -- restart the residual here (a realtime brake once read as a joint_1
            # failure of 82 N m when the controller came back after a re-plan)
            return self._restart_at(k)
        if not self.lockstep and k > 0:
            marked = held is not None
            if not marked:
                held = k - 1          # a plant that does not say: the answer to k-1 ...
            # realtime: the sim says which command it held over the step (an older one when
            # the controller lags); judge with that one, exactly.  Its copy to this node can
            # come after the state even when it answered k-1: on a loaded machine the state
            # overtook it, and the guess made then (hold the last command) made false
            # failures (joint_5 "torque_loss", a failure at 0.36 s before the fault at 1.0 s)
            if held not in self.cmds:
                if ((self.newest_cmd is not None and self.newest_cmd >= held)
                        or len(self.states) > self.stale_steps):
                    # lost on the way here (a later one came, or the states queue up):
                    # never judge with a guessed torque
                    self.diag.warn("lost_command", f"no command {held} (held by the sim "
                                   f"before {k * self.h:.3f} s): residual restarted")
                    return self._restart_at(k)
                return None                  # not here yet: wait for it
            # ... or one up to command_delay periods older (ros2_control, an older bag): the
            # thresholds cover their spread.  Until a command may have reached the plant the
            # state is not judged (it applied none, or its hardware's own hold): the
            # residual starts with the command stream
            if not marked and held - self.command_delay < self.first_cmd:
                return self._restart_at(k)
            spread = None if marked else command_spread(
                [self.cmds.get(j, self.cmds[held])
                 for j in range(oldest_in_effect(
                     held, self.command_delay,
                     self.cmd_at_state.get(k - max(1, self.command_delay))), held + 1)])
            t, q, v, _, _ = self.states.pop(k)
            return (t, *judge(self.observer, self.isolator, t, q, v, self.cmds[held], spread))
        if (self.lockstep and k > 0 and (k - 1) in self.cmds and self.observer.t is not None
                and not self._final_answer(k - 1)):
            # two-hop lockstep: the controller answers again when the verdict on k-1 told it
            # of a failure; the sim applied that answer, which is on its way here
            if len(self.states) < HISTORY:
                return None
            self.diag.warn("lost_command", f"no answer to step {k - 1} that knows the "
                           f"{len(self.isolator.detections)} failure(s) of its verdict: "
                           f"residual restarted at {k * self.h:.3f} s")
            return self._restart_at(k)
        if k > 0 and (k - 1) not in self.cmds and self.observer.t is not None:
            # lockstep (live, or a replay; a realtime state was judged above): one writer's
            # samples arrive in order, so command k-1 is lost only once a later one is here;
            # until then the command stream is just behind the states (a replay, a busy
            # reader) -- wait
            behind = self.newest_cmd is None or self.newest_cmd < k - 1
            # ... except when the sim re-offers state k a second time: it applied a
            # command k-1 this supervisor never got, and a live controller re-sends it
            # at the first re-offer -- so its writer is gone (a controller killed before
            # delivering it: CI, the restart test deadlocked, the new controller waiting
            # for this verdict)
            # (the start's fast re-offers while a match lags are not a lost controller)
            lost = self.reoffers.get(k, 0) >= REOFFERS_LOST + (
                START_FAST_REOFFERS if k < START_STEPS else 0)
            if behind and len(self.states) < HISTORY and not lost:
                return None
            # never judge a step with a guessed torque (a held or a zero one made false
            # failures): restart the observer at this state instead
            self.diag.warn("lost_command", f"no command for step {k - 1}: residual "
                           f"restarted at {k * self.h:.3f} s, not judged with a guessed "
                           "torque")
            return self._restart_at(k)
        tau_prev = self.cmds.get(k - 1, np.zeros(self.nv))
        t, q, v, _, _ = self.states.pop(k)
        return (t, *judge(self.observer, self.isolator, t, q, v, tau_prev))

    def _final_answer(self, j: int) -> bool:
        """Command j knows every failure of the verdict on state j (judged last, so that is
        every detection now), or does not say (another controller's)."""
        known = self.cmd_known.get(j)
        return known is None or known >= len(self.isolator.detections)

    def _process(self) -> None:
        while self.next_k is not None and self.next_k in self.states:
            k = self.next_k
            judged = self._judge(k)
            if judged is None:
                return
            t, r, d = judged
            if d is not None:
                self._save(t)
                self.pub_fault.publish(fault_to_msg(d, names=self.names))
                self.get_logger().error(
                    f"actuator failure: {self.names[d.joint]} ({d.mode}) at t = {d.time:.3f} s,"
                    f" residual {d.residual:.3e} N m > {d.threshold:.1e}")
                self._publish_status(stamp=time_to_msg(t))
            verdict = verdict_to_msg(t, self.isolator.detections, names=self.names)
            self.pub_verdict.publish(verdict)
            self.verdicts[k] = verdict
            if d is not None:
                self._request_replan()
            self.verdicts.prune(k)
            self.cmds.prune(k)
            self.cmd_at_state.prune(k)
            self.cmd_known.prune(k)
            self.q_seen.prune(k)
            self.next_k = k + 1
            self.reoffers.pop(k, None)
            if k % STATUS_EVERY == 0:
                self._publish_status(stamp=time_to_msg(t), residual=r)
                self._save(t)

    def _request_replan(self) -> None:
        def done(res):
            self.replan_outcome = ("success: " if res.success else "failed: ") + res.message
            # (one call site per severity: rclpy refuses to change it between calls)
            if res.success:
                self.get_logger().info(f"re-plan {self.replan_outcome}")
            else:
                self.get_logger().error(f"re-plan {self.replan_outcome}")
            self._publish_status()

        def give_up(why):
            self.replan_outcome = f"failed: {why}"
            self.get_logger().error(self.replan_outcome)
            self._publish_status()

        # "pending": the controller has not got the state at detected_at yet
        RetryingCall(self, self.replan_client, Trigger.Request, done, give_up,
                     retry_delay=REPLAN_RETRY_S, max_attempts=REPLAN_MAX_ATTEMPTS,
                     retry_if=lambda res: not res.success and res.message.startswith("pending")
                     ).start()

    def heartbeat(self) -> None:
        self._publish_status()

    def _publish_status(self, stamp=None, residual=None) -> None:
        dets = self.isolator.detections
        d = self.detection
        values = {"fault": "none" if d is None else self.names[d.joint],
                  "failures": len(dets)}
        if d is not None:
            values.update({"mode": d.mode, "detected_at": d.time, "residual": d.residual})
        if len(dets) > 1:
            values.update({"second_fault": self.names[dets[1].joint],
                           "second_detected_at": dets[1].time})
        if self.replan_outcome:
            values["replan"] = self.replan_outcome
        if residual is not None:
            values["residual_max"] = float(np.max(np.abs(residual)))
        level = self.diag.OK if d is None else self.diag.ERROR
        msg = ("no failure" if d is None else
               " and ".join(f"{self.names[x.joint]} failed ({x.mode})" for x in dets))
        self.diag.publish(level, msg, values, stamp=stamp)


def main(argv=None) -> int:
    return run(SupervisorNode, argv)


if __name__ == "__main__":
    raise SystemExit(main())
