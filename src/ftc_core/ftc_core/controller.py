"""The fault-tolerant controller: nominal motion, then re-plan, phase 1 and phase 2.

ROS-free: ``step(t, q, v)`` once per control period returns the torque to hold;
``on_fault(...)`` is called when the supervisor (or the offline detector) reports a failure.
Its life is a small state machine (:class:`Phase`, :data:`TRANSITIONS`); ``summary()`` is the
one frozen view of it that results, the node's /diagnostics and the demo all use.
"""

from __future__ import annotations

from concurrent.futures import Future
import dataclasses
import enum
import math
from typing import Callable

import numpy as np

from .control import SampledPFL
from .delay import DelayCompensator
from .detector import MomentumObserver
from .estimator import EstimatorConfig, joint_state_estimator
from .phase2 import (Coupling, CouplingIdentifier, PaperLaw, Phase2Config, PredictiveLaw,
                     SampledCyclePredictor, fit_coast)
from .phase2.ahead import FIRST_LEAD_S, MIN_PERIODS, Answer, DecisionsAhead, Submit
from .phase2.gravity_hold import GravityHold
from .phase2.held import (HELD, HoldWatch, Nudge, gravity_balanced_path, nudge_cycle,
                          torque_demand, transfer_duration)
from .params import default
from .profiles import (DRIVEN, Fig2Profile, PathProfile, Phase2Segment, Profile,
                       QuinticProfile, SegmentKind, cyclic_profile)
from .recovery import RecoveryPlan, plan_or_error
from .replan import Plan, PlanningError, plan_held_configuration
from .rewind import AppendLog
from .robot import Robot, wrap_angle


class Phase(enum.Enum):
    """The controller's states; the value is the wire text (phase 2 adds its cycle label)."""

    NOMINAL = "nominal"      # no failure known: the nominal motion (Fig. 2)
    PHASE1 = "phase1"        # re-planned: actuated joints to q_A^d, reduced model (eqs. 12-16)
    PHASE2 = "phase2"        # cycles of the driving joint walk q_B to q_B^d (eqs. 17-25)
    LANDED = "landed"        # q_B at q_B^d within tolerance: holding the final configuration
    HOLDING = "holding"      # no recovery possible (mode, plan): the actuated joints held
    STOPPED = "stopped"      # a second failure: safe stop, brakes requested


# The allowed transitions, all in one place.  LANDED -> PHASE2: a drift (model error) out of
# the landing tolerance is taken up again by the law.
TRANSITIONS: dict[Phase, frozenset[Phase]] = {
    Phase.NOMINAL: frozenset({Phase.PHASE1, Phase.HOLDING}),
    Phase.PHASE1: frozenset({Phase.PHASE2, Phase.STOPPED}),
    Phase.PHASE2: frozenset({Phase.LANDED, Phase.STOPPED}),
    Phase.LANDED: frozenset({Phase.PHASE2, Phase.STOPPED}),
    Phase.HOLDING: frozenset({Phase.STOPPED}),
    Phase.STOPPED: frozenset(),
}

PHASE2_PHASES = frozenset({Phase.PHASE2, Phase.LANDED})


class TransitionError(RuntimeError):
    pass


@dataclasses.dataclass
class ControllerConfig:
    q0: np.ndarray
    q_nominal_goal: np.ndarray
    p_desired: np.ndarray
    period: float = default("control.period")
    T1: float = default("phase1.duration")   # phase 1 ends T1 after the start, or later:
    # ... at least this long after the detection
    phase1_min_remaining: float = default("phase1.min_remaining")
    phase2: Phase2Config = dataclasses.field(default_factory=Phase2Config)
    law: str = default("phase2.law")
    driving_joint: int | None = None  # 0-based; None = automatic
    pole: float = default("control.pole")
    hold_pole: float = default("control.hold_pole")   # the feedback's pole in the gravity hold
    hold_dither: float = 0.0          # ... and the held joints' dither, peak [rad] (0: none)
    observe: float = 0.1              # rest after each cycle before the next decision [s]
    # integral action on the joint feedback (0: off) [s]
    integral_time: float = default("control.integral_time")
    estimator: EstimatorConfig = EstimatorConfig()   # off unless sensor noise is configured
    settle_at: float | None = None    # predictive law: from then on only brake (None: never)
    deadline: float | None = None     # the task's end t_f: no excursion that ends after it
    identify: bool = default("phase2.identify")          # identify the coupling on line
    hold_replan: bool = default("phase2.hold_replan")    # re-plan around a held link
    gravity_hold: bool = default("phase2.gravity_hold")  # hold the landed link by a tilt
    disturbance_gain: float = default("control.disturbance_gain")   # [1/s] (0: off)
    velocity_std: float = 0.0         # the sensors' qdot error (the identifier's weights)
    # periods from a state to when its answer acts (delay.py)
    command_delay: int = default("control.command_delay")
    # phase-2 decisions asked this far ahead of their instant [s] (0: in the step, at it)
    decision_lead: float = default("control.decision_lead")


@dataclasses.dataclass(frozen=True)
class ReplanResult:
    success: bool
    reason: str                      # "ok" | "unreachable" | "not_recoverable" | ...
    message: str
    q_desired: np.ndarray | None = None
    driving_joint: int | None = None
    coupling: Coupling | None = None


@dataclasses.dataclass(frozen=True)
class ControllerSummary:
    """What the controller is doing, frozen: results, /diagnostics and the demo read this."""

    phase: Phase
    label: str                       # wire text: "phase2 cycle 3 (coast/landing)", ...
    n_joints: int
    failed: int | None = None        # 0-based
    second_failed: int | None = None
    q_desired: np.ndarray | None = None
    t_phase1_end: float | None = None
    driving_joint: int | None = None
    cycles: int = 0
    landed_at: float | None = None
    replan: ReplanResult | None = None
    events: tuple[tuple[float, str], ...] = ()
    note: str = ""                   # phase 2: why it is not landing (settling), or ""
    phase2_start_speed: float | None = None   # |qdot_B| at phase 2's first decision [rad/s]
    identified: Coupling | None = None        # the coupling identified on line, once it is
    identified_beta: float | None = None      # ... and the free joint's viscous decay [1/s]
    held_replans: int = 0            # q^d re-planned around a held link (phase2.hold_replan)
    saturated_samples: int = 0       # control samples whose command hit an effort limit

    @property
    def active(self) -> np.ndarray:
        return np.array([j for j in range(self.n_joints)
                         if j != self.failed and j != self.second_failed])

    @property
    def brakes_requested(self) -> bool:
        return self.phase is Phase.STOPPED


