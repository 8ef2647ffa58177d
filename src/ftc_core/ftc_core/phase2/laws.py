"""The phase-2 laws (Section 4.3): decide the next segments at each cycle boundary.

* :class:`PaperLaw` - eqs. 17-23 as written (eq. 22 made dimensionally right).  It hunts and
  does not converge on this model (errata, "Convergence"); ftc reports that.
* :class:`PredictiveLaw` - predicts each cycle with the one-cycle map, coasts between cycles,
  and solves the braking cycle (start time and peak velocity) to land on (q_B^d, 0).

A new law subclasses :class:`Phase2Law` and implements ``decide``.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ..profiles import Phase2Segment, SegmentKind
from ..robot import wrap_angle
from .approach import HoldReach
from .coupling import Coupling, eq32_delta
from .predictor import ContinuousCyclePredictor, CyclePredictor
from .stepping import STEPPING, StepGain, plan_step, push_direction


@dataclasses.dataclass
class Phase2Config:
    T: float = 1.0
    w1: float = 2.0                  # W1 of eq. 20 (paper law)
    w2: float = 1.0                  # W2 of eq. 20 (paper law)
    v_max: float = 1.5               # limit on the driving joint's peak velocity [rad/s]
    approach_velocity: float = 0.4   # free-joint speed of the final approach [rad/s]
    tol_q: float = 5e-4              # landed: |q_B - q_B^d| [rad]
    tol_w: float = 2e-5              # landed: |qdot_B| [rad/s]
    park_time: float = 3.0           # parked this long before t_f: no friction step ends later


class Phase2Law:
    """Decides the next phase-2 segments at a cycle boundary (driving joint at rest)."""

    name = "base"

    def __init__(self, coupling: Coupling, qB_d: float, cfg: Phase2Config) -> None:
        self.c = coupling
        self.qB_d = qB_d
        self.cfg = cfg
        self.landed = False
        self.note = ""        # why the law is not landing, for /diagnostics and result.json

    def decide(self, t: float, qB: float, wB: float) -> list[Phase2Segment]:
        raise NotImplementedError

    def coast(self, qB: float, wB: float, t: float) -> tuple[float, float]:
        """(q_B, qdot_B) after t with the driving joint at rest (vertical axis: no torque on
        the free link, so it keeps its speed unless the law knows its friction)."""
        return qB + wB * t, wB

    def observe_coast(self, w0: float, dw: float, n_samples: int) -> None:
        """The free link was watched coasting (qdot_B ~ w0, slope dw): a law may learn."""

    def retarget(self, qB_d: float) -> None:
        """A new q_B^d (the arm re-planned around a link that friction holds): not landed."""
        self.qB_d = float(qB_d)
        self.landed = False

    def taken_over(self, landed: bool) -> None:
        """The controller's own landing (a gravity hold, a held link) has the free link
        landed (True) or let it go again (False); the law's next decisions start there."""
        self.landed = landed


class PaperLaw(Phase2Law):
    """Eqs. 17-23 with back-to-back cycles; v = 0 (coast a cycle) when eq. 18's sign forbids.

    Eq. 22 is used as dqbar = qdot T + dqdot T / 2 (the paper's T^2 is dimensionally wrong;
    with T = 1 s both agree).  The angle error of eq. 20 is wrapped to (-pi, pi].
    """

    name = "paper"

    def decide(self, t, qB, wB):
        cfg = self.cfg
        T = cfg.T
        e1 = float(wrap_angle(self.qB_d - qB))          # qbar^d - qbar
        e2 = 0.0 - wB
        beta = -0.5 * cfg.w1 * e1 * T - cfg.w2 * e2 + 0.5 * cfg.w1 * wB * T * T
        alpha = 0.5 * (0.25 * cfg.w1 * T * T + cfg.w2)
        d_w = -beta / (2 * alpha)                        # eq. 23
        unit = eq32_delta(self.c, qB, 1.0, T)           # eq. 18 per unit v^2
        v2 = d_w / unit if abs(unit) > 1e-15 else -1.0
        v = math.sqrt(min(v2, cfg.v_max**2)) if v2 > 0 else 0.0
        return [Phase2Segment(t, T, v, SegmentKind.CYCLE if v > 0 else SegmentKind.COAST)]


