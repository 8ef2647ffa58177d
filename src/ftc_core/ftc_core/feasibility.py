"""``ftc_feasibility``: for each joint, can a free-swinging failure of it be recovered?

Reports, per failed joint: whether its axis can be vertical at all (Section 4.1), whether the
target can then be reached (and by how much it misses), which actuated joint would drive
phase 2, and the coupling authority a2bar/a3bar (Appendix II) that joint has on it.  The
controller's re-plan goes through the same checks, so its answer names the same reason.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys

import numpy as np

from . import build
from .description import load_arm
from .recovery import plan_recovery
from .params import load_for_cli
from .replan import PlanningError, max_verticality


@dataclasses.dataclass
class Feasibility:
    joint: str
    recoverable: bool
    reason: str
    axis_can_be_vertical: bool
    driving_joint: str | None = None
    a2bar_over_a3bar: float | None = None
    q_desired: list[float] | None = None


def assess(p, q_current: np.ndarray | None = None) -> list[Feasibility]:
    robot = build.model_robot(p)
    cfg = build.controller_config(p)
    q = np.array(p["scenario.q_nominal_goal"] if q_current is None else q_current, dtype=float)
    out = []
    for j in range(robot.nv):
        name = robot.joint_names[j]
        vertical = bool(max_verticality(robot, j) > 1 - 1e-9)
        try:
            rp = plan_recovery(robot, cfg.p_desired, j, q, cfg.driving_joint)
        except PlanningError as exc:
            out.append(Feasibility(name, False, f"{exc.reason}: {exc}", vertical))
            continue
        out.append(Feasibility(name, True, "ok", vertical, robot.joint_names[rp.driving_joint],
                               rp.coupling.ratio,
                               [round(float(x), 6) for x in rp.final.q_desired]))
    return out


def table(rows: list[Feasibility]) -> str:
    wj = max([len("joint")] + [len(r.joint) for r in rows])
    wd = max([len("driver")] + [len(r.driving_joint or "-") for r in rows])
    lines = [f"{'joint':{wj}} {'recoverable':11} {'vertical?':9} {'driver':{wd}} "
             f"{'a2bar/a3bar':11} reason", "-" * 100]
    for r in rows:
        ratio = f"{r.a2bar_over_a3bar:.4g}" if r.a2bar_over_a3bar is not None else "-"
        lines.append(f"{r.joint:{wj}} {str(r.recoverable):11} {str(r.axis_can_be_vertical):9} "
                     f"{r.driving_joint or '-':{wd}} {ratio:11} {r.reason}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="ftc_feasibility", description=__doc__.split("\n\n")[0])
    ap.add_argument("--params-file", required=True)
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE")
    ap.add_argument("--json", action="store_true", help="print JSON instead of a table")
    args = ap.parse_args(argv)
    p = load_for_cli("ftc_feasibility", args.params_file, args.set)
    if p is None:
        return 2
    rows = assess(p)
    if args.json:
        print(json.dumps([dataclasses.asdict(r) for r in rows], indent=2))
    else:
        arm = load_arm(p["robot.urdf"], p["robot.tool_frame"])
        print(f"arm {arm.name} ({arm.urdf_path}), {arm.model.nv} joints; target p^d = "
              f"{p['scenario.p_desired']} m, task point {p['robot.tool_offset']} m on the z "
              f"axis of {arm.tool_frame}, tool mass {p['robot.tool_mass']} kg "
              f"(COM {p['robot.tool_com']})")
        print(table(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
