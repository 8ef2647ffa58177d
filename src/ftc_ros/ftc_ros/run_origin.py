"""Where the run's t = 0 lies on the clock /joint_states is stamped with
(``interface.time_origin``).

'zero': the stamps are the run's time (ftc_sim, a simulator's /clock started with the run).
'first_state': they are any clock's -- a hardware arm's controller manager stamps with the
system time (~1.8e9 s), a simulator started earlier has its /clock far on.  The run then
starts at the first state the controller answers: that stamp is the origin, latched on
/ftc/run_origin, which the supervisor takes (and latches again, so that a restarted
controller takes it back).  Only /joint_states is re-based; ftc's own topics stay on the
run's time, so a command, a verdict or a failure time means the same to every node.

The origin is the first stamp itself, not a multiple of the period: a controller manager's
cycles need not start on a whole multiple of it, and rounding the stamps to a grid half a
period off would split the steps at random.
"""

from __future__ import annotations

# two origins this close are the same one (its trip through builtin_interfaces/Time, a
# float of 1.8e9 s, rounds by less than a microsecond)
SAME_S = 1e-6


class RunOrigin:
    """The origin of one node: None until known (first_state), 0 for 'zero'."""

    def __init__(self, mode: str) -> None:
        self.mode = mode
        self.stamp: float | None = 0.0 if mode == "zero" else None

    @property
    def known(self) -> bool:
        return self.stamp is not None

    def run_time(self, stamp: float) -> float:
        """A stamp on the stack's clock, in the run's time."""
        if self.stamp is None:
            raise RuntimeError("the run's origin is not known yet")
        return stamp - self.stamp

    def take(self, stamp: float) -> str:
        """Take ``stamp`` as the origin if none is known: 'taken'; 'same' if it is the one
        known; 'other' if another is (another run's: it is not taken)."""
        if self.stamp is None:
            self.stamp = float(stamp)
            return "taken"
        return "same" if abs(stamp - self.stamp) <= SAME_S else "other"
