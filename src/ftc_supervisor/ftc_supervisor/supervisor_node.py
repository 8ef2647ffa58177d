"""ftc_supervisor: detects and isolates actuator failures from data, publishes them, re-plans.

For every /joint_states sample k it runs the generalized-momentum residual with the command
the controller sent for sample k-1 (matched by stamp), so only position, velocity and the
*commanded* torque are used.  On a trip it publishes /ftc/fault once per failed joint
(reliable, transient_local: a late joiner still learns of it), gives the verdict of sample k
on /ftc/supervisor/step (every known failure), and calls /ftc_controller/replan, reporting the
answer on /diagnostics.  A second failure during the recovery is isolated too.

The failure state is kept in ``supervisor.state_file``: a restarted supervisor restores it
(same run only, see ftc_ros.persist), re-offers it on the latched /ftc/fault marked
``restored`` and never reports it as new.
"""

from __future__ import annotations


import math

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Header
from std_srvs.srv import Trigger

from ftc_core.detector import Detection
from ftc_core.puma600 import JOINT_NAMES
from ftc_core.robot import Robot
from ftc_core.scenario import detector_parts, robot_config
from ftc_ros import persist, qos
from ftc_ros.diagnostics import Diagnostics
from ftc_ros.mapping import (effort_command_from_msg, fault_from_msg,
                             fault_to_msg, joint_state_from_msg, kv, step_of, time_to_msg,
                             verdict_to_msg)
from ftc_ros.parameters import declare_all
from ftc_ros.runtime import run, wall_timer


HISTORY = 200   # samples: the depth of the state and command streams


