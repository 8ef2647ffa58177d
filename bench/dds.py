"""DDS benchmarks, measured side by side in one run (loopback, own ROS_DOMAIN_ID):

1. the floor: a JointState passed around three processes (A -> B -> C -> A, same QoS and
   executor as the nodes), cycles per second; rclpy ping-pong between two for reference;
2. the lockstep three-node run as control steps per second (two hops a step: the sim's
   state to the controller and the supervisor in parallel, their answers back), and its
   ratio to the ring (goal >= 0.7);
3. the recorder's cost on the lockstep run (goal <= 5 % slower);
4. realtime mode at 100 Hz and 1 kHz: late steps and inter-arrival jitter percentiles;
5. (--only-path) where a lockstep step goes: the sim's part and the answers' round trips,
   from the log times of a run recorded from inside the sim (sim.record);
6. (--only-tick) realtime 100 Hz beside the machine's floor (a bare rclpy timer
   publishing), the step integrated at the tick against when its command arrives;
7. (--only-compose) the lockstep rate of the three processes against the nodes composed
   into fewer (ftc_compose).

Usage: python bench/dds.py [--steps 1000] [--rt-seconds 10]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "tests"))
CONFIG = os.path.join(HERE, "..", "config", "paper_puma600.yaml")

RELAY = r"""
import sys, rclpy
from sensor_msgs.msg import JointState
from ftc_ros import qos
from ftc_ros.runtime import drop_event_handlers, make_executor, spin
rclpy.init()
n = rclpy.create_node("bench_relay_" + sys.argv[2].rsplit("/", 1)[-1])
pub = n.create_publisher(JointState, sys.argv[3], qos.STATE)
n.create_subscription(JointState, sys.argv[2], pub.publish, qos.STATE)
drop_event_handlers(n)      # as the nodes, unless FTC_QOS_EVENTS=1
ex = make_executor(sys.argv[1]); ex.add_node(n)
try:
    spin(ex)
except Exception:  # noqa: BLE001 - terminated by the bench (any shutdown error is fine)
    pass
"""


TICKER = r"""
import sys, time, rclpy
from ftc_ros import qos
from ftc_ros.mapping import joint_state_to_msg
from ftc_ros.runtime import drop_event_handlers, make_executor, spin
from sensor_msgs.msg import JointState
rclpy.init()
n = rclpy.create_node("bench_ticker")
pub = n.create_publisher(JointState, sys.argv[2], qos.STATE)
z = [0.0] * 6
h = float(sys.argv[3])
delays = []


def tick():
    # as the sim's state_delay: from this tick's time on the timer to the message out
    now = time.monotonic()
    t_tick = now + timer.time_until_next_call() * 1e-9 - h
    pub.publish(joint_state_to_msg(now, z, z, z))
    delays.append(time.monotonic() - t_tick)
    if len(delays) % 100 == 0:
        with open(sys.argv[4], "w") as fh:
            fh.write(" ".join(f"{d:.6f}" for d in delays[-1000:]))


timer = n.create_timer(h, tick)
drop_event_handlers(n)
ex = make_executor(sys.argv[1]); ex.add_node(n)
try:
    spin(ex)
except Exception:  # noqa: BLE001 - terminated by the bench
    pass
"""


def rt_floor(tmp, env, period: float, seconds: float, kind: str) -> dict:
    """The realtime floor of this machine: a process whose rclpy timer (executor ``kind``,
    the nodes' QoS) publishes a JointState every ``period`` and does nothing else, received
    here as the realtime bench receives the sim's states.  Inter-arrival percentiles [ms],
    and the ticker's delay from its tick's time on the timer to the message out (as the
    sim's state_delay)."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState
    from ftc_ros import qos
    topic = "/bench/tick"
    delays_file = os.path.join(tmp, f"tick_delays_{env['ROS_DOMAIN_ID']}.txt")
    proc = subprocess.Popen([sys.executable, "-c", TICKER, kind, topic, str(period), delays_file],
                            env=env)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=int(env["ROS_DOMAIN_ID"]))
    node = rclpy.create_node("bench_tick_rx", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)      # (as the realtime bench's monitor)
    ex.add_node(node)
    arrivals: list[float] = []
    node.create_subscription(JointState, topic, lambda _: arrivals.append(time.perf_counter()),
                             qos.STATE)
    try:
        t_end = time.monotonic() + 60
        while len(arrivals) < 50 and time.monotonic() < t_end:
            ex.spin_once(timeout_sec=0.05)
        arrivals.clear()
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end:
            ex.spin_once(timeout_sec=0.05)
    finally:
        proc.terminate()
        proc.wait(10)
        ex.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)
    d = np.diff(arrivals) * 1e3
    delays = np.loadtxt(delays_file) * 1e3       # the ticker's last 10 s
    return {"rate": len(arrivals) / seconds,
            "p50": np.percentile(d, 50), "p99": np.percentile(d, 99), "max": d.max(),
            "late_pc": 100 * float(np.mean(d > 1.5e3 * period)),
            "delay_p50": np.percentile(delays, 50), "delay_p99": np.percentile(delays, 99)}


