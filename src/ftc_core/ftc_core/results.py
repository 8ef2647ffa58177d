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
from .faults import Fault
from .robot import Robot, wrap_angle

# the task goals (paper scenario, errata "Convergence"): free joint and task point at t_f
GOAL_QB = 2e-3          # |q_B - q_B^d| [rad]
GOAL_QB_DOT = 5e-5      # |qdot_B| [rad/s]
GOAL_P = 0.5e-3         # ||p - p^d|| [m]
GOAL_QA = 1e-4          # every actuated joint's |q - q^d| [rad], while parked
PARK_WINDOW = 3.0       # [s] before t_f over which a recovered arm stays parked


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



def parked(robot: Robot, traj: Trajectory, qd: np.ndarray, free: int, active: np.ndarray,
           pd: np.ndarray, window: float = PARK_WINDOW) -> dict:
    """Recovered as a user means it: over the last ``window`` seconds, at every sample of
    the plant's true state, the task point within GOAL_P, the free joint within GOAL_QB and
    every actuated joint within GOAL_QA of q^d; and the free joint's rms speed there within
    GOAL_QB_DOT.  The maxima are what the check saw; ``ok`` is the verdict."""
    k0 = int(np.searchsorted(traj.t, traj.t[-1] - window - 1e-9))
    q, v = traj.q[k0:], traj.v[k0:]
    p_err = max(float(np.linalg.norm(robot.fk(qk) - pd)) for qk in q)
    qB_err = float(np.max(np.abs(wrap_angle(q[:, free] - qd[free]))))
    qA_err = float(np.max(np.abs(q[:, active] - qd[active]))) if len(active) else 0.0
    rms = float(np.sqrt(np.mean(v[:, free] ** 2)))
    return {"window_s": float(traj.t[-1] - traj.t[k0]), "samples": int(len(q)),
            "p_mm_max": p_err * 1e3, "qB_max": qB_err, "qA_max": qA_err, "qB_dot_rms": rms,
            "ok": bool(p_err <= GOAL_P and qB_err <= GOAL_QB and qA_err <= GOAL_QA
                       and rms <= GOAL_QB_DOT)}


def build_result(p: Params, robot: Robot, ctrl: ControllerSummary, traj: Trajectory,
                 detection: Detection | None, fault: Fault) -> dict:
    """result.json of a run, judged on the plant's true state (traj.q, traj.v): ``recovered``
    parked over the last PARK_WINDOW (:func:`parked`), ``converged`` at the t_f sample."""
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
        # the t_f sample alone (the paper's test), beside the parked judgement
        res["converged"] = bool(eB <= GOAL_QB and abs(v_f[B]) <= GOAL_QB_DOT
                                and np.linalg.norm(pf - pd) <= GOAL_P)
        res["parked"] = parked(robot, traj, qd, B, act, pd)
        res["recovered"] = res["parked"]["ok"]
    else:
        res["converged"] = False
        res["parked"] = None
        res["recovered"] = False
    return res