@dataclasses.dataclass(frozen=True)
class _HeldAsk:
    """A re-plan around a held link asked beside the loop: its future and what it is for."""

    future: Future
    qB: float
    where: str
    withstood: float


class FaultTolerantController:
    def __init__(self, robot: Robot, cfg: ControllerConfig) -> None:
        if cfg.law not in ("paper", "predictive"):
            raise ValueError(f"phase2.law must be 'paper' or 'predictive', got {cfg.law!r}")
        self.robot = robot
        self.cfg = cfg
        self.pfl = SampledPFL(robot, cfg.period, pole=cfg.pole, integral_time=cfg.integral_time,
                              predict_substeps=1)
        self.n = robot.nv
        self.all = np.arange(self.n)
        self.nominal = Fig2Profile(np.asarray(cfg.q0, float), np.asarray(cfg.q_nominal_goal, float),
                                   0.0, cfg.T1)
        self.phase = Phase.NOMINAL
        self.cycle_label = ""        # phase 2: "cycle 3 (coast/landing)"
        self.failed: int | None = None
        self.second_failed: int | None = None
        self.active = self.all
        self.passive = np.zeros(0, dtype=int)
        self.profile: Profile = self.nominal
        self.q_desired: np.ndarray | None = None
        self.t_phase1_end: float | None = None
        self.law = None
        self.nz: int | None = None
        self.segments: list[Phase2Segment] = []
        self.cycles = 0
        self.landed_at: float | None = None
        self.replan_result: ReplanResult | None = None
        self.planning: tuple[int, np.ndarray] | None = None   # (joint, q) while a plan is due
        self.events: list[tuple[float, str]] = [(0.0, Phase.NOMINAL.value)]
        self._history: AppendLog = AppendLog()    # (t, q_B, w_B, at_rest)
        self._phase1_from: float | None = None   # the time phase 1's profile starts from
        self.phase1_reanchored_at: float | None = None
        self.estimator = joint_state_estimator(robot, cfg.period, cfg.estimator)
        self._tau_held = np.zeros(self.n)
        self.delay = (DelayCompensator(robot.with_own_data(), cfg.period, cfg.command_delay)
                      if cfg.command_delay > 0 else None)
        self.saturated_samples = 0          # control samples whose command was clamped
        self.phase2_start_speed: float | None = None
        self.identifier: CouplingIdentifier | None = None
        # what the model leaves out (gravity of COMs off by a centimetre, masses off by
        # 20 %), estimated by a momentum observer on the controller's own model and taken
        # off in the PFL: the integral action alone let the held wrist joint_4 give to the
        # swinging free link's changing gravity load (90th percentile 6.3e-5 rad at rest
        # with COMs off by 1 cm; 3.3e-6 with the observer), which tilted the free axis and
        # let gravity speed the link up and slow it down on every coast
        self.dob = (MomentumObserver(robot.with_own_data(), cfg.disturbance_gain)
                    if cfg.disturbance_gain > 0 else None)
        self._disturbance: np.ndarray | None = None
        self._driver_at: tuple | None = None      # (active, nz, nz's index in active)
        self._measured: tuple[np.ndarray, np.ndarray] | None = None
        # a free link that friction holds (phase2/held.py): watched while the driver moves;
        # once found held, q^d is re-planned around it and the arm transfers there
        self.watch: HoldWatch | None = None
        self.held_replans = 0
        self.held_note = ""
        self.hold_settle_note = ""
        self._transfer: QuinticProfile | PathProfile | None = None
        self._no_held_plan_at: float | None = None   # q_B where the last held re-plan failed
        # (q_B, the strongest nudge there is) sent where the link was held
        self._strongest_nudge: tuple[float, Nudge] | None = None
        # realtime: that re-plan computed beside the loop (plan_held_beside)
        self._held_submit: Callable[[tuple], Future] | None = None
        self._held_pending: _HeldAsk | None = None
        # once the link is close to q_B^d and slow: gravity holds it (phase2/gravity_hold)
        self.gravity_hold: GravityHold | None = None
        # the held joints' tilt the hold last asked, and (since when, that tilt, over how
        # long) while a released hold's tilt is eased out (_eased_tilt)
        self._tilt: np.ndarray | None = None
        self._tilt_out: tuple[float, np.ndarray, float] | None = None
        self.ahead = (DecisionsAhead(cfg.decision_lead, cfg.period)
                      if cfg.decision_lead > 0 else None)

    def decide_beside(self, submit: Submit) -> DecisionsAhead:
        """Phase-2 decisions computed by ``submit`` (beside the control loop), asked at least
        control.decision_lead ahead (phase2/ahead.py); the scheduler, to be told how long
        each took (:meth:`DecisionsAhead.took`)."""
        h = self.cfg.period
        self.ahead = DecisionsAhead(max(self.cfg.decision_lead, MIN_PERIODS * h), h, submit)
        self.ahead.lead = max(self.ahead.lead, FIRST_LEAD_S)
        return self.ahead

    def plan_held_beside(self, submit: Callable[[tuple], Future]) -> None:
        """Re-plans around a link that friction holds computed by ``submit`` (the inputs of
        :func:`~ftc_core.recovery.held_plan_or_error` -> a future of its answer), beside
        the control loop: the actuated joints hold still (and the link with them) until it
        is in."""
        self._held_submit = submit

    # ------------------------------------------------------------- the state
    @property
    def label(self) -> str:
        """The phase as published: the state, and in phase 2 its cycle label."""
        if self.phase is Phase.PHASE2 and self.cycle_label:
            return f"phase2 {self.cycle_label}"
        if self.planning is not None:
            return f"{self.phase.value} (re-planning)"
        return self.phase.value

    @property
    def brakes_requested(self) -> bool:
        return self.phase is Phase.STOPPED

    def _enter(self, t: float, phase: Phase, cycle_label: str = "") -> None:
        if phase is not self.phase and phase not in TRANSITIONS[self.phase]:
            raise TransitionError(f"controller: {self.phase.value} -> {phase.value} is not allowed")
        before = self.label
        self.phase, self.cycle_label = phase, cycle_label
        if self.label != before:
            self.events.append((t, self.label))

    def summary(self) -> ControllerSummary:
        idf = self.identifier
        return ControllerSummary(
            phase=self.phase, label=self.label, n_joints=self.n, failed=self.failed,
            second_failed=self.second_failed,
            q_desired=None if self.q_desired is None else self.q_desired.copy(),
            t_phase1_end=self.t_phase1_end, driving_joint=self.nz, cycles=self.cycles,
            landed_at=self.landed_at, replan=self.replan_result, events=tuple(self.events),
            note="; ".join(x for x in (self.law.note if self.law is not None else "",
                                       self.hold_settle_note, self.held_note,
                                       self._gravity_note()) if x),
            phase2_start_speed=self.phase2_start_speed,
            identified=idf.coupling() if idf is not None and idf.identified else None,
            identified_beta=idf.beta if idf is not None and idf.identified else None,
            held_replans=self.held_replans, saturated_samples=self.saturated_samples)

    # ----------------------------------------------------------------- replan
    def on_fault(self, joint: int, t: float, q: np.ndarray, v: np.ndarray,
                 mode: str = "free_swinging") -> ReplanResult:
        """Re-plan after a failure of ``joint`` (0-based) detected at t: :meth:`begin_fault`,
        the plan, :meth:`finish_fault`, all at t."""
        decided = self.begin_fault(joint, t, q, v, mode)
        if decided is not None:
            return decided
        return self.finish_fault(t, q, v, plan_or_error(self.plan_inputs()))

    def plan_inputs(self) -> tuple:
        """The arguments of :func:`~ftc_core.recovery.plan_recovery` for the failure being
        planned for (a robot with its own data: the plan may run in another thread)."""
        joint, q = self.planning
        return (self.robot.with_own_data(), self.cfg.p_desired, joint, q.copy(),
                self.cfg.driving_joint)

    def begin_fault(self, joint: int, t: float, q: np.ndarray, v: np.ndarray,
                    mode: str = "free_swinging") -> ReplanResult | None:
        """What a failure of ``joint`` detected at t changes at once: the joint is free (the
        feedback linearization treats it as passive from this step on) and the actuated
        joints keep their reference.  The result when nothing is to be planned (a re-send,
        a second failure, a mode the method does not recover); None when a plan is due
        (:meth:`plan_inputs`, then :meth:`finish_fault`)."""
        names = self.robot.joint_names
        if self.delay is not None and joint not in self.delay.failed:
            self.delay.failed.append(joint)
        if self.failed is not None:
            if joint == self.failed or self.second_failed is not None:
                return self.replan_result     # known already (a re-send), or stopped
            # two free joints: phase 2 drives one free joint through the coupling of one
            # actuated joint (eqs. 17-25); it has no law for two, so stop safely
            self.passive = np.array(sorted({self.failed, joint}))
            self.active = np.array([j for j in self.all if j not in self.passive])
            self.second_failed = joint
            # a second free link (joint 2 or 3 of the PUMA falls under gravity) cannot be held
            # by the others: a category-1 stop -- hold, and ask the plant for its brakes
            return self._stop(t, q, Phase.STOPPED, "second_failure",
                              f"a second actuator ({names[joint]}) failed during the "
                              f"recovery from {names[self.failed]}: the method recovers one "
                              "free joint; safe stop: brakes requested, actuated joints held")
        self.failed = joint
        self.estimator.mark_free(joint)
        self.active = np.array([j for j in self.all if j != joint])
        self.passive = np.array([joint])
        if mode != "free_swinging":
            return self._stop(t, q, Phase.HOLDING, "unsupported_mode",
                              f"{names[joint]} fault mode {mode!r}: the two-phase method "
                              "is for free-swinging failures; holding the actuated joints")
        self.planning = (joint, np.array(q, dtype=float))
        return None

    def finish_fault(self, t: float, q: np.ndarray, v: np.ndarray,
                     rp: RecoveryPlan | PlanningError) -> ReplanResult:
        """Start the recovery from the state at t (the detection's, or the one when a plan
        computed beside the control loop came in): phase 1 from where the arm is."""
        joint = self.planning[0]
        self.planning = None
        names = self.robot.joint_names
        if isinstance(rp, PlanningError):
            return self._stop(t, q, Phase.HOLDING, rp.reason, str(rp))
        plan, nz, coupling = rp.final, rp.driving_joint, rp.coupling
        self.q_desired = plan.q_desired
        self.nz = nz
        t_end = max(self.cfg.T1, t + self.cfg.phase1_min_remaining)
        a0 = self.profile.sample(t)[2][self._idx(self.profile, self.active)]
        self.profile = QuinticProfile(q[self.active].copy(), v[self.active].copy(), a0,
                                      plan.q_desired[self.active].copy(), t, t_end)
        self.t_phase1_end = t_end
        self._phase1_from = t
        qB_d = float(plan.q_desired[joint])
        if self.cfg.law == "predictive":
            pred = SampledCyclePredictor(coupling, self.cfg.phase2.T, self.cfg.period,
                                         self.pfl.k1, self.pfl.k2)
            self.law = PredictiveLaw(coupling, qB_d, self.cfg.phase2, predictor=pred,
                                     settle_at=self.cfg.settle_at,
                                     deadline=self.cfg.deadline)
            if self.cfg.identify:
                self.identifier = CouplingIdentifier(
                    coupling, self.cfg.period, self.cfg.velocity_std,
                    differenced=self.estimator.cfg.quantization > 0)
            if self.cfg.hold_replan:
                self.watch = HoldWatch(self.cfg.velocity_std)
            if self.cfg.gravity_hold:
                gh = GravityHold(self.robot, plan.q_desired, joint, self.active,
                                 self.cfg.period, noisy=self.estimator.enabled,
                                 dither=self.cfg.hold_dither,
                                 quantized=self.estimator.cfg.quantization > 0)
                if self.cfg.deadline is not None:
                    gh.land_by = self.cfg.deadline - self.cfg.phase2.park_time
                self.gravity_hold = gh if gh.available else None
        else:
            self.law = PaperLaw(coupling, qB_d, self.cfg.phase2)
        self._enter(t, Phase.PHASE1)
        self.replan_result = ReplanResult(
            True, "ok",
            f"re-planned for free {names[joint]}: q^d = {np.round(plan.q_desired, 4).tolist()},"
            f" phase 1 until {t_end:.2f} s, phase 2 drives {names[nz]} "
            f"(a2bar/a3bar = {coupling.ratio:.4f}), {self.cfg.law} law",
            plan.q_desired, nz, coupling)
        return self.replan_result

    def _stop(self, t, q, phase: Phase, reason, message) -> ReplanResult:
        self.profile = _Hold(q[self.active].copy())
        if self.ahead is not None:
            self.ahead.cancel()
        self._held_pending = None
        self._enter(t, phase)
        self.replan_result = ReplanResult(False, reason, message)
        return self.replan_result

    # ------------------------------------------------------------------- step
    @staticmethod
    def _idx(profile, active):
        # the nominal profile covers all joints; re-planned ones cover the active joints
        if isinstance(profile, Fig2Profile):
            return active
        return slice(None)

    def step(self, t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """The torque to hold until the next sample, from the measured (q, qdot) at t."""
        self._measured = (q, v)
        self.estimator.observe_disturbance(self._disturbance)
        # the torque the actuators held over the last interval
        held = self._tau_held if self.delay is None else self.delay.applied
        q, v = self.estimator.update(q, v, held)
        if self.dob is not None:
            self._disturbance = self.dob.update(t, q, v, held).copy()
        if self.delay is not None:
            # answer the state the arm will be in when this command acts (and identify on
            # it: raw readings are d periods behind the driver's motion the law plans)
            t, q, v = self.delay.predict(t, q, v)
            self._measured = (q, v)
        tau = self._step(t, q, v)
        # the actuators' limits: a command beyond them is clamped here, where the feedback is,
        # not left to the plant (its integral then stops against the limit)
        lim = self.robot.effort_limit
        # (np.count_nonzero is a quarter of ndarray.any's cost; a NaN is over neither way)
        over = np.abs(tau) > lim
        if np.count_nonzero(over):
            tau = np.minimum(np.maximum(tau, -lim), lim)
            self.pfl.unwind(over[self.active])
            self.saturated_samples += 1
        self._tau_held = tau
        if self.delay is not None:
            self.delay.sent(tau)
        return tau

    def _step(self, t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        h = self.cfg.period
        if self._phase1_from is not None and self.phase is Phase.PHASE1:
            if t > self._phase1_from + 1.5 * h:
                self._reanchor_phase1(t, q, v)
            self._phase1_from = None
        if self.phase is Phase.PHASE1 and t >= self.t_phase1_end - 1e-9:
            self._enter(t, Phase.PHASE2)
        if self.phase in PHASE2_PHASES:
            return self._phase2_step(t, q, v)
        idx = self._idx(self.profile, self.active)
        q_r, v_r, _ = self.profile.sample(t)
        a_m = self.profile.mean_accel(t, h)
        return self.pfl.torque(q, v, self.active, self.passive, q_r[idx], v_r[idx], a_m[idx],
                               self._disturbance)

    def _reanchor_phase1(self, t: float, q: np.ndarray, v: np.ndarray) -> None:
        """Phase 1 from where the arm is when the first re-planned command is computed.

        Offline and in lockstep that is the state the failure was detected at.  In realtime
        the arm moves on (or the sim brakes it) while the re-plan is computed: a realtime run
        on a loaded machine answered 0.55 s later with a profile still anchored at detection
        (replayed offline: 2552 N m asked of joint 1, limit 97.6), and its feedback saturated
        every joint for the rest of the run."""
        t_end = max(self.t_phase1_end, t + self.cfg.phase1_min_remaining)
        self.profile = QuinticProfile(q[self.active].copy(), v[self.active].copy(),
                                      np.zeros(len(self.active)), self.profile.q1, t, t_end)
        self.t_phase1_end = t_end
        self.phase1_reanchored_at = t

    def _driving_ref(self, t: float) -> tuple[float, float]:
        return self._driving(t)[1:]

    def _driving(self, t: float) -> tuple[int, float, float]:
        """(the joint driven at t, its displacement and velocity on the cycle)."""
        for s in self.segments:
            if s.t0 <= t < s.t1 and s.v_max > 0:
                x, vel, _ = cyclic_profile(t - s.t0, s.v_max, s.T)
                return (self.nz if s.driver is None else s.driver), x, vel
        return self.nz, 0.0, 0.0

    def _phase2_step(self, t, q, v):
        B = self.failed
        if self._transfer is not None and t < self._transfer.t1 - 1e-9:
            return self._transfer_step(t, q, v)
        gh = self.gravity_hold
        if gh is not None and gh.engaged_at is not None:
            gh.check_progress(t, float(q[B]), self.cfg.settle_at)
            if gh.keeps(float(q[B]), float(v[B])):
                return self._gravity_step(t, q, v)
            # knocked out of its reach: the law decides again (from the next decision)
            self._release_gravity(t)
        driver, x_drv, v_ref = self._driving(t)
        at_rest = (x_drv, v_ref) == (0.0, 0.0)
        qB, wB = self._momentum_state(q, v) if at_rest else (float(q[B]), float(v[B]))
        self._history.append((t, qB, wB, at_rest))
        if self.identifier is not None and driver == self.nz:
            # the free joint's raw readings (the filter's estimates lean on the wrong
            # model); the driver's filtered velocity (raw where the readings are
            # differenced: CouplingIdentifier.differenced) and its reference
            qm, vm = self._measured
            held = self.active[self.active != self.nz]
            rigid = held.size == 0 or float(np.max(np.abs(v[held]))) < \
                self.identifier.tuning.rigid_velocity
            v_drv = vm[self.nz] if self.identifier.differenced else v[self.nz]
            self.identifier.add(float(v_drv), v_ref, float(qm[B]), float(vm[B]), rigid)
        if self.watch is not None and not at_rest:
            a = np.zeros(self.n)
            a[driver] = (self._driving_ref(t + self.cfg.period)[1] - v_ref) / self.cfg.period
            self.watch.driven_sample(float(v[B]), lambda: torque_demand(self.robot, q, v, a, B))
        if len(self._history) > 200:
            del self._history[:100]
        if not self.segments or t >= self.segments[-1].t1 - 1e-9:
            last = self.segments[-1] if self.segments else None
            self._transfer = None
            if last is not None and (last.v_max > 0 or last.kind is SegmentKind.TRANSFER) \
                    and self.cfg.observe > 0:
                # the driver just stopped: watch the free link a moment before deciding
                self.segments = [Phase2Segment(t, self.cfg.observe, 0.0, SegmentKind.OBSERVE)]
                return self._hold_driving(t, q, v)
            if self._held_pending is not None:
                step = self._await_held(t, q, v)
                if step is not None:
                    return step
            if self.held_replans:
                if self._held_decide(t, q, v):
                    return self._transfer_step(t, q, v)
                return self._hold_driving(t, q, v)
            ahead, got = self.ahead, None
            if ahead is not None and ahead.asked is not None:
                got = ahead.collect(t)
                if got is ahead.WAITING:
                    self.segments = [Phase2Segment(t, self.cfg.period, 0.0, SegmentKind.DECIDE)]
                    return self._hold_driving(t, q, v)
                if isinstance(got, Answer):
                    self.law, self.segments = got.law, got.segments
                    return self._after_decision(t, q, v, got.qB, got.wB)
            qB, wB = self._estimate_free_state(t, qB, wB)
            if self.phase2_start_speed is None:
                self.phase2_start_speed = abs(wB)
            # held: judged on the sample itself (a fit over a coast that stopped within
            # milliseconds still slopes: -0.057 rad/s for a link at rest)
            if self.watch is not None and self.watch.held_after(float(v[B])) and \
                    self._start_held(t, q):
                return self._transfer_step(t, q, v)
            idf = self.identifier
            if idf is not None and idf.identified:
                c = idf.coupling()
                self.law.use_identified(c, idf.beta, idf.coulomb)
            gh = self.gravity_hold
            if isinstance(self.law, PredictiveLaw):
                # where the hold would take over at a decision (_engage_gravity), so the law
                # can brake or send a link into it rather than send it round; faster coming
                # against the law's landing once too late for the law to send it round (a
                # hold taking those sooner let PUMA links escape it at phase 2's start)
                if gh is not None:
                    gh.weak_coupling(self.law.w_app < self.cfg.phase2.approach_velocity,
                                     self.law.s_a if self.law.late(t) else 0.0)
                self.law.set_capture(gh.reach() if gh is not None and gh.available
                                     and not self.held_replans else None)
            if ahead is not None and got is not ahead.FAILED:
                t_at = ahead.ask(self.law, t, qB, wB)
                self.segments = [Phase2Segment(t, t_at - t, 0.0, SegmentKind.DECIDE)]
                return self._hold_driving(t, q, v)
            self.segments = self.law.decide(t, qB, wB)
            return self._after_decision(t, q, v, qB, wB)
        return self._hold_driving(t, q, v)

    def _after_decision(self, t: float, q: np.ndarray, v: np.ndarray, qB: float,
                        wB: float) -> np.ndarray:
        """What a decision of the law (self.segments, from (qB, wB) at t) starts."""
        if self._rest_replan(t, q, v):
            return self._transfer_step(t, q, v)
        drive = [s for s in self.segments if s.v_max > 0]
        probe = self._probe(t, q, v, qB, wB) if not drive else None
        if probe is not None:
            # at rest far from the target and the law would leave it there: a link that
            # friction holds shows itself in one cycle (seen: a campaign draw that sat
            # at rest 1.39 rad short from phase 2's start to t_f without a cycle)
            T, driver = self.cfg.phase2.T, None
            if self._no_held_plan_at is not None:
                # a nudge: the driver and period whose coupling exceeds the friction seen
                nudge = nudge_cycle(self.robot, q, self.failed, self.active, probe, T,
                                    self._withstood())
                T, driver = nudge.period, nudge.driver
                if not nudge.enough:      # the strongest there is: if it holds, no more
                    self._strongest_nudge = (qB, nudge)
            self.segments = drive = [Phase2Segment(t, T, probe, SegmentKind.PROBE,
                                                   driver)]
        if drive and self.watch is not None:
            self.watch.cycle_started(self.law.predict(
                qB, wB, drive[0].v_max, max(drive[0].t0 - t, 0.0))[1])
        kinds = {s.kind for s in self.segments}
        if kinds & DRIVEN:
            self.cycles += 1
        if self.law.landed:
            if self.landed_at is None:
                self.landed_at = t
            self._enter(t, Phase.LANDED)
            if self._engage_gravity(t, q, v):
                return self._gravity_step(t, q, v)
        elif self._engage_gravity(t, q, v):
            return self._gravity_step(t, q, v)
        else:
            kinds = "/".join(s.kind for s in self.segments)
            self._enter(t, Phase.PHASE2, f"cycle {self.cycles} ({kinds})")
        return self._hold_driving(t, q, v)

    # ---------------------------------------------------------- a held link
    def _start_held(self, t: float, q: np.ndarray) -> bool:
        """The free link is held by friction where it is: re-plan q^d around it
        (q_B^d = q_B, g_B(q^d) = 0) and start a transfer slow enough for it to stay held.
        False (with the reason in the note) when there is no such plan or no time for it.
        (q_B as measured, not the momentum state: that is where a *free* link would go.)
        Beside the loop (plan_held_beside) True once the plan is asked: the actuated
        joints hold until it is in (:meth:`_await_held`)."""
        B = self.failed
        q_now = np.array(q, dtype=float)
        qB = float(q_now[B])
        withstood = self._withstood()
        where = (f"{self.robot.joint_names[B]} held by friction at {qB:.4f} rad (withstood "
                 f"{withstood:.3g} N m)")
        # a plan costs 0.2-0.4 s and gives the same answer for a link that has not moved:
        # not again then (a draw held past its joint limit was re-planned after each of 20
        # cycles that did not move it; one that slips a little may find a plan, and did)
        last = self._no_held_plan_at
        if last is not None and abs(float(wrap_angle(qB - last))) < HELD.same_place:
            return False
        g_target = self._held_gravity_target(q_now)
        if self._held_submit is not None:
            inputs = (self.robot.with_own_data(), self.cfg.p_desired, B, q_now, g_target)
            self._held_pending = _HeldAsk(self._held_submit(inputs), qB, where, withstood)
            self._await_segment(t)
            if self.phase is Phase.PHASE2:
                self._enter(t, Phase.PHASE2, f"cycle {self.cycles} (held: re-planning)")
            return True
        try:
            plan = plan_held_configuration(self.robot, self.cfg.p_desired, B, q_now, g_target)
        except PlanningError as exc:
            plan = exc
        return self._held_transfer(t, q_now, plan, qB, where, withstood)

    def _held_gravity_target(self, q_now: np.ndarray) -> float:
        """The g_B a re-plan around a held link ends at: the model's g_B where it is held
        now, which the plant's friction is holding (0 where phase 1 left its axis vertical):
        the model's gravity error changes less from there to the re-plan than it is large.
        With masses and COMs off, g_B = 0 in the model can put 0.004-0.012 N m on the PUMA's
        wrist in the plant, over its 0.003-0.009 N m of friction (docs/results.md)."""
        return float(self.robot.gravity(q_now)[self.failed])

    def _await_segment(self, t: float) -> None:
        self.segments = [Phase2Segment(t, self.cfg.period, 0.0, SegmentKind.DECIDE)]

    def _await_held(self, t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray | None:
        """A decision while the re-plan around a held link is computed beside the loop:
        hold until it is in, then start its transfer (the step's torque), or None: no plan
        or no time for it, the law decides."""
        ask = self._held_pending
        if not ask.future.done():
            self._await_segment(t)
            return self._hold_driving(t, q, v)
        self._held_pending = None
        try:
            plan = ask.future.result()
        except Exception as exc:  # noqa: BLE001 - a worker that died is no plan, not a crash
            plan = PlanningError("worker_died", f"the re-plan's worker failed: {exc}")
        if self._held_transfer(t, np.array(q, dtype=float), plan, ask.qB, ask.where,
                               ask.withstood):
            return self._transfer_step(t, q, v)
        return None

    def _held_transfer(self, t: float, q_now: np.ndarray, plan: Plan | PlanningError,
                       qB: float, where: str, withstood: float) -> bool:
        """Start the transfer to a re-plan around the held link (True), or say why not."""
        tn = HELD
        if isinstance(plan, PlanningError):
            self._no_held_plan_at = qB
            self.held_note = f"{where}: no re-plan around it ({plan})"
            return False
        allowed = tn.demand_fraction * withstood
        tr = transfer_duration(self.robot, q_now, plan.q_desired, self.failed, allowed)
        if tr is None:
            # the straight line tilts the link on the way (~2 ms for the path)
            via = gravity_balanced_path(self.robot, q_now, plan.q_desired, self.failed)
            tr = None if via is None else transfer_duration(
                self.robot, q_now, plan.q_desired, self.failed, allowed, via=via)
        if tr is None:
            self.held_note = (f"{where}: a transfer to its re-plan, straight or balanced, puts "
                              f"more gravity torque on it than {allowed:.3g} N m")
            return False
        if self.cfg.deadline is not None and t + tr.duration + tn.end_margin > self.cfg.deadline:
            self.held_note = (f"{where}: its re-plan's transfer ({tr.duration:.1f} s) would "
                              f"not end before t_f")
            return False
        act = self.active
        self.q_desired = plan.q_desired.copy()
        self.law.retarget(qB)
        self._transfer = (
            QuinticProfile(q_now[act].copy(), np.zeros(len(act)), np.zeros(len(act)),
                           plan.q_desired[act].copy(), t, t + tr.duration)
            if tr.via is None else PathProfile(tr.via[:, act], t, t + tr.duration))
        self.segments = [Phase2Segment(t, tr.duration, 0.0, SegmentKind.TRANSFER)]
        self.held_replans += 1
        self.held_note = (f"{where}: q^d re-planned around it (g_B kept at "
                          f"{self.robot.gravity(plan.q_desired)[self.failed]:.2g} N m in place "
                          "of h = 0), "
                          f"{tr.duration:.1f} s {'straight' if tr.via is None else 'balanced'} "
                          f"transfer at <= {allowed:.2g} N m on it (re-plan {self.held_replans})")
        self._enter(t, Phase.PHASE2, f"cycle {self.cycles} (transfer)")
        return True

    def _withstood(self) -> float:
        """The friction torque the free link is known to withstand [N m]: the largest demand
        it was seen to withstand while driven, or its identified Coulomb friction F_c =
        c M_BB (the model's M_BB, off by its mass error: HELD.identified_fraction of it)."""
        c = self.law.predict.coulomb if self.law is not None else 0.0
        return max(self.watch.withstood, HELD.identified_fraction * c * self.law.c.m_bb)

    def _rest_replan(self, t: float, q: np.ndarray, v: np.ndarray) -> bool:
        """Friction stops the link, and no step brings it in from where it rests (past
        q_B^d on the side the coupling pushes away, or steps too small for the way left):
        re-plan around it where it is (True: a transfer started)."""
        law = self.law
        if self.watch is None or law.landed or not getattr(law, "wants_rest_replan", False) \
                or abs(v[self.failed]) >= self.watch.rest:
            return False
        return self._start_held(t, q)

    def _held_decide(self, t: float, q: np.ndarray, v: np.ndarray) -> bool:
        """A decision once re-planned around a held link: landed where it is held, or a
        new re-plan if it crept away (True: a transfer started), or hold."""
        B, cfg = self.failed, self.cfg.phase2
        tn = self.law.tuning
        err = abs(float(wrap_angle(q[B] - self.q_desired[B])))
        band = tn.release_tol_q if self.phase is Phase.LANDED else 1.0
        rest = self.watch.rest
        if err < band * cfg.tol_q and abs(v[B]) < rest:
            self.segments = [Phase2Segment(t, cfg.T, 0.0, SegmentKind.HOLD)]
            self.law.taken_over(landed=True)
            if self.landed_at is None:
                self.landed_at = t
            self._enter(t, Phase.LANDED)
            return False
        self.law.taken_over(landed=False)
        if abs(v[B]) < rest and self.held_replans < HELD.max_replans and \
                self._start_held(t, q):
            return True
        self.segments = [Phase2Segment(t, cfg.T, 0.0, SegmentKind.HOLD)]
        self._enter(t, Phase.PHASE2, f"cycle {self.cycles} (hold)")
        return False

    def _probe(self, t: float, q: np.ndarray, v: np.ndarray, qB: float, wB: float
               ) -> float | None:
        """The peak driver velocity of a cycle that finds out whether a link at rest far
        from q_B^d is held, or None.  It is aimed at leaving a free link at only
        HELD.probe_ratio rest speeds (seen if it moves, and braked in one cycle), so it is
        no excursion: a law that starts none late (a slow approach speed
        can make phase 2's start already late) does not stop it."""
        law = self.law
        if self.watch is None or law.landed or abs(v[self.failed]) >= self.watch.rest:
            return None
        nudge = self._no_held_plan_at is not None
        if abs(float(wrap_angle(qB - law.qB_d))) < law.tuning.no_excursion_tol_q * law.cfg.tol_q:
            return None
        T = self.cfg.phase2.T
        # never in the settle time (a link at rest there stays at rest), and with time left
        # after it for a transfer and its check
        if self.cfg.settle_at is not None and t + T > self.cfg.settle_at:
            return None
        if self.cfg.deadline is not None and \
                t + T + HELD.min_duration + HELD.end_margin > self.cfg.deadline:
            return None
        if nudge:
            # held where no configuration around it is inside the limits: a cycle at full
            # speed may make it slip to where one is (3 campaign draws held at 1.73-1.88
            # rad, past joint 5's 1.745 rad limit; under a full-speed first cycle one of them
            # had slipped to 1.51 rad and was re-planned there) -- unless the strongest
            # nudge there is has already left it where it is
            done = self._strongest_nudge
            if done is not None and abs(float(wrap_angle(qB - done[0]))) < HELD.nudge_freed:
                n = done[1]
                tried = (f"the strongest nudge ({self.robot.joint_names[n.driver]} at full "
                         f"speed, T = {n.period:.2f} s, {n.demand:.3g} N m on it) did not "
                         "free it")
                if tried not in self.held_note:
                    self.held_note = f"{self.held_note}; {tried}"
                return None
            return self.cfg.phase2.v_max
        k = law.c.authority(qB, T)
        if k == 0:
            return None
        return law.solve_velocity(qB, wB, math.copysign(HELD.probe_ratio * self.watch.rest, k))

    def _transfer_step(self, t, q, v):
        tr, h = self._transfer, self.cfg.period
        if tr is None:              # its re-plan is being computed beside the loop
            return self._hold_driving(t, q, v)
        q_r, v_r, _ = tr.sample(t)
        return self.pfl.torque(q, v, self.active, self.passive, q_r, v_r,
                               tr.mean_accel(t, h), self._disturbance)

    def _momentum_state(self, q: np.ndarray, v: np.ndarray) -> tuple[float, float]:
        """(q_B, qdot_B) the free link will have once the actuated joints have settled at
        q^d.  With its axis vertical and no torque the free joint's momentum
        p_B = M_B. qdot is conserved up to terms quadratic in the velocities, so
        qdot_B + sum_j M_Bj / M_BB qdot_j is what qdot_B becomes when the others stop, and
        q_B moves by sum_j M_Bj / M_BB (q_j - q_j^d) as they return.  Under model error the
        driver settles for a few tenths of a second after a cycle: at 1e-5 rad/s times
        M_1B / M_BB = 2.7 that tail was half the landing tolerance, and decisions taken on
        the raw qdot_B declared landings that then drifted out (model masses +-10 %)."""
        B, act = self.failed, self.active
        M = self.robot.mass_matrix(q)
        r = M[B, act] / M[B, B]
        if self.identifier is not None and self.identifier.identified:
            # the driver's entry from the identified coupling the law uses (set at each
            # decision): with COMs off by 1 cm the model's M_1B / M_BB is off by tens of
            # percent
            c = self.law.c
            r[act == self.nz] = (c.a3bar + c.a2bar * np.cos(q[B] + c.qB_offset)) / c.m_bb
        return (float(q[B] + r @ (q[act] - self.q_desired[act])),
                float(v[B] + r @ v[act]))

    def _estimate_free_state(self, t: float, qB: float, wB: float) -> tuple[float, float]:
        """(q_B, qdot_B) at t fitted over the samples since the driver stopped (averages
        sensor noise); the fit's velocity slope is offered to the law (viscous decay)."""
        rest = []
        for s in reversed(self._history):
            if not s[3]:
                break
            rest.append(s[:3])
        # with noisy sensors the whole coast is fitted (its jitter averages out over it);
        # without, the last samples suffice
        n_fit = int(round(self.cfg.phase2.T / self.cfg.period)) if self.estimator.enabled \
            else None
        fit = fit_coast(rest[::-1], t, max_samples=n_fit)
        if fit is None:
            return qB, wB
        q0, w0, dw, n = fit
        self.law.observe_coast(w0, dw, n)
        return q0, w0

    # ------------------------------------------------------- the gravity hold
    def _engage_gravity(self, t: float, q: np.ndarray, v: np.ndarray) -> bool:
        """At a decision: hand the free link to the gravity hold once it is within its reach
        (landed by the law, or close and slow).  Never around a link that friction holds (its
        axis is not vertical there, and friction, not gravity, keeps it), nor one whose
        identified Coulomb friction stops it (friction is the brake: the hold's tilt would
        only move the actuated joints off q_A^d)."""
        gh = self.gravity_hold
        if gh is None or self.held_replans or self.law.predict.coulomb > 0.0:
            return False
        if not gh.captures(float(q[self.failed]), float(v[self.failed])):
            return False
        gh.engage(t, float(v[self.failed]))
        self.segments = []
        if self.phase is not Phase.LANDED:
            self._enter(t, Phase.PHASE2, f"cycle {self.cycles} (gravity hold)")
        return True

    def _release_gravity(self, t: float) -> None:
        gh = self.gravity_hold
        gh.release(t)
        if self._tilt is not None:
            self._tilt_out = (t, self._tilt, gh.tuning.tilt_slew)
            self._tilt = None
        self.pfl.set_pole(self.cfg.pole)
        self.law.taken_over(landed=False)
        self.segments = [Phase2Segment(t, self.cfg.observe, 0.0, SegmentKind.OBSERVE)]

    def _gravity_note(self) -> str:
        return self.gravity_hold.note() if self.gravity_hold is not None else ""

    def _gravity_step(self, t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        B, cfg = self.failed, self.cfg.phase2
        qB, wB = float(q[B]), float(v[B])
        if self.phase is not Phase.LANDED and \
                abs(float(wrap_angle(qB - self.q_desired[B]))) < cfg.tol_q and abs(wB) < cfg.tol_w:
            self.law.taken_over(landed=True)
            if self.landed_at is None:
                self.landed_at = t
            self._enter(t, Phase.LANDED)
        settle = self.cfg.settle_at
        if settle is not None and t >= settle - 1e-9 and self.landed_at is None \
                and not self.hold_settle_note:
            # the law's own settle note is written only at its decisions, which the hold
            # has taken over: say why this run may not land by t_f
            self.hold_settle_note = (
                f"not landed by t = {t:.2f} s (settle time): the gravity hold still brings "
                f"the link in (|q_B - q_B^d| = {abs(float(wrap_angle(qB - self.q_desired[B]))):.3g}"
                f" rad, |qdot_B| = {abs(wB):.3g} rad/s)")
        gh = self.gravity_hold
        off = self._tilt = gh.offset(t, qB, wB, v[self.active])
        if gh.holding and self.estimator.enabled and not self.estimator.cfg.quantization \
                and self.pfl.pole != self.cfg.hold_pole:
            # the joint feedback's pole once gravity holds the link (the measurement ran with
            # control.pole): softer jitters the held joints less under noise but lags the
            # tilt; with the filter's floor at 0.005 (EstimatorConfig.adapt_min) the default
            # keeps the stiff one (see control.hold_pole's description).  Not under a quantized
            # encoder, whose held joints the hold dithers: there the soft pole's lag keeps a
            # sub-step limit cycle of the link going (docs/tuning.md)
            self.pfl.set_pole(self.cfg.hold_pole)
        if gh.failed:                  # no authority after all: the law decides again
            self._release_gravity(t)   # (its tilt eased out from this sample on)
            return self._hold_driving(t, q, v)
        return self._hold_driving(t, q, v, off)

    def _driver_index(self, driver: int | None = None) -> int:
        """A driving joint's (phase 2's by default) place among the active ones (cached:
        asked every sample)."""
        driver = self.nz if driver is None else driver
        c = self._driver_at
        if c is None or c[0] is not self.active or c[1] != driver:
            c = self._driver_at = (self.active, driver,
                                   int(np.where(self.active == driver)[0][0]))
        return c[2]

    def _hold_driving(self, t, q, v, offset: np.ndarray | None = None):
        h = self.cfg.period
        qd = self.q_desired
        q_r = qd[self.active].copy()
        if offset is not None:
            q_r += offset
        if self._tilt_out is not None:
            q_r += self._eased_tilt(t)
        v_r = np.zeros(len(self.active))
        driver, x0, v0 = self._driving(t)
        x1, v1 = self._driving_ref(t + h)
        k = self._driver_index(driver)
        q_r[k] += x0
        v_r[k] = v0
        a_m = np.zeros(len(self.active))
        a_m[k] = (v1 - v0) / h
        return self.pfl.torque(q, v, self.active, self.passive, q_r, v_r, a_m,
                               self._disturbance)

    def _eased_tilt(self, t: float) -> np.ndarray:
        """A released hold's tilt, eased out along a raised cosine over the hold's slew time
        (GravityHoldTuning.tilt_slew): dropped in one sample it stepped the held joints'
        reference by up to the tilt limit, whose torque the supervisor read as another
        joint's failure (a PUMA campaign draw: joint_6 `torque_loss` 0.02 s after a
        release)."""
        t0, tilt, duration = self._tilt_out
        s = (t - t0) / duration
        if s >= 1.0:
            self._tilt_out = None
            return 0.0 * tilt
        return tilt * (0.5 * (1.0 + math.cos(math.pi * s)))


class _Hold(Profile):
    def __init__(self, q: np.ndarray) -> None:
        self.q = q
        self.t0, self.t1 = 0.0, float("inf")

    def sample(self, t):
        return self.q.copy(), 0 * self.q, 0 * self.q
