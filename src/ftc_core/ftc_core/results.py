"""What a run produced: its trajectory and its result.json, judged on the plant's true state.

Both runners -- offline (:mod:`.scenario`) and over DDS (``ftc_ros.collect``) -- end here.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from .controller import ControllerSummary
from .detector import Detection
from .params import Params
from .plant import Fault
from .robot import Robot, wrap_angle

# the task goals (paper scenario, errata "Convergence"): free joint and task point at t_f
GOAL_QB = 2e-3          # |q_B - q_B^d| [rad]
GOAL_QB_DOT = 5e-5      # |qdot_B| [rad/s]
GOAL_P = 0.5e-3         # ||p - p^d|| [m]


@dataclasses.dataclass
class Trajectory:
    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    tau_cmd: np.ndarray
    tau_applied: np.ndarray
    residual: np.ndarray
    phase: list[str]
    q_measured: np.ndarray | None = None     # what the sensors reported (noise)
    v_measured: np.ndarray | None = None



def build_result(p: Params, robot: Robot, ctrl: ControllerSummary, traj: Trajectory,
                 detection: Detection | None, fault: Fault) -> dict:
    """result.json of a run, judged on the plant's true state at t_f (traj.q, traj.v)."""
    q_f, v_f = traj.q[-1], traj.v[-1]
    names = robot.joint_names
    qd = ctrl.q_desired
    pf = robot.fk(q_f)
    pd = np.array(p["scenario.p_desired"])
    res: dict = {
        "q_desired": qd.tolist() if qd is not None else None,
        "p_desired": pd.tolist(),
        "t_final": float(traj.t[-1]),
        "q_final": q_f.tolist(),
        "qdot_final": v_f.tolist(),
        "p_final": pf.tolist(),
        "tool_offset": [0.0, 0.0, float(p["robot.tool_offset"])],
        "robot": robot.name,
        "joint_names": list(names),
        "fault": {"joint": names[fault.joint] if fault.joint >= 0 else None,
                  "mode": fault.mode,
                  "injected_at": fault.time if math.isfinite(fault.time) else None,
                  "detected_at": detection.time if detection else None,
                  "detected_joint": names[detection.joint] if detection else None,
                  "detection_delay": (detection.time - fault.time)
                  if detection and math.isfinite(fault.time) else None,
                  "residual": detection.residual if detection else None},
        "replan": None,
        "phase2": {"law": p["phase2.law"],
                   "driving_joint": (names[ctrl.driving_joint]
                                     if ctrl.driving_joint is not None else None),
                   "landed_at": ctrl.landed_at, "cycles": ctrl.cycles, "note": ctrl.note,
                   "qdot_B_at_start": ctrl.phase2_start_speed,
                   # q^d re-planned around a link friction holds (phase2.hold_replan)
                   "held_replans": ctrl.held_replans,
                   # the coupling identified on line (phase2.identify), null until it is
                   "identified": None if ctrl.identified is None else {
                       "a2bar": ctrl.identified.a2bar, "a3bar": ctrl.identified.a3bar,
                       "m_bb": ctrl.identified.m_bb, "ratio": ctrl.identified.ratio,
                       "qB_offset": ctrl.identified.qB_offset,
                       "viscous_decay": ctrl.identified_beta}},
        "tau_peak": np.max(np.abs(traj.tau_cmd), axis=0).tolist(),
        # control samples whose command the controller clamped to the effort limits
        "saturated_samples": ctrl.saturated_samples,
        "events": [{"t": t, "phase": ph} for t, ph in ctrl.events],
    }
    rr = ctrl.replan
    if rr is not None:
        res["replan"] = {"success": rr.success, "reason": rr.reason, "message": rr.message}
        if rr.coupling is not None:
            c = rr.coupling
            res["phase2"]["coupling"] = {"a2bar": c.a2bar, "a3bar": c.a3bar, "m_bb": c.m_bb,
                                         "ratio": c.ratio, "qB_offset": c.qB_offset,
                                         "a2bar_geometric": c.a2bar_geometric}
    if qd is not None:
        B = ctrl.failed
        k1 = int(np.searchsorted(traj.t, ctrl.t_phase1_end - 1e-9))
        act = ctrl.active
        res["phase1"] = {"ends_at": ctrl.t_phase1_end,
                         "qA_error_at_T1": float(np.max(np.abs(traj.q[k1, act] - qd[act])))
                         if k1 < len(traj.t) else None}
        eB = float(abs(wrap_angle(q_f[B] - qd[B])))
        res["errors"] = {"qB": eB, "qB_dot": float(abs(v_f[B])),
                         "qA": float(np.max(np.abs(q_f[act] - qd[act]))),
                         "p_mm": float(np.linalg.norm(pf - pd) * 1e3)}
        res["converged"] = bool(eB <= GOAL_QB and abs(v_f[B]) <= GOAL_QB_DOT
                                and np.linalg.norm(pf - pd) <= GOAL_P)
    else:
        res["converged"] = False
    return res