@dataclasses.dataclass(frozen=True)
class PredictiveTuning:
    """Every threshold of :class:`PredictiveLaw`, with the reason for it.

    Velocities are relative to the approach speed w_app or the creep w_creep, angles to
    tol_q, times to cycles of T: the law is the same at any scale.
    """

    # w_app <= this fraction of the largest one-cycle braking at v_max: margin for model error
    approach_brake_fraction: float = 0.6
    # the slowest creep is w_app / creep_divisor, but no slower than creep_min_tol_w tol_w
    # (it must still reach the target within a few cycles)
    creep_divisor: float = 100.0
    creep_min_tol_w: float = 20.0
    # each braking stage ends at |w| / creep_ratio: a model error of a fraction of the braking
    # then never reverses the link (it cannot be braked back from the other side)
    creep_ratio: float = 8.0
    # land on qdot_B = 0 in one cycle only from |qdot_B| <= final_landing_tol_w tol_w; faster,
    # brake in stages (each to |qdot_B| / creep_ratio, no slower than this): a landing off
    # by 20 % of its braking then leaves a residual within the goal whatever its sign, while
    # a larger residual on the far side cannot be braked near q_B^d (the coupling has one
    # sign there) and would need a whole excursion
    final_landing_tol_w: float = 25.0
    # ... but up to this many tol_w, when a stage no longer fits before the target, land in
    # one cycle anyway (passing the target at a creep costs an excursion)
    direct_landing_tol_w: float = 100.0
    # a stage ends this many cycles (at its end speed) short of the target
    stage_margin_cycles: float = 3.0
    # the link is in the landing window up to this many w_app
    landing_window: float = 1.5
    # a landing that needs a coast longer than this many cycles coasts one cycle and re-solves
    max_coast_cycles: float = 2.0
    # slower than this fraction of w_app is a crawl ...
    crawl_fraction: float = 0.5
    # ... and a crawl whose landing is more than this many cycles away speeds up first
    crawl_max_coast_cycles: float = 6.0
    # so does any link slower than w_app when speeding up to w_app (one cycle) reaches the
    # target this many cycles sooner: a reversal under a quantized encoder that left the
    # link at 0.23 rad/s, 4.9 rad the long way round, coasted 19 s and landed at 27 s
    speed_up_saving_cycles: float = 3.0
    # farther than this many cycles at the current speed: coast on, re-solved every cycle
    near_target_cycles: float = 3.0
    # the long way round is crossed at up to transit_ratio w_app, and no faster than one
    # braking cycle of approach_brake_fraction of the largest takes back to w_app, when that
    # lands speed_up_saving_cycles sooner than coasting at w_app (docs/tuning.md).  Only
    # with the coupling identified: before, the side of the approach itself may be wrong
    transit_ratio: float = 2.5
    # near the target with no landing found: halve the speed (factor on qdot_B), or slow
    # further, to what a staged landing needs, times this margin, in the way left
    slow_down_factor: float = 0.5
    landable_margin: float = 1.3
    # ... but no slower than this many tol_w (half the one-cycle landing speed)
    slow_down_floor_tol_w: float = 12.5
    # a touch-up creeps in again when within this many cycles at w_creep of the target
    touch_up_cycles: float = 4.0
    # just past the target, within this many tol_q: stop there (it cannot be braked back)
    past_target_tol_q: float = 4.0
    # a residual within (hold_tol_q tol_q, hold_tol_w tol_w) that no cycle improves: hold
    # (1e-3 rad: half the task tolerance; 5e-3 held a landing 2.7e-3 rad off that drifted)
    hold_tol_q: float = 2.0
    hold_tol_w: float = 5.0
    # once landed, hold until the state leaves (release_tol_q tol_q, release_tol_w tol_w):
    # hysteresis, so that sensor noise on an estimate at the landing tolerance does not
    # start a touch-up cycle that only adds error
    release_tol_q: float = 2.0
    release_tol_w: float = 2.0
    # within this many tol_q of the target never start an excursion
    no_excursion_tol_q: float = 20.0
    # ... unless it moves away, past the target, the way the coupling brakes (then going
    # round again is the only way in) and farther than this many tol_q
    no_excursion_past_tol_q: float = 2.0
    # slower than this [rad/s] the link is at rest: move it the way the coupling can push
    at_rest_velocity: float = 1e-3
    # a cycle is worth driving only if it takes out at least 2 % of the velocity error
    min_improvement: float = 0.98
    # with a gravity hold to hand the link to (:attr:`PredictiveLaw.capture`), brake it when
    # one cycle ends inside these fractions of the hold's capture region (the prediction is
    # off by a fraction of the braking under model error; the next decision re-measures)
    capture_margin_q: float = 0.8
    capture_margin_w: float = 0.5
    # where the law's own way in is a crawl or none (_send_to_capture), the link may be
    # sent into the hold's capture region at one of these fractions of its capture speed
    # (the fastest leaves a cycle's prediction error still capturable), or coast on into it
    # between capture_coast_fractions of it
    capture_send_fractions: tuple[float, ...] = (0.1, 0.2, 0.35, 0.5)
    capture_coast_fractions: tuple[float, float] = (0.05, 0.8)
    # a fast link that no cycle started now slows is braked by a cycle started after a
    # coast of one of these fractions of T (_brake_later)
    brake_delays: tuple[float, ...] = (0.125, 0.25, 0.375, 0.5, 0.625, 0.75, 0.875)
    # this many cycles in a row, each meant to slow a fast link (faster than the landing
    # window) with the coupling identified from the motion, that left it contrary_fraction
    # faster than they found it: the prediction is wrong at that speed, and no cycle meant to
    # slow the link is driven from contrary_speed_fraction of the slowest of them up.
    # Counted only with the coupling identified: before that, under COM error, a first
    # contrary cycle is common and the identification puts it right (docs/tuning.md)
    contrary_cycles: int = 2
    contrary_fraction: float = 0.05
    contrary_speed_fraction: float = 0.9


