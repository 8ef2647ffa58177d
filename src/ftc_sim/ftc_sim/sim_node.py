"""ftc_sim: the plant node.

Publishes /clock and /joint_states (effort = torque the actuators really applied), takes
/ftc/effort_command.  Faults are injected by the ``fault.*`` parameters, also at run time.

sim.mode picks the clock (:mod:`ftc_sim.clocks`): lockstep (step k+1 when state k is
answered; the run equals the offline ``ftc_scenario``) or realtime (a wall timer holding the
last command, the brakes on a lost controller).  How a run starts: :mod:`ftc_sim.start`.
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

from functools import partial
import sys
import time

import numpy as np
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Header
from std_srvs.srv import SetBool

from ftc_core import build
from ftc_core.arm import SimulatedArm
from ftc_core.params import ParameterError, RUNTIME_CHANGEABLE
from ftc_ros import qos
from ftc_ros.mapping import (effort_command_from_msg, joint_state_to_msg, time_to_msg,
                             verdict_from_msg)
from ftc_ros.node_kit import FtcNode
from ftc_ros.parameters import runtime_validator, value_from_ros_args
from ftc_ros.runtime import run

from .clocks import LockstepClock, RealtimeClock
from .plant_io import composed_recorder, latch_description, send

class SimNode(FtcNode):
    """The arm, its topics and its reports; when a step runs is the clock's
    (:attr:`clock`, one of :mod:`ftc_sim.clocks`)."""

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
        self.finished = False
        self.braked_step = False          # the step to the current state ran braked
        self.applied_step: int | None = None   # ... under the answer to this state
        self.brake_hold = False           # /ftc_sim/brakes engaged
        self.clamped = 0
        self.last_progress = time.monotonic()
        self.last_report: tuple = ("waiting for the controller and the supervisor", None)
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
        self.clock = LockstepClock(self) if self.lockstep else RealtimeClock(self)
        self.get_logger().info(
            f"ftc_sim: {p['sim.mode']}, {self.n_final} steps of {self.h * 1e3:.0f} ms, fault "
            f"{self.arm.faults[0].mode} on {self.arm.robot.joint_names[p['fault.joint'] - 1]} at {p['fault.time']} s"
            + ("" if self.arm.sensor.exact else
               f"; sensor noise {p['sim.noise_position']} rad, {p['sim.noise_velocity']} rad/s "
               f"(seed {p['sim.noise_seed']})"))

    @property
    def k(self) -> int:
        return self.arm.k

    # -------------------------------------------------------------- inputs
    def _on_params(self, new) -> None:
        self.clock.forget_early()       # (integrated with the faults before)
        self.arm.faults = build.plant_faults(new)
        self.get_logger().info(f"faults set at run time: {self.arm.faults}")

    def _on_brakes(self, request, response):
        self.brake_hold = bool(request.data)
        self.arm.brakes_engaged = self.brake_hold
        response.success = True
        response.message = (f"brakes {'engaged' if self.brake_hold else 'released'} at "
                            f"t = {self.k * self.h:.3f} s")
        self.get_logger().warn(response.message)
        self.report(response.message, self.diag.WARN if self.brake_hold else None)
        return response

    def _on_command(self, msg: JointState) -> None:
        got = self.stamped(partial(effort_command_from_msg, names=self.names), msg, "effort command")
        if got is not None:
            k, (_, tau, known) = got
            self.clock.on_command(k, tau, known)

    def _on_verdict(self, msg: Header) -> None:
        got = self.stamped(partial(verdict_from_msg, names=self.names), msg, "verdict")
        if got is not None:
            k, (_, faults) = got
            self.clock.on_verdict(k, len(faults))

    def controller_missing(self) -> str:
        # a SIGKILLed controller stays matched until its DDS lease runs out (Fast DDS: 20 s)
        n = self.count_publishers(qos.TOPIC_COMMAND)
        return ("controller missing: nothing publishes " + qos.TOPIC_COMMAND if n == 0 else
                f"controller missing: {n} {qos.TOPIC_COMMAND} publisher(s) matched, none answers")

    # -------------------------------------------------------------- a step
    def advance(self, tau: np.ndarray, command_step: int | None, early=None) -> None:
        """One step holding tau, the command that answered state ``command_step`` (None:
        no command); the next state says which (and whether the brakes were on).  ``early``
        (a :class:`~ftc_sim.clocks.EarlyStep`): this step already integrated (the same tau
        and brakes), its arm taken as it is."""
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
        self.clock.stepped(self.k, self.last_progress)
        if self.k >= self.n_final:
            self.finished = True
            self.clock.t_wall_end = time.monotonic()
        self.publish_state(None if early is None else early.out)
        self.clock.t_state_out = time.monotonic()
        if self.finished:
            self.report(f"finished at t = {self.k * self.h:.3f} s")
            self.get_logger().info(f"run finished at t = {self.k * self.h:.3f} s")
        elif self.k % 100 == 0:
            self.report("running")

    # -------------------------------------------------------------- outputs
    def state_out(self, arm: SimulatedArm, braked: bool, command_step: int | None,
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

    def publish_state(self, out: list | None = None) -> None:
        """Publish the state (``out``: its messages made beforehand, by an early step)."""
        for pub, data in out or self.state_out(self.arm, self.braked_step, self.applied_step):
            self._send(pub, data)
        # /clock after it: the controller and the supervisor wait for the state (lockstep's
        # critical path), /clock is ROS time for the nodes and observers
        self._send(self.pub_clock, Clock(clock=time_to_msg(self.arm.t)))
        if self.rec is not None:
            self.rec.flush()        # while the controller and the supervisor answer

    def _send(self, pub, msg) -> None:
        send(pub, msg, self.rec)

    def heartbeat(self) -> None:
        self.report(*self.last_report)

    def report(self, message: str, level=None) -> None:
        self.last_report = (message, level)
        self.diag.publish(self.diag.OK if level is None else level, message,
                          {"mode": self.p["sim.mode"], "step": self.k, "t": self.k * self.h,
                           "finished": self.finished, **self.clock.counters(),
                           "clamped_commands": self.clamped,
                           "brakes": self.arm.brakes_engaged, **self.clock.rates()},
                          stamp=time_to_msg(self.k * self.h))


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
