"""A re-plan (and phase-2 decisions) computed in another process, beside a realtime loop.

The plan (:func:`~ftc_core.recovery.plan_or_error`, 0.1-0.5 s of Python) run in a thread
shares the interpreter lock with the loop: a thread switch every few milliseconds still left
periods unanswered.  A process shares nothing: the loop answers every period while the plan
runs.  The worker is started from a fork server (a fresh interpreter, not a fork of a process
whose DDS threads may hold locks) with the planner imported, and warmed by a first call, so
the first failure does not pay for either.
"""

from __future__ import annotations

from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
import multiprocessing
import os
import signal
import threading
import time

from ftc_core.recovery import RecoveryPlan, held_plan_or_error, plan_or_error
from ftc_core.phase2 import ahead
from ftc_core.phase2.laws import Phase2Law
from ftc_core.replan import Plan, PlanningError

# worker_priority first: the fork server's own imports run at the worker's priority
PRELOAD = ["ftc_core.worker_priority", "ftc_core.controller", "ftc_core.replan",
           "ftc_core.phase2.ahead"]
OWNER_POLL_S = 0.5   # how often the worker looks for its node


def _ready() -> bool:
    """The worker's first task: the compiled predictor loaded before the first decision."""
    from ftc_core.phase2 import fast_drive
    fast_drive.warm_up()
    return True


def _in_background(owner: int) -> None:
    # a Ctrl-C or a SIGTERM to the group is the node's to handle: it shuts the worker down
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    # on a machine with fewer free cores than processes, the loop's periods come first
    # (inherited from the fork server, whose preload lowered its own)
    from ftc_core import worker_priority
    worker_priority.lower()
    # a node killed outright (SIGKILL) shuts nothing down, and the pool's queue never reads
    # as closed here: go when the node is gone
    threading.Thread(target=_exit_without, args=(owner,), daemon=True).start()


def _exit_without(owner: int) -> None:
    while True:
        try:
            os.kill(owner, 0)
        except ProcessLookupError:
            os._exit(0)
        time.sleep(OWNER_POLL_S)


class PlanWorker:
    """One worker process; :meth:`submit` the controller's ``plan_inputs()``, read the plan
    (or the PlanningError that says why there is none) from :meth:`result`.  A worker that
    died is replaced: the next call starts a new one (:attr:`respawns` counts them)."""

    def __init__(self) -> None:
        self.respawns = 0
        self._pool, self.ready = self._start()

    @staticmethod
    def _start() -> tuple[ProcessPoolExecutor, Future]:
        """The pool, and its warm-up (``ready``: done once the worker can plan at once)."""
        ctx = multiprocessing.get_context("forkserver")
        ctx.set_forkserver_preload(PRELOAD)
        pool = ProcessPoolExecutor(max_workers=1, mp_context=ctx, initializer=_in_background,
                                   initargs=(os.getpid(),))
        return pool, pool.submit(_ready)    # started now, not at the first failure

    def _respawn(self) -> None:
        self._pool.shutdown(wait=False, cancel_futures=True)
        self._pool, self.ready = self._start()
        self.respawns += 1

    def _submit(self, fn, *args) -> Future:
        # a pool whose worker died refuses work at once: a new worker takes it
        try:
            return self._pool.submit(fn, *args)
        except BrokenProcessPool:
            self._respawn()
            return self._pool.submit(fn, *args)

    def submit(self, inputs: tuple) -> Future:
        return self._submit(plan_or_error, inputs)

    def plan_held(self, inputs: tuple) -> Future:
        """The re-plan around a link that friction holds (:func:`~ftc_core.recovery.
        held_plan_or_error`); read it with :meth:`result`."""
        return self._submit(held_plan_or_error, inputs)

    def decide(self, law: Phase2Law, t: float, qB: float, wB: float) -> Future:
        """A phase-2 decision (:func:`ftc_core.phase2.ahead.decide`): the segments and the
        law as it left it; a dead worker raises from ``result()``, and the controller then
        decides in the step."""
        return self._submit(ahead.decide, law, t, qB, wB)

    @staticmethod
    def result(fut: Future) -> RecoveryPlan | Plan | PlanningError:
        """The plan of a finished ``fut``; a worker that died is a failed plan, not a crash."""
        try:
            return fut.result()
        except BrokenProcessPool as exc:
            return PlanningError("worker_died", f"the re-plan's worker process died: {exc}")

    def close(self) -> None:
        self._pool.shutdown(wait=False, cancel_futures=True)
