"""Where a lockstep step goes: the message pattern alone, against the ring, side by side.

A lockstep step of the product moves more samples between processes than a ring cycle does,
and computes.  This bench separates the two: stand-ins for the three nodes with the product's
topics, QoS and executor but no work (the sim publishes a state, the controller answers a
command, the supervisor a verdict, as fast as the samples arrive), in the product's pattern
and in leaner ones, each measured right after the ring (A -> B -> C -> A) in one run:

* ``product``: sim -> /joint_states + /clock; controller reads state, clock, verdict; the
  supervisor reads state, clock, command (8 deliveries a step);
* ``no clock``: the same without /clock (6 deliveries);
* ``minimal``: the supervisor reads only the state and the controller only the state (4
  deliveries: state to two, command and verdict back) -- two hops, nothing else;
* ``product + a reader``: the product's pattern and a fourth process that takes all four
  topics raw and drops them (what ftc_record adds before it writes anything: 12 deliveries).

and the product itself (``bench/dds.py``'s lockstep run of the three nodes, two hops), also
right after a ring.  Each process's CPU per step is read from /proc: what the product's
nodes spend beyond their stand-ins is their own work (the message mapping, the guard, the
plant, the observers, the controller).

Usage: python bench/protocol.py [--rounds 3] [--steps 2000] [--product-steps 1000]
"""

from __future__ import annotations

import argparse
import os
import random
import subprocess
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
sys.path.insert(0, os.path.join(HERE, "..", "tests"))

# a stand-in node: reads the topics it is given, answers each state on its output topic
# (stamp copied) once it has what the pattern says it needs (the product's controller and
# supervisor answer on the state; their other inputs arrive around it)
STAND_IN = r"""
import sys, rclpy
from std_msgs.msg import Header
from sensor_msgs.msg import JointState
from rosgraph_msgs.msg import Clock
from ftc_ros import qos
from ftc_ros.mapping import effort_command_to_msg
from ftc_ros.runtime import drop_event_handlers, make_executor, spin
import numpy as np
role, extra = sys.argv[1], sys.argv[2].split(",") if sys.argv[2] else []
rclpy.init()
n = rclpy.create_node("stand_in_" + role)
tau = np.zeros(6)
if role == "reader":
    # a recorder that does nothing: raw takes of what ftc_record records each step
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    rq = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    for typ, topic in ((JointState, qos.TOPIC_STATE), (JointState, qos.TOPIC_COMMAND),
                       (Header, qos.TOPIC_VERDICT), (Clock, qos.TOPIC_CLOCK)):
        n.create_subscription(typ, topic, lambda m: None, rq, raw=True)
    pub = None
elif role == "controller":
    pub = n.create_publisher(JointState, qos.TOPIC_COMMAND, qos.COMMAND)
    def on_state(m):
        c = effort_command_to_msg(0.0, tau, faults_known=0)
        c.header.stamp = m.header.stamp
        pub.publish(c)
else:
    pub = n.create_publisher(Header, qos.TOPIC_VERDICT, qos.VERDICT)
    def on_state(m):
        pub.publish(Header(stamp=m.header.stamp, frame_id="ok"))
if pub is not None:
    n.create_subscription(JointState, qos.TOPIC_STATE, on_state, qos.READER)
if "clock" in extra:
    n.create_subscription(Clock, qos.TOPIC_CLOCK, lambda m: None, qos.CLOCK)
if "verdict" in extra:
    n.create_subscription(Header, qos.TOPIC_VERDICT, lambda m: None, qos.READER)
if "command" in extra:
    n.create_subscription(JointState, qos.TOPIC_COMMAND, lambda m: None, qos.READER)
drop_event_handlers(n)
ex = make_executor(); ex.add_node(n)
try:
    spin(ex)
except Exception:  # noqa: BLE001 - terminated by the bench
    pass
"""

PATTERNS = {
    "product": {"clock": True, "controller": "clock,verdict", "supervisor": "clock,command"},
    "no clock": {"clock": False, "controller": "verdict", "supervisor": "command"},
    "minimal": {"clock": False, "controller": "", "supervisor": ""},
    # the product's pattern and one more reader of all of it (what ftc_record adds)
    "product + a reader": {"clock": True, "controller": "clock,verdict",
                           "supervisor": "clock,command", "reader": True},
}


