"""Friction as the brake: a landed link the gravity hold holds by a large tilt is left to stiction.

The gravity hold's integral (phase2/gravity_hold.py) takes up any constant torque on the free
link.  A link with Coulomb friction the model does not know is brought in against it, so the
integral ends up holding a tilt that pushes the link with the kinetic friction torque: a UR5
wrist carrying a 2 kg tool (25 mN m of Coulomb friction, 1.22 N m/rad of gravity authority)
landed with its held joints 0.02 rad off q_A^d, the task met and the link parked, but the arm
200 times the 1e-4 rad goal from the configuration it was planned to.  At rest the same
friction holds the link against anything smaller than its breakaway torque (Arai & Tachi's
brake, with friction as the brake), so the tilt is no longer needed once the link is landed.

:class:`FrictionBrake` eases the tilt to zero along a raised cosine while it watches the link:
if it moves ``slip`` from where the easing began, friction does not hold it (a frictionless
link under a constant torque the tilt was cancelling) and the PID takes the link back from
the tilt the easing had reached.  One try per hold.
"""

from __future__ import annotations

import dataclasses
import math


@dataclasses.dataclass(frozen=True)
class FrictionBrakeTuning:
    """When and how the hold leaves a landed link to friction (docs/tuning.md)."""

    # a tilt of the held joints larger than this [rad] (twice the 1e-4 rad goal for q_A) is
    # worth taking off; a frictionless landing's is smaller (at 5e-5 a noisy UR5 draw's
    # landing, its tilt 5.1e-5, slipped: docs/tuning.md)
    tilt: float = 2e-4
    # landed: within this [rad] of q_B^d (phase2.tol_q) and this slow [rad/s] (the parked
    # goal's rms speed)
    within_q: float = 5e-4
    within_w: float = 5e-5
    # the tilt is eased off over this long [s]: the held joints' inertial torque on the link
    # stays a fraction of the friction that holds it (0.02 rad over 2 s on a UR5: ~9 mN m)
    ramp: float = 2.0
    # the link moved this far [rad] (5 % of the 2e-3 rad goal, ten times the noisy sensors'
    # 1e-5) from where the easing began: friction does not hold it
    slip: float = 1e-4


FRICTION_BRAKE = FrictionBrakeTuning()


class FrictionBrake:
    """``u(t, e)``: the hold's torque while it leaves a landed link to friction (e = q_B -
    q_B^d), or None when the PID holds it (not begun, slipped, or not wanted)."""

    def __init__(self, tuning: FrictionBrakeTuning = FRICTION_BRAKE) -> None:
        self.tuning = tuning
        self._from: tuple[float, float, float] | None = None   # (t, u, e) at the start
        self.released_at: float | None = None    # the tilt all off: friction holds the link
        self.slipped_at: float | None = None     # the link moved: the PID took it back
        self.u_slip = 0.0                        # the torque the easing had reached then

    @property
    def active(self) -> bool:
        return self._from is not None and self.slipped_at is None

    def wants(self, e: float, w: float, tilt: float) -> bool:
        """Landed (|e|, |w| within the goal) with a tilt worth taking off, and not tried."""
        tn = self.tuning
        return (self._from is None and tilt > tn.tilt and abs(e) < tn.within_q
                and abs(w) < tn.within_w)

    def start(self, t: float, u: float, e: float) -> None:
        self._from = (t, u, e)

    def u(self, t: float, e: float) -> float | None:
        """The eased torque at t, or None once the link has slipped (then ``u_slip``)."""
        if not self.active:
            return None
        t0, u0, e0 = self._from
        s = min((t - t0) / self.tuning.ramp, 1.0)
        u = u0 * 0.5 * (1.0 + math.cos(math.pi * s))
        if abs(e - e0) > self.tuning.slip:
            self.slipped_at, self.u_slip = t, u
            return None
        if s >= 1.0 and self.released_at is None:
            self.released_at = t
        return u

    def note(self) -> str:
        if self.slipped_at is not None:
            return f"; friction did not hold the landed link (slipped at {self.slipped_at:.2f} s)"
        if self.released_at is not None:
            return f"; left to friction from {self.released_at:.2f} s (tilt off)"
        return ""
