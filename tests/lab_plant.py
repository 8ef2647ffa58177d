"""A plant written for the tests alone, as a lab's simulator under ros2_control runs:
Pinocchio's ABA under its own RK4 at 1 ms, paced to wall time at 100 Hz, /clock and
/joint_states every period with joint_state_broadcaster's conventions (names sorted, a
gripper joint appended, frame_id base_link, effort NaN), the latest effort command held
(at each tick the plant steps on the newest command it has: the answer to the state before,
at best) and applied ``--delay`` periods later still.  No ftc_sim code, no handshake,
no marks; the arm is enabled (its clock starts) once it is commanded.  ``--fault-time``:
joint 5 gives no torque from then on.  ``--effort-controller``: commands as a
JointGroupEffortController takes them (std_msgs/Float64MultiArray on
/effort_controller/commands, its joints in alphabetical order; a wrong length or a NaN
dropped, the last command held); otherwise ftc's /ftc/effort_command.

    python tests/lab_plant.py --delay 1 --fault-time 2.5 --t-final 4 --subscribers 2
"""

from __future__ import annotations

import argparse
import collections
import sys
import time

import numpy as np
import pinocchio as pin
import rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from ftc_core.description import load_arm

PERIOD, DT = 0.01, 0.001
Q0 = [-1.57, -1.05, 1.05, 0.20, 3.00, 0.52]


class LabPlant(Node):
    def __init__(self, args) -> None:
        super().__init__("lab_arm")
        self.model = load_arm().model
        self.data = self.model.createData()
        self.names = [self.model.names[j] for j in range(1, self.model.njoints)]
        self.q, self.v = np.array(Q0), np.zeros(self.model.nv)
        self.args, self.t, self.held = args, 0.0, np.zeros(self.model.nv)
        self.queue: collections.deque = collections.deque([np.zeros(self.model.nv)] * args.delay)
        self.latest = np.zeros(self.model.nv)
        self.commanded = False
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.pub_state = self.create_publisher(JointState, "/joint_states", qos)
        self.pub_clock = self.create_publisher(Clock, "/clock", qos)
        if args.effort_controller:
            self.joints = sorted(self.names)
            self.create_subscription(Float64MultiArray, "/effort_controller/commands",
                                     self._on_array, qos)
        else:
            self.create_subscription(JointState, "/ftc/effort_command", self._on_command, qos)

    def _on_array(self, msg: Float64MultiArray) -> None:
        data = list(msg.data)
        if len(data) != len(self.joints) or not np.isfinite(data).all():
            return
        by_name = dict(zip(self.joints, data))
        self.latest = np.array([by_name[n] for n in self.names])
        self.commanded = True

    def _on_command(self, msg: JointState) -> None:
        by_name = dict(zip(msg.name, msg.effort))
        if all(n in by_name for n in self.names):
            self.latest = np.array([by_name[n] for n in self.names])
            self.commanded = True

    def _accel(self, q, v, tau):
        return pin.aba(self.model, self.data, q, v, tau).copy()

    def step(self) -> None:
        """Publish the state at t, then integrate one period with the command in effect."""
        self._publish()
        self.queue.append(self.latest.copy())
        tau = self.queue.popleft()
        if self.t >= self.args.fault_time:
            tau = tau.copy()
            tau[4] = 0.0
        for _ in range(int(round(PERIOD / DT))):
            q, v, h = self.q, self.v, DT
            a1 = self._accel(q, v, tau)
            a2 = self._accel(q + h / 2 * v, v + h / 2 * a1, tau)
            a3 = self._accel(q + h / 2 * (v + h / 2 * a1), v + h / 2 * a2, tau)
            a4 = self._accel(q + h * (v + h / 2 * a2), v + h * a3, tau)
            self.q = q + h * v + h * h / 6 * (a1 + a2 + a3)
            self.v = v + h / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
        self.t += PERIOD

    def _publish(self) -> None:
        ns = int(round(self.t * 1e9))
        clock = Clock()
        clock.clock.sec, clock.clock.nanosec = divmod(ns, 1_000_000_000)
        self.pub_clock.publish(clock)
        order = sorted(range(len(self.names)), key=lambda i: self.names[i])
        msg = JointState()
        msg.header.stamp = clock.clock
        msg.header.frame_id = "base_link"
        msg.name = [self.names[i] for i in order] + ["gripper_joint"]
        msg.position = [float(self.q[i]) for i in order] + [0.0]
        msg.velocity = [float(self.v[i]) for i in order] + [0.0]
        msg.effort = [float("nan")] * (len(order) + 1)
        self.pub_state.publish(msg)


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--delay", type=int, default=0)
    ap.add_argument("--fault-time", type=float, default=float("inf"))
    ap.add_argument("--t-final", type=float, default=4.0)
    ap.add_argument("--subscribers", type=int, default=2)
    ap.add_argument("--effort-controller", action="store_true")
    args = ap.parse_args()
    rclpy.init()
    node = LabPlant(args)
    try:
        # the arm is enabled once it is commanded: until then its first state is offered
        # each period (a reader that matched late has it too), the clock at 0
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not (
                node.commanded and node.pub_state.get_subscription_count() >= args.subscribers):
            node._publish()
            rclpy.spin_once(node, timeout_sec=PERIOD)
        start = time.monotonic()
        k = 0
        while node.t <= args.t_final + 1e-9:
            node.step()
            k += 1
            while True:                       # the commands that come before the next tick
                left = start + k * PERIOD - time.monotonic()
                if left <= 0:
                    break
                rclpy.spin_once(node, timeout_sec=left)
    except KeyboardInterrupt:
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
