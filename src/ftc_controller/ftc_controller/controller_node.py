"""ftc_controller: nominal control, then the two-phase fault-tolerant controller.

Answers every /joint_states sample with /ftc/effort_command stamped like the state.  In
lockstep it first waits for the supervisor's verdict on that sample, so a failure detected
at step k changes the command of step k in every run.  It learns of a failure only from the
supervisor (the verdict, the latched /ftc/fault, or /ftc_controller/replan), never from the
sim.  The re-plan uses the state stamped ``detected_at``, so its outcome does not depend on
which of those messages arrives first.

A controller that joins mid-run (a restart) re-syncs: it answers nothing until it knows the
failure state (the verdict lists every known failure; realtime: at most
control.resync_timeout), then re-plans from where the arm is now.  A second failure stops
safely: the actuated joints are held and the sim's brakes are requested (/ftc_sim/brakes).
Without /joint_states it commands nothing (a torque from a stale state is worse than none;
the sim brakes after sim.command_timeout) and says so on /diagnostics.
"""

from __future__ import annotations


import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Header
from std_srvs.srv import SetBool, Trigger

from ftc_core.controller import FaultTolerantController
from ftc_core.robot import Robot
from ftc_core.scenario import controller_config, robot_config
from ftc_ros import qos
from ftc_ros.diagnostics import Diagnostics
from ftc_ros.mapping import (effort_command_to_msg, fault_from_msg,
                             joint_state_from_msg, step_of, verdict_from_msg)
