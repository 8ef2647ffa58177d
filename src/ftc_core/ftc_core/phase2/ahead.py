"""Phase-2 decisions computed ahead of the instant they act at.

A decision of the predictive law (:meth:`~.laws.PredictiveLaw.decide`) costs 15-20 ms in the
paper run and ~130 ms under Coulomb friction (the stick-slip predictor, tried for every
step candidate): in the control step that is 2-13 periods at 100 Hz without a command.
Asked ``lead`` seconds ahead instead, from the free link's state predicted by its coast
(the driving joint is at rest at every decision), it can be computed anywhere meanwhile --
in a worker process, beside the loop -- while the actuated joints are held at q^d.  A
decision in by its instant acts exactly as one taken then from that predicted state; one
that comes in later is thrown away and asked again from where the link is.
"""

from __future__ import annotations

import dataclasses
import math
import statistics
from typing import Any, Callable, Protocol

from ..profiles import Phase2Segment
from .laws import Phase2Law

# a decision this far past its instant [periods] is late: the link has coasted on
LATE_PERIODS = 0.5
# beside the loop: asked this much longer ahead than the median of the last few decisions
# took (plus a period), at least this many periods, and this far before any is measured.
# The median, not the slowest: one slow decision (the landing solve can take 0.2-0.6 s)
# comes in late and is asked again that far ahead; a lead that long on every decision
# leaves the free link coasting on predictions the law cannot land from.
MARGIN = 1.5
WINDOW = 8
MIN_PERIODS = 2
FIRST_LEAD_S = 0.1


class Handle(Protocol):
    """What a submitted decision is (a concurrent.futures.Future fits)."""

    def done(self) -> bool: ...

    def result(self) -> Any: ...


Submit = Callable[[Phase2Law, float, float, float], Handle]


def decide(law: Phase2Law, t: float, qB: float, wB: float
           ) -> tuple[list[Phase2Segment], Phase2Law]:
    """``law.decide`` and the law as the decision left it (it learns at decisions): what a
    worker process sends back."""
    segs = law.decide(t, qB, wB)
    return segs, law


class Done:
    """A decision computed at once (offline: deterministic, and copied with the controller)."""

    def __init__(self, value: Any) -> None:
        self.value = value

    def done(self) -> bool:
        return True

    def result(self) -> Any:
        return self.value


def decide_now(law: Phase2Law, t: float, qB: float, wB: float) -> Done:
    return Done(decide(law, t, qB, wB))


@dataclasses.dataclass
class Asked:
    """A decision asked at t_asked for the instant t_at, from the state (qB, wB) predicted
    there."""

    t_asked: float
    t_at: float
    qB: float
    wB: float
    handle: Handle


@dataclasses.dataclass
class Answer:
    segments: list[Phase2Segment]
    law: Phase2Law
    t_at: float
    qB: float
    wB: float


class DecisionsAhead:
    """The one decision in flight: :meth:`ask` at a decision instant, :meth:`collect` at
    each instant after it until it answers.

    ``lead`` [s] is how far ahead a decision is asked (rounded up to whole periods, at least
    one), raised past any answer that came in late; a caller that measures how long
    decisions take may set it between decisions.
    ``submit`` computes one (:func:`decide_now` by default: in the step, offline)."""

    WAITING = "waiting"
    LATE = "late"
    FAILED = "failed"

    def __init__(self, lead: float, period: float, submit: Submit = decide_now) -> None:
        self.lead = self.floor = lead
        self.h = period
        self.submit = submit
        self.took_s: list[float] = []   # how long the last WINDOW decisions took [s]
        self.asked: Asked | None = None
        self.answered = 0
        self.late = 0          # answers that came in after their instant (asked again)
        self.waited = 0        # periods held past an instant for its answer
        self.failed = 0        # submissions that raised (decided in the step instead)

    def took(self, seconds: float) -> None:
        """A decision took this long beside the loop: the lead of the next ones (may be
        called from another thread: a list appended, a float set)."""
        self.took_s.append(seconds)
        del self.took_s[:-WINDOW]
        self.lead = max(self.floor, MIN_PERIODS * self.h,
                        MARGIN * statistics.median(self.took_s) + self.h)

    def lead_periods(self) -> int:
        return max(1, math.ceil(self.lead / self.h - 1e-9))

    def ask(self, law: Phase2Law, t: float, qB: float, wB: float) -> float:
        """Ask the decision for ``lead`` after t, from the link's coast from (qB, wB) at t;
        the instant it is for."""
        dt = self.lead_periods() * self.h
        q1, w1 = law.coast(qB, wB, dt)
        t_at = t + dt
        self.asked = Asked(t, t_at, q1, w1, self.submit(law, t_at, q1, w1))
        return t_at

    def collect(self, t: float) -> Answer | str:
        """The answer (if in, and in time for t) or why not: WAITING (not in yet: hold a
        period more), LATE (in after its instant: ask again), FAILED (the computation
        raised: decide in the step)."""
        a = self.asked
        if not a.handle.done():
            self.waited += 1
            return self.WAITING
        self.asked = None
        try:
            segs, law = a.handle.result()
        except Exception:           # a worker lost: the caller decides in the step
            self.failed += 1
            return self.FAILED
        if t > a.t_at + LATE_PERIODS * self.h:
            # the next one is asked at least as far ahead as this one took
            self.late += 1
            self.lead = max(self.lead, t - a.t_asked + self.h)
            return self.LATE
        self.answered += 1
        return Answer(segs, law, a.t_at, a.qB, a.wB)

    def cancel(self) -> None:
        self.asked = None
