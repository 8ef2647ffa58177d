"""``ftc_demo``: start the three nodes as processes, run the scenario over DDS, report.

No launch package: a small process runner (:mod:`ftc_ros.procs`).  Every process gets
ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and this run's ROS_DOMAIN_ID.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

from ftc_core import build

from .bag.reader import BagError, read_bag
from .bag.report import collect
from .collect import Monitor, report
from .procs import executable, ros_env, start_nodes, stop_nodes


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="ftc_demo", description=__doc__)
    ap.add_argument("--params-file", required=True)
    ap.add_argument("--out", default="out/demo")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE")
    ap.add_argument("--domain-id", type=int, default=None)
    ap.add_argument("--timeout", type=float, default=600.0, help="wall-clock limit [s]")
    ap.add_argument("--record", metavar="FILE.mcap", help="also record the run to an MCAP bag")
    ap.add_argument("--recorder", choices=("sim", "process"), default="sim",
                    help="with --record: the recorder composed into ftc_sim's process "
                    "(sim.record, default: no fourth process on the step's path) or ftc_record "
                    "in a process of its own")
    ap.add_argument("--compose", action="store_true",
                    help="the three nodes composed into one process (ftc_compose) instead of "
                    "one process each")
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
                                               "FASTRTPS_DEFAULT_PROFILES_FILE")})
    os.makedirs(args.out, exist_ok=True)
    import rclpy
    from rclpy.executors import ExternalShutdownException
    rclpy.init()
    mon = Monitor(names=build.joint_names(p))
    # the sim starts only when this monitor (and the recorder) are matched, so no sample is lost
    own_process = bool(args.record) and args.recorder == "process"
    overrides.setdefault("sim.expected_subscribers", 4 if own_process else 3)
    if args.record and not own_process:
        overrides["sim.record"] = os.path.abspath(args.record)
    print(f"ftc_demo: ROS_DOMAIN_ID={env['ROS_DOMAIN_ID']} (loopback only); logs in {args.out}/")
    procs = {}
    if own_process:
        rec_log = open(os.path.join(args.out, "ftc_record.log"), "w")
        procs["ftc_record"] = subprocess.Popen(
            [executable("ftc_record"), "-o", args.record, "--params-file", args.params_file]
            + sum((["--set", s_] for s_ in args.set), []), env=env, stdout=rec_log,
            stderr=subprocess.STDOUT)
    # (composed, the one process is named after the sim: its log is ftc_sim.log)
    which = {"which": ((executable("ftc_compose"), "ftc_sim"),)} if args.compose else {}
    procs.update(start_nodes(args.params_file, env, overrides, log_dir=args.out, **which))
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
            if ok:
                # every failure the supervisor counts in a report sent from now on (its 1 Hz
                # heartbeat) also in: the latched /ftc/fault reaches a reader that matched
                # it late, and a 3 s run once ended before it had (the report then said
                # "not detected" of a failure detected in 10 ms)
                mon.diag.pop("ftc_supervisor", None)
                mon.spin_until(lambda: "ftc_supervisor" in mon.diag and int(
                    mon.diag["ftc_supervisor"].get("failures", 0)) <= len(mon.faults), 5.0)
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
        try:
            source, _ = collect(read_bag(args.record), build.joint_names(p))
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