from ftc_ros.parameters import declare_all
from ftc_ros.runtime import run, wall_timer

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
        self.verdicts: dict[int, list[tuple[int, str, float]]] = {}  # step -> known faults
        self.answers: dict[int, JointState] = {}
        self.pending: set[int] = set()
        self.faults: list[tuple[int, str, float]] = []     # joint, mode, detected_at
        self.handled = 0                                    # how many re-planned for
        self.last_phase = None
        self.first_k: int | None = None
        self.first_wall = 0.0
        self.verdict_seen = False
        self.last_state_wall: float | None = None
        self.stale_reported = False
        self.brakes_called = False
        self.pub_cmd = self.create_publisher(JointState, qos.TOPIC_COMMAND, qos.COMMAND)
        self.diag = Diagnostics(self, "ftc_controller")
        self.create_subscription(JointState, qos.TOPIC_STATE, self._on_state, qos.STATE)
        self.create_subscription(Header, qos.TOPIC_VERDICT, self._on_verdict, qos.VERDICT)
        self.create_subscription(DiagnosticStatus, qos.TOPIC_FAULT, self._on_fault, qos.FAULT)
        self.create_service(Trigger, qos.SERVICE_REPLAN, self._on_replan)
        self.brake_client = self.create_client(SetBool, qos.SERVICE_BRAKES)
        wall_timer(self, 0.25, self._watchdog)
        self.get_logger().info(f"ftc_controller: {p['sim.mode']}, phase-2 law {p['phase2.law']}")

    @property
    def fault(self) -> tuple[int, str, float] | None:
        return self.faults[0] if self.faults else None

    # ---------------------------------------------------------------- faults
    def _learn_fault(self, joint: int, mode: str, detected_at: float) -> None:
        if any(f[0] == joint for f in self.faults):
            return
        self.faults.append((joint, mode, detected_at))
        self.get_logger().error(f"supervisor reports joint_{joint + 1} failed ({mode}) "
                                f"at {detected_at:.3f} s")

    def _handle_faults(self, k_now: int | None = None) -> bool:
        """Re-plan for every known failure, from the state stamped detected_at (or, for a
        failure older than anything this controller has seen -- it joined mid-run -- from the
        state it is answering now); True once all are handled."""
        while self.handled < len(self.faults):
            joint, mode, t_d = self.faults[self.handled]
            k = step_of(t_d, self.h)
            if k not in self.states:
                if not self.states:
                    return False
                if k < min(self.states):
                    k = k_now if k_now in self.states else max(self.states)
                    self.get_logger().warn(
                        f"joined mid-run: joint_{joint + 1} failed at {t_d:.3f} s, before my "
                        f"first sample; re-planning from the arm's state at {k * self.h:.3f} s")
                elif self.lockstep:
                    return False
                else:
                    k = max(self.states)  # realtime: re-plan from where the arm is now
            t, q, v = self.states[k]
            self.ctrl.on_fault(joint, t, q, v, mode)
            self.handled += 1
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
            self._handle_faults()

    def _on_replan(self, request, response):
        if self.fault is None:
            response.success = False
            response.message = "no actuator failure has been reported"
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
        parsed = self.diag.parse(joint_state_from_msg, msg, "/joint_states sample")
        if parsed is None:
            return
        t, q, v, _ = parsed
        k = step_of(t, self.h)
        t = k * self.h                   # the exact sample time, as the offline runner uses
        if k in self.answers:           # a re-send by the sim: answer the same again
            self.pub_cmd.publish(self.answers[k])
            return
        if self.states:
            last = max(self.states)
            if k < last:
                self.diag.warn("stamp_backwards",
                               f"state stamp {t:.3f} s is older than the last one")
                return
            if k > last + 1:
                if self.lockstep:
                    # lockstep offers one step at a time: a stamp ahead is not the sim's
                    self.diag.warn("stamp_jump", f"state stamp {t:.3f} s jumps ahead of "
                                   f"{last * self.h:.3f} s in lockstep: dropped")
                    return
                self.diag.warn("stamp_jump", f"{k - last - 1} samples missing before "
                               f"{t:.3f} s: answering the newest")
        if self.first_k is None:
            self.first_k, self.first_wall = k, time.monotonic()
            if k > 0:
                self.get_logger().warn(f"joined mid-run at t = {t:.3f} s: waiting for the "
                                       "supervisor's failure state before commanding")
        self.last_state_wall = time.monotonic()
        self.states[k] = (t, q, v)
        self._try_answer(k)

    def _on_verdict(self, msg: Header) -> None:
        parsed = self.diag.parse(verdict_from_msg, msg, "verdict")
        if parsed is None:
            return
        t, faults = parsed
        k = step_of(t, self.h)
        self.verdict_seen = True
        self.verdicts[k] = faults
        for joint, mode, t_d in faults:
            self._learn_fault(joint, mode, t_d)
        self._try_answer(k)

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
        age = time.monotonic() - self.last_state_wall
        limit = 3.0 if self.lockstep else max(0.5, 20 * self.h)
        if age > limit and not self.stale_reported:
            self.stale_reported = True
            self.diag.warn("stale_state", f"no /joint_states for {age:.2f} s: not commanding "
                           "(the sim brakes on a stale command)")
            self.diag.publish(self.diag.WARN, f"no /joint_states for {age:.2f} s",
                              {"phase": self.ctrl.phase, "state_age": age})
        elif age <= limit and self.stale_reported:
            self.stale_reported = False
            self.get_logger().info("/joint_states resumed")
        if self.states:                 # a re-sync that timed out answers the newest state
            self._try_answer(max(self.states))

    def _try_answer(self, k: int) -> None:
        if k in self.answers or k not in self.states or k in self.pending:
            return
        if self.lockstep and k not in self.verdicts:
            return
        if not self._resynced():
            return
        if self.handled < len(self.faults):
            self._handle_faults(k)
        t, q, v = self.states[k]
        tau = self.ctrl.step(t, q, v)
        msg = effort_command_to_msg(t, tau)
        if self.ctrl.brakes_requested and not self.brakes_called:
            self._request_brakes(k, msg)
            return
        self._publish_answer(k, msg)

    def _publish_answer(self, k: int, msg: JointState) -> None:
        self.pending.discard(k)
        self.pub_cmd.publish(msg)
        self.answers[k] = msg
        if k % 50 == 0:                 # prune now and then: a scan per step cost 0.1 ms
            for d in (self.states, self.verdicts, self.answers):
                for old in [j for j in d if j < k - BUFFER]:
                    del d[old]
        if self.ctrl.phase != self.last_phase or k % 50 == 0:
            self._publish_status(stamp=msg.header.stamp)

    def _request_brakes(self, k: int, msg: JointState) -> None:
        """Safe stop: brakes on before this step's command goes out (lockstep: before the
        sim computes the next step), so the stop is the same in every run."""
        self.brakes_called = True
        if not self.brake_client.service_is_ready():
            self.diag.warn("no_brakes", f"{qos.SERVICE_BRAKES} not available: holding the "
                           "actuated joints only")
            self._publish_answer(k, msg)
            return
        self.pending.add(k)
        fut = self.brake_client.call_async(SetBool.Request(data=True))

        def done(f):
            try:
                res = f.result()
                self.get_logger().error(f"safe stop: brakes {'on' if res.success else 'refused'}"
                                        f": {res.message}")
            except Exception as exc:  # noqa: BLE001 - report, never die
                self.diag.warn("no_brakes", f"brake request failed: {exc}")
            self._publish_answer(k, msg)

        fut.add_done_callback(done)

    def _publish_status(self, force: bool = False, stamp=None) -> None:
        c = self.ctrl
        changed = c.phase != self.last_phase
        self.last_phase = c.phase
        rr = c.replan_result
        values = {"phase": c.phase, "cycles": c.cycles,
                  "landed_at": c.landed_at if c.landed_at is not None else "",
                  "driving_joint": f"joint_{c.nz + 1}" if c.nz is not None else "",
                  "failed_joint": f"joint_{c.failed + 1}" if c.failed is not None else "",
                  "phase1_end": c.t_phase1_end if c.t_phase1_end is not None else "",
                  "second_failed_joint": (f"joint_{c.second_failed + 1}"
                                          if c.second_failed is not None else ""),
                  "brakes_requested": c.brakes_requested}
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
