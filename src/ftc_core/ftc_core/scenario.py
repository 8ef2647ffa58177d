"""The offline scenario: plant + detector + controller in one process, no ROS.

The loop is the same step protocol the nodes use over DDS: at sample k the state is
measured, the detector sees it with the torque held over the previous interval, a detection
re-plans the controller at that same sample, and the controller's torque is held until k+1.
With ``sim.command_delay_steps`` d the plant holds the answer to k - d instead and says
nothing of it: the detector judges with the answer to k - 1, its thresholds covering the
spread of the answers that may be in effect (``supervisor.command_delay``).  With
``control.replan_latency`` the re-plan after a failure lands that long after its detection,
as it does in realtime where it is computed beside the control loop: meanwhile the actuated
joints keep their reference with the failed joint free.
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import numpy as np

from . import build
from .controller import FaultTolerantController
from .recovery import held_plan_or_error, plan_or_error
from .detector import Detection, command_spread, judge
from .params import Params
from .results import Trajectory, build_result


@dataclasses.dataclass
class RunOutput:
    traj: Trajectory
    result: dict
    controller: FaultTolerantController
    detection: Detection | None


class _Later:
    """A worker's answer that is in ``latency`` control steps after it was asked (offline,
    control.replan_latency: what a realtime loop sees of a re-plan computed beside it)."""

    def __init__(self, value: object, due: int, now: Callable[[], int]) -> None:
        self.value, self.due, self.now = value, due, now

    def done(self) -> bool:
        return self.now() >= self.due

    def result(self) -> object:
        return self.value


def run_offline(p: Params, progress: Callable[[float], None] | None = None,
                restart_controller_at: float | None = None) -> RunOutput:
    """The scenario in one process.  ``restart_controller_at``: replace the controller by a
    fresh one at that time, told only the known failure (what a restarted node re-syncs)."""
    arm = build.simulated_arm(p)
    model = build.model_robot(p)
    fault = arm.faults[0]
    ctrl = build.controller(p, model)
    k_restart = (int(round(restart_controller_at / p["control.period"]))
                 if restart_controller_at is not None else -1)
    observer, isolator = build.detector(p, model)
    h = p["control.period"]
    n_steps = int(round(p["scenario.t_final"] / h))
    n = arm.robot.nv
    T = np.zeros(n_steps + 1)
    Q = np.zeros((n_steps + 1, n)); V = np.zeros_like(Q)
    QM = np.zeros_like(Q); VM = np.zeros_like(Q)
    TC = np.zeros_like(Q); TA = np.zeros_like(Q); R = np.zeros_like(Q)
    phases: list[str] = []
    tau = np.zeros(n)
    detection = None
    delay, window = p["sim.command_delay_steps"], p["supervisor.command_delay"]
    sent: list[np.ndarray] = []           # the answer to each state
    latency = int(round(p["control.replan_latency"] / h))
    due: tuple[int, object] | None = None   # (step, plan) of a re-plan still on its way
    step = [0]

    def beside(c: FaultTolerantController) -> FaultTolerantController:
        if latency:
            c.plan_held_beside(lambda inputs: _Later(held_plan_or_error(inputs),
                                                     step[0] + latency, lambda: step[0]))
        return c
    beside(ctrl)
    for k in range(n_steps + 1):
        step[0] = k
        m = arm.measure()
        t, q_m, v_m = m.t, m.q, m.v
        if delay:
            # before the first answers the plant held nothing
            cands = [sent[j] if j >= 0 else np.zeros(n)
                     for j in range(k - 1, k - 2 - window, -1)]
            r, d = judge(observer, isolator, t, q_m, v_m, cands[0], command_spread(cands))
        else:
            r, d = judge(observer, isolator, t, q_m, v_m, tau)
        if d is not None:
            detection = detection or d
            if latency and ctrl.begin_fault(d.joint, t, q_m, v_m, d.mode) is None:
                due = (k + latency, plan_or_error(ctrl.plan_inputs()))
            elif not latency:
                ctrl.on_fault(d.joint, t, q_m, v_m, d.mode)
        if due is not None and k >= due[0]:
            ctrl.finish_fault(t, q_m, v_m, due[1])
            due = None
        if k == k_restart:
            ctrl = beside(build.controller(p, model))
            for known in isolator.detections:
                ctrl.on_fault(known.joint, t, q_m, v_m, known.mode)
        tau = ctrl.step(t, q_m, v_m) if k < n_steps else tau
        sent.append(tau)
        arm.brakes_engaged = arm.brakes_engaged or ctrl.brakes_requested
        T[k], Q[k], V[k], QM[k], VM[k], TC[k], R[k] = t, arm.q, arm.v, q_m, v_m, tau, r
        phases.append(ctrl.label)
        if k < n_steps:
            applied = tau if not delay else sent[k - delay] if k >= delay else np.zeros(n)
            TA[k] = arm.actuator_output(applied)
            arm.step(applied)
        else:
            TA[k] = TA[k - 1]
        if progress and k % 100 == 0:
            progress(t)
    traj = Trajectory(T, Q, V, TC, TA, R, phases, QM, VM)
    result = build_result(p, arm.robot, ctrl.summary(), traj, detection, fault)
    result["detections"] = [d.to_dict(arm.robot.joint_names) for d in isolator.detections]
    return RunOutput(traj, result, ctrl, detection)
