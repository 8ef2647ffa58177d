"""``ftc_demo``: start the three nodes as processes, run the scenario over DDS, report.

No launch package: a small process runner.  Every process gets
ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and this run's ROS_DOMAIN_ID.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time
import types

import numpy as np

NODES = (("ftc_sim_node", "ftc_sim"), ("ftc_supervisor_node", "ftc_supervisor"),
         ("ftc_controller_node", "ftc_controller"))


def ros_env(domain_id: int | None = None) -> dict[str, str]:
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.setdefault("FASTDDS_BUILTIN_TRANSPORTS", "UDPv4")   # see runtime.dds_defaults
    env["ROS_DOMAIN_ID"] = str(domain_id if domain_id is not None else random.randint(1, 100))
    prefix = os.path.dirname(os.path.dirname(sys.executable))
    env.setdefault("AMENT_PREFIX_PATH", prefix)
    env.setdefault("PYTHONUNBUFFERED", "1")
    return env


def executable(name: str) -> str:
    here = os.path.join(os.path.dirname(sys.executable), name)
    if os.path.exists(here):
        return here
    found = shutil.which(name)
    if not found:
        raise FileNotFoundError(f"{name} not found next to {sys.executable} or on PATH")
    return found


def ros_args(params_file: str, overrides: dict | None = None, sim_time: bool = False) -> list[str]:
    args = ["--ros-args", "--params-file", params_file]
    for k, v in (overrides or {}).items():
        if isinstance(v, bool):
            v = str(v).lower()
        elif isinstance(v, (list, tuple)):
            v = "[" + ",".join(repr(float(x)) for x in v) + "]"
        args += ["-p", f"{k}:={v}"]
    if sim_time:
        args += ["-p", "use_sim_time:=true"]
    return args


def start_nodes(params_file: str, env: dict, overrides: dict | None = None,
                log_dir: str | None = None, which=NODES) -> dict[str, subprocess.Popen]:
    procs = {}
    for exe, short in which:
        out = open(os.path.join(log_dir, f"{short}.log"), "w") if log_dir else subprocess.DEVNULL
        cmd = [executable(exe)] + ros_args(params_file, overrides, sim_time=short != "ftc_sim")
        procs[short] = subprocess.Popen(cmd, env=env, stdout=out, stderr=subprocess.STDOUT)
    return procs


def stop_nodes(procs: dict[str, subprocess.Popen], timeout: float = 10.0) -> dict[str, int]:
    for p in procs.values():
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    codes = {}
    deadline = time.monotonic() + timeout
    for name, p in procs.items():
        try:
            codes[name] = p.wait(max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            p.kill()
            codes[name] = p.wait()
    return codes


class Collector:
    """The streams a report needs, fed from live subscriptions or from a bag."""

    def __init__(self) -> None:
        self.states: dict[float, tuple] = {}
        self.cmds: dict[float, np.ndarray] = {}
        self.faults: list[tuple] = []
        self.diag: dict[str, dict[str, str]] = {}
        self.events: list[tuple[float, str]] = []
        self.timeline: list[tuple[float, str, str]] = []
        self.messages: dict[str, list[str]] = {}      # each node's /diagnostics messages

        self.dropped = 0

    def on_state(self, msg) -> None:
        from .mapping import MessageError, joint_state_from_msg
        try:
            t, q, v, e = joint_state_from_msg(msg)
        except MessageError:
            self.dropped += 1
            return
        self.states[round(t, 6)] = (t, q, v, e)

    def on_cmd(self, msg) -> None:
        from .mapping import MessageError, effort_command_from_msg
        try:
            t, tau = effort_command_from_msg(msg)
        except MessageError:
            self.dropped += 1
            return
        self.cmds[round(t, 6)] = tau

    def on_fault(self, msg) -> None:
        from .mapping import MessageError, fault_from_msg
        try:
            f = fault_from_msg(msg)
        except MessageError:
            self.dropped += 1
            return
        if not any(f[0] == g[0] and f[2] == g[2] for g in self.faults):
            self.faults.append(f)
            self.timeline.append((f[2], "fault", msg.message))

    def on_diag(self, msg) -> None:
        from .mapping import time_from_msg
        t = time_from_msg(msg.header.stamp)
        for st in msg.status:
            vals = {kv.key: kv.value for kv in st.values}
            old = self.diag.get(st.name, {})
            self.diag[st.name] = vals
            msgs = self.messages.setdefault(st.name, [])
            if not msgs or msgs[-1] != st.message:
                msgs.append(st.message)
                del msgs[:-500]
            if st.name == "ftc_controller" and vals.get("phase") != old.get("phase"):
                self.events.append((t, vals.get("phase")))
                self.timeline.append((t, "phase", vals.get("phase", "")))
            if st.name == "ftc_supervisor" and vals.get("replan") and vals.get("replan") != old.get("replan"):
                self.timeline.append((t, "replan", vals["replan"]))

    def last_time(self) -> float:
        return max(self.states) if self.states else -1.0


class Monitor(Collector):
    """An in-process node that records the streams a report needs."""

    def __init__(self, node_name: str = "ftc_monitor", context=None,
                 streams=("state", "cmd", "fault", "diag")) -> None:
        super().__init__()
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile
        from sensor_msgs.msg import JointState

        from . import qos

        self.node = rclpy.create_node(node_name, context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        # an observer must not lose samples when it falls behind: a deep reader history
        # (compatible with the writers' QoS; history depth is the reader's own choice)
        deep = QoSProfile(depth=10000, reliability=qos.STATE.reliability,
                          durability=qos.STATE.durability)
        if "state" in streams:
            self.node.create_subscription(JointState, qos.TOPIC_STATE, self.on_state, deep)
        if "cmd" in streams:
            self.node.create_subscription(JointState, qos.TOPIC_COMMAND, self.on_cmd, deep)
        if "fault" in streams:
            self.node.create_subscription(DiagnosticStatus, qos.TOPIC_FAULT, self.on_fault,
                                          qos.FAULT)
        if "diag" in streams:
            self.node.create_subscription(DiagnosticArray, qos.TOPIC_DIAGNOSTICS, self.on_diag,
                                          deep)

    def spin_until(self, predicate, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.05)
            if predicate():
                return True
        return False

    def close(self) -> None:
        self.executor.remove_node(self.node)
        self.executor.shutdown()
        self.node.destroy_node()


def _floats(text: str) -> np.ndarray:
    return np.array([float(x) for x in text.strip("[]").split(",") if x.strip()])


def summary_from_diagnostics(vals: dict[str, str]):
    """The controller's published state as the attributes build_result reads."""
    from ftc_core.controller import ReplanResult
    from ftc_core.phase2 import Coupling

    def opt(key, conv=float):
        v = vals.get(key, "")
        return conv(v) if v not in ("", "None") else None

    failed = opt("failed_joint", lambda s: int(s.split("_")[1]) - 1)
    nz = opt("driving_joint", lambda s: int(s.split("_")[1]) - 1)
    rr = None
    if "replan_success" in vals:
        coupling = None
        if "a2bar" in vals:
            coupling = Coupling(float(vals["a2bar"]), float(vals["a3bar"]),
                                float(vals.get("m_bb", vals["a3bar"])), float(vals["qB_offset"]),
                                float("nan"), float("nan"))
        rr = ReplanResult(vals["replan_success"] == "True", vals.get("replan_reason", ""),
                          vals.get("replan_message", ""), coupling=coupling)
    qd = _floats(vals["q_desired"]) if "q_desired" in vals else None
    active = np.array([j for j in range(6) if j != failed]) if failed is not None else np.arange(6)
    return types.SimpleNamespace(q_desired=qd, failed=failed, active=active,
                                 t_phase1_end=opt("phase1_end"), nz=nz,
                                 landed_at=opt("landed_at"), cycles=int(vals.get("cycles", 0)),
                                 replan_result=rr, events=[])


