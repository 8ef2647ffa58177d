"""ftc_supervisor: detects and isolates an actuator failure from data, publishes it, re-plans.

For every /joint_states sample k it runs the generalized-momentum residual with the command
the controller sent for sample k-1 (matched by stamp), so only position, velocity and the
*commanded* torque are used.  On a trip it publishes /ftc/fault once (reliable,
transient_local: a late joiner still learns of it), gives the verdict of sample k on
/ftc/supervisor/step (lockstep), and calls /ftc_controller/replan, reporting the answer on
/diagnostics.
"""

from __future__ import annotations


import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Header
from std_srvs.srv import Trigger

from ftc_core.puma600 import JOINT_NAMES
from ftc_core.robot import Robot
from ftc_core.scenario import detector_parts, robot_config
from ftc_ros import qos
from ftc_ros.diagnostics import Diagnostics
from ftc_ros.mapping import (effort_command_from_msg, fault_from_msg,
                             fault_to_msg, joint_state_from_msg, step_of, time_to_msg,
                             verdict_to_msg)
from ftc_ros.parameters import declare_all
from ftc_ros.runtime import run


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
        self.detection = None
        self.replan_outcome: str | None = None
        self.pub_fault = self.create_publisher(DiagnosticStatus, qos.TOPIC_FAULT, qos.FAULT)
        self.pub_verdict = self.create_publisher(Header, qos.TOPIC_VERDICT, qos.VERDICT)
        self.diag = Diagnostics(self, "ftc_supervisor")
        self.create_subscription(JointState, qos.TOPIC_STATE, self._on_state, qos.STATE)
        self.create_subscription(JointState, qos.TOPIC_COMMAND, self._on_command, qos.COMMAND)
        # a restarted supervisor learns an earlier failure from its own latched topic
        self.create_subscription(DiagnosticStatus, qos.TOPIC_FAULT, self._on_latched_fault,
                                 qos.FAULT)
        self.replan_client = self.create_client(Trigger, qos.SERVICE_REPLAN)
        self.verdicts: dict[int, Header] = {}
        self.get_logger().info("ftc_supervisor: momentum residual, thresholds "
                               f"{p['detector.thresholds']} N m")

    def _on_latched_fault(self, msg: DiagnosticStatus) -> None:
        if self.detection is not None:
            return
        parsed = self.diag.parse(fault_from_msg, msg, "/ftc/fault")
        if parsed is None:
            return
        joint, mode, t_d, r = parsed
        from ftc_core.detector import Detection
        self.detection = Detection(joint, t_d, r, float("nan"), mode)
        self.isolator.detection = self.detection
        self.get_logger().info(f"known failure from /ftc/fault: {JOINT_NAMES[joint]} ({mode})")

    def _on_command(self, msg: JointState) -> None:
        parsed = self.diag.parse(effort_command_from_msg, msg, "effort command")
        if parsed is None:
            return
        t, tau = parsed
        self.cmds[step_of(t, self.h)] = tau
        self.last_cmd = tau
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
        if self.next_k is None:
            self.next_k = k
        if k < self.next_k:
            self.diag.warn("stamp_backwards", f"state stamp {t:.3f} s already processed")
            return
        self.states[k] = (t, q, v)
        self._process()

    def _process(self) -> None:
        while self.next_k is not None and self.next_k in self.states:
            k = self.next_k
            if k > 0 and (k - 1) not in self.cmds and self.observer.t is not None:
                later = [j for j in self.cmds if j >= k]
                if self.lockstep and not later:
                    return                   # wait for the command that was held
                # the command of k-1 was lost (later ones are in): hold the last one we had
                self.diag.warn("lost_command", f"no command for step {k - 1}; holding the last")
                tau_prev = self.cmds.get(max((j for j in self.cmds if j < k), default=-1),
                                         self.last_cmd)
            else:
                tau_prev = self.cmds.get(k - 1, np.zeros(6))
            t, q, v = self.states.pop(k)
            r = self.observer.update(t, q, v, tau_prev)
            d = self.isolator.update(t, r, tau_prev)
            if d is not None:
                self.detection = d
                self.pub_fault.publish(fault_to_msg(d.joint, d.mode, d.time, d.residual,
                                                    d.threshold))
                self.get_logger().error(
                    f"actuator failure: {JOINT_NAMES[d.joint]} ({d.mode}) at t = {d.time:.3f} s,"
                    f" residual {d.residual:.3e} N m > {d.threshold:.1e}")
                self._publish_status(stamp=time_to_msg(t))
            fault = (self.detection.joint, self.detection.mode) if self.detection else None
            verdict = verdict_to_msg(t, fault)
            self.pub_verdict.publish(verdict)
            self.verdicts[k] = verdict
            if d is not None:
                self._request_replan()
            for old in [j for j in self.verdicts if j < k - 200]:
                del self.verdicts[old]
            for old in [j for j in self.cmds if j < k - 200]:
                del self.cmds[old]
            self.next_k = k + 1
            if k % 100 == 0:
                self._publish_status(stamp=time_to_msg(t), residual=r)

    def _retry(self, delay: float, attempt: int) -> None:
        timer = None

        def fire():
            timer.cancel()
            self.destroy_timer(timer)
            self._request_replan(attempt)

        timer = self.create_timer(delay, fire)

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
            log = self.get_logger().info if res.success else self.get_logger().error
            log(f"re-plan {self.replan_outcome}")
            self._publish_status()

        future.add_done_callback(done)

    def _publish_status(self, stamp=None, residual=None) -> None:
        d = self.detection
        values = {"fault": "none" if d is None else JOINT_NAMES[d.joint]}
        if d is not None:
            values.update({"mode": d.mode, "detected_at": d.time, "residual": d.residual})
        if self.replan_outcome:
            values["replan"] = self.replan_outcome
        if residual is not None:
            values["residual_max"] = float(np.max(np.abs(residual)))
        level = self.diag.OK if d is None else self.diag.ERROR
        msg = "no failure" if d is None else f"{JOINT_NAMES[d.joint]} failed ({d.mode})"
        self.diag.publish(level, msg, values, stamp=stamp)


def main(argv=None) -> int:
    return run(SupervisorNode, argv)


if __name__ == "__main__":
    raise SystemExit(main())
