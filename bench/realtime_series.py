"""A series of realtime runs of the three nodes, each judged as a user judges it.

Per run: the failures the supervisor reported (a false one is any but the injected joint's
free-swinging failure), the detection delay, parked (issue #17: over the last 3 s, on the
plant's true state), and what the loop lost -- the controller's periods without a command,
the plant's steps run on an older state's answer (held_steps), late decisions -- and each
node's CPU share (its worker processes included).  ``--busy N`` keeps N cores busy with
shell loops for the whole series; ``--latency`` also times, at this monitor, each state's
answer (the state's arrival to its stamped command's): the delay the controller's Smith
predictor and the supervisor's spread must cover.

Usage: python bench/realtime_series.py [--runs 5] [--stack] [--set key=value ...]
       [--busy 1] [--compose] [--config config/paper_puma600.yaml] [--keep-logs DIR]
       [--latency]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "tests"))
CONFIG = os.path.join(HERE, "..", "config", "paper_puma600.yaml")

STACK = {"sim.mode": "realtime", "sim.interface": "ros2_control",
         "interface.commands": "ros2_control", "interface.safe_stop": "hold",
         # the stack applies the answer to the state before: one period late
         "control.command_delay": 1}
OWN = {"sim.mode": "realtime"}
STALLED_PERIODS = 10    # --keep-logs also keeps a run whose controller lost this many periods


def parse_value(text: str):
    import yaml
    return yaml.safe_load(text)


def cpu_seconds(pid: int) -> float:
    """User + system CPU of a process and of every process below it (a node's re-plan
    worker and its fork server) [s]; 0 for one that is gone."""
    tick = os.sysconf("SC_CLK_TCK")
    children: dict[int, list[int]] = {}
    stats: dict[int, float] = {}
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            with open(f"/proc/{d}/stat") as fh:
                f = fh.read().rpartition(")")[2].split()
        except OSError:
            continue
        children.setdefault(int(f[1]), []).append(int(d))    # f[1]: ppid
        stats[int(d)] = (int(f[11]) + int(f[12])) / tick      # utime + stime
    todo, total = [pid], 0.0
    while todo:
        p = todo.pop()
        total += stats.get(p, 0.0)
        todo.extend(children.get(p, ()))
    return total


def latencies(states: list, cmds: list, h: float) -> dict:
    """Percentiles [ms] of each state's answer time: from the state's arrival here to the
    arrival of the command stamped with it (the first of each)."""
    first_state: dict[int, float] = {}
    for wall, t in states:
        first_state.setdefault(round(t / h), wall)
    first_cmd: dict[int, float] = {}
    for wall, t in cmds:
        first_cmd.setdefault(round(t / h), wall)
    lat = np.array([first_cmd[k] - w for k, w in first_state.items() if k in first_cmd])
    if lat.size == 0:
        return {}
    ms = lat * 1e3
    return {"n": int(ms.size), "p50": float(np.median(ms)), "p90": float(np.percentile(ms, 90)),
            "p99": float(np.percentile(ms, 99)), "max": float(ms.max()),
            "over_1_period": float(np.mean(ms > h * 1e3))}


def one_run(config: str, over: dict, timeout: float, compose: bool = False,
            keep_logs: str | None = None, latency: bool = False, sim_time: bool = True) -> dict:
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    from ftc_core.build import joint_names, plant_robot
    from ftc_core.params import load
    from ftc_core.results import Trajectory, parked
    from ftc_ros.mapping import joint_state_from_msg
    from ros_graph import Graph

    p = load(config).updated(over)
    names = joint_names(p)
    with tempfile.TemporaryDirectory() as tmp:
        if keep_logs:        # and the run's bag, to replay what the supervisor read
            over = {**over, "sim.record": os.path.join(tmp, "run.mcap")}
        # only what the judgement needs: at 500 Hz a monitor of every stream took 0.4 core
        stack = p["sim.interface"] == "ros2_control"
        which = ((("ftc_compose", "ftc_sim", "sim", "supervisor"),
                  ("ftc_controller_node", "ftc_controller")) if compose else None)
        g = Graph(tmp, over, config=config, which=which, sim_time=sim_time,
                  streams=("fault", "diag") if stack else ("fault", "diag", "state"))
        truth: list = []      # raw: parsed after the run
        if stack:         # (ftc_sim's own mode publishes it with noisy sensors only)
            g.mon.node.create_subscription(
                JointState, "/ftc/sim/ground_truth", truth.append,
                QoSProfile(depth=20000, reliability=ReliabilityPolicy.RELIABLE,
                           durability=DurabilityPolicy.TRANSIENT_LOCAL))
        arrivals: dict = {"state": [], "cmd": []}
        if latency:
            from ftc_ros import qos

            def arrived(kind):
                return lambda m: arrivals[kind].append(
                    (time.monotonic(), m.header.stamp.sec + m.header.stamp.nanosec * 1e-9))
            g.mon.node.create_subscription(JointState, qos.TOPIC_STATE, arrived("state"),
                                           qos.BROADCASTER_STATE if stack else qos.STATE)
            g.mon.node.create_subscription(JointState, qos.TOPIC_COMMAND, arrived("cmd"),
                                           qos.COMMAND)
        ctl: dict = {}
        sim: dict = {}
        wall0 = time.monotonic()
        cpu0 = {name: cpu_seconds(proc.pid) for name, proc in g.procs.items()}

        def finished():
            # every key's newest value (a node's last report at shutdown has fewer)
            ctl.update(g.mon.diag.get("ftc_controller", {}))
            sim.update(g.mon.diag.get("ftc_sim", {}))
            return sim.get("finished") == "True"
        try:
            done = g.mon.spin_until(finished, timeout)
            g.mon.spin_until(lambda: finished() and False, 1.0)
        finally:
            wall = time.monotonic() - wall0
            cpu = {name: round((cpu_seconds(proc.pid) - cpu0[name]) / wall, 2)
                   for name, proc in g.procs.items()}
            codes = g.close()
        joint, t_fault = int(p["fault.joint"]) - 1, float(p["fault.time"])
        faults = [(names[d.joint], d.mode, d.time) for d in g.mon.faults]
        false = [f for f in faults if (f[0], f[1]) != (names[joint], "free_swinging")]
        stalled = int(ctl.get("periods_without_command") or 0) >= STALLED_PERIODS
        if not done or false:
            print(g.logs()[-4000:])       # (what the nodes said: the run's tmp dir goes)
        hit = [f[2] for f in faults if f not in false]
        out = {"finished": done, "exit": sorted(set(codes.values())), "faults": faults,
               "false": len(false), "detected_after_ms":
               (min(hit) - t_fault) * 1e3 if hit else None,
               "without_command": ctl.get("periods_without_command"),
               "decisions_late": ctl.get("decisions_late"),
               "decision_lead": ctl.get("decision_lead"),
               "held_steps": sim.get("held_steps"), "late_steps": sim.get("late_steps"),
               "phase": ctl.get("phase"), "note": ctl.get("phase2_note", ""), "parked": None,
               "qB_off": None, "cpu": cpu,
               "latency_ms": latencies(arrivals["state"], arrivals["cmd"], p["control.period"])}
        rows = {}
        for m in truth:         # (a stack's clock re-based on the run's: sim.stamp_offset)
            t, q, v, _ = joint_state_from_msg(m, names)
            rows[round(t - p["sim.stamp_offset"], 6)] = (q, v)
        if not rows:      # noiseless sensors: the states are the truth
            rows = {t: (s[1], s[2]) for t, s in g.mon.states.items()}
        if ctl.get("q_desired") and rows:
            ts = np.array(sorted(rows))
            q = np.array([rows[t][0] for t in ts])
            v = np.array([rows[t][1] for t in ts])
            qd = np.array([float(x) for x in ctl["q_desired"].strip("[]").split(",")])
            act = np.array([j for j in range(len(names)) if j != joint])
            pk = parked(plant_robot(p), Trajectory(ts, q, v, q, q, q, []), qd, joint, act,
                        np.array(p["scenario.p_desired"]))
            out["parked"] = bool(pk["ok"])
            out["qB_off"] = pk["qB_max"]
        if keep_logs and (not done or false or stalled or not out["parked"]):
            import shutil
            shutil.copytree(tmp, os.path.join(keep_logs, os.path.basename(tmp)))
            print(f"logs kept in {keep_logs}/{os.path.basename(tmp)}")
        return out


def fmt(d: dict) -> str:
    return ", ".join(f"{k} {v:.3g}" for k, v in d.items())


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--stack", action="store_true", help="ftc_sim as a ros2_control stack")
    ap.add_argument("--config", default=CONFIG)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--busy", type=int, default=0, help="cores kept busy meanwhile")
    ap.add_argument("--timeout", type=float, default=150.0)
    ap.add_argument("--keep-logs", metavar="DIR",
                    help="record each run (sim.record) and copy a run with a false "
                    "failure, a controller stall or not parked here: its whole logs and its bag")
    ap.add_argument("--compose", action="store_true",
                    help="the sim and the supervisor in one process (ftc_compose)")
    ap.add_argument("--wall-clock", action="store_true",
                    help="ftc's controller and supervisor without use_sim_time (no /clock read)")
    ap.add_argument("--latency", action="store_true",
                    help="time each state's answer at the monitor (two more 1-per-period "
                    "streams on the machine)")
    a = ap.parse_args()
    from ftc_ros.dds_env import watcher_env
    watcher_env(os.environ)     # loopback only; a domain of its own, +1 per run (ros_graph)
    os.environ.setdefault("AMENT_PREFIX_PATH", os.path.dirname(os.path.dirname(sys.executable)))
    over = dict(STACK if a.stack else OWN)
    for kv in a.set:
        k, _, v = kv.partition("=")
        over[k] = parse_value(v)
    busy = [subprocess.Popen(["sh", "-c", "while :; do :; done"]) for _ in range(a.busy)]
    runs = []
    try:
        for i in range(a.runs):
            r = one_run(a.config, over, a.timeout, a.compose, a.keep_logs, a.latency,
                        not a.wall_clock)
            runs.append(r)
            print(f"run {i + 1}: parked {r['parked']} false {r['false']} detected after "
                  f"{r['detected_after_ms']} ms, without command {r['without_command']}, "
                  f"held steps {r['held_steps']}, late decisions {r['decisions_late']} "
                  f"(lead {r['decision_lead']}), {r['phase']}; faults {r['faults']}; "
                  f"|q_B - q_B^d| max over the last 3 s {r['qB_off']}; {r['note']}; "
                  f"CPU (cores) {r['cpu']}"
                  + (f"; answer latency [ms] {fmt(r['latency_ms'])}" if a.latency else ""),
                  flush=True)
    finally:
        for b in busy:
            b.kill()
    n = len(runs)
    print(f"{'stack' if a.stack else 'ftc_sim'} {over}, busy {a.busy}: parked "
          f"{sum(bool(r['parked']) for r in runs)}/{n}, runs with a false failure "
          f"{sum(r['false'] > 0 for r in runs)}/{n}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
