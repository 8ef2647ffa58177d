"""ftc_sim playing a ros2_control stack (``sim.interface: ros2_control``).

What a controller manager with a JointGroupEffortController and a joint_state_broadcaster
offers a node outside it, on ftc's plant (the same SimulatedArm, faults and sensors):

- commands: std_msgs/Float64MultiArray on ``interface.command_topic``, ``data[i]`` for
  ``interface.command_joints[i]``; one of the wrong length or with a NaN is dropped and the
  last one held, without a timeout (the effort controller's behaviour);
- states: /joint_states every ``sim.state_rate`` as the broadcaster publishes them (names
  sorted, frame_id base_link, effort NaN, no mark of the command applied), its QoS;
- /clock after every physics step; no handshake, no brakes service.

Each cycle k, as the controller manager's read-update-write: the state at t_k goes out and
the arm is integrated over [t_k, t_{k+1}] under the command held at that moment -- the
answer to state k-1 at best -- applied ``sim.command_delay_steps`` cycles later still.  The
arm sits on its brakes, the clock at 0 and state 0 offered every period, until the first
command comes (a robot enabled when its controller activates).  The true state goes out on
/ftc/sim/ground_truth for the record.  Every stamp adds ``sim.stamp_offset``: a stack whose
clock did not start with the run.
"""

from __future__ import annotations

from collections import deque
import time

import numpy as np
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from ftc_core import build
from ftc_core.params import ParameterError, RUNTIME_CHANGEABLE
from ftc_ros import qos
from ftc_ros.mapping import (MessageError, broadcaster_state_to_msg,
                             effort_array_from_msg, joint_state_to_msg, time_to_msg)
from ftc_ros.node_kit import FtcNode, effort_controller_order
from ftc_ros.parameters import runtime_validator

from .plant_io import MAX_CATCHUP, composed_recorder, latch_description, send, slip_steps

REPORT_EVERY = 100        # cycles between reports on /diagnostics
# a stall longer than this many periods is slipped, not caught up (plant_io.slip_steps):
# a controller manager's loop runs late by its jitter, not by its simulator's stalls (a
# 40 ms stall caught up at 500 Hz is 20 periods of one command, no feedback between)
SLIP_HOLD_PERIODS = 2


