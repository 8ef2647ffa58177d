"""A campaign of offline scenarios beyond the paper, run in parallel on the 2 cores.

Varies failure time, target, failed joint, tool mass, model error and sensor noise, and
prints: recovered / not recoverable (why) / failed to converge, with final errors and
detection delays.  Usage: python bench/campaign.py [--n 120] [--jobs 2] [--t-final 35]
"""

from __future__ import annotations

import argparse
import collections
import json
import multiprocessing as mp
import os
import sys
import time

import numpy as np

CONFIG = os.path.join(os.path.dirname(__file__), "..", "config", "paper_puma600.yaml")
Q_D = np.array([0.0987, 1.2770, 0.2938, np.pi / 2, 0.9103, 0.61])


def scenarios(n: int, seed: int = 11) -> list[dict]:
    from ftc_core.robot import Robot
    rng = np.random.default_rng(seed)
    robot = Robot()
    out = []
    for i in range(n):
        s: dict = {"fault.time": float(np.round(rng.uniform(0.8, 4.5), 2))}
        # targets on the constraint manifold: turn q1, trade q2 against q3, move q5
        dq = np.array([rng.uniform(-0.5, 0.5), 0, 0, 0, rng.uniform(-0.6, 0.6), 0])
        d23 = rng.uniform(-0.15, 0.15)
        dq[1], dq[2] = d23, -d23
        if i % 10 != 0:
            s["scenario.p_desired"] = [float(x) for x in np.round(robot.fk(Q_D + dq), 4)]
        kind = i % 6
        if kind == 1:
            s["robot.tool_mass"] = float(np.round(rng.uniform(0.1, 1.0), 2))
        elif kind == 2:
            s["model.mass_scale"] = [float(x) for x in np.round(rng.uniform(0.9, 1.1, 6), 3)]
        elif kind == 3:
            s["sim.noise_position"] = 1e-6
            s["sim.noise_velocity"] = 1e-5
            s["sim.noise_seed"] = int(i)
        elif kind == 4:
            s["fault.joint"] = int(rng.choice([1, 2, 3, 4, 6]))
        elif kind == 5:
            s["robot.viscous"] = [0, 0, 0, 0, float(np.round(rng.uniform(1e-5, 1e-4), 6)), 0]
        out.append(s)
    return out


def run_one(args) -> dict:
    i, overrides, t_final = args
    from ftc_core.params import load
    from ftc_core.scenario import run_offline
    p = load(CONFIG).updated({**overrides, "scenario.t_final": t_final})
    t0 = time.perf_counter()
    try:
        out = run_offline(p)
    except Exception as exc:  # noqa: BLE001 - a crash is a finding, reported as such
        return {"i": i, "overrides": overrides, "outcome": "crashed", "why": repr(exc)}
    r = out.result
    rr = r.get("replan") or {}
    det = r["fault"]
    res = {"i": i, "overrides": overrides, "wall": time.perf_counter() - t0,
           "detected_joint": det.get("detected_joint"), "delay": det.get("detection_delay"),
           "errors": r.get("errors")}
    injected = f"joint_{p['fault.joint']}"
    if det.get("detected_at") is None:
        res.update(outcome="not detected", why="no residual over threshold")
    elif det.get("detected_joint") != injected or det["detected_at"] < p["fault.time"]:
        res.update(outcome="false/wrong detection",
                   why=f"{det.get('detected_joint')} at {det['detected_at']:.3f} s")
    elif not rr.get("success"):
        res.update(outcome="not recoverable", why=rr.get("reason", "") + ": " +
                   rr.get("message", "")[:90])
    elif r["converged"]:
        res.update(outcome="recovered", why="")
    else:
        res.update(outcome="failed to converge", why=json.dumps(r.get("errors")))
    return res


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=120)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--t-final", type=float, default=35.0)
    ap.add_argument("--json", help="also write every result here")
    args = ap.parse_args()
    scs = scenarios(args.n)
    t0 = time.perf_counter()
    with mp.get_context("spawn").Pool(args.jobs) as pool:
        results = []
        for k, res in enumerate(pool.imap_unordered(run_one, [(i, s, args.t_final)
                                                              for i, s in enumerate(scs)])):
            results.append(res)
            print(f"\r  {k + 1}/{len(scs)} done", end="", file=sys.stderr, flush=True)
    print("", file=sys.stderr)
    wall = time.perf_counter() - t0
    results.sort(key=lambda r: r["i"])
    by = collections.defaultdict(list)
    for r in results:
        by[r["outcome"]].append(r)
    print(f"{len(results)} scenarios, {wall:.0f} s wall on {args.jobs} processes")
    print(f"{'outcome':24} {'count':>5}  {'|q5-q5d| p50/max [rad]':>24}  {'|qdot5| max':>11}  "
          f"{'delay p50/max [ms]':>18}")
    for outcome in ("recovered", "not recoverable", "failed to converge", "not detected",
                    "false/wrong detection", "crashed"):
        rs = by.get(outcome, [])
        if not rs:
            continue
        eq = [r["errors"]["qB"] for r in rs if r.get("errors")]
        ew = [r["errors"]["qB_dot"] for r in rs if r.get("errors")]
        dl = [r["delay"] * 1e3 for r in rs if r.get("delay") is not None]
        f = lambda xs, fn: f"{fn(xs):.2e}" if xs else "-"  # noqa: E731
        print(f"{outcome:24} {len(rs):5d}  {f(eq, np.median):>11}/{f(eq, max):<11}  "
              f"{f(ew, max):>11}  {(f'{np.median(dl):.0f}/{max(dl):.0f}' if dl else '-'):>18}")
    kinds = {"robot.tool_mass": "tool mass", "model.mass_scale": "model error",
             "sim.noise_position": "sensor noise", "fault.joint": "other joint",
             "robot.viscous": "friction on q5"}
    print("\nby variation (recovered / total):")
    groups = collections.defaultdict(lambda: [0, 0])
    for r in results:
        key = next((v for k, v in kinds.items() if k in r["overrides"]), "time/target only")
        groups[key][1] += 1
        groups[key][0] += r["outcome"] == "recovered"
    for k, (a, b) in groups.items():
        print(f"  {k:18} {a:3d} / {b}")
    print("\nwhy (not recovered):")
    whys = collections.Counter(f"{r['outcome']}: {r['why'][:110]}" for r in results
                               if r["outcome"] != "recovered")
    for w, c in whys.most_common(15):
        print(f"  {c:3d} x {w}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(results, fh, indent=1)


if __name__ == "__main__":
    main()