class PredictiveLaw(Phase2Law):
    """Land on (q_B^d, 0) with the exact one-cycle map; coast between cycles.

    Each decision (at a cycle boundary, driving joint at rest) measures (q_B, qdot_B) and:
    1. if the free link approaches from the side where the coupling can brake it
       (s_a = -sign of the authority at q_B^d), solves coast time tau and braking peak v
       so that coast + one cycle ends at (q_B^d, 0) -- or, when fast, at an intermediate
       slow creep short of it, so a second, small braking cycle lands with a small error;
    2. otherwise shapes qdot_B toward the approach speed with one cycle where the coupling
       has the needed sign, or coasts (at most one cycle) to where it has;
    3. the long way round (the right direction, the target far ahead) is crossed faster
       than w_app where one cycle can brake the link back near the target (the transit).
    A coast never exceeds one cycle: every decision re-measures, so the law is feedback.
    """

    name = "predictive"

    def __init__(self, coupling: Coupling, qB_d: float, cfg: Phase2Config,
                 predictor: CyclePredictor | None = None,
                 tuning: PredictiveTuning = PredictiveTuning(),
                 settle_at: float | None = None, deadline: float | None = None) -> None:
        super().__init__(coupling, qB_d, cfg)
        self.tuning = tuning
        # from this time on only brake: a run that has not landed by then must not end with
        # the free link spinning (it is left slower than when phase 2 found it)
        self.settle_at = settle_at
        self.deadline = deadline     # the end of the task (t_f): no excursion past it
        self._pending: tuple[float, float] | None = None   # (coast, predicted) qdot_B
        self._settle_from: float | None = None   # |qdot_B| before the last braking cycle
        self._settle_gave_up = False
        # the gravity hold's reach: where it takes the link over at a decision and its
        # approach from there; None without one (set_capture)
        self.capture: HoldReach | None = None
        self.cycles_driven = 0
        self.decisions_made = 0
        self._start_speed: float | None = None    # |qdot_B| at the first decision
        self._cycle_from: tuple[float, float] | None = None   # (|qdot_B|, predicted) then
        self._contrary: list[float] = []          # see PredictiveTuning.contrary_cycles
        self._unbrakable: float | None = None
        self.predict: CyclePredictor = predictor or ContinuousCyclePredictor(coupling, cfg.T)
        self.step_gain = StepGain()    # friction steps' measured / predicted displacement
        self._brakes_cache: dict[tuple, bool] = {}     # see _brakes_from
        # no step brings the link in from where it rests: the caller may re-plan around it
        self.wants_rest_replan = False
        self.set_coupling(coupling)

    def set_coupling(self, coupling: Coupling) -> None:
        """Use this coupling from now on (the model's, or one identified from the motion)."""
        cfg, tn = self.cfg, self.tuning
        self.c = coupling
        k_d = coupling.authority(self.qB_d, cfg.T)
        self.s_a = -1.0 if k_d > 0 else 1.0              # approach direction that can brake
        self.k_d = k_d
        brake = abs(k_d) * cfg.v_max**2
        self.w_app = min(cfg.approach_velocity, tn.approach_brake_fraction * brake) \
            if brake > 0 else 0.0
        self.w_creep = max(self.w_app / tn.creep_divisor, tn.creep_min_tol_w * cfg.tol_w)
        self.w_transit = min(tn.transit_ratio * self.w_app,
                             self.w_app + tn.approach_brake_fraction * brake)

    def observe_coast(self, w0: float, dw: float, n_samples: int) -> None:
        self.predict.learn_decay(w0, dw, n_samples)

    def use_identified(self, coupling: Coupling, beta: float, coulomb: float) -> None:
        """The coupling, viscous decay and Coulomb friction identified from the motion
        (eq. 27), in the predictor and the law from now on."""
        self.predict.use_identified(coupling, beta, coulomb)
        self.set_coupling(coupling)

    def set_capture(self, reach: HoldReach | None) -> None:
        """The gravity hold's reach: the region within which it takes the link over at a
        decision, and its approach from there (None: no hold), so that a decision can brake
        or send the link into it."""
        self.capture = reach

    def coast(self, qB: float, wB: float, t: float) -> tuple[float, float]:
        return self.predict.coast(qB, wB, t)

    # ---------------------------------------------------------------- helpers
    def _target_ahead(self, qB: float, wB: float, margin: float = 0.0) -> float:
        """The copy of q_B^d (mod 2 pi) ahead of q_B in the direction of motion."""
        d = float(wrap_angle(self.qB_d - qB)) - math.copysign(margin, wB)
        if d * wB < 0:
            d += 2 * math.pi * math.copysign(1.0, wB)
        return qB + d

    def _landable_speed(self, ahead: float, wB: float) -> float:
        """The fastest |qdot_B| a cycle from |wB| can end at that still leaves room for a
        staged landing (:meth:`_landing_plan`) before the target ``ahead`` away: the
        cycle itself covers about (|wB| + w) T / 2, a braking stage from w about
        (1 + 1 / creep_ratio) w T / 2 and its margin stage_margin_cycles w T / creep_ratio
        (times landable_margin)."""
        tn, T = self.tuning, self.cfg.T
        stage = ((1 + 1 / tn.creep_ratio) / 2 + tn.stage_margin_cycles / tn.creep_ratio) \
            * tn.landable_margin
        return max((ahead - 0.5 * abs(wB) * T) / ((0.5 + stage) * T), 0.0)

    def solve_landing(self, qB: float, wB: float, target: float, w_end: float = 0.0):
        """(tau, v) with predict(qB, wB, v, tau) = (target, w_end), or None."""
        T = self.cfg.T
        if wB == 0.0 or (w_end - wB) * wB >= 0:
            return None
        q_mid = target - (wB + w_end) * T / 4
        k = self.c.authority(q_mid, T)
        if k * (w_end - wB) <= 0:
            return None
        u_guess = (w_end - wB) / k                            # v^2
        tau = max((target - (wB + w_end) * T / 2 - qB) / wB, 0.0)

        # The sampled map is continuous but kinked in tau (the cycle's phase against the
        # 10 ms grid), so a 2-D Newton with a local slope hunts.  Instead: for each tau
        # solve v (smooth, 1-D) for the end velocity, then find tau by secant/bisection.
        vmax2 = self.cfg.v_max**2

        def u_for(tau_: float, u0: float) -> float | None:
            u_ = u0
            for _ in range(20):
                w1 = self.predict(qB, wB, math.sqrt(u_), tau_)[1] - w_end
                if abs(w1) < 1e-11:
                    return u_
                du = max(1e-9, 1e-5 * u_)
                slope = (self.predict(qB, wB, math.sqrt(u_ + du), tau_)[1] - w_end - w1) / du
                if slope == 0 or not math.isfinite(slope):
                    return None
                u_ = u_ - w1 / slope
                if not (0 < u_ < 4 * vmax2):
                    return None
            return u_ if abs(w1) < 1e-9 else None

        last_u = u_guess          # each solve of v starts from the last one found

        def g(tau_: float):
            nonlocal last_u
            u_ = u_for(tau_, last_u)
            if u_ is None:
                return None, None
            last_u = u_
            return self.predict(qB, wB, math.sqrt(u_), tau_)[0] - target, u_

        t0, (g0, _) = tau, g(tau)
        if g0 is None:
            return None
        t1 = max(tau + 0.05 * T, 0.0) if tau == 0.0 else tau - 0.05 * T
        g1, u1 = g(t1)
        if g1 is None:
            return None
        lo = hi = None
        for _ in range(40):
            if abs(g1) < 1e-9:
                break
            if g0 * g1 < 0:
                lo, hi = (t0, t1) if g0 < 0 else (t1, t0)
            t2 = t1 - g1 * (t1 - t0) / (g1 - g0) if g1 != g0 else t1 + 0.01
            if lo is not None and not (min(lo, hi) < t2 < max(lo, hi)):
                t2 = 0.5 * (lo + hi)                       # bisection when secant leaves
            t2 = min(max(t2, -0.5 * T), t0 + 20 * T)
            g2, u2 = g(t2)
            if g2 is None:
                return None
            t0, g0, t1, g1, u1 = t1, g1, t2, g2, u2
        if abs(g1) > 1e-7:
            # secant lost (a kink, or a far start): bracket on a coarse grid, then bisect
            grid = np.linspace(0.0, max(tau * 1.5, 2 * T), 24)
            vals = []
            for tg in grid:
                gv, uv = g(float(tg))
                vals.append((float(tg), gv, uv))
            br = [(a, b) for a, b in zip(vals, vals[1:])
                  if a[1] is not None and b[1] is not None and a[1] * b[1] <= 0]
            if not br:
                return None
            (ta, ga, _), (tb, _, ub) = br[0]
            for _ in range(50):
                tm = 0.5 * (ta + tb)
                last_u = ub
                gm, um = g(tm)
                if gm is None:
                    return None
                if abs(gm) < 1e-9:
                    break
                if ga * gm < 0:
                    tb, ub = tm, um
                else:
                    ta, ga = tm, gm
            if abs(gm) > 1e-7:
                return None
            t1, u1 = tm, um
        tau, u = t1, u1
        if tau < -1e-9 or u > self.cfg.v_max**2 * (1 + 1e-9):
            return None
        return max(tau, 0.0), math.sqrt(u)

    def solve_velocity(self, qB: float, wB: float, w_goal: float, tau: float = 0.0
                       ) -> float | None:
        """Peak v of one cycle (after a coast of tau [s]) that brings qdot_B closest to
        w_goal; None if none helps.

        A coarse search over v first (at high |qdot_B| the link turns through regions of
        both signs within one cycle, so the map is not monotone in v), then Newton on v^2.
        """
        vmax2 = self.cfg.v_max**2
        q0, w0 = self.predict.coast(qB, wB, tau)
        err0 = abs(w0 - w_goal)
        best_u, best_err = 0.0, err0
        # a linear grid in v for large changes, a geometric one in v^2 for the small
        # touch-ups near the target (one step of the linear grid can overshoot them)
        grid = [vmax2 * (i / 12) ** 2 for i in range(1, 13)]
        grid += [vmax2 / 144 * 0.25**i for i in range(1, 8)]
        k = self.c.authority(q0, self.cfg.T)
        if k != 0 and 0 < (w_goal - w0) / k < vmax2:
            grid.append((w_goal - w0) / k)
        for u in grid:
            e = abs(self.predict(qB, wB, math.sqrt(u), tau)[1] - w_goal)
            if e < best_err:
                best_u, best_err = u, e
        if best_u == 0.0 or best_err > self.tuning.min_improvement * err0:
            return None
        u = best_u
        for _ in range(10):
            w1 = self.predict(qB, wB, math.sqrt(u), tau)[1]
            err = w1 - w_goal
            if abs(err) < 1e-12:
                break
            du = max(1e-8, 1e-3 * u)
            dw = (self.predict(qB, wB, math.sqrt(u + du), tau)[1] - w1) / du
            if dw == 0:
                break
            u_new = min(max(u - err / dw, 1e-12), vmax2)
            if abs(self.predict(qB, wB, math.sqrt(u_new), tau)[1] - w_goal) >= abs(err):
                break
            u = u_new
        return math.sqrt(u)

    def _brake_later(self, t: float, qB: float, wB: float, w_goal: float
                     ) -> list[Phase2Segment] | None:
        """A fast link that no cycle started now slows: the cycle started after a coast of
        a fraction of T (brake_delays) that brings qdot_B closest to w_goal.  A link that
        turns about a third of a turn a cycle is met at the decisions at three angles only,
        where the coupling's effect over a cycle can have the wrong sign at every one: a
        Panda wrist coasted at 2.07 rad/s for 14 s.  None: no delay helps either.  Not at
        phase 2's first decision, where the link comes from phase 1 and none of its coasts
        has been measured (friction the law does not know yet): started there, the braking
        left 3 UR5 links under Coulomb friction where no friction step moved them."""
        best = None
        for f in self.tuning.brake_delays:
            tau = f * self.cfg.T
            v = self.solve_velocity(qB, wB, w_goal, tau)
            if v is None or v <= 0:
                continue
            err = abs(self.predict(qB, wB, v, tau)[1] - w_goal)
            if best is None or err < best[0]:
                best = (err, tau, v)
        if best is None:
            return None
        _, tau, v = best
        return [Phase2Segment(t, tau, 0.0, SegmentKind.COAST),
                Phase2Segment(t + tau, self.cfg.T, v, SegmentKind.BRAKING)]

    def _turns_to_a_crawl(self, qB: float, wB: float, v: float) -> bool:
        """The cycle at v turns a link that is not crawling into a crawl the other way, far
        from the target or short of it -- where the crawl rule of _decide_alone sends it
        back the way the coupling pushes: the two decisions undo each other, and under the
        settle time's no-excursion rule the link is left crawling (a Panda noise draw,
        seed 13: reversed from -0.26 to +0.14 rad/s, sent back to -0.33, then left at
        -0.007 rad/s 2.3 rad from q_B^d).  The link coasts on instead."""
        crawl = self.tuning.crawl_fraction * self.w_app
        if abs(wB) < crawl:
            return False
        q1, w1 = self.predict(qB, wB, v)
        return w1 * wB < 0 and abs(w1) < crawl and (
            abs(self._target_ahead(q1, w1) - q1) > math.pi or self._stops_short(q1, w1))

    def _stops_short(self, qB: float, wB: float) -> bool:
        """A coast under the identified viscous decay beta ends at rest |w| / beta on, short
        of the copy of q_B^d ahead of the link."""
        beta = self.predict.beta
        return beta > 1e-9 and abs(wB) / beta < abs(self._target_ahead(qB, wB) - qB)

    def _speed_up_pays(self, qB: float, wB: float) -> bool:
        """A link slower than w_app, going the way it can be landed, reaches the target
        speed_up_saving_cycles sooner after one cycle up to w_app than coasting on."""
        w = abs(wB)
        if not 0 < w < self.w_app:
            return False
        ahead = abs(self._target_ahead(qB, wB) - qB)
        T = self.cfg.T
        return ahead / w - (T + ahead / self.w_app) > self.tuning.speed_up_saving_cycles * T

    def _transit_way(self, w_tr: float) -> float:
        """How far before the target a transit at w_tr is braked: its braking cycle (about
        w_tr T), then near_target_cycles and one more at w_app for the landing."""
        T, w = self.cfg.T, self.w_app
        return w_tr * T + (self.tuning.near_target_cycles + 1.0) * w * T

    def _transits(self) -> bool:
        return self.predict.identified and \
            self.w_transit > self.tuning.landing_window * self.w_app

    def _transit_speed(self, t: float, qB: float, wB: float) -> float | None:
        """The speed to cross the way round at, or None: for a link going the way it can be
        landed, no faster than the landing window, the fastest of w_transit down to the
        window (in steps of w_app / 4) that one cycle can brake back to w_app a cycle's way
        short of the target (:meth:`_brakes_from`) and that lands speed_up_saving_cycles
        sooner (a cycle to speed up, one to brake back) than coasting on at w_app -- and
        before settle_at."""
        tn, T, w_app = self.tuning, self.cfg.T, self.w_app
        w = abs(wB)
        if not self._transits() or wB * self.s_a <= 0 or w > tn.landing_window * w_app:
            return None
        ahead = abs(self._target_ahead(qB, wB) - qB)
        coast = ahead / max(w, w_app)
        w_tr = self.w_transit
        while w_tr > tn.landing_window * w_app:
            way = self._transit_way(w_tr)
            # speed up (covers (w + w_tr) T / 2), cross, brake (covers (w_tr + w_app) T / 2),
            # the rest of the way at w_app
            cross = ahead - way - (w + w_tr) * T / 2
            transit = 2 * T + cross / w_tr + (way - (w_tr + w_app) * T / 2) / w_app
            if cross > 0 and coast - transit > tn.speed_up_saving_cycles * T and (
                    self.settle_at is None or t + transit <= self.settle_at) and \
                    self._brakes_from(w_tr):
                return w_tr
            w_tr -= w_app / 4
        return None

    def _brakes_from(self, w_tr: float) -> bool:
        """One cycle brakes a transit at w_tr back to w_app (:meth:`_transit_brake`) from
        where the first decision within its way may find it (a cycle closer than the way);
        cached per coupling identified."""
        key = (self.c, self.predict.beta, self.predict.coulomb, round(w_tr, 9))
        if key not in self._brakes_cache:
            start = self.qB_d - self.s_a * (self._transit_way(w_tr) - w_tr * self.cfg.T)
            self._brakes_cache[key] = self._transit_brake(start, self.s_a * w_tr) is not None
        return self._brakes_cache[key]

    def _transit(self, t: float, qB: float, wB: float) -> list[Phase2Segment] | None:
        """Crossing the way round at about w_transit: coast on while farther than the
        transit way from the target; then the coast (up to max_coast_cycles) and braking
        cycle that bring the link closest to w_app with at least a cycle at w_app left
        before the target (the coupling brakes only near it, and the link crosses that
        region in about one cycle, so the cycle is timed, not started at a decision).
        None: not in transit, or no such braking."""
        w, T = abs(wB), self.cfg.T
        # (up to 20 % above w_transit: what a speed-up cycle's prediction error leaves)
        if not (self._transits() and wB * self.s_a > 0
                and self.tuning.landing_window * self.w_app < w <= 1.2 * self.w_transit):
            return None
        if abs(self._target_ahead(qB, wB) - qB) > self._transit_way(w):
            return [Phase2Segment(t, T, 0.0, SegmentKind.COAST)]
        brake = self._transit_brake(qB, wB)
        if brake is None:
            return None
        tau, v = brake
        segs = [Phase2Segment(t, tau, 0.0, SegmentKind.COAST)] if tau > 0 else []
        return segs + [Phase2Segment(t + tau, T, v, SegmentKind.CYCLE)]

    def _transit_brake(self, qB: float, wB: float, steps: int = 10
                       ) -> tuple[float, float] | None:
        """(coast tau <= max_coast_cycles T, peak v) of the braking cycle that brings the
        link closest to w_app, inside the landing window and short of the target by a cycle
        at w_app, or None when none gets there (at speed the coupling brakes much less than
        its linear estimate at rest says: the predictor decides)."""
        T, tn = self.cfg.T, self.tuning
        goal, best = self.s_a * self.w_app, None
        for i in range(int(round(steps * tn.max_coast_cycles)) + 1):
            tau = i * T / steps
            q0, w0 = self.predict.coast(qB, wB, tau)
            v = self.solve_velocity(q0, w0, goal)
            if v is None:
                continue
            q1, w1 = self.predict(qB, wB, v, tau)
            left = float(wrap_angle(self.qB_d - q1)) * self.s_a
            if left < self.w_app * T or not 0 < w1 * self.s_a <= tn.landing_window * self.w_app:
                continue
            if best is None or abs(w1 - goal) < best[0] - 1e-9:
                best = (abs(w1 - goal), tau, v)
        return None if best is None else best[1:]

    def _landing_plan(self, t, qB, wB):
        T = self.cfg.T
        tn = self.tuning
        floor = tn.final_landing_tol_w * self.cfg.tol_w
        if abs(wB) > floor:
            # brake in stages to a slower creep short of the target, so that a model error
            # of a fraction of the braking never reverses the link (it cannot be braked back)
            w_end = math.copysign(max(abs(wB) / tn.creep_ratio, floor), wB)
            margin = tn.stage_margin_cycles * abs(w_end) * T
            sol = self.solve_landing(qB, wB, self._target_ahead(qB, wB, margin), w_end)
        else:
            sol = None
        if sol is None and abs(wB) <= tn.direct_landing_tol_w * self.cfg.tol_w:
            # slow, and no room left for a stage: land in one cycle (with the coupling
            # identified on line its error is a few percent) rather than pass the target
            sol = self.solve_landing(qB, wB, self._target_ahead(qB, wB))
        if sol is None:
            return None
        tau, v = sol
        if tau > tn.max_coast_cycles * T:  # coast one cycle, re-measure and re-solve
            if (abs(wB) < tn.crawl_fraction * self.w_app and tau > tn.crawl_max_coast_cycles * T
                    or self._speed_up_pays(qB, wB) or self._transit_speed(t, qB, wB)):
                return None  # a crawl far from the target, or the way round: speed up first
            return [Phase2Segment(t, T, 0.0, SegmentKind.COAST)]
        segs = [Phase2Segment(t, tau, 0.0, SegmentKind.COAST)] if tau > 0 else []
        return segs + [Phase2Segment(t + tau, T, v, SegmentKind.LANDING)]

    # ---------------------------------------------------------------- decision
    def decide(self, t, qB, wB):
        """One decision; first lets the predictor learn from the cycle just driven (a gain, when
        the coupling is not identified on line)."""
        if self._pending is not None:
            self.predict.learn_gain(*self._pending, wB)
        if self._start_speed is None:
            self._start_speed = abs(wB)
        self._check_contrary(t, wB)
        segs = self._decide(t, qB, wB)
        if self.deadline is not None and any(
                s.v_max > 0 and s.t1 > self.deadline + 1e-9 for s in segs):
            # a cycle still running at t_f leaves the free link mid-swing (a braking cycle
            # begun 0.13 s before t_f ended a COM-error run at 0.09 rad/s): none is started
            segs = [Phase2Segment(t, self.cfg.T, 0.0, SegmentKind.COAST)]
            if not self.note:
                self.note = (f"not landed by t = {t:.2f} s: no cycle fits before t_f = "
                             f"{self.deadline:.2f} s (|q_B - q_B^d| = "
                             f"{abs(float(wrap_angle(qB - self.qB_d))):.3g} rad, "
                             f"|qdot_B| = {abs(wB):.3g} rad/s)")
        self._pending = None
        drive = [s for s in segs if s.v_max > 0]
        if drive:
            s = drive[0]
            tau = max(s.t0 - t, 0.0)
            w1 = self.predict(qB, wB, s.v_max, tau)[1]
            if self._unbrakable is not None and abs(w1) < abs(wB) and \
                    abs(wB) >= self.tuning.contrary_speed_fraction * self._unbrakable:
                segs, drive = [Phase2Segment(t, self.cfg.T, 0.0, SegmentKind.COAST)], []
        if drive:
            self.cycles_driven += 1
            if self.predict.identified:
                self._cycle_from = (abs(wB), abs(w1))
            if self.predict.learns:
                self._pending = (self.predict(qB, wB, 0.0, tau)[1], w1)
        self.decisions_made += 1
        return segs

    def _check_contrary(self, t: float, wB: float) -> None:
        """Count the cycles in a row that, meant to slow a fast link, sped it up."""
        if self._cycle_from is None:
            return
        (w0, w_pred), self._cycle_from = self._cycle_from, None
        tn = self.tuning
        if not (w_pred < w0 and w0 > tn.landing_window * self.w_app
                and abs(wB) > (1 + tn.contrary_fraction) * w0):
            self._contrary = []
            return
        self._contrary.append(w0)
        if len(self._contrary) >= tn.contrary_cycles:
            w_min = min(self._contrary)
            if self._unbrakable is None:
                self.note = (self.note + "; " if self.note else "") + (
                    f"{len(self._contrary)} cycles in a row meant to slow the free link sped "
                    f"it up (last {w0:.3g} -> {abs(wB):.3g} rad/s, predicted {w_pred:.3g}) by "
                    f"t = {t:.2f} s: no cycle meant to slow it from "
                    f"{tn.contrary_speed_fraction * w_min:.3g} rad/s up")
            self._unbrakable = min(self._unbrakable or math.inf, w_min)

    def _decide(self, t, qB, wB):
        segs = self._send_to_capture(t, qB, wB)
        if segs is not None:
            return segs
        segs = self._decide_alone(t, qB, wB)
        own_way_in = any(s.kind in (SegmentKind.LANDING, SegmentKind.STEP) for s in segs)
        if self.capture is None or self.landed or own_way_in \
                or not self._ends_past_target(t, qB, wB, segs):
            return segs
        return self._brake_to_capture(t, qB, wB) or segs

    def _ends_past_target(self, t, qB, wB, segs) -> bool:
        """The decision's first cycle (or a coast of one period) leaves the link past q_B^d,
        on the side from which the coupling cannot land it: what follows is the long way
        round, or an excursion."""
        drive = [s for s in segs if s.v_max > 0]
        q1, _ = (self.predict(qB, wB, drive[0].v_max, max(drive[0].t0 - t, 0.0)) if drive
                 else self.predict(qB, wB, 0.0))
        return float(wrap_angle(q1 - self.qB_d)) * self.s_a > 0

    def _decide_alone(self, t, qB, wB):
        """The decision with no gravity hold to hand the link to."""
        cfg = self.cfg
        tn = self.tuning
        T = cfg.T
        err = float(wrap_angle(qB - self.qB_d))
        if abs(err) < cfg.tol_q and abs(wB) < cfg.tol_w or (
                self.landed and abs(err) < tn.release_tol_q * cfg.tol_q
                and abs(wB) < tn.release_tol_w * cfg.tol_w):
            self.landed = True
            return [Phase2Segment(t, T, 0.0, SegmentKind.HOLD)]
        self.landed = False
        if self.predict.coulomb > 0.0:
            return self._friction_step(t, qB, wB, err)
        in_window = abs(wB) <= tn.landing_window * self.w_app + 1e-9
        settling = self.settle_at is not None and t >= self.settle_at - 1e-9
        late = self.late(t)
        if settling and not self.note:
            self.note = (f"not landed by t = {t:.2f} s (settle time): only braking the free "
                         f"link from now on (|q_B - q_B^d| = {abs(err):.3g} rad, "
                         f"|qdot_B| = {abs(wB):.3g} rad/s)")
        if wB * self.s_a > 0 and in_window:
            plan = self._landing_plan(t, qB, wB)
            if plan is not None and (not settling or any(p.kind is SegmentKind.LANDING
                                                         for p in plan)):
                return plan
        if settling:
            return self._settle(t, qB, wB)
        w_goal = self.s_a * self.w_app
        transit = self._transit(t, qB, wB)
        if transit is not None:
            return transit
        if wB * self.s_a > 0 and self.w_creep < abs(wB) and in_window:
            # right side but no landing found: coast on (it is re-solved every cycle),
            # unless the link is too fast for one braking cycle near the target
            ahead = abs(self._target_ahead(qB, wB) - qB)
            if ahead > tn.near_target_cycles * abs(wB) * T:
                w_tr = self._transit_speed(t, qB, wB)
                if w_tr is not None:
                    w_goal = self.s_a * w_tr
                elif abs(wB) >= tn.crawl_fraction * self.w_app and \
                        not self._speed_up_pays(qB, wB):
                    return [Phase2Segment(t, T, 0.0, SegmentKind.COAST)]
                # a crawl far from the target, or the way round: fall through and speed up
            else:
                # near the target, no landing: slow down -- to a speed from which a staged
                # landing still fits in the way left after this cycle (halving blindly left
                # the link 0.03 rad short at 0.21 rad/s, too fast to land: a whole turn)
                # (down to half the one-cycle landing speed, below the creep: slowed only
                # to w_creep = 4e-3 rad/s a COM-error run passed the target at that speed)
                w_goal = math.copysign(min(tn.slow_down_factor * abs(wB),
                                           max(self._landable_speed(ahead, wB),
                                               tn.slow_down_floor_tol_w * cfg.tol_w)),
                                       wB)
        if abs(wB) < self.w_creep and abs(err) < tn.touch_up_cycles * self.w_creep * T:
            if err * self.s_a < 0:
                w_goal = self.s_a * self.w_creep             # touch-up: creep in again
            elif abs(err) < tn.past_target_tol_q * cfg.tol_q:
                # just past the target: an approach from this side cannot be braked, so
                # stop here (a drift left by the driver's settling under model error)
                w_goal = 0.0
        v = self.solve_velocity(qB, wB, w_goal)
        # speeding up a link already going the way it can be landed only shortens the way
        # round: that is late only if it cannot be back by the deadline.  Sent the way it
        # can be landed, the way in is to the copy of q_B^d ahead (a reversal of a slow link
        # just past the target is not a turn round), at the speed it is sent at (a
        # transit's, which _transit_speed found in time, or w_app): late only if that is
        # too far.
        way_in = (t + abs(self._target_ahead(qB, w_goal) - qB) / max(abs(w_goal), self.w_app)
                  + T if self.w_app > 0 and w_goal * self.s_a > 0 else math.inf)
        speed_up_late = late and way_in > (self.settle_at or math.inf) and not (
            wB * w_goal > 0 and wB * self.s_a > 0 and (
                self.deadline is None or t + 2 * math.pi / self.w_app <= self.deadline - T))
        if v is not None and v > 0 and not (speed_up_late and abs(w_goal) > abs(wB)) \
                and not self._turns_to_a_crawl(qB, wB, v):
            return [Phase2Segment(t, T, v, SegmentKind.CYCLE)]
        if (v is None or v <= 0) and abs(w_goal) < abs(wB) and self.decisions_made > 0 and \
                abs(wB) > tn.landing_window * self.w_app:
            later = self._brake_later(t, qB, wB, w_goal)
            if later is not None:
                return later
        if abs(err) < tn.hold_tol_q * cfg.tol_q and abs(wB) < tn.hold_tol_w * cfg.tol_w:
            # a residual the coupling cannot take out here without a long excursion: it is
            # far inside the task tolerance, so hold rather than undo the landing
            self.landed = True
            return [Phase2Segment(t, T, 0.0, SegmentKind.HOLD)]
        if late or abs(err) < tn.no_excursion_tol_q * cfg.tol_q and (
                wB * self.s_a <= 0 or abs(err) < tn.no_excursion_past_tol_q * cfg.tol_q):
            # near the target an excursion (speeding the link up to go round again) would
            # only make things worse: coast, re-measure, brake when the coupling allows
            return [Phase2Segment(t, T, 0.0, SegmentKind.COAST)]
        if abs(wB) < tn.at_rest_velocity or (abs(wB) < tn.crawl_fraction * self.w_app and (
                abs(self._target_ahead(qB, wB) - qB) > math.pi or self._stops_short(qB, wB))):
            # at rest, or crawling away from the target (an overshoot at a creep), where the
            # coupling has the wrong sign: move the way it can push, to where it has the
            # other sign (a crawl toward the target just coasts in -- unless the free joint's
            # friction stops it short: a viscous-friction draw crawled from 0.034 rad/s for
            # 24 s and came to rest 0.37 rad before q_B^d, never slower than at_rest_velocity)
            k = self.c.authority(qB, T)
            v = self.solve_velocity(qB, wB, math.copysign(self.w_app, k))
            if v is not None and v > 0:
                return [Phase2Segment(t, T, v, SegmentKind.CYCLE)]
        return [Phase2Segment(t, T, 0.0, SegmentKind.COAST)]

    def _friction_step(self, t, qB, wB, err):
        """Coulomb friction stops the link within a cycle: step its rest point toward q_B^d
        (:mod:`.stepping`), and once it comes to rest close enough leave it to stiction."""
        cfg, tn = self.cfg, self.tuning
        self.step_gain.observe(qB)
        past = push_direction(self.predict, self.qB_d, cfg.v_max)
        step, stay = plan_step(self.predict, qB, wB, self.qB_d, cfg.v_max,
                               self.step_gain.value, past=past)
        # resting past q_B^d on the side the coupling pushes away from it, or no step that
        # gets on: re-plan around where friction holds it rather than go round (a way round
        # at the speeds it takes slides too far to predict)
        self.wants_rest_replan = past * stay.error > 0 or abs(stay.error) - abs(step.error) \
            < STEPPING.min_progress * abs(stay.error) or abs(stay.error) < STEPPING.replan_within
        if abs(stay.error) < tn.hold_tol_q * cfg.tol_q:
            # coming to rest within half the task tolerance: stiction parks it there (a
            # step from there is near the stick threshold, where its move is least certain)
            self.landed = True
            return [Phase2Segment(t, cfg.T, 0.0, SegmentKind.HOLD)]
        coast = [Phase2Segment(t, cfg.T, 0.0, SegmentKind.COAST)]
        if self.deadline is not None and t + cfg.T > self.deadline - cfg.park_time + 1e-9:
            if not self.note:
                self.note = (f"not landed by t = {t:.2f} s: no step ends {cfg.park_time:g} s "
                             f"before t_f (|q_B - q_B^d| = {abs(err):.3g} rad)")
            return coast
        if step.score < stay.score:
            self.step_gain.started(qB, self.qB_d + step.error)
            return [Phase2Segment(t, cfg.T, step.v, SegmentKind.STEP)]
        return coast

    def late(self, t: float) -> bool:
        """An excursion (speeding the link up to come round again) would not be back before
        settle_at: it only leaves the link spinning, so none is started (allowing them until
        t_f instead cut the robustness campaign's recoveries from 82 to 55 of 100)."""
        return self.settle_at is not None and self.w_app > 0 and \
            t + 2 * math.pi / self.w_app > self.settle_at

    def _own_way_in(self, qB: float, wB: float) -> float:
        """About how long the law alone takes to the target [s]: the way in the landing's
        direction s_a, at the fastest it crosses it (a transit, or the landing window; the
        link's own speed if faster and going that way)."""
        tn = self.tuning
        way = float(wrap_angle(self.qB_d - qB)) * self.s_a
        way = way if way > 0 else way + 2 * math.pi
        w = self.w_transit if self._transits() else tn.landing_window * self.w_app
        if wB * self.s_a > 0:
            w = max(w, abs(wB))
        return way / w if w > 0 else math.inf

    def _send_to_capture(self, t, qB, wB):
        """Send the link into the gravity hold's capture region -- coasting on, or a cycle
        to one of capture_send_fractions of the capture speed, either way round -- and let
        the hold, which pushes either way, land it (HoldReach.landing_time from where it
        takes over), when that lands before the parked window (_hand_over_by) and
        speed_up_saving_cycles sooner than the law's own way in.  Where the coupling at
        q_B^d is too weak to approach at phase2.approach_velocity (w_app of a UR5 wrist:
        0.01 rad/s where it is 0.05 a turn away), or once no excursion is started (it
        would not be back by settle_at): the law's own way in is then a crawl, or none.
        None: the law decides alone (friction stops a coast short, so not under Coulomb
        friction)."""
        reach = self.capture
        if reach is None or self.landed or self.predict.coulomb > 0.0 or \
                self.settle_at is None or not self.predict.identified:
            return None
        tn, T = self.tuning, self.cfg.T
        late = self.late(t)
        err = float(wrap_angle(qB - self.qB_d))
        if abs(err) <= reach.capture_q or t >= self.settle_at - 1e-9 or not (
                late or self.w_app < self.cfg.approach_velocity):
            return None
        own = self._own_way_in(qB, wB) if not late or wB * self.s_a > 0 else math.inf
        best = (min(own - tn.speed_up_saving_cycles * T, self._hand_over_by() - t), None)
        lo, hi = tn.capture_coast_fractions
        w_cap = self._capture_speed(wB)
        if lo * w_cap <= abs(wB) <= hi * w_cap:
            best = min(best, (self._capture_eta(qB, wB), 0.0), key=lambda b: b[0])
        for f in tn.capture_send_fractions:
            for way in (1.0, -1.0):
                w_cap = self._capture_speed(way)
                v = self.solve_velocity(qB, wB, way * f * w_cap)
                if v is None or v <= 0:
                    continue
                q1, w1 = self.predict(qB, wB, v)
                if lo * w_cap <= w1 * way <= hi * w_cap:
                    best = min(best, (T + self._capture_eta(q1, w1), v), key=lambda b: b[0])
        if best[1] is None:
            return None
        if best[1] == 0.0:
            return [Phase2Segment(t, T, 0.0, SegmentKind.COAST)]
        return [Phase2Segment(t, T, best[1], SegmentKind.CYCLE)]

    def _hand_over_by(self) -> float:
        """[s] the latest a hand-over's landing (the hold's approach and tail: HoldReach.
        landing_time) may end: when the parked window begins, park_time before the deadline
        (settle_at without one)."""
        if self.deadline is None:
            return self.settle_at
        return self.deadline - self.cfg.park_time

    def _capture_speed(self, w: float) -> float:
        """[rad/s] the fastest the hold takes a link over that moves w's way: faster coming
        against the landing's way s_a, which the law cannot brake near q_B^d."""
        reach = self.capture
        return reach.capture_w_against if w * self.s_a < 0 else reach.capture_w

    def _capture_eta(self, qB: float, wB: float) -> float:
        """[s] for a link coasting at wB from qB into the hold's region -- taken over at the
        first decision (one a cycle) inside it -- and the hold's landing from there."""
        reach = self.capture
        way = float(wrap_angle(self.qB_d - qB))
        if way * wB < 0:
            way += math.copysign(2 * math.pi, wB)
        step = abs(wB) * self.cfg.T
        into = max(abs(way) - reach.capture_q, 0.0) + 0.5 * step
        e_at = -math.copysign(max(reach.capture_q - 0.5 * step, 0.0), wB)
        return into / abs(wB) + reach.landing_time(e_at, wB)

    def _brake_to_capture(self, t, qB, wB):
        """The law alone would leave the link past the target, but one braking cycle ends
        close and slow enough for the gravity hold, which pushes either way: brake into its
        reach.  Near q_B^d the coupling changes qdot_B one way only, so a link past the
        target otherwise goes the long way round -- 22 of the robustness campaign's 25 misses
        (both seeds, other joints apart) travelled more than a turn in phase 2.  Not
        sooner: the hold approaches at ~0.03 rad/s, so where the law has a way in of its
        own it is faster (braked 0.36 rad short, a 1e-6 rad noise draw was still 6.6e-3 rad
        off at t_f; the law slowing it and landing, 1.5e-5)."""
        cq, cw = self.capture.capture_q, self.capture.capture_w
        tn = self.tuning
        if abs(wB) < cw:
            return None         # slow: within reach already, or the law's own way in
        v = self.solve_velocity(qB, wB, 0.0)
        if v is None or v <= 0:
            return None
        q1, w1 = self.predict(qB, wB, v)
        if abs(float(wrap_angle(q1 - self.qB_d))) < tn.capture_margin_q * cq and \
                abs(w1) < tn.capture_margin_w * cw:
            return [Phase2Segment(t, self.cfg.T, v, SegmentKind.BRAKING)]
        return None

    def _settle(self, t, qB, wB):
        """Past settle_at and no landing: brake the free link toward rest, never speed it up.

        A braking cycle that left the link faster than it found it (a prediction far off --
        a fast wrist link shaking the held joints) ends the braking: coast from then on."""
        T = self.cfg.T
        last = self._settle_from
        if last is not None and abs(wB) > last:
            self._settle_gave_up = True
            self.note += (f"; a braking cycle sped the free link up ({last:.3g} -> "
                          f"{abs(wB):.3g} rad/s): coasting from t = {t:.2f} s")
        self._settle_from = None
        if not self.cycles_driven and self._start_speed is not None \
                and abs(wB) <= self._start_speed:
            # no cycle driven in this phase 2: how one moves the link is not measured, and
            # under model error it may speed it up (a masses-and-COM draw, seed 13: braking
            # from 2.3e-3 rad/s, the first cycle of its phase 2, left it at 4.3e-2); the link
            # is no faster than phase 2 found it, so it is left as it is
            if "no cycle driven" not in self.note:
                self.note += ("; no cycle driven in phase 2 and the link no faster than phase 2 "
                              "found it: not braked (the cycle's effect is not measured)")
            return [Phase2Segment(t, T, 0.0, SegmentKind.COAST)]
        if abs(wB) >= self.cfg.tol_w and not self._settle_gave_up:
            v = self.solve_velocity(qB, wB, 0.0)
            if v is not None and v > 0:
                self._settle_from = abs(wB)
                return [Phase2Segment(t, T, v, SegmentKind.BRAKING)]
        return [Phase2Segment(t, T, 0.0, SegmentKind.COAST)]