def ring(env, n_round: int, kind: str = "single", hops: int = 2) -> float:
    """Round trips/s of a JointState passed around ``hops`` processes (this one and
    hops - 1 relays: 2 = ping-pong, 3 = A -> B -> C -> A) with the nodes' QoS and executor
    ``kind``."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.experimental import EventsExecutor
    from sensor_msgs.msg import JointState
    from ftc_ros import qos
    from ftc_ros.mapping import joint_state_to_msg
    from ftc_ros.runtime import drop_event_handlers
    topics = [f"/bench/hop{i}" for i in range(hops + 1)]
    procs = [subprocess.Popen([sys.executable, "-c", RELAY, kind, topics[i], topics[i + 1]],
                              env=env) for i in range(hops - 1)]
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=int(env["ROS_DOMAIN_ID"]))
    node = rclpy.create_node("bench_ring", context=ctx)
    ex = (EventsExecutor if kind == "events" else SingleThreadedExecutor)(context=ctx)
    ex.add_node(node)
    got = []
    pub = node.create_publisher(JointState, topics[0], qos.STATE)
    node.create_subscription(JointState, topics[hops - 1], got.append, qos.STATE)
    drop_event_handlers(node)
    try:
        while pub.get_subscription_count() < 1 or node.count_publishers(topics[hops - 1]) < 1:
            ex.spin_once(timeout_sec=0.05)
        time.sleep(0.5)
        z = np.zeros(6)
        msg = joint_state_to_msg(0.0, z, z, z)

        def go(n):
            for _ in range(n):
                pub.publish(msg)
                while not got:
                    ex.spin_once(timeout_sec=0.1)
                got.clear()
        go(20)                    # warm up (the relays matched each other too)
        t0 = time.perf_counter()
        go(n_round)
        return n_round / (time.perf_counter() - t0)
    finally:
        for proc in procs:
            proc.terminate()
            proc.wait(10)
        ex.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)


REC_CPU: list[float] = []     # ftc_record's CPU seconds per wall second, per run
NODE_CPU: list[dict] = []     # each node's CPU milliseconds per lockstep step, per run
THREAD_CPU: list[dict] = []   # per run, over its processes: main thread user / sys, others [ms a step]


def _times(stat_path: str) -> tuple[float, float]:
    """User and system time [s] of a /proc stat file (a process's or a thread's)."""
    f = open(stat_path).read().rsplit(")", 1)[1].split()
    tck = os.sysconf("SC_CLK_TCK")
    return int(f[11]) / tck, int(f[12]) / tck


def _thread_cpu(pid: int) -> dict[str, float]:
    """A process's CPU [s] by thread kind: its main thread's user and system time, and every
    other thread's (the middleware's) together (/proc/<pid>/task)."""
    out = {"main_user": 0.0, "main_sys": 0.0, "others": 0.0}
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            u, st = _times(f"/proc/{pid}/task/{tid}/stat")
        except OSError:         # (a thread that has just ended)
            continue
        if int(tid) == pid:
            out["main_user"] += u
            out["main_sys"] += st
        else:
            out["others"] += u + st
    return out


def _cpu(pid: int) -> float:
    """A process's user + system time [s] (/proc)."""
    return sum(_times(f"/proc/{pid}/stat"))


START_S: list[float] = []      # per run: what the start cost beyond the steady rate [s]
LAST_BAG: list[str] = []      # the bags of the runs recorded from inside the sim


def pin_process(pid: int, cpus: set[int]) -> None:
    """Pin every thread of a process (its middleware threads too) to ``cpus``."""
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            os.sched_setaffinity(int(tid), cpus)
        except OSError:         # (a thread that has just ended)
            pass