def _cpu(pid: int) -> float:
    f = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
    return (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")


def lockstep_floor(env, pattern: dict, steps: int) -> tuple[float, dict]:
    """Steps/s of the stand-in sim (this process) with stand-in controller and supervisor,
    and each process's CPU per step [ms]."""
    import rclpy
    from rclpy.experimental import EventsExecutor
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Header
    from ftc_ros import qos
    from ftc_ros.mapping import joint_state_to_msg, time_to_msg
    from ftc_ros.runtime import drop_event_handlers
    roles = ("controller", "supervisor") + (("reader",) if pattern.get("reader") else ())
    procs = {}
    for role in roles:
        procs[role] = subprocess.Popen([sys.executable, "-c", STAND_IN, role,
                                        pattern[role] if role != "reader" else ""], env=env)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=int(env["ROS_DOMAIN_ID"]))
    node = rclpy.create_node("stand_in_sim", context=ctx)
    ex = EventsExecutor(context=ctx)
    ex.add_node(node)
    got = {"cmd": set(), "verdict": set()}
    pub = node.create_publisher(JointState, qos.TOPIC_STATE, qos.STATE)
    clock = node.create_publisher(Clock, qos.TOPIC_CLOCK, qos.CLOCK) if pattern["clock"] else None
    node.create_subscription(JointState, qos.TOPIC_COMMAND,
                             lambda m: got["cmd"].add(m.header.stamp.nanosec), qos.READER)
    node.create_subscription(Header, qos.TOPIC_VERDICT,
                             lambda m: got["verdict"].add(m.stamp.nanosec), qos.READER)
    drop_event_handlers(node)
    try:
        deadline = time.monotonic() + 60
        readers = 3 if pattern.get("reader") else 2
        while (pub.get_subscription_count() < readers
               or node.count_publishers(qos.TOPIC_COMMAND) < 1
               or node.count_publishers(qos.TOPIC_VERDICT) < 1
               or (clock is not None and clock.get_subscription_count() < readers)):
            ex.spin_once(timeout_sec=0.05)
            if time.monotonic() > deadline:
                raise RuntimeError("stand-ins did not match")
        time.sleep(1.0)      # the stand-ins' own subscriptions (verdict, command) match too
        z = np.zeros(6)

        def go(k0: int, n: int) -> None:
            for k in range(k0, k0 + n):
                t = k * 1e-3            # nanosec field carries the step (k < 1e6)
                msg = joint_state_to_msg(t, z, z, z, command_step=k - 1)
                pub.publish(msg)
                if clock is not None:
                    clock.publish(Clock(clock=time_to_msg(t)))
                ns = msg.header.stamp.nanosec
                while ns not in got["cmd"] or ns not in got["verdict"]:
                    ex.spin_once(timeout_sec=0.1)
                got["cmd"].discard(ns)
                got["verdict"].discard(ns)
        go(1, 50)
        c0 = {r: _cpu(p.pid) for r, p in procs.items()}
        s0, t0 = time.process_time(), time.perf_counter()
        go(51, steps)
        dt = time.perf_counter() - t0
        cpu = {"sim": (time.process_time() - s0) / steps * 1e3}
        cpu.update({r: (_cpu(p.pid) - c0[r]) / steps * 1e3 for r, p in procs.items()})
        return steps / dt, cpu
    finally:
        for p in procs.values():
            p.terminate()
            p.wait(10)
        ex.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--pings", type=int, default=2000)
    ap.add_argument("--product-steps", type=int, default=1000)
    args = ap.parse_args()
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ["FTC_QOS_EVENTS"] = "0"
    os.environ.setdefault("ROS_DOMAIN_ID", str(random.randint(110, 200)))
    import dds
    from ftc_ros.procs import ros_env
    from ros_graph import fresh_domain_id
    import tempfile
    tmp = tempfile.mkdtemp(prefix="ftc_bench_")
    rings, floors = [], {k: [] for k in (*PATTERNS, "the product")}
    for r in range(args.rounds):
        ring = dds.ring(ros_env(fresh_domain_id()), args.pings, "events", hops=3)
        rate = dds.lockstep(tmp, args.product_steps, False, "events")
        rings.append(ring)
        floors["the product"].append(rate / ring)
        print(f"round {r + 1}: ring {ring:5.0f} cycles/s; the product {rate:5.0f} steps/s = "
              f"{rate / ring:.2f} of the ring; CPU per step " + ", ".join(
                  f"{k[4:]} {v:.2f}" for k, v in dds.NODE_CPU[-1].items())
              + f" ms (sum {sum(dds.NODE_CPU[-1].values()):.2f})", flush=True)
        for name, pat in PATTERNS.items():
            # the ring right before each pattern: the ratio of a pair is what the drift of
            # this machine leaves alone
            ring = dds.ring(ros_env(fresh_domain_id()), args.pings, "events", hops=3)
            rate, cpu = lockstep_floor(ros_env(fresh_domain_id()), pat, args.steps)
            rings.append(ring)
            floors[name].append(rate / ring)
            print(f"round {r + 1}: ring {ring:5.0f} cycles/s; stand-ins '{name}' {rate:5.0f} "
                  f"steps/s = {rate / ring:.2f} of the ring; CPU per step " + ", ".join(
                      f"{k} {v:.2f}" for k, v in cpu.items()) + f" ms (sum {sum(cpu.values()):.2f})",
                  flush=True)
    print(f"medians of {args.rounds} rounds (ring {np.median(rings):.0f} cycles/s): " + "; ".join(
        f"'{k}' {np.median(v):.2f} of the ring" for k, v in floors.items()))


if __name__ == "__main__":
    main()
