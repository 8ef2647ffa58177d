"""``ftc_scenario``: run the paper's scenario (or any params file) offline, no ROS."""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

from .params import ParameterError, load_for_cli
from .replan import PlanningError

PAPER = {  # the paper's own figures, for the table
    "q_desired": [0.26, 1.05, 0.52, 1.57, 1.96, 0.78],
    "a2bar/a3bar": 1.0869,
    "qB_offset": -0.1910,
}


def _parked_text(pk: dict | None) -> str:
    if not pk:
        return "False"
    return (f"{pk['ok']} (max |qB - qB^d| {pk['qB_max']:.2g} rad, rms |qdot_B| "
            f"{pk['qB_dot_rms']:.2g} rad/s, max |qA - qA^d| {pk['qA_max']:.2g} rad)")


def result_table(res: dict, extra: dict | None = None) -> str:
    def f(x, fmt="{:.4g}"):
        return "-" if x is None else fmt.format(x)

    e = res.get("errors") or {}
    fl = res["fault"]
    p2 = res["phase2"]
    c = p2.get("coupling") or {}
    names = res.get("joint_names") or []
    B = names.index(fl["joint"]) + 1 if fl.get("joint") in names else 5
    rows = [
        ("fault", f"{fl['joint']} {fl['mode']} at {f(fl['injected_at'])} s", "joint_5 at 2.5 s"),
        ("detected", f"{fl.get('detected_joint')} at {f(fl['detected_at'])} s "
                     f"(delay {f(fl.get('detection_delay'), '{:.3f}')} s)", "-"),
        ("q^d [rad]", str(np.round(res["q_desired"], 4).tolist()) if res["q_desired"] else "-",
         str(PAPER["q_desired"])),
        ("a2bar/a3bar", f(c.get("ratio")), str(PAPER["a2bar/a3bar"])),
        ("qB_offset [rad]", f(c.get("qB_offset")), str(PAPER["qB_offset"])),
        ("identified on line", "-" if not p2.get("identified") else
         f"a2bar/a3bar {f(p2['identified']['ratio'])}, qB_offset "
         f"{f(p2['identified']['qB_offset'])} rad", "-"),
        ("|qA - qA^d| at T1 [rad]", f((res.get("phase1") or {}).get("qA_error_at_T1")), "0 (plot)"),
        ("phase-2 law / driver", f"{p2['law']} / {p2['driving_joint']}", "eq. 17-23 / joint_1"),
        ("landed at [s] / cycles", f"{f(p2['landed_at'])} / {p2['cycles']}", "-"),
        (f"|q{B} - q{B}^d| at t_f [rad]", f(e.get("qB")), "~0 (plot)"),
        (f"|qdot{B}| at t_f [rad/s]", f(e.get("qB_dot")), "~0 (plot)"),
        ("||p - p^d|| at t_f [mm]", f(e.get("p_mm")), "0"),
        ("peak |tau| [N m]", str(np.round(res["tau_peak"], 3).tolist()), "-"),
        ("converged (t_f sample)", str(res["converged"]), "yes (claimed)"),
        ("recovered (parked 3 s)", _parked_text(res.get("parked")), "-"),
    ]
    for k, v in (extra or {}).items():
        rows.append((k, v, "-"))
    w0 = max(len(r[0]) for r in rows)
    w1 = max(len(r[1]) for r in rows)
    if res.get("robot", "puma600") != "puma600":     # the paper's figures are the PUMA's
        lines = [f"{'quantity'.ljust(w0)} | ftc (measured) on {res['robot']}",
                 f"{'-' * w0}-+-{'-' * w1}"]
        lines += [f"{a.ljust(w0)} | {b}" for a, b, _ in rows]
    else:
        lines = [f"{'quantity'.ljust(w0)} | {'ftc (measured)'.ljust(w1)} | paper",
                 f"{'-' * w0}-+-{'-' * w1}-+------"]
        lines += [f"{a.ljust(w0)} | {b.ljust(w1)} | {c_}" for a, b, c_ in rows]
    if res.get("replan") and not res["replan"]["success"]:
        lines.append(f"re-plan failed: {res['replan']['message']}")
    return "\n".join(lines)


def save_trajectory(path: str, traj) -> None:
    np.savez_compressed(path, t=traj.t, q=traj.q, qdot=traj.v, tau_cmd=traj.tau_cmd,
                        tau_applied=traj.tau_applied, residual=traj.residual,
                        phase=np.array(traj.phase))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="ftc_scenario", description=__doc__)
    ap.add_argument("--params-file", required=True, help="ROS 2 params YAML (/**: ros__parameters)")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                    help="override one parameter (repeatable), e.g. --set phase2.law=paper")
    ap.add_argument("--out", required=True, help="output directory")
    ap.add_argument("--no-figures", action="store_true",
                    help="skip the PNG figures and recovery.gif")
    ap.add_argument("--no-animation", action="store_true", help="skip recovery.gif")
    ap.add_argument("--quiet", action="store_true")
    args = ap.parse_args(argv)
    p = load_for_cli("ftc_scenario", args.params_file, args.set)
    if p is None:
        return 2
    from .scenario import run_offline

    t_f = p["scenario.t_final"]

    def progress(t: float) -> None:
        if not args.quiet:
            print(f"\r  simulating {t:6.2f} / {t_f:.2f} s", end="", file=sys.stderr, flush=True)

    wall0 = time.perf_counter()
    try:
        out = run_offline(p, progress)
    except (ParameterError, PlanningError, ValueError) as exc:
        print(f"\nftc_scenario: error: {exc}", file=sys.stderr)
        return 2
    wall = time.perf_counter() - wall0
    if not args.quiet:
        print("", file=sys.stderr)
    os.makedirs(args.out, exist_ok=True)
    res = out.result
    res["wall_time_s"] = wall
    res["real_time_factor"] = t_f / wall if wall > 0 else None
    with open(os.path.join(args.out, "result.json"), "w", encoding="utf-8") as fh:
        json.dump(res, fh, indent=2)
    save_trajectory(os.path.join(args.out, "trajectory.npz"), out.traj)
    if not args.no_figures:
        from .figures import roles, write_figures
        ctrl = out.controller
        write_figures(args.out, out.traj.t, out.traj.q, out.traj.v, out.traj.tau_cmd,
                      fault_time=res["fault"]["injected_at"], phase1_end=ctrl.t_phase1_end,
                      cycle=p["phase2.cycle"], q_desired=ctrl.q_desired, **roles(res))
        if not args.no_animation:
            from . import build
            from .animation import write_recovery_gif
            write_recovery_gif(args.out, build.plant_robot(p), out.traj.t, out.traj.q,
                               out.traj.phase, res)
    print(result_table(res, {"real-time factor": f"{res['real_time_factor']:.1f}x"}))
    print(f"wrote {args.out}/result.json, trajectory.npz"
          + ("" if args.no_figures else " and fig4-10 PNGs")
          + ("" if args.no_figures or args.no_animation else ", recovery.gif"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
