"""``ftc_report``: result.json and figures from a bag (the live monitor's Collector, fed from it)."""

from __future__ import annotations

import argparse
import json
import os
import sys

from .. import qos
from ..collect import Collector, report
from .cli import _fail
from .reader import Bag, BagError, read_bag
from .schema import SchemaError, message_class


def collect(bag: Bag, names=None):
    """Deserialize the bag into the same Collector the live monitor fills (``names``: the
    arm's joints, build.joint_names of the run's parameters)."""
    from rclpy.serialization import deserialize_message
    c = Collector(names)
    handlers = {qos.TOPIC_STATE: c.on_state, qos.TOPIC_TRUTH: c.on_truth,
                qos.TOPIC_COMMAND: c.on_cmd, qos.TOPIC_FAULT: c.on_fault,
                qos.TOPIC_DIAGNOSTICS: c.on_diag, qos.TOPIC_RUN_ORIGIN: c.on_origin}
    classes = {}
    bad = 0
    for m in bag.messages:
        topic = bag.channels[m.channel_id].topic
        h = handlers.get(topic)
        if h is None:
            continue
        tname = bag.type_of(m.channel_id)
        cls = classes.get(tname) or classes.setdefault(tname, message_class(tname))
        try:
            h(deserialize_message(m.data, cls))
        except Exception:  # noqa: BLE001 - a bad sample is counted, not fatal
            bad += 1
    return c, bad


def _phases(coll: Collector, t) -> list[str]:
    """The controller's phase at each state time, from its /diagnostics phase changes."""
    ev = sorted(coll.events)
    out, k, cur = [], 0, "nominal"
    for x in t:
        while k < len(ev) and ev[k][0] <= x + 1e-9:
            cur = ev[k][1] or cur
            k += 1
        out.append(cur)
    return out


def report_main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="ftc_report", description="result.json and figures from a bag")
    ap.add_argument("bag")
    ap.add_argument("--out", required=True)
    ap.add_argument("--params-file", help="scenario parameters (default: those stored in the bag)")
    ap.add_argument("--no-figures", action="store_true", help="skip the PNGs and recovery.gif")
    ap.add_argument("--no-animation", action="store_true", help="skip recovery.gif")
    args = ap.parse_args(argv)
    from ftc_core.params import ParameterError, Params, load
    try:
        bag = read_bag(args.bag)
    except BagError as exc:
        return _fail("ftc_report", str(exc))
    try:
        if args.params_file:
            p = load(args.params_file)
        elif "ftc_params" in bag.metadata:
            p = Params.defaults().updated(json.loads(bag.metadata["ftc_params"]["params"]))
        else:
            print("ftc_report: warning: no parameters in the bag and no --params-file; "
                  "using the defaults", file=sys.stderr)
            p = Params.defaults()
    except (ParameterError, ValueError) as exc:
        return _fail("ftc_report", str(exc))
    if bag.truncated:
        print(f"ftc_report: warning: {args.bag} is truncated ({bag.error}); reporting the "
              f"{len(bag.messages)} messages that could be read", file=sys.stderr)
    if "/joint_states" not in bag.topics():
        return _fail("ftc_report", f"{args.bag} has no /joint_states (topics: "
                                   f"{sorted(bag.topics())})")
    try:
        from ftc_core.build import joint_names
        coll, bad = collect(bag, joint_names(p))
    except SchemaError as exc:
        return _fail("ftc_report", str(exc))
    if not coll.states:
        return _fail("ftc_report", f"{args.bag}: no readable /joint_states message")
    from ftc_core.cli import result_table
    res, traj = report(p, coll)
    res["source"] = os.path.abspath(args.bag)
    res["truncated"] = bag.truncated
    res["undecodable_messages"] = bad
    res["timeline"] = [{"t": t, "kind": k, "what": w} for t, k, w in sorted(coll.timeline)]
    os.makedirs(args.out, exist_ok=True)
    with open(os.path.join(args.out, "result.json"), "w", encoding="utf-8") as fh:
        json.dump(res, fh, indent=2)
    with open(os.path.join(args.out, "timeline.txt"), "w", encoding="utf-8") as fh:
        for t, k, w in sorted(coll.timeline):
            fh.write(f"{t:9.3f} s  {k:7s} {w}\n")
    if not args.no_figures:
        from ftc_core.figures import roles, write_figures
        qd = res["q_desired"]
        write_figures(args.out, traj.t, traj.q, traj.v, traj.tau_cmd,
                      fault_time=res["fault"]["injected_at"],
                      phase1_end=(res.get("phase1") or {}).get("ends_at"),
                      cycle=p["phase2.cycle"], q_desired=qd, **roles(res))
        if not args.no_animation:
            from ftc_core import build
            from ftc_core.animation import write_recovery_gif
            write_recovery_gif(args.out, build.plant_robot(p), traj.t, traj.q,
                               _phases(coll, traj.t), res)
    print(result_table(res))
    print(f"wrote {args.out}/result.json, timeline.txt"
          + ("" if args.no_figures else ", fig4-10 PNGs")
          + ("" if args.no_figures or args.no_animation else ", recovery.gif"))
    return 0
