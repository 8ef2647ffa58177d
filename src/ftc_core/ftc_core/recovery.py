"""The re-plan after a failure: q^d with the failed axis vertical (eqs. 10-11) and the
phase-2 driving joint with the most coupling authority (Appendix II).

ROS-free and pure: the controller calls it in the step (offline, lockstep) or hands its
inputs to a worker process (:mod:`ftc_core.plan_worker`) beside a realtime loop.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .phase2 import Coupling, coupling_constants
from .replan import (NotRecoverable, Plan, PlanningError, always_vertical,
                     plan_final_configuration, plan_held_configuration)
from .robot import Robot


@dataclasses.dataclass(frozen=True)
class RecoveryPlan:
    """A re-plan's choice: q^d (eqs. 10-11), the phase-2 driving joint and its coupling."""

    final: Plan
    driving_joint: int
    coupling: Coupling


def plan_or_error(inputs: tuple) -> RecoveryPlan | PlanningError:
    """:func:`plan_recovery` of ``FaultTolerantController.plan_inputs()``, or the
    PlanningError that says why there is no plan (for :meth:`~ftc_core.controller.
    FaultTolerantController.finish_fault`; safe in another process or thread: the inputs
    carry their own robot data)."""
    try:
        return plan_recovery(*inputs)
    except PlanningError as exc:
        return exc


def held_plan_or_error(inputs: tuple) -> Plan | PlanningError:
    """:func:`~ftc_core.replan.plan_held_configuration` of ``inputs`` (robot with its own
    data, p^d, the free joint, q now), or the PlanningError that says why there is none
    (safe in another process: the re-plan around a link that friction holds)."""
    try:
        return plan_held_configuration(*inputs)
    except PlanningError as exc:
        return exc


def plan_recovery(robot: Robot, p_desired: np.ndarray, joint: int, q: np.ndarray,
                  driving_joint: int | None = None) -> RecoveryPlan:
    """The re-plan after a free-swinging failure of ``joint`` (0-based) at configuration q:
    q^d with the failed axis vertical (eqs. 10-11) and the driving joint of phase 2 with the
    most coupling authority (Appendix II).  Raises :class:`PlanningError` with the reason."""
    cands = ([driving_joint] if driving_joint is not None else [j for j in range(joint)])
    if not cands:
        raise NotRecoverable(
            f"{robot.joint_names[joint]} cannot be recovered by this method: phase 2 needs an actuated "
            "joint between the base and the free joint to drive it (Section 4.3)")
    best = None
    errors = []
    # structurally vertical drivers (joint 1) need no extra constraint: try them first
    cands.sort(key=lambda j: not always_vertical(robot, j))
    for nz in cands:
        if nz == joint:
            raise NotRecoverable(f"phase2.driving_joint {robot.joint_names[nz]} is the "
                                 "failed joint")
        try:
            plan = plan_final_configuration(robot, p_desired, joint, q, driving_joint=nz)
        except PlanningError as exc:
            errors.append(exc)
            continue
        c = coupling_constants(robot, plan.q_desired, joint, nz)
        if best is None or c.ratio > best.coupling.ratio + 1e-9:
            best = RecoveryPlan(plan, nz, c)
        if always_vertical(robot, nz):
            break
    if best is None:
        raise errors[0]
    if best.coupling.ratio < 1e-3:
        qd = best.final.q_desired
        o, z = robot.joint_origins(qd), robot.joint_axes(qd)
        gap = float(np.linalg.norm(np.cross(o[joint] - o[best.driving_joint],
                                            z[best.driving_joint])))
        why = (f"its axis and {robot.joint_names[best.driving_joint]}'s are the same line "
               f"at q^d ({gap * 1e3:.1g} mm apart), so the driver only turns it rigidly"
               if gap < 1e-6 else
               "the COM of the links it carries lies on its axis; an off-axis payload would "
               "give it some")
        raise NotRecoverable(
            f"{robot.joint_names[joint]} has no coupling authority from "
            f"{robot.joint_names[best.driving_joint]}: "
            f"a2bar/M_BB = {best.coupling.ratio:.2e} ({why})")
    return best
