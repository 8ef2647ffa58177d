"""Holding the landed free link with gravity: a tilt of its axis in the task's null space.

With the failed axis vertical (h(q) = 0, eq. 11) gravity puts no torque on the free link
whatever q_B is, so a landed link is at rest only *neutrally*: whatever tilts the axis walks
it.  A quantized encoder (2 pi / 2^18) leaves the held joints up to half a step (1.2e-5 rad)
off where they read, a constant tilt; the PUMA's joint 5 link (M_BB = 6.4e-4 kg m^2) then
speeds up by ~1e-3 rad/s every second -- the robustness campaign's quantized runs all ended
5.9e-2 rad (median) off.  Sensor noise and COM error do the same more slowly.

Tilting the axis on purpose turns that around: ``delta q_A = d u`` with d in the null space of
the task Jacobian (p stays at p^d to first order) and ``dg_B/dq_A d = 1`` puts a gravity
torque u on the free joint.  A PID through it, ``u = M_BB (3 w q_dot_B + 3 w^2 e + w^3 int e)``
with e = q_B - q_B^d (a triple pole at -w: M_BB q_ddot_B = -g_B), makes q_B^d an
asymptotically stable rest point; its integral takes up a constant tilt the sensors cannot
see.  The tilts are small: 1e-3 rad of error asks ~1e-5 rad of the held joints.

The hold also brings the link in from afar: it takes over at any decision of the law with
the link within 0.5 rad and 0.1 rad/s of rest at q_B^d (0.4 rad/s where the coupling is too
weak for the law's own approach speed).  A link moving away is braked with the PID's
position error capped (at the tilt limit); at rest or coming in, the PID tracks a reference
from the link's own state to q_B^d (:mod:`.approach`: up to 0.15 rad/s, half the tilt's
acceleration), so it lands when the reference ends rather than after a capped approach at
~bandwidth x 0.03 rad/s and the triple pole's tail.  The tilt's limit is the one that gives
the link the same acceleration on every arm (a heavy tool's link needs a larger tilt than
the PUMA's wrist), and a hold whose approach would not bring the link in by the settle time
gives it back.  Near the target the coupling can only brake a link coming in the landing's
way (it would speed it up only the other way), so a landing that left a slow crawl short of
q_B^d was there to stay; the tilt pushes either way.

The model's gravity authority is not trusted: with COMs off by up to 1 cm the true response
of the PUMA's wrist to the model's tilt was 0.45 to 4.2 times the model's, and of the opposite
sign in 3 of 20 campaign draws (a hold that pushes the link away).  So the hold first
*measures* it: a doublet of +u_p then -u_p (0.5 s each with exact sensors, 1 s with noisy
ones; the levels blended in along raised cosines), aimed at changing q_dot_B by 5e-4 rad/s
per half; the difference of the two fitted accelerations is the response with any
constant torque (a tilt the sensors cannot see) cancelled.  The PID's output is divided by
the measured response.

Under a quantized encoder the held joints rest inside their cells, where the filter cannot see
them: their sub-cell positions, each a tilt, wander unseen and the free link's predicted
acceleration with them; the hold's feedback then chases estimates (given the true state, a
quantized campaign draw whose link swung at 2.8e-4 rad/s rms settled to 1e-10).  So while it holds,
the hold *dithers* the held joints (``dither`` > 0): a sum of three sines along directions that
put neither a gravity torque (dg_B/dq_A d = 0) nor an inertial one (M_BA d = 0) on the free
joint, so each held joint crosses its cells every fraction of a second and the filter pins it
down at each crossing.

Once landed, a tilt the integral built against friction the model does not know is eased off
and the link left to stiction (:mod:`.friction_brake`).  With exact sensors a hold engaged too
late for its capped approach and tail to land the link by the parked window runs its PID
faster, as far as the tilt limit allows (``bandwidth_late``).

Not from the paper: its h(q) = 0 is what makes gravity vanish; this leaves it by micro-
radians once the link is landed or phase 2 has only braking left.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pinocchio as pin

from ..rewind import AppendLog
from ..robot import Robot, wrap_angle
from .approach import ApproachReference, HoldReach, tilt_shape
from .friction_brake import FrictionBrake
from .predictor import fit_coast


@dataclasses.dataclass(frozen=True)
class GravityHoldTuning:
    """Constants of the gravity hold; the campaign evidence behind each is in
    docs/tuning.md ("The gravity hold")."""

    # the triple pole [rad/s] with exact sensors: 4e-2 rad of error down to 1e-4 in ~5 s
    bandwidth: float = 2.0
    # ... and with noisy ones (the estimator runs), where the joint loop's lag limits it;
    # under a quantized encoder (held joints dithered) slower (docs/tuning.md)
    bandwidth_noisy: float = 1.5
    bandwidth_quantized: float = 1.0
    # with exact sensors, a hold that at `bandwidth` would land after land_by (its capped
    # approach, then a tail of about tail_poles / bandwidth [s]) runs faster, up to this, and
    # no faster than the tilt limit allows its PID (3 w^2 approach_error of acceleration:
    # a UR5 wrist with a 2 kg tool saturates at 3 rad/s); at 3 rad/s a PUMA joint-6 payload
    # draw's wrist rang (docs/tuning.md)
    bandwidth_late: float = 2.5
    tail_poles: float = 8.0
    # the held joints tilt at most as far as gives the free link this acceleration under the
    # model [rad/s^2], within these bounds [rad] (the final hold needs ~1e-5 rad): 0.02 rad
    # gives the PUMA's wrist link 0.64 rad/s^2 but a UR5 wrist carrying a 2 kg tool only
    # 0.07, less than the PID asks at its approach cap (0.36)
    tilt_accel: float = 0.5
    tilt_range: tuple[float, float] = (0.02, 0.15)
    # ... and change by at most that limit in this long [s]: a PID saturating back and forth
    # swung a UR5's held joints through +-0.1 rad for seconds, whose inertial torque kicked
    # the link by +-0.2 rad/s, which the PID's D term answered (it never landed);
    # at 0.5 s the bound's own lag set a PUMA wrist's hold swinging at ~0.5 Hz
    tilt_slew: float = 0.25
    # the hold takes over from the law at a decision this close [rad] and slow [rad/s]:
    # near the target the coupling can only brake a link coming in the landing's way, the
    # tilt pushes either way
    capture_q: float = 0.5
    capture_w: float = 0.1
    # ... which is this far [rad] or fast [rad/s]: the law decides again
    release_q: float = 0.8
    release_w: float = 0.2
    # ... and up to this fast where the coupling at q_B^d is too weak for the law to approach
    # at its phase2.approach_velocity (a UR5 wrist: 0.03-0.3 rad/s), released this fast: the
    # law's landing there is slower than the tilt's (docs/tuning.md)
    capture_w_weak: float = 0.4
    release_w_weak: float = 0.6
    # ... and the PID's position error is capped at this [rad], so a hold engaged far away
    # approaches at about bandwidth x this, its integral runs only inside the cap and the
    # held joints tilt less on the way
    approach_error: float = 0.03
    # the PID tracks a reference from where it finds the link to q_B^d (phase2/approach.py)
    # at up to this speed [rad/s] and this fraction of the acceleration the tilt limit gives
    # along the way (the rest is the feedback's)
    approach_speed: float = 0.15
    approach_accel: float = 0.5
    # ... its integral running meanwhile only within this fraction of approach_error of the
    # reference: a link lagging it under friction the model does not know wound the
    # integral up (a UR5 lab-arm link passed q_B^d by 2.6e-3 rad and stuck), while a
    # small steady lag, held, was left for the tail (a noisy UR5 draw 1.1e-3 rad off at
    # the reference's end landed after the parked window began)
    approach_integral: float = 0.1
    # ... and needs this much gravity authority along the tilt [N m/rad] (a link whose COM
    # lies on its axis has none)
    min_authority: float = 1e-3
    # the approach runs up to this fast [rad/s] where at approach_speed it and its tail
    # would end after land_by (the parked window), where the link misses anyway; the
    # tilt's acceleration bound still holds
    approach_speed_late: float = 0.4
    # the doublet that measures the authority: each half this long [s] with noisy sensors
    # (fitted slopes of 1 s of estimates are good to ~3e-5 rad/s^2 at 1e-4 rad/s of sensor
    # noise), and with exact ones, where the time matters more; aimed at this change of
    # q_dot_B per half under the model [rad/s]; its first samples skipped (the held joints
    # and the filter settle) [s]
    probe_half: float = 0.5
    probe_half_noisy: float = 1.0
    probe_dw: float = 5e-4
    probe_skip: float = 0.1
    # ... and started once every held joint is slower than this [rad/s], or after waiting
    # this long [s]: a joint still settling tilts the axis more than the doublet does
    quiet_velocity: float = 1e-4
    quiet_wait: float = 1.0
    # the measured response over the model's is kept within this range of magnitudes; below
    # the smallest the hold gives up (no authority worth the name)
    response_range: tuple[float, float] = (0.1, 10.0)
    # the smallest |k(q_B)| the PID divides by: the response falls to zero a quarter turn or
    # less from q_B^d on some arms (UR5 wrist_2: 0.22 of q_B^d's 0.45 rad off)
    min_response_shape: float = 0.2
    # the dither's frequencies [Hz]: incommensurate (no common period in a run), under the
    # held joints' feedback bandwidth; ... ramped in over this time [s]
    dither_hz: tuple[float, float, float] = (1.0, 1.37, 1.81)
    dither_ramp: float = 1.0
    # the hold gives up when, this long [s] after its response was measured, the link is
    # still this fraction or more of its error then: friction it does not know holds the
    # link (a hold that works takes out a third of it)
    stall_time: float = 5.0
    stall_fraction: float = 0.9
    stall_min_error: float = 0.05    # [rad]: a link held this close is the hold working


GRAVITY_HOLD = GravityHoldTuning()


def tilt_direction(robot: Robot, q_d: np.ndarray, joint: int, active: np.ndarray
                   ) -> tuple[np.ndarray, float]:
    """(d, authority): delta q_A = d u puts the gravity torque u on ``joint`` to first order
    and leaves p where it is; authority = |dg_B/dq_A projected on the task's null space|
    [N m/rad] (d = N G / |N G|^2)."""
    dg = pin.computeGeneralizedGravityDerivatives(robot.model, robot.data,
                                                  np.asarray(q_d, float))[joint, active]
    J = robot.tcp_jacobian(np.asarray(q_d, float))[:, active]
    N = np.eye(len(active)) - np.linalg.pinv(J, rcond=1e-10) @ J
    g_n = N @ dg
    authority = float(np.linalg.norm(g_n))
    if authority == 0.0:
        return np.zeros(len(active)), 0.0
    return g_n / authority ** 2, authority


def tilt_response_shape(robot: Robot, q_d: np.ndarray, joint: int, active: np.ndarray,
                        d: np.ndarray) -> float:
    """C in k(q_B) = cos(q_B - q_B^d) + C sin(q_B - q_B^d): the tilt d's gravity torque on
    ``joint`` per unit u with the free link at q_B, relative to its value at q_B^d (1 by
    construction of d).  The torque comes from the COM of everything the free joint
    carries, which turns with q_B, so it is a sinusoid in q_B; C is its value a quarter turn
    on.  A response measured away from q_B^d is that far along this curve."""
    q = np.asarray(q_d, float).copy()
    q[joint] += 0.5 * math.pi
    dg = pin.computeGeneralizedGravityDerivatives(robot.model, robot.data, q)[joint, active]
    return float(dg @ d)


def dither_directions(robot: Robot, q_d: np.ndarray, joint: int, active: np.ndarray,
                      count: int = 3) -> np.ndarray:
    """At most ``count`` rows d (over the active joints) with dg_B/dq_A d = 0 and M_BA d = 0
    at q_d: moving the held joints along them puts no torque on the free ``joint`` to first
    order.  Scaled together so that a sum of the rows times sines is at most 1 on every
    joint."""
    q_d = np.asarray(q_d, float)
    dg = pin.computeGeneralizedGravityDerivatives(robot.model, robot.data, q_d)[joint, active]
    m_ba = robot.mass_matrix(q_d)[joint, active]
    C = np.vstack([r / n for r in (dg, m_ba) if (n := float(np.linalg.norm(r))) > 0])
    _, sv, Vt = np.linalg.svd(C)
    rank = int(np.sum(sv > 1e-9 * max(float(sv[0]), 1e-300)))
    rows = Vt[rank:rank + count]
    peak = float(np.max(np.sum(np.abs(rows), axis=0), initial=0.0))
    return rows / peak if peak > 0 else rows


class GravityHold:
    """``offset(t, qB, wB) -> delta q_A``, once per control sample, for the held joints'
    reference: first the doublet that measures the response (started once the held joints
    are quiet, or ``quiet_wait`` after engaging), then the PID (plus the dither, if any: at
    most ``dither`` [rad] on each held joint)."""

    def __init__(self, robot: Robot, q_d: np.ndarray, joint: int, active: np.ndarray,
                 period: float, noisy: bool = False, dither: float = 0.0,
                 tuning: GravityHoldTuning = GRAVITY_HOLD, quantized: bool = False) -> None:
        self.tuning, self.h = tuning, period
        self.bandwidth = (tuning.bandwidth_quantized if quantized else
                          tuning.bandwidth_noisy if noisy else tuning.bandwidth)
        self.qB_d = float(q_d[joint])
        self.d, self.authority = tilt_direction(robot, q_d, joint, active)
        self.shape = tilt_response_shape(robot, q_d, joint, active, self.d) \
            if self.authority > 0 else 0.0
        self.m_bb = float(robot.mass_matrix(np.asarray(q_d, float))[joint, joint])
        # |d| = 1 / authority: u_max is the torque of the tilt limit
        lo, hi = tuning.tilt_range
        self.max_tilt = min(max(tuning.tilt_accel * self.m_bb / max(self.authority, 1e-300),
                                lo), hi)
        self.u_max = self.max_tilt / max(float(np.linalg.norm(self.d)), 1e-300)
        self.capture_w, self.release_w = tuning.capture_w, tuning.release_w
        self.probe_half = tuning.probe_half_noisy if noisy else tuning.probe_half
        self.u_probe = tuning.probe_dw * self.m_bb / self.probe_half
        self.engaged_at: float | None = None
        self.response: float | None = None     # measured / model's; None until measured
        self.failed = ""                        # why the hold gave up, once it has
        self._probe: tuple[AppendLog, AppendLog] = (AppendLog(), AppendLog())   # (t, q_B, w_B)
        self._doublet_t0: float | None = None
        self.let_go: list[tuple[float, float]] = []   # (engaged, released) of past holds
        self.integral = 0.0
        # the time by which the link should be in (None: no deadline): see bandwidth_late
        self.land_by: float | None = None
        self.landing_way = 0.0          # see weak_coupling
        self._bandwidth0 = self.bandwidth
        self._late_checked = True
        # the approach the PID tracks, and when it began (None: not planned yet)
        self._ref: tuple[float, ApproachReference] | None = None
        # the error inside approach_error at the last PID sample (None: no sample yet)
        self._inside: bool | None = None
        self._preset: tuple[float, int] | None = None   # (integral's start, samples in)
        self.u = 0.0
        self._measured_at: tuple[float, float] | None = None   # (t, |q_B - q_B^d|) then
        self._ramp = (0.0, 0.0)    # (since when, from which u) the PID's output is blended in
        self.dither = dither
        self._dither_d = (dither_directions(robot, q_d, joint, active, len(tuning.dither_hz))
                          if dither > 0 else np.zeros((0, len(active))))
        self._dither_w = 2 * np.pi * np.asarray(tuning.dither_hz[:len(self._dither_d)])
        self._dither_t0: float | None = None
        self.brake = FrictionBrake()   # a landed link held by a large tilt: left to friction
        self._tilt_per_u = float(np.max(np.abs(self.d)))   # the largest held joint's tilt / u

    @property
    def holding(self) -> bool:
        """The PID runs (the response is measured)."""
        return self.engaged_at is not None and self.response is not None

    @property
    def available(self) -> bool:
        return self.authority >= self.tuning.min_authority and not self.failed

    def weak_coupling(self, weak: bool, landing_way: float = 0.0) -> None:
        """The law approaches slower than its phase2.approach_velocity (a weak coupling at
        q_B^d): take faster links over (capture_w_weak).  So too a link coming against
        ``landing_way`` (the sign of qdot_B the law's cycles brake near q_B^d; 0: either),
        which the law could only send round again."""
        tn = self.tuning
        self.landing_way = landing_way
        self.capture_w, self.release_w = ((tn.capture_w_weak, tn.release_w_weak) if weak
                                          else (tn.capture_w, tn.release_w))

    def _capture_speed(self, wB: float) -> float:
        return self.tuning.capture_w_weak if wB * self.landing_way < 0 else self.capture_w

    def captures(self, qB: float, wB: float) -> bool:
        """Close and slow enough to take over."""
        return (self.available and abs(float(wrap_angle(qB - self.qB_d))) < self.tuning.capture_q
                and abs(wB) < self._capture_speed(wB))

    def check_progress(self, t: float, qB: float, land_by: float | None = None) -> None:
        """Give up (``failed``, the reason) on a hold that has not moved the link, or that
        at the rate it brings it in would not have it in by ``land_by`` [s] (friction it
        does not know slows its approach; the law, which identifies friction, has other
        ways): see GravityHoldTuning.stall_time."""
        if self.response is None or self.failed:
            return
        if self._measured_at is None:
            self._measured_at = (t, self._to_go(t, qB))
            return
        t0, e0 = self._measured_at
        tn = self.tuning
        if t - t0 >= tn.stall_time:
            err = self._to_go(t, qB)
            rate = (e0 - err) / (t - t0)
            if err > tn.stall_fraction * e0 and err > tn.stall_min_error:
                self.failed = (f"the gravity hold left the link {err:.3g} rad off "
                               f"({e0:.3g} at {t0:.2f} s): friction holds it, no gravity hold")
            elif land_by is not None and err > tn.stall_min_error and \
                    t + err / rate > land_by:
                self.failed = (f"the gravity hold brings the link in at {rate:.2g} rad/s, "
                               f"{err:.3g} rad off at {t:.2f} s: not in by {land_by:.2f} s")
            self._measured_at = (t, err)

    def keeps(self, qB: float, wB: float) -> bool:
        """Still within reach once engaged."""
        tn = self.tuning
        return (self.available and abs(float(wrap_angle(qB - self.qB_d))) < tn.release_q
                and abs(wB) < self.release_w)

    def engage(self, t: float, wB: float = 0.0) -> None:
        if wB * self.landing_way < 0:
            self.release_w = max(self.release_w, self.tuning.release_w_weak)
        if self.engaged_at is None:
            self.engaged_at = t
            self._doublet_t0 = None
            self._probe = (AppendLog(), AppendLog())
            self.integral = 0.0
            self._inside, self._preset = None, None
            # exact sensors only: the noisy and quantized bandwidths are the joint loop's
            self.bandwidth = self._bandwidth0
            self._late_checked = self.bandwidth != self.tuning.bandwidth
            self._ref = None
            # the held joints are back on q_A^d since the release: the tilt starts from
            # none (the slew bound would hold the old one, a step of the held joints that
            # the supervisor can read as another joint's failure)
            self.u = 0.0
            self._ramp = (t, 0.0)
            self._dither_t0 = None
            self._measured_at = None

    def release(self, t: float) -> None:
        if self.engaged_at is not None:
            self.let_go.append((self.engaged_at, t))
        self.engaged_at, self.integral = None, 0.0

    def offset(self, t: float, qB: float, wB: float, v_held: np.ndarray) -> np.ndarray:
        """The held joints' reference offset for this sample (v_held: their velocities)."""
        if self.response is None:
            tn = self.tuning
            if self._doublet_t0 is None:
                quiet = float(np.max(np.abs(v_held), initial=0.0)) < tn.quiet_velocity
                if not quiet and t - self.engaged_at < tn.quiet_wait - 1e-9:
                    self.u = 0.0
                    return self.d * 0.0
                self._doublet_t0 = t
            u = self._doublet(t, qB, wB)
        else:
            u = self._left_to_friction(t, qB, wB)
            if u is None:
                if self._ref is None and not self.dither and \
                        float(wrap_angle(qB - self.qB_d)) * wB <= 0 and \
                        t - self._ramp[0] >= self.tuning.probe_skip - 1e-9:
                    # at rest or coming in, the PID tracks an approach (a link moving away
                    # is braked by the capped PID first, at the tilt limit); blended in
                    # from the output it had, once the last blend is done.  Not dithered
                    # (a quantized encoder): its landed link's wobble is at the goal's edge
                    # and the tracked approach and slew bound lost more draws to it than
                    # they won (docs/tuning.md)
                    self._ref = (t, self._plan_approach(t, qB, wB))
                    self._ramp = (t, self.u)
                    # its progress is judged from here (check_progress), not from where
                    # a link that was moving away was taken
                    self._measured_at = (t, self._to_go(t, qB))
                    if not self._late_checked:
                        self._late_checked = True
                        self.bandwidth = self._late_bandwidth(t, self._ref[1].duration)
                t0, u0 = self._ramp
                ref = self._ref[1].at(t - self._ref[0]) if self._ref else (0.0, 0.0, 0.0)
                u = self._blend(t - t0, u0, self._pid(qB, wB, ref, self._approaching(t))
                                / (self.response * self._k(qB)))
        if not self.dither:
            du = self.u_max * self.h / self.tuning.tilt_slew
            u = min(max(u, self.u - du), self.u + du)
        self.u = float(min(max(u, -self.u_max), self.u_max))   # (np.clip on a scalar: 4 us)
        if self.dither > 0:
            return self.d * self.u + self._dither(t)
        return self.d * self.u

    def _to_go(self, t: float, qB: float) -> float:
        """[rad] the link's way to q_B^d: while the approach runs, its lag behind the
        reference and the reference's way left (a reference that passes q_B^d and comes
        back takes |q_B - q_B^d| up on its way; a link that friction holds still keeps this
        where it was), else |q_B - q_B^d|."""
        e = float(wrap_angle(qB - self.qB_d))
        if not self._approaching(t):
            return abs(e)
        t_ref, ref = self._ref
        return abs(e - ref.at(t - t_ref)[0]) + ref.way_left(t - t_ref)

    def _approaching(self, t: float) -> bool:
        """The PID tracks its approach's reference, not yet ended."""
        return self._ref is not None and t - self._ref[0] < self._ref[1].duration

    def reach(self, bandwidth: float | None = None) -> HoldReach:
        """Where the hold takes a link over and how its approach is planned from there
        (with the model's response while none is measured; at the bandwidth an engagement
        starts with unless told)."""
        tn = self.tuning
        w = bandwidth or self._bandwidth0
        return HoldReach(tn.capture_q, self.capture_w, self._capture_speed(-self.landing_way),
                         self.shape, tn.min_response_shape,
                         self.u_max * abs(self.response or 1.0) / self.m_bb,
                         tn.approach_speed, tn.approach_accel, 3.0 / w, tn.tail_poles / w)

    def _plan_approach(self, t: float, qB: float, wB: float) -> ApproachReference:
        """The reference the PID tracks from (q_B, qdot_B) (at rest or coming in) to q_B^d
        (:meth:`HoldReach.plan`), faster where it would land after land_by
        (approach_speed_late)."""
        reach, e = self.reach(self.bandwidth), float(wrap_angle(qB - self.qB_d))
        ref = reach.plan(e, wB)
        if self.land_by is not None and t + ref.duration + reach.tail > self.land_by:
            ref = min(ref, reach.plan(e, wB, self.tuning.approach_speed_late),
                      key=lambda r: r.duration)
        return ref

    def _late_bandwidth(self, t: float, approach: float) -> float:
        """The PID's bandwidth from its first sample on: ``bandwidth``, or, where the
        approach (``approach`` [s] long) and its tail would land the link after land_by,
        faster (see GravityHoldTuning.bandwidth_late): a Panda hold engaged 0.14 rad out at
        26.9 s landed at 34.3 s at 2 rad/s."""
        tn, w = self.tuning, self.bandwidth
        if self.land_by is None or t + approach + tn.tail_poles / w <= self.land_by:
            return w
        a_max = self.u_max * abs(self.response or 1.0) / self.m_bb
        return max(w, min(tn.bandwidth_late, math.sqrt(a_max / (3.0 * tn.approach_error))))

    def _left_to_friction(self, t: float, qB: float, wB: float) -> float | None:
        """The eased torque while a landed link is left to friction (phase2/friction_brake),
        or None: the PID's.  A link that slipped is taken back by the PID from the torque
        the easing had reached (its integral set to give it).  Not while the approach runs
        (the link passes through the landed window on its way in)."""
        fb = self.brake
        e = float(wrap_angle(qB - self.qB_d))
        if not self._approaching(t) and fb.wants(e, wB, abs(self.u) * self._tilt_per_u):
            fb.start(t, self.u, e)
        if not fb.active:
            return None
        u = fb.u(t, e)
        if u is None:
            w = self.bandwidth
            e_max = self.tuning.approach_error
            e_s = min(max(e, -e_max), e_max)
            pid = fb.u_slip * self.response * self._k(qB) / self.m_bb
            self.integral = (pid - 3 * w * wB - 3 * w * w * e_s) / w ** 3
            self._ramp = (t, fb.u_slip)
        return u

    def _dither(self, t: float) -> np.ndarray:
        if not self.holding or not len(self._dither_d):
            return self.d * 0.0
        if self._dither_t0 is None:
            self._dither_t0 = t
        s = t - self._dither_t0
        level = self.dither * min(1.0, s / self.tuning.dither_ramp)
        return level * (np.sin(self._dither_w * s) @ self._dither_d)

    def _doublet(self, t: float, qB: float, wB: float) -> float:
        tn = self.tuning
        dt = t - self._doublet_t0
        ph = self.probe_half
        half = 0 if dt < ph - 1e-9 else 1
        if dt < 2 * ph - 1e-9:
            if dt - half * ph >= tn.probe_skip - 1e-9:
                self._probe[half].append((t, qB, wB))
            up = self.u_probe
            return self._blend(dt, 0.0, up) if half == 0 else self._blend(dt - ph, up, -up)
        # M_BB q_ddot_B = -k u + b: the model's k is _k(q_B) where the doublet ran
        a1, a2 = (fit_coast(p, p[-1][0], max_samples=len(p))[2] for p in self._probe)
        q_mean = float(np.mean([s[1] for p in self._probe for s in p]))
        k = (a2 - a1) * self.m_bb / (2 * self.u_probe) / self._k(q_mean)
        lo, hi = tn.response_range
        if abs(k) < lo:
            self.failed = (f"the measured gravity authority is {k:.2g} of the model's: "
                           "no gravity hold")
            return 0.0
        self.response = float(np.clip(k, -hi, hi))
        self._ramp = (t, -self.u_probe)
        return -self.u_probe

    def _k(self, qB: float) -> float:
        """The model's tilt response at q_B relative to q_B^d (:func:`tilt_response_shape`),
        kept at least min_response_shape in magnitude: where it crosses zero the link's COM
        lies on the tilt's axis and no tilt moves it."""
        return tilt_shape(float(wrap_angle(qB - self.qB_d)), self.shape,
                          self.tuning.min_response_shape)

    def _blend(self, dt: float, u_from: float, u_to: float) -> float:
        """u_from to u_to along a raised cosine over the first probe_skip [s]: a step of the
        held joints' reference rang the wrist of the joint-6 campaign draws at ~8 Hz (the
        free link thrown out of reach); the doublet's fits skip that time anyway."""
        skip = self.tuning.probe_skip
        if dt >= skip - 1e-9:
            return u_to
        return u_from + (u_to - u_from) * 0.5 * (1.0 - math.cos(math.pi * dt / skip))

    def _pid(self, qB: float, wB: float, ref: tuple[float, float, float] = (0.0, 0.0, 0.0),
             approaching: bool = False) -> float:
        """u = M_BB (3 w (q_dot_B - r_dot) + 3 w^2 e + w^3 int e - r_ddot), e = q_B - q_B^d
        - r on the approach's reference r (phase2/approach.py; 0 once it has ended) capped
        at approach_error (a velocity-limited way back to it), with anti-windup; while
        approaching, the integral runs only within approach_integral of the reference.
        A link that comes in through the cap has its integral started at -e / w, on the
        approach's own mode e ~ exp(-w t), which the capped approach (q_dot_B = -w e_cap)
        enters on: started at 0 it passes q_B^d by 18 % of the cap.  The start is blended in
        over probe_skip; a PID that starts inside the cap (the link need not be on that
        mode) and a dithered hold start at 0 (docs/tuning.md, "The gravity hold")."""
        w = self.bandwidth
        r, rd, rdd = ref
        e = float(wrap_angle(qB - self.qB_d)) - r
        e_max = self.tuning.approach_error
        inside = abs(e) < e_max
        if inside and self._inside is False and not self.dither:
            # blended in over probe_skip (a step of -M_BB w^2 e in u is a step of the held
            # joints' reference: at 1 ms control it rang the wrist)
            self._preset = (-e / w, 0)
        self._inside = inside
        if self._preset is not None:
            target, i = self._preset
            n = max(1, int(round(self.tuning.probe_skip / self.h)))
            step = 0.5 * (math.cos(math.pi * i / n) - math.cos(math.pi * (i + 1) / n))
            self.integral += target * step
            self._preset = (target, i + 1) if i + 1 < n else None
        e_s = min(max(e, -e_max), e_max)
        u = self.m_bb * (3 * w * (wB - rd) + 3 * w * w * e_s + w ** 3 * self.integral - rdd)
        if abs(u / (self.response or 1.0)) < self.u_max and inside and (
                not approaching or abs(e) < self.tuning.approach_integral * e_max):
            self.integral += e * self.h
        return u

    def note(self) -> str:
        past = "".join(f"gravity hold from {a:.2f} s let go at {b:.2f} s (out of its reach); "
                       for a, b in self.let_go)
        if self.failed:
            return past + self.failed
        if self.engaged_at is None:
            return past.rstrip("; ")
        measured = (f", measured {self.response:.2g} x the model's"
                    if self.response is not None else "")
        return past + (f"gravity hold from {self.engaged_at:.2f} s (free axis tilted in the task's "
                       f"null space, {self.authority:.3g} N m/rad{measured})") + self.brake.note()
