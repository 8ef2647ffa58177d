"""The re-plan's worker process (ftc_core.plan_worker): the same plan as in the caller, and a
dead worker is a failed plan with its reason, not a crash."""

from __future__ import annotations

from concurrent.futures import Future
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path

import numpy as np

from ftc_core import build
from ftc_core.controller import plan_or_error
from ftc_core.params import load
from ftc_core.plan_worker import PlanWorker
from ftc_core.replan import PlanningError

CONFIG = Path(__file__).resolve().parents[1] / "config" / "paper_puma600.yaml"


def _inputs():
    p = load(CONFIG)
    ctrl = build.controller(p, build.model_robot(p))
    q = np.array(p["scenario.q0"])
    assert ctrl.begin_fault(4, 2.5, q, np.zeros(6)) is None
    return ctrl.plan_inputs()


def test_the_worker_plans_what_the_caller_would():
    inputs = _inputs()
    worker = PlanWorker()
    try:
        fut = worker.submit(inputs)
        fut.result(timeout=60)
        got = worker.result(fut)
    finally:
        worker.close()
    want = plan_or_error(inputs)
    assert np.array_equal(got.final.q_desired, want.final.q_desired)
    assert got.driving_joint == want.driving_joint
    assert got.coupling == want.coupling


def test_a_dead_worker_is_a_failed_plan():
    fut: Future = Future()
    fut.set_exception(BrokenProcessPool("killed"))
    res = PlanWorker.result(fut)
    assert isinstance(res, PlanningError) and res.reason == "worker_died"