class SupervisorNode(Node):
    def __init__(self) -> None:
        super().__init__("ftc_supervisor")
        self.p = declare_all(self)
        p = self.p
        self.h = p["control.period"]
        self.lockstep = p["sim.mode"] == "lockstep"
        self.observer, self.isolator = detector_parts(p, Robot(robot_config(p, False)))
        self.states: dict[int, tuple[float, np.ndarray, np.ndarray]] = {}
        self.cmds: dict[int, np.ndarray] = {}
        self.next_k: int | None = None
        self.last_cmd = np.zeros(6)
        self.newest_cmd: int | None = None
        self.stale_steps = int(math.ceil(p["sim.command_timeout"] / self.h))
        self.replan_outcome: str | None = None
        self.state_path = persist.default_state_path(p["supervisor.state_file"])
        self.restore_checked = False
        self.pub_fault = self.create_publisher(DiagnosticStatus, qos.TOPIC_FAULT, qos.FAULT)
        self.pub_verdict = self.create_publisher(Header, qos.TOPIC_VERDICT, qos.VERDICT)
        self.diag = Diagnostics(self, "ftc_supervisor")
        self.create_subscription(JointState, qos.TOPIC_STATE, self._on_state, qos.STATE)
        self.create_subscription(JointState, qos.TOPIC_COMMAND, self._on_command, qos.COMMAND)
        # a failure latched by another live publisher of /ftc/fault is known, not new
        self.create_subscription(DiagnosticStatus, qos.TOPIC_FAULT, self._on_latched_fault,
                                 qos.FAULT)
        self.replan_client = self.create_client(Trigger, qos.SERVICE_REPLAN)
        self.verdicts: dict[int, Header] = {}
        self.get_logger().info("ftc_supervisor: momentum residual, thresholds "
                               f"{p['detector.thresholds']} N m; failure state in "
                               f"{self.state_path or '(not kept)'}")

    @property
    def detection(self) -> Detection | None:
        return self.isolator.detection

    def _on_latched_fault(self, msg: DiagnosticStatus) -> None:
        parsed = self.diag.parse(fault_from_msg, msg, "/ftc/fault")
        if parsed is None:
            return
        joint, mode, t_d, r = parsed
        if self.isolator.known(Detection(joint, t_d, r, float("nan"), mode)):
            self.get_logger().info(f"known failure from /ftc/fault: {JOINT_NAMES[joint]} ({mode})")

    # ------------------------------------------------------------ persistence
    def _restore(self, t_first: float) -> None:
        """Before the first sample: take over the failure state of a killed predecessor."""
        self.restore_checked = True
        if self.state_path is None:
            return
        rec = persist.load(self.state_path)
        if rec is None:
            return
        if not persist.restorable(rec, t_first, self.p["supervisor.restore_window"]):
            self.get_logger().info(f"{self.state_path} is from another run (last sample at "
                                   f"{rec['last_t']:.2f} s, now {t_first:.2f} s): ignored")
            return
        for f in rec["faults"]:
            if f["joint"] not in JOINT_NAMES:
                continue
            d = Detection(JOINT_NAMES.index(f["joint"]), float(f["detected_at"]),
                          float(f.get("residual", float("nan"))),
                          float(f.get("threshold", float("nan"))), f["mode"])
            if not self.isolator.known(d):
                continue
            msg = fault_to_msg(d.joint, d.mode, d.time, d.residual, d.threshold)
            msg.values.append(kv("restored", "true"))   # the same failure, not a new one
            self.pub_fault.publish(msg)
            self.get_logger().warn(f"restored failure state: {JOINT_NAMES[d.joint]} ({d.mode}) "
                                   f"detected at {d.time:.3f} s -- not reported as new")
        self.replan_outcome = "restored after a supervisor restart"
        self._publish_status(stamp=time_to_msg(t_first))

    def _save(self, t: float) -> None:
        if self.state_path is None:
            return
        faults = [persist.fault_record(JOINT_NAMES[d.joint], d.mode, d.time, d.residual,
                                       d.threshold) for d in self.isolator.detections]
        try:
            persist.save(self.state_path, faults, t)
        except OSError as exc:
            self.diag.warn("state_file", f"cannot write {self.state_path}: {exc}")

    def _on_command(self, msg: JointState) -> None:
        parsed = self.diag.parse(effort_command_from_msg, msg, "effort command")
        if parsed is None:
            return
        t, tau = parsed
        j = step_of(t, self.h)
        if self.next_k is None:
            return          # state k is judged with command k-1: none is needed before a state
        if j > self.next_k + HISTORY:
            # far ahead of the samples being judged (a replayed bag may run a little ahead,
            # a live controller never does): not a command of this run
            self.diag.warn("stamp_jump", f"command stamped {t:.3f} s is far ahead of the "
                           f"state being judged ({self.next_k * self.h:.3f} s): dropped")
            return
        if j < self.next_k - 1:
            if j not in self.cmds:
                self.diag.warn("stamp_backwards", f"command stamped {t:.3f} s is older than "
                               "the state being judged: dropped")
            return
        self.cmds[j] = tau
        self.last_cmd = tau
        self.newest_cmd = j if self.newest_cmd is None else max(self.newest_cmd, j)
        self._process()

    def _on_state(self, msg: JointState) -> None:
        parsed = self.diag.parse(joint_state_from_msg, msg, "/joint_states sample")
        if parsed is None:
            return
        t, q, v, _ = parsed
        k = step_of(t, self.h)
        t = k * self.h                   # the exact sample time, as the offline runner uses
        if k in self.verdicts:               # a re-send: repeat the verdict
            self.pub_verdict.publish(self.verdicts[k])
            return
        if not self.restore_checked:
            self._restore(t)
        if self.next_k is None:
            self.next_k = k
        if k < self.next_k:
            self.diag.warn("stamp_backwards", f"state stamp {t:.3f} s already processed")
            return
        if self.lockstep and k > self.next_k + HISTORY:
            self.diag.warn("stamp_jump", f"state stamp {t:.3f} s jumps far ahead of "
                           f"{self.next_k * self.h:.3f} s: dropped")
            return
        if not self.lockstep and k > self.next_k and self.next_k not in self.states:
            self.diag.warn("stamp_jump", f"{k - self.next_k} samples missing before "
                           f"{t:.3f} s: going on from there")
            self.next_k = k
        self.states[k] = (t, q, v)
        self._process()

    def _judge(self, k: int):
        """(t, residual, new detection) for state k, or None to wait for its command."""
        if not self.lockstep and (self.newest_cmd is None
                                  or k - 1 - self.newest_cmd > self.stale_steps):
            # realtime without a fresh command: the sim holds the arm on its brakes
            # (sim.command_timeout), whose torque the residual would read as a failure
            t, _, _ = self.states.pop(k)
            self.observer.reset()
            return t, np.zeros(6), None
        if k > 0 and (k - 1) not in self.cmds and self.observer.t is not None:
            if not self.lockstep:
                # realtime: the sim itself holds the last command it got
                self.diag.warn("lost_command", f"no command for step {k - 1}; holding the last")
                tau_prev = self.cmds.get(max((j for j in self.cmds if j < k), default=-1),
                                         self.last_cmd)
            else:
                # lockstep (live, or a replay): one writer's samples arrive in order, so
                # command k-1 is lost only once a later one is here; until then the command
                # stream is just behind the states (a replay, a busy reader) -- wait
                behind = self.newest_cmd is None or self.newest_cmd < k - 1
                if behind and len(self.states) < HISTORY:
                    return None
                # never judge a step with a guessed torque (a held or a zero one made false
                # failures): restart the observer at this state instead
                t, q, v = self.states.pop(k)
                self.diag.warn("lost_command", f"no command for step {k - 1}: residual "
                               f"restarted at {t:.3f} s, not judged with a guessed torque")
                self.observer.reset()
                self.observer.update(t, q, v, np.zeros(6))
                return t, np.zeros(6), None
        else:
            tau_prev = self.cmds.get(k - 1, np.zeros(6))
        t, q, v = self.states.pop(k)
        r = self.observer.update(t, q, v, tau_prev)
        return t, r, self.isolator.update(t, r, tau_prev)

    def _process(self) -> None:
        while self.next_k is not None and self.next_k in self.states:
            k = self.next_k
            judged = self._judge(k)
            if judged is None:
                return
            t, r, d = judged
            if d is not None:
                self._save(t)
                self.pub_fault.publish(fault_to_msg(d.joint, d.mode, d.time, d.residual,
                                                    d.threshold))
                self.get_logger().error(
                    f"actuator failure: {JOINT_NAMES[d.joint]} ({d.mode}) at t = {d.time:.3f} s,"
                    f" residual {d.residual:.3e} N m > {d.threshold:.1e}")
                self._publish_status(stamp=time_to_msg(t))
            verdict = verdict_to_msg(t, [(x.joint, x.mode, x.time)
                                         for x in self.isolator.detections])
            self.pub_verdict.publish(verdict)
            self.verdicts[k] = verdict
            if d is not None:
                self._request_replan()
            if k % 50 == 0:             # prune now and then, not a scan per step
                for old in [j for j in self.verdicts if j < k - HISTORY]:
                    del self.verdicts[old]
                for old in [j for j in self.cmds if j < k - HISTORY]:
                    del self.cmds[old]
            self.next_k = k + 1
            if k % 100 == 0:
                self._publish_status(stamp=time_to_msg(t), residual=r)
                self._save(t)

    def _retry(self, delay: float, attempt: int) -> None:
        timer = None

        def fire():
            timer.cancel()
            self.destroy_timer(timer)
            self._request_replan(attempt)

        timer = wall_timer(self, delay, fire)

    def _request_replan(self, attempt: int = 0) -> None:
        if attempt > 100:
            self.replan_outcome = "failed: /ftc_controller/replan did not answer"
            self.get_logger().error(self.replan_outcome)
            self._publish_status()
            return
        if not self.replan_client.service_is_ready():
            self._retry(0.05, attempt + 1)
            return
        future = self.replan_client.call_async(Trigger.Request())

        def done(fut):
            try:
                res = fut.result()
            except Exception as exc:  # noqa: BLE001 - report, never die
                self.get_logger().error(f"replan call failed: {exc}")
                self._retry(0.1, attempt + 1)
                return
            if not res.success and res.message.startswith("pending"):
                self._retry(0.05, attempt + 1)
                return
            self.replan_outcome = ("success: " if res.success else "failed: ") + res.message
            # (one call site per severity: rclpy refuses to change it between calls)
            if res.success:
                self.get_logger().info(f"re-plan {self.replan_outcome}")
            else:
                self.get_logger().error(f"re-plan {self.replan_outcome}")
            self._publish_status()

        future.add_done_callback(done)

    def _publish_status(self, stamp=None, residual=None) -> None:
        dets = self.isolator.detections
        d = self.detection
        values = {"fault": "none" if d is None else JOINT_NAMES[d.joint],
                  "failures": len(dets)}
        if d is not None:
            values.update({"mode": d.mode, "detected_at": d.time, "residual": d.residual})
        if len(dets) > 1:
            values.update({"second_fault": JOINT_NAMES[dets[1].joint],
                           "second_detected_at": dets[1].time})
        if self.replan_outcome:
            values["replan"] = self.replan_outcome
        if residual is not None:
            values["residual_max"] = float(np.max(np.abs(residual)))
        level = self.diag.OK if d is None else self.diag.ERROR
        msg = ("no failure" if d is None else
               " and ".join(f"{JOINT_NAMES[x.joint]} failed ({x.mode})" for x in dets))
        self.diag.publish(level, msg, values, stamp=stamp)


def main(argv=None) -> int:
    return run(SupervisorNode, argv)


if __name__ == "__main__":
    raise SystemExit(main())
