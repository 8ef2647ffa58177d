"""Friction as the brake: walk a free link that Coulomb friction stops, one rest point at a time.

With Coulomb friction on the free joint the link does not coast between cycles: it slides
while a cycle's coupling pulls harder than friction and comes to rest soon after.  The
frictionless law's plan -- coast at a creep, brake onto (q_B^d, 0) -- has nothing to act on.
What a cycle does is move the rest point, so each decision picks the one cycle whose
predicted rest point (:meth:`~.predictor.CyclePredictor.rest`) is nearest q_B^d and
re-measures after it (receding horizon: plan one cycle, apply it, re-plan).  Nearest counts
the prediction's own error: a rest point reached after a long slide is only as good as the
identified friction and coupling, so the score adds a fraction of the way the link travels.
Once there, stiction holds the link with no torque -- Arai & Tachi's brake, with friction as
the brake -- as long as the arm's motion pulls on it less than friction withstands.
"""

from __future__ import annotations

import dataclasses
import math

from ..robot import wrap_angle
from .predictor import CyclePredictor


@dataclasses.dataclass(frozen=True)
class SteppingTuning:
    """The stepping planner's constants, each with its reason."""

    # peak velocities tried, evenly over (0, v_max]: the rest point is not monotone in v
    # (below the stick threshold a cycle does nothing, above it the slip grows, and a fast
    # link's own motion adds to it)
    grid: int = 16
    # a rest point bracketed on q_B^d is refined to this fraction of v_max
    refine_tol: float = 1e-4
    # the prediction's relative error: a rest point travelled to over d radians is expected
    # off by this fraction of d (the identified coupling and friction are off by percents,
    # and the rest point after a slide goes with w^2 / c)
    travel_error: float = 0.15
    # a step's measured / predicted displacement is learnt from steps predicted to move the
    # rest point at least this much [rad] (smaller ones start near the stick threshold,
    # where the ratio swung 0.2-3 from step to step) and at most gain_max_move (a long
    # slide's miss is the prediction's error, not a bias of every step) ...
    gain_min_move: float = 5e-3
    gain_max_move: float = 0.5
    # ... filtered and bounded like the coupling gain (predictor.LearningTuning)
    gain_filter: float = 0.5
    gain_bounds: tuple[float, float] = (0.2, 2.0)
    # a step that takes out less than this fraction of the rest error is no way in: the
    # link is left to the caller (re-plan around where friction holds it)
    min_progress: float = 0.25
    # ... and once the link rests this close [rad] to q_B^d: the last few millimetres are
    # steps near the stick threshold, each move least certain, while a re-plan around the
    # link is exact (lab-arm draws ended 2-8 mrad off, stepping until the time ran out)
    replan_within: float = 0.05


STEPPING = SteppingTuning()


@dataclasses.dataclass(frozen=True)
class Step:
    """One candidate: peak v (0: coast), predicted rest error and its expected miss."""

    v: float
    error: float
    score: float


class StepGain:
    """Measured / predicted displacement of the rest point, learnt step by step: the
    prediction's bias (the 2R reduction leaves out the held joints, friction is smoothed)
    scales every step alike, so a filtered ratio takes it out."""

    def __init__(self, tuning: SteppingTuning = STEPPING) -> None:
        self.tuning = tuning
        self.value = 1.0
        self._pending: tuple[float, float] | None = None    # (q_B then, predicted rest)

    def started(self, qB: float, q_rest: float) -> None:
        self._pending = (qB, q_rest)

    def observe(self, qB: float) -> None:
        """The link's rest point at the next decision."""
        if self._pending is None:
            return
        (q0, q_pred), self._pending = self._pending, None
        tn = self.tuning
        d_pred = (q_pred - q0) / self.value
        if not tn.gain_min_move <= abs(d_pred) * self.value <= tn.gain_max_move:
            return
        a = tn.gain_filter
        g = (1 - a) * self.value + a * (qB - q0) / d_pred
        self.value = float(min(max(g, tn.gain_bounds[0]), tn.gain_bounds[1]))


def candidate(predict: CyclePredictor, qB: float, wB: float, v: float, qB_d: float,
              gain: float = 1.0, tuning: SteppingTuning = STEPPING,
              past: float = 0.0) -> Step:
    """The cycle of peak v started now (v = 0: a coast to rest), scored; its displacements
    scaled by the learnt gain.  ``past``: the sign of a rest error no step brings back from
    (:func:`push_direction`), which costs the way round."""
    q_end, q_rest = predict.rest(qB, wB, v)
    q_end, q_rest = qB + gain * (q_end - qB), qB + gain * (q_rest - qB)
    e = float(wrap_angle(q_rest - qB_d))
    travel = abs(q_end - qB) + abs(q_rest - q_end)
    if past and e * past > 0:
        travel += 2 * math.pi
    return Step(v, e, abs(e) + tuning.travel_error * travel)


def push_direction(predict: CyclePredictor, qB_d: float, v_max: float,
                   tuning: SteppingTuning = STEPPING) -> float:
    """+1 or -1 when every step from rest at q_B^d moves the link that way (near q_B^d the
    coupling has one sign), 0 when steps go both ways: a rest point past q_B^d in the
    pushed direction is not stepped back from."""
    moves = [predict.rest(qB_d, 0.0, v_max * (k + 1) / tuning.grid)[1] - qB_d
             for k in range(tuning.grid)]
    moves = [m for m in moves if abs(m) > 1e-9]
    if moves and all(m > 0 for m in moves):
        return 1.0
    if moves and all(m < 0 for m in moves):
        return -1.0
    return 0.0


def plan_step(predict: CyclePredictor, qB: float, wB: float, qB_d: float, v_max: float,
              gain: float = 1.0, tuning: SteppingTuning = STEPPING,
              past: float = 0.0) -> tuple[Step, Step]:
    """(the best-scored cycle started now, the coast) -- the caller drives the first when it
    scores better than the second."""
    def cand(v: float) -> Step:
        return candidate(predict, qB, wB, v, qB_d, gain, tuning, past)

    coast = cand(0.0)
    if past * coast.error > 0:
        past = 0.0          # past already: every way in is the way round alike
        coast = cand(0.0)

    cands = [cand(v_max * (k + 1) / tuning.grid) for k in range(tuning.grid)]
    refined = []
    for a, b in zip(cands, cands[1:]):
        # a sign change that is not the wrap at +-pi brackets a rest point on q_B^d
        if a.error * b.error <= 0 and abs(a.error) + abs(b.error) < 1.0:
            refined.append(_bisect(cand, a, b, tuning.refine_tol * v_max))
    return min(cands + refined, key=lambda s: s.score), coast


def _bisect(cand, a: Step, b: Step, tol: float) -> Step:
    best = min(a, b, key=lambda s: abs(s.error))
    while b.v - a.v > tol:
        m = cand(0.5 * (a.v + b.v))
        best = min(best, m, key=lambda s: abs(s.error))
        if m.error == 0.0:
            break
        if (m.error > 0) == (a.error > 0):
            a = m
        else:
            b = m
    return best
