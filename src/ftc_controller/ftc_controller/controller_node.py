"""ftc_controller: nominal control, then the two-phase fault-tolerant controller.

Answers every /joint_states sample with /ftc/effort_command stamped like the state.  In
lockstep it first waits for the supervisor's verdict on that sample, so a failure detected
at step k changes the command of step k in every run.  It learns of a failure only from the
supervisor (the verdict, the latched /ftc/fault, or /ftc_controller/replan), never from the
sim.  The re-plan always uses the state stamped ``detected_at``, so its outcome does not
depend on which of those messages arrives first.
"""

from __future__ import annotations


import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Header
from std_srvs.srv import Trigger

from ftc_core.controller import FaultTolerantController
from ftc_core.robot import Robot
from ftc_core.scenario import controller_config, robot_config
from ftc_ros import qos
from ftc_ros.diagnostics import Diagnostics
from ftc_ros.mapping import (effort_command_to_msg, fault_from_msg,
                             joint_state_from_msg, step_of, time_to_msg, verdict_from_msg)
from ftc_ros.parameters import declare_all
from ftc_ros.runtime import run

BUFFER = 200  # samples kept for re-plans and re-sends


class ControllerNode(Node):
    def __init__(self) -> None:
        super().__init__("ftc_controller")
        self.p = declare_all(self)
        p = self.p
        self.h = p["control.period"]
        self.lockstep = p["sim.mode"] == "lockstep"
        self.ctrl = FaultTolerantController(Robot(robot_config(p, False)), controller_config(p))
        self.states: dict[int, tuple[float, np.ndarray, np.ndarray]] = {}
        self.verdicts: dict[int, tuple[int, str] | None] = {}
        self.answers: dict[int, JointState] = {}
        self.fault: tuple[int, str, float] | None = None   # joint, mode, detected_at
        self.handled = False
        self.last_phase = None
        self.pub_cmd = self.create_publisher(JointState, qos.TOPIC_COMMAND, qos.COMMAND)
        self.diag = Diagnostics(self, "ftc_controller")
        self.create_subscription(JointState, qos.TOPIC_STATE, self._on_state, qos.STATE)
        self.create_subscription(Header, qos.TOPIC_VERDICT, self._on_verdict, qos.VERDICT)
        self.create_subscription(DiagnosticStatus, qos.TOPIC_FAULT, self._on_fault, qos.FAULT)
        self.create_service(Trigger, qos.SERVICE_REPLAN, self._on_replan)
        self.get_logger().info(f"ftc_controller: {p['sim.mode']}, phase-2 law {p['phase2.law']}")

    # ---------------------------------------------------------------- faults
    def _learn_fault(self, joint: int, mode: str, detected_at: float) -> None:
        if self.fault is None:
            self.fault = (joint, mode, detected_at)
            self.get_logger().error(f"supervisor reports joint_{joint + 1} failed ({mode}) "
                                    f"at {detected_at:.3f} s")
        elif self.fault[0] != joint and not self.ctrl.phase == "holding":
            # a second failure: the core stops safely with the reason
            t, q, v = self.states.get(step_of(detected_at, self.h), self._latest())
            self.ctrl.on_fault(joint, t, q, v, mode)
            self._report_replan()

    def _handle_fault_if_possible(self) -> bool:
        """Re-plan from the state stamped detected_at; True once done."""
        if self.handled or self.fault is None:
            return self.handled
        joint, mode, t_d = self.fault
        k = step_of(t_d, self.h)
        if k not in self.states:
            if self.lockstep:
                return False
            if not self.states:
                return False
            k = max(self.states)  # realtime: re-plan from where the arm is now
        t, q, v = self.states[k]
        self.ctrl.on_fault(joint, t, q, v, mode)
        self.handled = True
        self._report_replan()
        return True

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
        parsed = self.diag.parse(fault_from_msg, msg, "/ftc/fault")
        if parsed is None:
            return
        joint, mode, t_d, _ = parsed
        self._learn_fault(joint, mode, t_d)
        if not self.lockstep:
            self._handle_fault_if_possible()

    def _on_replan(self, request, response):
        if self.fault is None:
            response.success = False
            response.message = "no actuator failure has been reported"
            return response
        if not self._handle_fault_if_possible():
            response.success = False
            response.message = "pending: the state at detected_at has not arrived yet; retry"
            return response
        rr = self.ctrl.replan_result
        response.success = bool(rr.success)
        response.message = rr.message if rr.success else f"{rr.reason}: {rr.message}"
        return response

    # ---------------------------------------------------------------- states
    def _latest(self):
        return self.states[max(self.states)]

    def _on_state(self, msg: JointState) -> None:
        parsed = self.diag.parse(joint_state_from_msg, msg, "/joint_states sample")
        if parsed is None:
            return
        t, q, v, _ = parsed
        k = step_of(t, self.h)
        t = k * self.h                   # the exact sample time, as the offline runner uses
        if k in self.answers:           # a re-send by the sim: answer the same again
            self.pub_cmd.publish(self.answers[k])
            return
        if self.states and k < max(self.states):
            self.diag.warn("stamp_backwards", f"state stamp {t:.3f} s is older than the last one")
            return
        self.states[k] = (t, q, v)
        self._try_answer(k)

    def _on_verdict(self, msg: Header) -> None:
        parsed = self.diag.parse(verdict_from_msg, msg, "verdict")
        if parsed is None:
            return
        t, fault = parsed
        k = step_of(t, self.h)
        self.verdicts[k] = fault
        if fault is not None:
            self._learn_fault(fault[0], fault[1], t if self.fault is None else self.fault[2])
        self._try_answer(k)

    def _try_answer(self, k: int) -> None:
        if k in self.answers or k not in self.states:
            return
        if self.lockstep and k not in self.verdicts:
            return
        if self.fault is not None and not self.handled:
            self._handle_fault_if_possible()
        t, q, v = self.states[k]
        tau = self.ctrl.step(t, q, v)
        msg = effort_command_to_msg(t, tau)
        self.pub_cmd.publish(msg)
        self.answers[k] = msg
        for d in (self.states, self.verdicts, self.answers):
            for old in [j for j in d if j < k - BUFFER]:
                del d[old]
        if self.ctrl.phase != self.last_phase or k % 50 == 0:
            self._publish_status(stamp=time_to_msg(t))

    def _publish_status(self, force: bool = False, stamp=None) -> None:
        c = self.ctrl
        changed = c.phase != self.last_phase
        self.last_phase = c.phase
        rr = c.replan_result
        values = {"phase": c.phase, "cycles": c.cycles,
                  "landed_at": c.landed_at if c.landed_at is not None else "",
                  "driving_joint": f"joint_{c.nz + 1}" if c.nz is not None else "",
                  "failed_joint": f"joint_{c.failed + 1}" if c.failed is not None else "",
                  "phase1_end": c.t_phase1_end if c.t_phase1_end is not None else ""}
        if c.q_desired is not None:
            values["q_desired"] = c.q_desired
        if rr is not None:
            values.update({"replan_success": rr.success, "replan_reason": rr.reason,
                           "replan_message": rr.message})
            if rr.coupling is not None:
                values.update({"a2bar": rr.coupling.a2bar, "a3bar": rr.coupling.a3bar,
                               "m_bb": rr.coupling.m_bb,
                               "qB_offset": rr.coupling.qB_offset})
        level = self.diag.OK
        if rr is not None and not rr.success:
            level = self.diag.ERROR
        elif c.failed is not None:
            level = self.diag.WARN
        if changed or force or stamp is not None:
            self.diag.publish(level, f"phase: {c.phase}", values, stamp=stamp)


def main(argv=None) -> int:
    return run(ControllerNode, argv)


if __name__ == "__main__":
    raise SystemExit(main())