def lockstep(tmp, steps: int, record: str = "", kind: str = "single", extra=None,
             which=None, placement: dict | None = None) -> float:
    """The lockstep run's steady rate [steps/s]: the sim's ``steady_hz`` (from step 10 on;
    its ``achieved_hz`` counts from step 0, so it holds the start -- matching, the
    acknowledgement of step 0 -- which START_S keeps apart).  ``record``: "" none,
    "process" ftc_record in a process of its own, "sim" the recorder in the sim's process
    (sim.record).  ``placement``: node -> CPUs its process is pinned to (at start and
    again once running, for the threads made after)."""
    from ftc_ros.procs import executable, ros_env
    from ros_graph import Graph, fresh_domain_id
    os.environ["FTC_EXECUTOR"] = kind          # the nodes' executor (ftc_ros.runtime)
    dom = fresh_domain_id()
    rec = None
    bag = os.path.join(tmp, f"b{dom}.mcap")
    if record == "process":
        rec = subprocess.Popen([executable("ftc_record"), "-o", bag],
                               env=ros_env(dom), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    elif record == "sim":
        extra = {**(extra or {}), "sim.record": bag}
        LAST_BAG.append(bag)
    t_f = steps * 0.01
    # the product alone: the monitor reads /diagnostics only (not the 100 Hz streams, which
    # would cost the 2 cores a 4th consumer); the sim reports its own rates
    g = Graph(tmp, {"scenario.t_final": t_f, "sim.expected_subscribers": 3 if record == "process" else 2,
                    **(extra or {})}, domain_id=dom, streams=("diag",),
              **({"which": which} if which else {}))
    try:
        sim = lambda: g.mon.diag.get("ftc_sim", {})  # noqa: E731
        c0, w0 = (_cpu(rec.pid), time.monotonic()) if rec else (0.0, 0.0)
        for name, cpus in (placement or {}).items():
            pin_process(g.procs[name].pid, cpus)
        # each node's CPU per step, from step 100 on (start-up and imports left out)
        g.mon.spin_until(lambda: int(sim().get("step", 0)) >= 100, 600)
        for name, cpus in (placement or {}).items():
            pin_process(g.procs[name].pid, cpus)
        procs = {**g.procs, **({"ftc_record": rec} if rec else {})}
        k0, n0 = int(sim().get("step", 0)), {n: _cpu(p.pid) for n, p in procs.items()}
        t0 = {n: _thread_cpu(p.pid) for n, p in g.procs.items()}
        g.mon.spin_until(lambda: sim().get("finished") == "True", 600)
        # (a monitor that matched the sim's /diagnostics late saw no report before the last)
        dk = int(sim()["step"]) - k0 or float("nan")
        k, rate, steady = int(sim()["step"]), float(sim()["achieved_hz"]), float(sim()["steady_hz"])
        START_S.append(k / rate - k / steady)
        rate = steady
        NODE_CPU.append({n: (_cpu(p.pid) - n0[n]) / dk * 1e3 for n, p in procs.items()})
        t1 = {n: _thread_cpu(p.pid) for n, p in g.procs.items()}
        THREAD_CPU.append({k: sum(t1[n][k] - t0[n][k] for n in t1) / dk * 1e3
                           for k in ("main_user", "main_sys", "others")})
        if rec:
            REC_CPU.append((_cpu(rec.pid) - c0) / (time.monotonic() - w0))
    finally:
        g.close()
        if rec:
            rec.send_signal(2)
            rec.wait(30)
    return rate


VIZ_CPU: list[float] = []     # ftc_viz's CPU seconds per wall second, per run


def lockstep_with_viz(tmp, steps: int, kind: str) -> float:
    """The lockstep rate while ftc_viz serves a connected Foxglove client (/tf, scene,
    series subscribed).  ftc_viz is not an expected reader: it joins before the run starts."""
    import re
    from ftc_ros.procs import executable, ros_env
    from ros_graph import Graph, fresh_domain_id
    from foxglove_client import FoxgloveClient
    os.environ["FTC_EXECUTOR"] = kind
    dom = fresh_domain_id()
    viz = subprocess.Popen([executable("ftc_viz"), "--port", "0"], env=ros_env(dom),
                           stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    client = None
    try:
        port = int(re.search(r":(\d+) ", viz.stdout.readline()).group(1))
        client = FoxgloveClient(f"ws://127.0.0.1:{port}", ["/tf", "/ftc/scene", "/ftc/series",
                                                            "/joint_states"])
        client.wait(client.subscribed, 10)
        time.sleep(1.0)                       # its ROS readers discovered
        def cpu():     # ftc_viz's user + system time [s]
            f = open(f"/proc/{viz.pid}/stat").read().rsplit(")", 1)[1].split()
            return (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")
        c0, w0 = cpu(), time.monotonic()
        g = Graph(tmp, {"scenario.t_final": steps * 0.01, "sim.expected_subscribers": 2},
                  domain_id=dom, streams=("diag",))
        try:
            sim = lambda: g.mon.diag.get("ftc_sim", {})  # noqa: E731
            g.mon.spin_until(lambda: sim().get("finished") == "True", 600)
            rate = float(sim()["steady_hz"])       # as lockstep(): the start left out
            VIZ_CPU.append((cpu() - c0) / (time.monotonic() - w0))
        finally:
            g.close()
        if not client.messages["/tf"]:
            raise RuntimeError("ftc_viz forwarded nothing: the measurement would be empty")
    finally:
        if client is not None:
            client.close()
        viz.terminate()
        viz.wait(10)
    return rate


def realtime(tmp, period: float, seconds: float, extra: dict | None = None) -> dict:
    from ros_graph import Graph, fresh_domain_id
    dom = fresh_domain_id()
    # recorded from inside the sim: the bag's log times of /joint_states are when the sim's
    # publish() returned, so the jitter the sim makes is told apart from the delivery's
    bag = os.path.join(tmp, f"rt{dom}.mcap")
    g = Graph(tmp, {"sim.mode": "realtime", "control.period": period, "sim.dt": min(0.001, period),
                    "scenario.t_final": seconds + 5, "fault.joint": 0, "sim.record": bag,
                    "sim.wait_for_supervisor": False,      # (no supervisor in this graph)
                    **(extra or {})},
              domain_id=dom,
              which=(("ftc_sim_node", "ftc_sim"), ("ftc_controller_node", "ftc_controller")))
    arrivals = []
    orig = g.mon.on_state

    def on_state(msg):
        arrivals.append(time.perf_counter())
        orig(msg)
    g.mon.node.destroy_subscription  # keep the monitor's own subscription; add a timer-free hook
    g.mon.on_state = on_state
    from sensor_msgs.msg import JointState
    from ftc_ros import qos
    g.mon.node.create_subscription(JointState, qos.TOPIC_STATE, on_state, qos.STATE)
    try:
        g.mon.spin_until(lambda: len(arrivals) > 10, 60)
        arrivals.clear()
        g.mon.spin_until(lambda: False, seconds)
        g.mon.spin_until(lambda: "late_steps" in g.mon.diag.get("ftc_sim", {}), 5)
        sim = dict(g.mon.diag.get("ftc_sim", {}))
    finally:
        g.close()
    d = np.diff(arrivals) * 1e3
    from ftc_ros.bag.reader import read_bag
    b = read_bag(bag)
    sent = np.array([m.log_time for m in b.messages
                     if m.channel_id == b.topics()["/joint_states"].id])[50:]   # (the start)
    ds = np.diff(sent) / 1e6
    return {"rate": len(arrivals) / seconds, "p50": np.percentile(d, 50), "p99": np.percentile(d, 99),
            "max": d.max(), "late": sim.get("late_steps"), "stale": sim.get("stale_steps"),
            "step": sim.get("step"), "sim_p99": np.percentile(ds, 99), "sim_max": ds.max(),
            "delay_p50": float(sim.get("state_delay_p50_ms", "nan")),
            "delay_p99": float(sim.get("state_delay_p99_ms", "nan"))}


def step_breakdown(path: str, verdicts: bool = True) -> dict[str, float]:
    """Where a lockstep step goes, from a ``sim.record`` bag: its log times are the sim's
    own clock (a tapped state: when its publish() returned; a command or a verdict: when
    the sim's callback got it).  Medians over the steps after the start [us]: the step; the
    sim's part (the later answer in -> the next state out: the plant, the mapping, the
    publish); the controller's and the supervisor's round trips (state out -> answer in:
    two deliveries and the node's work); how often the command is the later answer."""
    from ftc_ros.bag.reader import read_bag
    bag = read_bag(path)
    topics = bag.topics()

    def times(topic: str, last: bool) -> dict[int, int]:
        out: dict[int, int] = {}
        for m in bag.messages:
            if m.channel_id == topics[topic].id and (last or m.publish_time not in out):
                out[m.publish_time] = m.log_time      # (a re-offer: the first; a re-answer: the last)
        return out
    state, cmd = times("/joint_states", False), times("/ftc/effort_command", True)
    # (no supervisor: the command is the only answer)
    verdict = times("/ftc/supervisor/step", True) if verdicts else {k: 0 for k in cmd}
    ks = sorted(state)
    h = ks[1] - ks[0]
    ks = [k for k in ks[20:] if k in cmd and k in verdict and k + h in state]
    us = lambda xs: float(np.median(xs)) / 1e3  # noqa: E731
    return {"step": us([state[k + h] - state[k] for k in ks]),
            "sim": us([state[k + h] - max(cmd[k], verdict[k]) for k in ks]),
            "controller": us([cmd[k] - state[k] for k in ks]),
            "supervisor": us([verdict[k] - state[k] for k in ks]),
            "later": us([max(cmd[k], verdict[k]) - state[k] for k in ks]),
            "command_last": float(np.mean([cmd[k] > verdict[k] for k in ks]))}


def paired_costs(n: int, without, with_, kind: str, what: str) -> list[float]:
    """n alternating (without, with) lockstep rates: the machine's drift cancels in the
    median; returns each pair's cost in percent."""
    return compared_costs(n, without, {what: with_}, kind)[what]


def compared_costs(n: int, without, variants: dict, kind: str) -> dict[str, list[float]]:
    """n rounds of the lockstep run without, then with each variant, alternating; each
    variant's cost against the run without of its own round [%]."""
    costs: dict[str, list[float]] = {name: [] for name in variants}
    for _ in range(n):
        a = without()
        line = f"[{kind:6}] lockstep {a:5.0f} steps/s"
        for name, with_ in variants.items():
            b = with_()
            costs[name].append(100 * (1 - b / a))
            line += f"; with {name} {b:5.0f} steps/s -> costs {costs[name][-1]:.1f}%"
        print(line, flush=True)
    return costs


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--rt-seconds", type=float, default=10.0)
    ap.add_argument("--pings", type=int, default=2000)
    ap.add_argument("--only-viz", action="store_true", help="only the ftc_viz cost")
    ap.add_argument("--only-record", action="store_true", help="only the ftc_record cost")
    ap.add_argument("--composed", action="store_true",
                    help="--only-record: the nodes composed into one process (ftc_compose)")
    ap.add_argument("--pairs", type=int, default=5,
                    help="--only-record / --only-viz: alternating pairs (the median is printed)")
    # the measurements run alone, each in N rounds
    for flag, text in (
            ("--only-hops", "the lockstep protocol (three hops vs two) against the "
             "three-process ring, alternating"),
            ("--only-path", "where a lockstep step goes (a run recorded from inside the sim, "
             "its log times), after a ring"),
            ("--only-latency", "the lockstep rate and the ring with and without "
             "/dev/cpu_dma_latency held at 0 (FTC_RT=latency), alternating"),
            ("--only-placement", "the lockstep rate with the sim and the supervisor on CPU 0 "
             "and the controller on CPU 1 against no pinning, after a ring"),
            ("--only-compose", "the lockstep rate of the three node processes against the "
             "nodes composed (ftc_compose: sim + supervisor beside a controller process, sim + "
             "controller beside a supervisor process, all three in one), with each layout's "
             "CPU by thread, after a ring, the order rotating")):
        ap.add_argument(flag, type=int, default=0, metavar="N", help=f"only {text}; N rounds")
    ap.add_argument("--rt-only", nargs="*", default=[], metavar="FTC_RT",
                    help="with --only-rt: just these settings ('' = default), in order")
    ap.add_argument("--only-tick", type=int, default=0, metavar="N",
                    help="only realtime 100 Hz: the machine's floor (a bare rclpy timer "
                    "publishing), then the sim with the step integrated at the tick and when "
                    "its command arrives (sim.early_step); N rounds of --rt-seconds each")
    ap.add_argument("--rate", type=float, default=100.0,
                    help="--only-tick's rate [Hz] (1000: the floor and the sim at 1 kHz)")
    ap.add_argument("--only-rt", action="store_true",
                    help="only realtime 100 Hz under each FTC_RT setting, side by side")
    args = ap.parse_args()
    from ftc_ros.dds_env import watcher_env
    watcher_env(os.environ)                        # loopback only, as the nodes
    from ftc_ros.procs import ros_env
    from ros_graph import fresh_domain_id
    import tempfile
    tmp = tempfile.mkdtemp(prefix="ftc_bench_")
    from ftc_ros.runtime import DEFAULT_EXECUTOR
    node_kind = os.environ.get("FTC_EXECUTOR", DEFAULT_EXECUTOR)   # what the nodes run
    rows = {}
    if args.only_rt:
        os.environ["FTC_QOS_EVENTS"] = "0"
        os.environ["FTC_EXECUTOR"] = node_kind
        settings = (("default", ""), ("gc", "gc"), ("mlock", "mlock"), ("fifo", "fifo"),
                    ("cpu:1", "cpu:1"), ("latency", "latency"),
                    ("fifo,gc,mlock", "fifo,gc,mlock"), ("fifo,gc,latency", "fifo,gc,latency"),
                    ("default again", ""))
        if args.rt_only:
            settings = tuple((s_, s_) for s_ in args.rt_only)
        for label, spec in settings:
            os.environ["FTC_RT"] = spec
            r = realtime(tmp, 0.01, args.rt_seconds)
            n = float(r["step"] or 0) or args.rt_seconds * 100
            late = float(r["late"] or 0)
            print(f"FTC_RT={label:14} 100 Hz {args.rt_seconds:.0f} s: late steps "
                  f"{late:.0f} ({100 * late / n:.2f} %), inter-arrival p50 {r['p50']:.2f} ms "
                  f"p99 {r['p99']:.2f} ms max {r['max']:.1f} ms (as the sim published: p99 "
                  f"{r['sim_p99']:.2f} ms, max {r['sim_max']:.1f} ms)", flush=True)
        os.environ["FTC_RT"] = ""
        return
    if args.only_tick:
        # what a realtime tick does, side by side with the machine's floor: the step
        # integrated at the tick (the default) and when its command arrives (sim.early_step)
        os.environ["FTC_QOS_EVENTS"] = "0"
        variants = {"at the tick": {"sim.early_step": False},
                    "early": {"sim.early_step": True}}
        got: dict[str, list[dict]] = {name: [] for name in ("floor", *variants)}
        names = list(variants)
        h = 1.0 / args.rate
        hz = f"{args.rate:g} Hz"
        for i in range(args.only_tick):
            r = rt_floor(tmp, ros_env(fresh_domain_id()), h, args.rt_seconds, node_kind)
            got["floor"].append(r)
            print(f"{'floor (a bare timer)':18} {hz} {args.rt_seconds:.0f} s: rate {r['rate']:.0f} "
                  f"Hz, gaps > 1.5 periods "
                  f"{r['late_pc']:.2f} %, inter-arrival p99 {r['p99']:.2f} ms max {r['max']:.1f} ms; "
                  f"the message out after its tick's time p50 {r['delay_p50']:.2f} p99 "
                  f"{r['delay_p99']:.2f} ms", flush=True)
            for name in (names if i % 2 == 0 else names[::-1]):    # each goes first in turn
                r = realtime(tmp, h, args.rt_seconds, variants[name])
                r["late_pc"] = 100 * float(r["late"] or 0) / (float(r["step"] or 0) or 1)
                got[name].append(r)
                print(f"{name:18} {hz} {args.rt_seconds:.0f} s: rate {r['rate']:.0f} Hz, late steps {r['late_pc']:.2f} %, "
                      f"inter-arrival p99 {r['p99']:.2f} ms max {r['max']:.1f} ms (as the sim "
                      f"published: p99 {r['sim_p99']:.2f} ms, max {r['sim_max']:.1f} ms); the "
                      f"state out after its time p50 {r['delay_p50']:.2f} p99 {r['delay_p99']:.2f} ms "
                      "(the sim's own, last 10 s)", flush=True)
        for name, rs in got.items():
            med = {key: float(np.median([r.get(key, np.nan) for r in rs]))
                   for key in ("late_pc", "p99", "sim_p99", "delay_p50", "delay_p99")}
            over = np.median([r["p99"] - f["p99"] for r, f in zip(rs, got["floor"])])
            print(f"medians of {args.only_tick}, {name:18}: late steps {med['late_pc']:.2f} %, p99 "
                  f"{med['p99']:.2f} ms (as published {med['sim_p99']:.2f} ms; {over:+.2f} ms over "
                  f"the floor of its round); state out after its time p50 {med['delay_p50']:.2f} "
                  f"p99 {med['delay_p99']:.2f} ms; rate {np.median([r['rate'] for r in rs]):.0f} Hz "
                  "(100 Hz goal: <= 0.1 % late, p99 <= 11 ms)")
        return
    if args.only_hops:
        # the lockstep protocol against its floor, alternating (the machine drifts)
        os.environ["FTC_QOS_EVENTS"] = "0"
        rings, threes, twos = [], [], []
        for _ in range(args.only_hops):
            rings.append(ring(ros_env(fresh_domain_id()), args.pings, node_kind, hops=3))
            threes.append(lockstep(tmp, args.steps, "", node_kind,
                                   extra={"control.wait_for_verdict": True}))
            twos.append(lockstep(tmp, args.steps, "", node_kind))
            print(f"[{node_kind}] ring A->B->C->A {rings[-1]:5.0f} cycles/s; lockstep three "
                  f"hops {threes[-1]:4.0f} steps/s, two hops {twos[-1]:4.0f} steps/s (steady, "
                  f"from step 10; the start cost {START_S[-2]:.2f} / {START_S[-1]:.2f} s more)",
                  flush=True)
            for label, cpu in (("three hops", NODE_CPU[-2]), ("two hops", NODE_CPU[-1])):
                print(f"    CPU per step, {label}: " + ", ".join(
                    f"{n} {ms:.2f} ms" for n, ms in cpu.items())
                    + f" (sum {sum(cpu.values()):.2f} ms)", flush=True)
        r3, l3, l2 = (float(np.median(x)) for x in (rings, threes, twos))
        print(f"medians of {args.only_hops}: ring {r3:.0f} cycles/s; lockstep three hops "
              f"{l3:.0f} steps/s ({l3 / r3:.2f} of the ring), two hops {l2:.0f} steps/s "
              f"({l2 / r3:.2f} of the ring, goal >= 0.70; {l2 / l3:.2f}x three hops)")
        return
    if args.only_latency:
        # the same ring and lockstep run with idle CPUs halting (the default) and polling
        # (the request held by this process: it is machine-wide, so the ring and all the
        # nodes see it), alternating which goes first
        from ftc_ros import rt
        if not os.access(rt.CPU_DMA_LATENCY, os.W_OK):
            print(f"--only-latency: {rt.CPU_DMA_LATENCY} is not writable here (needs root)")
            return
        os.environ["FTC_QOS_EVENTS"] = "0"
        got = {"default": [], "latency": []}
        for i in range(args.only_latency):
            for setting in (("default", "latency") if i % 2 == 0 else ("latency", "default")):
                if setting == "latency":
                    rt.hold_latency(0)
                try:
                    r3 = ring(ros_env(fresh_domain_id()), args.pings, node_kind, hops=3)
                    rate = lockstep(tmp, args.steps, "", node_kind)
                finally:
                    rt.release_latency()
                got[setting].append((r3, rate))
                print(f"[{node_kind}] {setting:7}: ring {r3:5.0f} cycles/s, lockstep "
                      f"{rate:4.0f} steps/s ({rate / r3:.2f} of the ring)", flush=True)
        for setting, rows in got.items():
            r3, ls = (float(np.median([r[j] for r in rows])) for j in (0, 1))
            ratios = ", ".join(f"{b / a:.2f}" for a, b in rows)
            print(f"medians of {args.only_latency}, {setting}: ring {r3:.0f} cycles/s, lockstep "
                  f"{ls:.0f} steps/s ({ls / r3:.2f} of the ring, goal >= 0.70; rounds {ratios})")
        gain = [b[1] / a[1] for a, b in zip(got["default"], got["latency"])]
        print("lockstep with latency held vs default, per round: "
              + ", ".join(f"{x:.2f}x" for x in gain) + f" (median {np.median(gain):.2f}x)")
        return
    if args.only_compose:
        # rclpy has no component container: ftc_compose spins the nodes on one executor
        os.environ["FTC_QOS_EVENTS"] = "0"
        from ftc_ros.procs import executable
        comp = executable("ftc_compose")
        layouts = {"three processes": None,
                   "sim+supervisor | controller": ((comp, "ftc_sim", "sim", "supervisor"),
                                                   ("ftc_controller_node", "ftc_controller")),
                   # the critical path (the sim's step, the controller's answer) in one process
                   "sim+controller | supervisor": ((comp, "ftc_sim", "sim", "controller"),
                                                   ("ftc_supervisor_node", "ftc_supervisor")),
                   "one process": ((comp, "ftc_sim"),)}
        names = list(layouts)
        rows = []
        for i in range(args.only_compose):
            r3 = ring(ros_env(fresh_domain_id()), args.pings, node_kind, hops=3)
            got, cpu, thr = {}, {}, {}
            for name in names[i % len(names):] + names[:i % len(names)]:
                got[name] = lockstep(tmp, args.steps, "", node_kind, which=layouts[name])
                cpu[name] = sum(NODE_CPU[-1].values())
                thr[name] = THREAD_CPU[-1]
            rows.append((r3, got))
            # the main threads' user time: the nodes' Python (and rclpy's), where a process
            # boundary shows as the same work taking longer
            print(f"[{node_kind}] ring {r3:5.0f} cycles/s; " + "; ".join(
                f"{n} {got[n]:4.0f} steps/s ({got[n] / r3:.2f} of the ring, CPU "
                f"{cpu[n]:.2f} ms a step: main threads user {thr[n]['main_user']:.2f} sys "
                f"{thr[n]['main_sys']:.2f}, the others {thr[n]['others']:.2f})" for n in names),
                flush=True)
        print(f"medians of {args.only_compose} (goal >= 0.70 of the ring): " + "; ".join(
            f"{n} {np.median([g[n] / r for r, g in rows]):.2f} of the ring, "
            f"{np.median([g[n] / g[names[0]] for _, g in rows]):.2f}x three processes "
            f"({min(g[n] / g[names[0]] for _, g in rows):.2f}-"
            f"{max(g[n] / g[names[0]] for _, g in rows):.2f})" for n in names))
        return
    if args.only_placement:
        # the critical path is the sim's step and the controller's answer in series; the
        # supervisor judges while the sim waits: give the controller a core of its own
        os.environ["FTC_QOS_EVENTS"] = "0"
        split = {"ftc_sim": {0}, "ftc_supervisor": {0}, "ftc_controller": {1}}
        rows = []
        for i in range(args.only_placement):
            r3 = ring(ros_env(fresh_domain_id()), args.pings, node_kind, hops=3)
            got = {}
            for name in (("free", "split") if i % 2 == 0 else ("split", "free")):
                got[name] = lockstep(tmp, args.steps, "", node_kind,
                                     placement=split if name == "split" else None)
            rows.append((r3, got["free"], got["split"]))
            print(f"[{node_kind}] ring {r3:5.0f} cycles/s; lockstep unpinned {got['free']:4.0f} "
                  f"steps/s ({got['free'] / r3:.2f} of the ring), sim + supervisor on CPU 0 and "
                  f"the controller on CPU 1 {got['split']:4.0f} ({got['split'] / r3:.2f}; "
                  f"{got['split'] / got['free']:.2f}x)", flush=True)
        gain = [c / b for _, b, c in rows]
        print(f"medians of {args.only_placement}: unpinned "
              f"{np.median([b / a for a, b, _ in rows]):.2f} of the ring, pinned "
              f"{np.median([c / a for a, _, c in rows]):.2f} (goal >= 0.70); pinned vs unpinned "
              f"{np.median(gain):.2f}x ({min(gain):.2f}-{max(gain):.2f})")
        return
    if args.only_path:
        # a ring, then a lockstep run recorded from inside the sim, alternating
        os.environ["FTC_QOS_EVENTS"] = "0"
        rows = []
        for _ in range(args.only_path):
            r3 = ring(ros_env(fresh_domain_id()), args.pings, node_kind, hops=3)
            rate = lockstep(tmp, args.steps, "sim", node_kind)
            b = step_breakdown(LAST_BAG[-1])
            hop = 1e6 / r3 / 3
            rows.append((r3, rate, b, hop))
            # the same without the supervisor's process (nothing else answers the state on
            # the other core): what sharing two cores among three nodes costs the controller
            rate2 = lockstep(tmp, args.steps, "sim", node_kind,
                             extra={"sim.wait_for_supervisor": False,
                                    "sim.expected_subscribers": 1},
                             which=(("ftc_sim_node", "ftc_sim"),
                                    ("ftc_controller_node", "ftc_controller")))
            b2 = step_breakdown(LAST_BAG[-1], verdicts=False)
            rows[-1] += (rate2, b2)
            print(f"[{node_kind}] ring {r3:5.0f} cycles/s (a hop {hop:4.0f} us); lockstep "
                  f"{rate:4.0f} steps/s ({rate / r3:.2f} of the ring); a step {b['step']:5.0f} us "
                  f"= the sim's part {b['sim']:4.0f} (the later answer in -> the next state out) "
                  f"+ the later answer {b['later']:5.0f} (controller round trip "
                  f"{b['controller']:5.0f}, supervisor {b['supervisor']:5.0f}; the command the "
                  f"later one in {b['command_last']:.0%} of steps); two hops of the ring "
                  f"{2 * hop:4.0f} us; without the supervisor: {rate2:4.0f} steps/s "
                  f"({rate2 / r3:.2f}), a step {b2['step']:5.0f} us, the sim's part "
                  f"{b2['sim']:4.0f}, the controller round trip {b2['controller']:5.0f}", flush=True)
        med = lambda i, key=None: float(np.median([r[i] if key is None else r[i][key] for r in rows]))  # noqa: E731
        print(f"medians of {args.only_path}: ring {med(0):.0f} cycles/s, lockstep {med(1):.0f} "
              f"steps/s ({med(1) / med(0):.2f} of the ring, goal >= 0.70); a step "
              f"{med(2, 'step'):.0f} us: the sim {med(2, 'sim'):.0f}, the later answer "
              f"{med(2, 'later'):.0f} (controller {med(2, 'controller'):.0f}, supervisor "
              f"{med(2, 'supervisor'):.0f}); two hops of the ring {2 * med(3):.0f} us; "
              f"without the supervisor {med(4):.0f} steps/s ({med(4) / med(0):.2f}), the "
              f"controller round trip {med(5, 'controller'):.0f} us")
        return
    if args.only_record or args.only_viz:
        os.environ["FTC_QOS_EVENTS"] = "0"
        if args.only_record:
            # the recorder composed into the sim (sim.record) and ftc_record in a process
            # of its own, each against the run without, in the same rounds
            # --composed: the nodes in one process (ftc_compose), CPU-bound on one core, so
            # the rate follows the work and the recorder's cost shows as CPU per step
            from ftc_ros.procs import executable
            which = ((executable("ftc_compose"), "ftc_sim"),) if args.composed else None
            costs = compared_costs(
                args.pairs, lambda: lockstep(tmp, args.steps, "", node_kind, which=which),
                {"sim.record": lambda: lockstep(tmp, args.steps, "sim", node_kind, which=which),
                 "ftc_record": lambda: lockstep(tmp, args.steps, "process", node_kind,
                                                which=which)},
                node_kind)
            for name, c in costs.items():
                print(f"{name} cost, median of {args.pairs} rounds: {np.median(c):.1f}% "
                      f"(goal <= 5%; each round: {', '.join(f'{x:.1f}' for x in c)})")
            print(f"ftc_record itself used {np.median(REC_CPU) * 100:.1f}% of one core (median)")
            # the sim's own CPU per step (/proc), less noisy than the rates: what the
            # composed recorder adds to the process on the step's path
            # (nan: a run whose last report the monitor missed; left out)
            sim_ms = [float(np.nanmedian([c["ftc_sim"] for c in NODE_CPU[i::3]])) for i in range(3)]
            all_ms = [float(np.nanmedian([sum(c.values()) for c in NODE_CPU[i::3]])) for i in range(3)]
            print(f"{'the composed process' if args.composed else 'ftc_sim'} CPU per step (median): without {sim_ms[0]:.3f} ms, with sim.record "
                  f"{sim_ms[1]:.3f} ms ({sim_ms[1] - sim_ms[0]:+.3f}), with ftc_record "
                  f"{sim_ms[2]:.3f} ms; every process's together: {all_ms[0]:.3f} ms, "
                  f"{all_ms[1]:.3f} ms ({all_ms[1] - all_ms[0]:+.3f}), {all_ms[2]:.3f} ms "
                  f"({all_ms[2] - all_ms[0]:+.3f})")
            return
        costs = paired_costs(args.pairs, lambda: lockstep(tmp, args.steps, "", node_kind),
                             lambda: lockstep_with_viz(tmp, args.steps, node_kind),
                             node_kind, "ftc_viz + a Foxglove client")
        print(f"ftc_viz cost, median of {args.pairs} pairs: {np.median(costs):.1f}% (goal <= 5%); "
              f"ftc_viz itself used {np.median(VIZ_CPU) * 100:.1f}% of one core (median)")
        return
    # (executor, rclpy's per-endpoint QoS event handlers kept?): rclpy's defaults first
    for kind, qos_events in (("single", True), ("single", False), ("events", False)):
        os.environ["FTC_QOS_EVENTS"] = "1" if qos_events else "0"
        pong = ring(ros_env(fresh_domain_id()), args.pings, kind, hops=2)
        ring3 = ring(ros_env(fresh_domain_id()), args.pings, kind, hops=3)
        ls3 = lockstep(tmp, args.steps, record="", kind=kind,
                       extra={"control.wait_for_verdict": True})
        ls = lockstep(tmp, args.steps, record="", kind=kind)
        name = f"{kind}{' +qos-events' if qos_events else ''}"
        rows[name] = (ring3, ls)
        print(f"[{name:18}] rclpy ping-pong (2 processes) {pong:6.0f} round trips/s, ring "
              f"A->B->C->A {ring3:6.0f} cycles/s; lockstep 3 nodes: three hops a step "
              f"{ls3:5.0f} steps/s, two hops {ls:5.0f} steps/s ({ls / ls3:.2f}x) -> "
              f"{ls / ring3:.2f} of the ring (goal >= 0.70)", flush=True)
    base = rows["single +qos-events"][1]
    print("lockstep vs rclpy's defaults (single +qos-events): "
          + ", ".join(f"{k} {v[1] / base:.2f}x" for k, v in rows.items() if k != "single +qos-events"))
    os.environ["FTC_QOS_EVENTS"] = "0"
    kind = node_kind
    costs = paired_costs(3, lambda: lockstep(tmp, args.steps, "", kind),
                         lambda: lockstep(tmp, args.steps, "process", kind), kind, "ftc_record")
    print(f"recorder cost, median of 3 pairs: {np.median(costs):.1f}% (goal <= 5%)")
    os.environ["FTC_EXECUTOR"] = kind
    for period in (0.01, 0.001):
        r = realtime(tmp, period, args.rt_seconds)
        print(f"realtime {1 / period:5.0f} Hz for {args.rt_seconds:.0f} s: {r['rate']:7.1f} states/s, "
              f"inter-arrival p50 {r['p50']:.2f} ms p99 {r['p99']:.2f} ms max {r['max']:.1f} ms, "
              f"late steps {r['late']}, stale steps {r['stale']}")


if __name__ == "__main__":
    main()
