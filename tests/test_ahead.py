"""Phase-2 decisions asked ahead of their instant (ftc_core/phase2/ahead.py): what the
realtime controller computes in its worker process beside the loop."""

import copy
import pickle

import numpy as np
import pytest

from ftc_core import build, scenario
from ftc_core.params import load
from ftc_core.phase2 import Phase2Config, PredictiveLaw, coupling_constants
from ftc_core.phase2.ahead import Answer, DecisionsAhead, Done, decide
from ftc_core.phase2.predictor import SampledCyclePredictor
from ftc_core.profiles import SegmentKind
from ftc_core.robot import Robot

from ros_graph import CONFIG

Q_D = np.array([0.09869343, 1.27701618, 0.29378015, np.pi / 2, 0.91031575, 0.61])
H = 0.01


@pytest.fixture(scope="module")
def law():
    c = coupling_constants(Robot(), Q_D, 4, 0)
    pred = SampledCyclePredictor(c, 1.0, H, 400.0, 40.0)
    pred.beta, pred.coulomb = 0.05, 0.02
    return PredictiveLaw(c, 0.3, Phase2Config(), predictor=pred)


class Later:
    """A handle that is done after ``polls`` looks (a worker that takes that long)."""

    def __init__(self, value, polls: int) -> None:
        self.value, self.polls = value, polls

    def done(self) -> bool:
        self.polls -= 1
        return self.polls < 0

    def result(self):
        if isinstance(self.value, Exception):
            raise self.value
        return self.value


def test_an_answer_in_time_is_the_decision_taken_then_from_the_predicted_coast(law):
    own = copy.deepcopy(law)
    ahead = DecisionsAhead(0.043, H)             # rounded up to 5 periods
    t_at = ahead.ask(copy.deepcopy(law), 7.0, 1.2, 0.4)
    assert t_at == pytest.approx(7.05)
    qB, wB = own.predict.coast(1.2, 0.4, 0.05)
    # the coast under the decay and friction the law knows, not a straight line
    assert 1.2 + 0.4 * 0.05 - qB > 1e-5 and wB < 0.4
    got = ahead.collect(7.05)
    assert isinstance(got, Answer)
    assert (got.t_at, got.qB, got.wB) == (t_at, qB, wB)
    assert got.segments == own.decide(7.05, qB, wB)
    assert got.segments[0].t0 == pytest.approx(7.05)


def test_the_worker_gets_the_law_and_sends_it_back_as_the_decision_left_it(law):
    sent = pickle.loads(pickle.dumps(copy.deepcopy(law)))
    segs, back = pickle.loads(pickle.dumps(decide(sent, 3.0, 0.9, 0.2)))
    own = copy.deepcopy(law)
    assert segs == own.decide(3.0, 0.9, 0.2)
    assert back.cycles_driven == own.cycles_driven and back._pending == own._pending


def test_an_answer_not_in_holds_and_a_late_one_is_asked_again_further_ahead(law):
    slow = DecisionsAhead(0.02, H, submit=lambda *a: Later(decide(*a), polls=3))
    t_at = slow.ask(copy.deepcopy(law), 5.0, 0.5, 0.1)
    assert t_at == pytest.approx(5.02)
    assert [slow.collect(5.02 + i * H) for i in range(3)] == [slow.WAITING] * 3
    assert slow.collect(5.05) == slow.LATE
    assert (slow.late, slow.waited, slow.asked) == (1, 3, None)
    assert slow.lead == pytest.approx(0.06)      # as long as that one took, and a period
    failing = DecisionsAhead(0.02, H, submit=lambda *a: Later(RuntimeError("gone"), 0))
    failing.ask(copy.deepcopy(law), 5.0, 0.5, 0.1)
    assert failing.collect(5.02) == failing.FAILED and failing.failed == 1


def _run(monkeypatch, over: dict, submit_for, lead: float):
    """The offline scenario, its controller's decisions computed by ``submit_for(ctrl)``,
    asked ``lead`` ahead."""
    made = []

    def controller(p, model, _build=build.controller):
        ctrl = _build(p, model)
        ctrl.decide_beside(submit_for(ctrl)).lead = lead
        made.append(ctrl)
        return ctrl
    monkeypatch.setattr(scenario.build, "controller", controller)
    out = scenario.run_offline(load(CONFIG).updated(over))
    return out, made[0]


def test_the_paper_run_lands_with_decisions_ahead_and_a_worker_slower_than_the_lead(
        monkeypatch):
    """A worker that takes 12 periods, asked 2 ahead: the first decision comes in late and
    is asked again 13 periods ahead; every later one is in time, and the run parks."""
    def submit_for(ctrl):
        def submit(law, t_at, qB, wB):
            # done 0.12 s after it was asked: polled from t_at on, once a period
            polls = max(0, round((0.12 - ctrl.ahead.lead_periods() * H) / H))
            return Later(decide(copy.deepcopy(law), t_at, qB, wB), polls)
        return submit
    out, ctrl = _run(monkeypatch, {}, submit_for, lead=0.02)
    ahead = ctrl.ahead
    assert ahead.late == 1 and ahead.answered >= 5 and ahead.failed == 0
    assert ahead.waited == 10
    assert ahead.lead == pytest.approx(0.13)
    assert out.result["parked"]["ok"], out.result["parked"]
    assert not [ph for ph in out.traj.phase if "deciding" in ph], \
        "a decision under way keeps the cycle label it has"


def test_decisions_asked_ahead_offline_are_deterministic_and_land(monkeypatch):
    a = scenario.run_offline(load(CONFIG).updated({"control.decision_lead": 0.1}))
    b = scenario.run_offline(load(CONFIG).updated({"control.decision_lead": 0.1}))
    assert np.array_equal(a.traj.q, b.traj.q)
    assert a.controller.ahead.answered >= 5 and a.controller.ahead.late == 0
    assert a.result["parked"]["ok"]
    assert SegmentKind.DECIDE.value == "deciding"
    ref = scenario.run_offline(load(CONFIG))
    assert ref.controller.ahead is None
    # the decisions act 0.1 s later than at their instants
    assert not np.array_equal(a.traj.q, ref.traj.q)


def test_a_worker_lost_decides_in_the_step(monkeypatch):
    out, ctrl = _run(monkeypatch, {}, lambda _c: lambda *a: Later(EOFError("worker gone"), 0),
                     lead=0.02)
    assert ctrl.ahead.failed >= 5 and ctrl.ahead.answered == 0
    assert out.result["parked"]["ok"]


def test_done_is_copied_with_the_controller(law):
    d = Done(([], law))
    assert copy.deepcopy(d).result()[1].qB_d == law.qB_d


def test_the_lead_beside_the_loop_follows_the_median_decision_time():
    ahead = DecisionsAhead(0.02, H)
    for took in (0.02, 0.03, 0.6):          # one slow landing solve
        ahead.took(took)
    assert ahead.lead == pytest.approx(1.5 * 0.03 + H)
    for _ in range(8):                     # the window forgets it
        ahead.took(0.004)
    assert ahead.lead == pytest.approx(0.02)   # never under the floor (two periods here)
