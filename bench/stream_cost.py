"""What one message stream costs this machine, measured side by side in one run.

A process whose rclpy timer ticks every period (the nodes' executor) and publishes nothing or
one JointState a tick (the broadcaster's QoS) to 0, 1 or 2 reader processes that take each
in a callback, at 100 Hz and at 500 Hz.  Printed per period, idle processes' CPU taken off:
the writer's tick, a publish, what each reader adds to the publish, and each reader's part
(its wake-up, the message's conversion, the callback); then what the per-period streams of
ftc's 500 Hz stack run (``bench/realtime_series.py --stack``) cost at those prices, against
the two cores' 4 ms of CPU per 2 ms period.

Usage: python bench/stream_cost.py [--seconds 6] [--rounds 2]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

import numpy as np
from ftc_ros import qos

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from realtime_series import cpu_seconds  # noqa: E402  (the bench's own CPU reading)

WRITER = r"""
import sys, rclpy
from sensor_msgs.msg import JointState
from ftc_ros import qos
from ftc_ros.mapping import broadcaster_state_to_msg
from ftc_ros.runtime import drop_event_handlers, make_executor, spin, stop_on_signals
from rclpy.signals import SignalHandlerOptions
stop = stop_on_signals()        # SIGTERM ends the spin between callbacks, as in the nodes
rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
n = rclpy.create_node("bench_writer")
period, publish = float(sys.argv[1]), sys.argv[2] == "1"
pub = n.create_publisher(JointState, "/bench/stream", qos.BROADCASTER_STATE)
names = [f"joint_{i}" for i in range(1, 7)]
z = [0.0] * 6
k = [0]


def tick():
    k[0] += 1
    if publish:
        pub.publish(broadcaster_state_to_msg(k[0] * period, z, z, names))


n.create_timer(period, tick)
drop_event_handlers(n)
ex = make_executor(); ex.add_node(n)
spin(ex, stop)
"""

READER = r"""
import sys, rclpy
from sensor_msgs.msg import JointState
from ftc_ros import qos
from ftc_ros.runtime import drop_event_handlers, make_executor, spin, stop_on_signals
from rclpy.signals import SignalHandlerOptions
stop = stop_on_signals()
rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
n = rclpy.create_node("bench_reader_" + sys.argv[1])
got = []
n.create_subscription(JointState, "/bench/stream", lambda m: got.append(m.header.stamp.sec),
                      qos.BROADCASTER_STATE)
drop_event_handlers(n)
ex = make_executor(); ex.add_node(n)
spin(ex, stop)
"""

# the per-period streams of the 500 Hz stack run: (writer, readers) of each
STACK_STREAMS = {
    qos.TOPIC_STATE: ("ftc_sim", ("controller", "supervisor")),
    qos.TOPIC_CLOCK: ("ftc_sim", ("controller", "supervisor")),     # their use_sim_time
    qos.TOPIC_TRUTH: ("ftc_sim", ("the bench's monitor",)),
    qos.TOPIC_ROS2_CONTROL_COMMAND: ("controller", ("ftc_sim",)),
    qos.TOPIC_COMMAND: ("controller", ("supervisor",)),
    qos.TOPIC_VERDICT: ("supervisor", ("controller",)),
}


def measure(env: dict, period: float, readers: int, seconds: float,
            publish: bool = True) -> dict:
    """CPU [s per s] of the writer and the mean reader over ``seconds``, after a settle."""
    procs = [subprocess.Popen([sys.executable, "-c", READER, str(i)], env=env)
             for i in range(readers)]
    procs.append(subprocess.Popen([sys.executable, "-c", WRITER, str(period),
                                   "1" if publish else "0"], env=env))
    try:
        time.sleep(3.0)                   # started, matched, past the start-up's work
        c0 = [cpu_seconds(p.pid) for p in procs]
        t0 = time.monotonic()
        time.sleep(seconds)
        c1 = [cpu_seconds(p.pid) for p in procs]
        wall = time.monotonic() - t0
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            p.wait(10)
    use = [(b - a) / wall for a, b in zip(c0, c1)]
    return {"writer": use[-1], "reader": float(np.mean(use[:-1])) if readers else 0.0}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=6.0)
    ap.add_argument("--rounds", type=int, default=2)
    args = ap.parse_args()
    from ftc_ros.dds_env import watcher_env
    env = watcher_env(dict(os.environ))
    rows: dict[tuple, list] = {}
    for _ in range(args.rounds):            # alternated, so a busy moment hits every case
        rows.setdefault(("idle",), []).append(measure(env, 1.0, 1, args.seconds, False))
        for rate in (100, 500):
            rows.setdefault((rate, "tick"), []).append(
                measure(env, 1.0 / rate, 0, args.seconds, False))
            for readers in (0, 1, 2):
                rows.setdefault((rate, readers), []).append(
                    measure(env, 1.0 / rate, readers, args.seconds))
    med = {key: {k: float(np.median([r[k] for r in v])) for k in ("writer", "reader")}
           for key, v in rows.items()}
    idle = med[("idle",)]
    print(f"idle: writer {idle['writer'] * 1e3:.1f} ms/s, reader {idle['reader'] * 1e3:.1f} "
          f"ms/s (medians of {args.rounds} rounds of {args.seconds:g} s)")
    cost = {}
    for rate in (100, 500):
        def writer(key):
            return (med[key]["writer"] - idle["writer"]) / rate
        tick = writer((rate, "tick"))
        publish = writer((rate, 0)) - tick
        per_reader = (writer((rate, 2)) - writer((rate, 0))) / 2
        reader = float(np.mean([(med[(rate, n)]["reader"] - idle["reader"]) / rate
                                for n in (1, 2)]))
        cost[rate] = (tick, publish, per_reader, reader)
        print(f"{rate} Hz [us of CPU per period]: the writer's tick {tick * 1e6:.0f}, a publish "
              f"{publish * 1e6:.0f}, + {per_reader * 1e6:.0f} a reader; each reader "
              f"{reader * 1e6:.0f}")
    tick, publish, per_reader, reader = cost[500]
    publishes = len(STACK_STREAMS)
    deliveries = sum(len(readers) for _, readers in STACK_STREAMS.values())
    # the sim's one tick a period; every other wake-up is a delivery's (in its reader part)
    per_period = tick + publishes * publish + deliveries * (per_reader + reader)
    print(f"the 500 Hz stack's per-period streams: the sim's tick, {publishes} publishes, "
          f"{deliveries} deliveries -> {per_period * 1e3:.2f} ms of CPU per 2 ms period, "
          f"{per_period / 0.002:.2f} cores of 2 ({per_period / 0.004:.0%} of the machine) "
          "before any node computes anything")


if __name__ == "__main__":
    main()