def report(p, mon: Monitor, wall: float | None = None) -> dict:
    """result.json of a DDS run, from what the monitor recorded."""
    from ftc_core.detector import Detection
    from ftc_core.robot import Robot
    from ftc_core.scenario import Trajectory, build_result, plant_faults, robot_config

    keys = sorted(mon.states)
    t = np.array([mon.states[k][0] for k in keys])
    q = np.array([mon.states[k][1] for k in keys])
    v = np.array([mon.states[k][2] for k in keys])
    e = np.array([mon.states[k][3] for k in keys])
    tau = np.array([mon.cmds.get(k, np.zeros(6)) for k in keys])
    traj = Trajectory(t, q, v, tau, e, np.zeros_like(q), [])
    summary = summary_from_diagnostics(mon.diag.get("ftc_controller", {}))
    summary.events = mon.events
    det = None
    if mon.faults:
        j, mode, t_d, r = mon.faults[0]
        det = Detection(j, t_d, r, float("nan"), mode)
    res = build_result(p, Robot(robot_config(p, True)), summary, traj, det, plant_faults(p)[0])
    res["transport"] = "dds-lockstep" if p["sim.mode"] == "lockstep" else "dds-realtime"
    sup = mon.diag.get("ftc_supervisor", {})
    res["supervisor_replan"] = sup.get("replan")
    if wall:
        res["wall_time_s"] = wall
        res["real_time_factor"] = float(t[-1] / wall) if len(t) else None
    return res, traj


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="ftc_demo", description=__doc__)
    ap.add_argument("--params-file", required=True)
    ap.add_argument("--out", default="out/demo")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE")
    ap.add_argument("--domain-id", type=int, default=None)
    ap.add_argument("--timeout", type=float, default=600.0, help="wall-clock limit [s]")
    ap.add_argument("--record", metavar="FILE.mcap", help="also record the run with ftc_record")
    args = ap.parse_args(argv)
    from ftc_core.params import ParameterError, load, parse_set
    try:
        p = load(args.params_file, args.set)
        overrides = parse_set(args.set)
    except ParameterError as exc:
        print(f"ftc_demo: error: {exc}", file=sys.stderr)
        return 2
    env = ros_env(args.domain_id)
    os.environ.update({k: env[k] for k in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_DOMAIN_ID",
                                               "FASTDDS_BUILTIN_TRANSPORTS")})
    os.makedirs(args.out, exist_ok=True)
    import rclpy
    from rclpy.executors import ExternalShutdownException
    rclpy.init()
    mon = Monitor()
    # the sim starts only when this monitor (and the recorder) are matched, so no sample is lost
    overrides.setdefault("sim.expected_subscribers", 4 if args.record else 3)
    print(f"ftc_demo: ROS_DOMAIN_ID={env['ROS_DOMAIN_ID']} (loopback only); logs in {args.out}/")
    procs = {}
    if args.record:
        rec_log = open(os.path.join(args.out, "ftc_record.log"), "w")
        procs["ftc_record"] = subprocess.Popen(
            [executable("ftc_record"), "-o", args.record, "--params-file", args.params_file]
            + sum((["--set", s_] for s_ in args.set), []), env=env, stdout=rec_log,
            stderr=subprocess.STDOUT)
    procs.update(start_nodes(args.params_file, env, overrides, log_dir=args.out))
    t_f = p["scenario.t_final"]
    n_final = int(round(t_f / p["control.period"]))
    wall0 = None
    ok = False
    try:
        if mon.spin_until(lambda: len(mon.states) > 0, 60.0):
            wall0 = time.monotonic()
            last_print = 0.0

            def finished():
                nonlocal last_print
                if time.monotonic() - last_print > 1.0 and sys.stderr.isatty():
                    last_print = time.monotonic()
                    print(f"\r  t = {mon.last_time():6.2f} / {t_f:.2f} s", end="",
                          file=sys.stderr, flush=True)
                dead = [n for n, pr in procs.items() if pr.poll() is not None]
                if dead:
                    raise RuntimeError(f"node(s) exited early: {dead}")
                return mon.last_time() >= n_final * p["control.period"] - 1e-9
            ok = mon.spin_until(finished, args.timeout)
            mon.spin_until(lambda: False, 0.3)  # the last diagnostics
        print("", file=sys.stderr)
    except RuntimeError as exc:
        print(f"\nftc_demo: {exc}; see {args.out}/*.log", file=sys.stderr)
    except (KeyboardInterrupt, ExternalShutdownException):
        print("\nftc_demo: interrupted; stopping the nodes", file=sys.stderr)
    finally:
        wall = (time.monotonic() - wall0) if wall0 else None
        codes = stop_nodes(procs)
    if not ok:
        print(f"ftc_demo: the run did not reach t_f (last state {mon.last_time():.2f} s)",
              file=sys.stderr)
        mon.close()
        if rclpy.ok():
            rclpy.shutdown()
        return 1
    source = mon
    if args.record and os.path.exists(args.record):
        # the finalized bag holds every sample (the live monitor may miss the answer to
        # step 0 while its reader is still matching), so the table is computed from it
        from .bag.reader import BagError, read_bag
        from .bag.tools import collect
        try:
            source, _ = collect(read_bag(args.record))
        except BagError as exc:
            print(f"ftc_demo: warning: {exc}; reporting from the live monitor", file=sys.stderr)
    res, traj = report(p, source, wall)
    res["exit_codes"] = codes
    mon.close()
    rclpy.shutdown()
    with open(os.path.join(args.out, "result.json"), "w", encoding="utf-8") as fh:
        json.dump(res, fh, indent=2)
    from ftc_core.cli import result_table
    d = res["fault"]
    extra = {"transport": res["transport"], "bag": args.record or "-",
             "detection delay": f"{d['detection_delay'] * 1e3:.0f} ms" if d.get("detection_delay") is not None else "-",
             "real-time factor": f"{res['real_time_factor']:.1f}x" if res.get("real_time_factor") else "-",
             "node exit codes": str(codes)}
    print(result_table(res, extra))
    print(f"wrote {args.out}/result.json and node logs")
    if args.record:
        print(f"recorded the run to {args.record} (ftc_report {args.record} --out DIR to "
              "report it, ftc_replay to play it back)")
    return 0 if all(c == 0 for c in codes.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