class StackNode(FtcNode):
    """The plant behind a controller manager: one :meth:`_tick` per control period."""

    def __init__(self) -> None:
        super().__init__("ftc_sim", RUNTIME_CHANGEABLE)
        self.add_on_set_parameters_callback(runtime_validator(self, self.p, self._on_params))
        p = self.p
        if p["sim.interface"] != "ros2_control":
            raise ParameterError("sim.interface", "ftc_sim's own plant is sim_node.SimNode")
        self.arm = build.simulated_arm(p)
        self.n_final = int(round(p["scenario.t_final"] / self.h))
        self.order = effort_controller_order(p, self.names)
        rate = p["sim.state_rate"]
        self.state_every = 1 if rate == 0 else int(round(1.0 / (rate * self.h)))
        self.gravity_added = p["interface.gravity_compensated"]
        self.drop = p["sim.drop_states"]
        self.offset = p["sim.stamp_offset"]
        self.rng = np.random.default_rng([p["sim.noise_seed"], 1])
        zeros = np.zeros(self.arm.robot.nv)
        self.held = zeros                     # the effort controller's last command
        self.in_flight = deque([zeros] * p["sim.command_delay_steps"])
        self.commanded = False
        self.t_wall0: float | None = None
        self.finished = False
        self.counts = {"commands": 0, "rejected_commands": 0, "dropped_states": 0,
                       "late_steps": 0, "clamped_commands": 0,
                       "slipped_steps": 0}
        self.last_report: tuple = ("waiting for the first command (brakes on)", None)
        # sim.record: the recorder composed into this process, handed what the stack sends
        self.companions = [] if not p["sim.record"] else [composed_recorder(
            p, (qos.TOPIC_STATE, qos.TOPIC_TRUTH, qos.TOPIC_CLOCK),
            {qos.TOPIC_STATE: qos.BROADCASTER_STATE})]
        self.rec = self.companions[0] if self.companions else None
        self.pub_state = self.create_publisher(JointState, qos.TOPIC_STATE,
                                               qos.BROADCASTER_STATE)
        self.pub_truth = self.create_publisher(JointState, qos.TOPIC_TRUTH, qos.STATE)
        self.pub_clock = self.create_publisher(Clock, qos.TOPIC_CLOCK, qos.CLOCK)
        self.pub_description = latch_description(self, self.arm.robot.arm.urdf_path)
        self.create_subscription(Float64MultiArray, p["interface.command_topic"],
                                 self._on_command, qos.ROS2_CONTROL_COMMAND)
        self.arm.brakes_engaged = True
        self.tick_timer = self.create_timer(self.h, self._tick)
        self.get_logger().info(
            f"ftc_sim: a ros2_control stack, {self.n_final} cycles of {self.h * 1e3:g} ms, "
            f"states every {self.state_every}, commands on {p['interface.command_topic']} "
            f"{self.p['sim.command_delay_steps']} cycle(s) late; fault "
            f"{self.arm.faults[0].mode} on {self.names[p['fault.joint'] - 1]} at "
            f"{p['fault.time']} s")

    def _on_params(self, new) -> None:
        self.arm.faults = build.plant_faults(new)
        self.get_logger().info(f"faults set at run time: {self.arm.faults}")

    def _on_command(self, msg: Float64MultiArray) -> None:
        try:
            self.held = effort_array_from_msg(msg, self.order)
        except MessageError as exc:
            self.counts["rejected_commands"] += 1
            self.diag.warn(exc.kind, f"command dropped, the last one held: {exc}")
            return
        self.counts["commands"] += 1
        self.commanded = True

    def _tick(self) -> None:
        now = time.monotonic()
        if self.finished:
            return
        if self.t_wall0 is None:
            if not self.commanded:
                self._publish()                 # state 0, for readers that match late
                return
            self.t_wall0 = now
            self.arm.brakes_engaged = False
            self.get_logger().info("first command: brakes released, the clock starts")
        # absolute deadlines: a late tick runs the cycles that are due, each counted late
        n_due = int(round((now - self.t_wall0) / self.h)) + 1 - self.counts["slipped_steps"]
        behind = slip_steps(n_due - self.arm.k, SLIP_HOLD_PERIODS * self.h, self.h)
        if behind:
            n_due -= behind
            self.counts["slipped_steps"] += behind
            self.diag.warn("slipped", f"the stack fell {(behind + 1) * self.h:.3f} s behind "
                           "the wall clock (its own stall): the simulated arm waited for it")
        late = n_due - self.arm.k > 1
        for _ in range(MAX_CATCHUP):
            if self.arm.k >= n_due or self.finished:
                break
            self.counts["late_steps"] += int(late)
            self._cycle()

    def _cycle(self) -> None:
        """read, update, write: state k out, then [t_k, t_{k+1}] under the held command."""
        k = self.arm.k
        self._publish(state=k % self.state_every == 0)
        self.in_flight.append(self.held)
        tau = self.in_flight.popleft()
        if self.gravity_added:
            tau = tau + self.arm.robot.gravity(self.arm.q)
        if self.arm.step(tau):
            self.counts["clamped_commands"] += 1
        if self.arm.k >= self.n_final:
            self.finished = True
            self._publish()
            self.last_report = (f"finished at t = {self.arm.t:.3f} s", None)
            self.get_logger().info(self.last_report[0])
            self.heartbeat()
        elif self.arm.k % REPORT_EVERY == 0:
            self.last_report = ("running", None)
            self.heartbeat()

    def _publish(self, state: bool = True) -> None:
        m = self.arm.measure()
        t = m.t + self.offset
        self._send(self.pub_truth, joint_state_to_msg(t, self.arm.q, self.arm.v, m.effort,
                                                      names=self.names))
        if state and self.drop > 0 and self.rng.random() < self.drop:
            self.counts["dropped_states"] += 1
        elif state:
            self._send(self.pub_state, broadcaster_state_to_msg(t, m.q, m.v, self.names))
        self._send(self.pub_clock, Clock(clock=time_to_msg(t)))
        if self.rec is not None:
            self.rec.flush()

    def _send(self, pub, msg) -> None:
        send(pub, msg, self.rec)     # (a state dropped in transport is not in the bag)

    def heartbeat(self) -> None:
        message, level = self.last_report
        wall = (time.monotonic() - self.t_wall0) if self.t_wall0 is not None else 0.0
        self.diag.publish(self.diag.OK if level is None else level, message,
                          {"mode": "ros2_control", "step": self.arm.k, "t": self.arm.t,
                           "finished": self.finished, "brakes": self.arm.brakes_engaged,
                           "achieved_hz": self.arm.k / wall if wall > 0 else 0.0,
                           **self.counts},
                          stamp=time_to_msg(self.arm.t + self.offset))
