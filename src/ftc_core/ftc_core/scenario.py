"""The offline scenario: plant + detector + controller in one process, no ROS.

The loop is the same step protocol the nodes use over DDS: at sample k the state is
measured, the detector sees it with the torque held over the previous interval, a detection
re-plans the controller at that same sample, and the controller's torque is held until k+1.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Callable

import numpy as np

from .controller import ControllerConfig, FaultTolerantController
from .detector import Detection, FaultIsolator, MomentumObserver
from .params import Params
from .phase2 import Phase2Config
from .plant import Fault, Plant
from .robot import Robot, RobotConfig, wrap_angle


def robot_config(p: Params, for_plant: bool) -> RobotConfig:
    """Robot for the plant (the truth) or for the controller (its model, maybe wrong)."""
    n = 6
    kw = dict(tool_offset=p["robot.tool_offset"], tool_mass=p["robot.tool_mass"],
              tool_com=tuple(p["robot.tool_com"]) if len(p["robot.tool_com"]) == 3 else None,
              armature=p["robot.armature"])
    if for_plant:
        kw.update(viscous=tuple(p["robot.viscous"]) if p["robot.viscous"] else (0.0,) * n,
                  coulomb=tuple(p["robot.coulomb"]) if p["robot.coulomb"] else (0.0,) * n)
    else:
        s = p["model.mass_scale"]
        if s:
            kw.update(mass_scale=tuple(s), inertia_scale=tuple(s))
    return RobotConfig(**kw)


def controller_config(p: Params) -> ControllerConfig:
    dj = p["phase2.driving_joint"]
    return ControllerConfig(
        q0=np.array(p["scenario.q0"]), q_nominal_goal=np.array(p["scenario.q_nominal_goal"]),
        p_desired=np.array(p["scenario.p_desired"]), period=p["control.period"],
        T1=p["phase1.duration"], phase1_min_remaining=p["phase1.min_remaining"],
        phase2=Phase2Config(T=p["phase2.cycle"], w1=p["phase2.w1"], w2=p["phase2.w2"],
                            epsilon=p["phase2.epsilon"], v_max=p["phase2.max_velocity"],
                            approach_velocity=p["phase2.approach_velocity"]),
        law=p["phase2.law"], driving_joint=(dj - 1) if dj > 0 else None,
        pole=p["control.pole"], integral_time=p["control.integral_time"])


def detector_parts(p: Params, robot: Robot) -> tuple[MomentumObserver, FaultIsolator]:
    th = np.array(p["detector.thresholds"], dtype=float)
    return (MomentumObserver(robot, p["detector.gain"]),
            FaultIsolator(th, p["detector.persistence"], p["detector.relative_threshold"]))


@dataclasses.dataclass
class Trajectory:
    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    tau_cmd: np.ndarray
    tau_applied: np.ndarray
    residual: np.ndarray
    phase: list[str]


@dataclasses.dataclass
class RunOutput:
    traj: Trajectory
    result: dict
    controller: FaultTolerantController
    detection: Detection | None


def plant_faults(p: Params) -> list[Fault]:
    """The faults the plant gets from ``fault.*`` (the first, and an optional second)."""
    out = [Fault(joint=p["fault.joint"] - 1, time=p["fault.time"],
                 mode=p["fault.mode"] if p["fault.joint"] > 0 else "none",
                 scale=p["fault.scale"])]
    if p["fault.second_joint"] > 0:
        out.append(Fault(joint=p["fault.second_joint"] - 1, time=p["fault.second_time"],
                         mode="free_swinging"))
    return out


def run_offline(p: Params, progress: Callable[[float], None] | None = None,
                restart_controller_at: float | None = None) -> RunOutput:
    """The scenario in one process.  ``restart_controller_at``: replace the controller by a
    fresh one at that time, told only the known failure (what a restarted node re-syncs)."""
    plant_robot = Robot(robot_config(p, True))
    det_robot = Robot(robot_config(p, False))
    faults = plant_faults(p)
    fault = faults[0]
    plant = Plant(plant_robot, np.array(p["scenario.q0"]), dt=p["sim.dt"], faults=faults)
    ctrl = FaultTolerantController(Robot(robot_config(p, False)), controller_config(p))
    k_restart = (int(round(restart_controller_at / p["control.period"]))
                 if restart_controller_at is not None else -1)
    observer, isolator = detector_parts(p, det_robot)
    h = p["control.period"]
    n_steps = int(round(p["scenario.t_final"] / h))
    rng = np.random.default_rng(p["sim.noise_seed"])
    sq, sv = p["sim.noise_position"], p["sim.noise_velocity"]
    n = plant_robot.nv
    T = np.zeros(n_steps + 1)
    Q = np.zeros((n_steps + 1, n)); V = np.zeros_like(Q)
    TC = np.zeros_like(Q); TA = np.zeros_like(Q); R = np.zeros_like(Q)
    phases: list[str] = []
    tau = np.zeros(n)
    detection = None
    for k in range(n_steps + 1):
        t = k * h
        q_m, v_m = plant.q.copy(), plant.v.copy()
        if sq or sv:
            q_m += rng.normal(0, sq, n) if sq else 0
            v_m += rng.normal(0, sv, n) if sv else 0
        r = observer.update(t, q_m, v_m, tau)
        d = isolator.update(t, r, tau)
        if d is not None:
            detection = detection or d
            ctrl.on_fault(d.joint, t, q_m, v_m, d.mode)
        if k == k_restart:
            ctrl = FaultTolerantController(Robot(robot_config(p, False)), controller_config(p))
            for known in isolator.detections:
                ctrl.on_fault(known.joint, t, q_m, v_m, known.mode)
        tau = ctrl.step(t, q_m, v_m) if k < n_steps else tau
        plant.brakes_engaged = plant.brakes_engaged or ctrl.brakes_requested
        T[k], Q[k], V[k], TC[k], R[k] = t, plant.q, plant.v, tau, r
        if k < n_steps:
            TA[k] = plant.actuator_output(tau, t)
            phases.append(ctrl.phase)
            plant.step(tau, h)
        else:
            TA[k] = TA[k - 1]
            phases.append(ctrl.phase)
        if progress and k % 100 == 0:
            progress(t)
    traj = Trajectory(T, Q, V, TC, TA, R, phases)
    result = build_result(p, plant_robot, ctrl, traj, detection, fault)
    result["detections"] = [detection_dict(d) for d in isolator.detections]
    return RunOutput(traj, result, ctrl, detection)


def detection_dict(d: Detection) -> dict:
    return {"joint": f"joint_{d.joint + 1}", "time": d.time, "mode": d.mode,
            "residual": d.residual, "threshold": d.threshold}


def build_result(p: Params, robot: Robot, ctrl: FaultTolerantController, traj: Trajectory,
                 detection: Detection | None, fault: Fault) -> dict:
    q_f, v_f = traj.q[-1], traj.v[-1]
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
        "fault": {"joint": f"joint_{fault.joint + 1}" if fault.joint >= 0 else None,
                  "mode": fault.mode,
                  "injected_at": fault.time if math.isfinite(fault.time) else None,
                  "detected_at": detection.time if detection else None,
                  "detected_joint": f"joint_{detection.joint + 1}" if detection else None,
                  "detection_delay": (detection.time - fault.time)
                  if detection and math.isfinite(fault.time) else None,
                  "residual": detection.residual if detection else None},
        "replan": None,
        "phase2": {"law": p["phase2.law"],
                   "driving_joint": f"joint_{ctrl.nz + 1}" if ctrl.nz is not None else None,
                   "landed_at": ctrl.landed_at, "cycles": ctrl.cycles},
        "tau_peak": np.max(np.abs(traj.tau_cmd), axis=0).tolist(),
        "events": [{"t": t, "phase": ph} for t, ph in ctrl.events],
    }
    rr = ctrl.replan_result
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
        res["converged"] = bool(eB <= 2e-3 and abs(v_f[B]) <= 5e-5
                                and np.linalg.norm(pf - pd) <= 0.5e-3)
    else:
        res["converged"] = False
    return res
