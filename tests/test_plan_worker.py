"""The re-plan's worker process (ftc_core.plan_worker): the same plan as in the caller, and a
dead worker is a failed plan with its reason, not a crash."""

from __future__ import annotations

from concurrent.futures import Future
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path

import numpy as np

from ftc_core import build
from ftc_core.recovery import held_plan_or_error, plan_or_error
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
    want = plan_or_error(inputs)
    # and the re-plan around the link held by friction at 0.3 rad from q_B^d
    q_held = want.final.q_desired.copy()
    q_held[4] += 0.3
    held = (inputs[0], inputs[1], 4, q_held)
    try:
        fut = worker.submit(inputs)
        fut.result(timeout=60)
        got = worker.result(fut)
        fut = worker.plan_held(held)
        fut.result(timeout=60)
        got_held = worker.result(fut)
    finally:
        worker.close()
    assert np.array_equal(got.final.q_desired, want.final.q_desired)
    assert got.driving_joint == want.driving_joint
    assert got.coupling == want.coupling
    want_held = held_plan_or_error(held)
    assert not isinstance(want_held, PlanningError), want_held
    assert np.array_equal(got_held.q_desired, want_held.q_desired)
    assert got_held.q_desired[4] == q_held[4]


def test_a_dead_worker_is_a_failed_plan():
    fut: Future = Future()
    fut.set_exception(BrokenProcessPool("killed"))
    res = PlanWorker.result(fut)
    assert isinstance(res, PlanningError) and res.reason == "worker_died"


def test_a_worker_killed_mid_plan_is_replaced_by_a_new_one():
    """The plan whose worker was killed is a failed plan; the next call (the controller's
    retry) runs in a new worker and plans what the caller would."""
    import os
    import signal
    import time
    inputs = _inputs()
    want = plan_or_error(inputs)
    worker = PlanWorker()
    try:
        assert worker._pool.submit(time.sleep, 0).result(timeout=60) is None   # it is up
        pid, = worker._pool._processes
        fut = worker._pool.submit(time.sleep, 30)
        os.kill(pid, signal.SIGKILL)
        died = worker.result(fut)
        assert isinstance(died, PlanningError) and died.reason == "worker_died"
        fut = worker.submit(inputs)
        fut.result(timeout=60)
        got = worker.result(fut)
        assert worker.respawns == 1
        assert pid not in worker._pool._processes
    finally:
        worker.close()
    assert np.array_equal(got.final.q_desired, want.final.q_desired)


def test_the_worker_goes_when_its_node_is_killed(tmp_path):
    """A node killed outright (SIGKILL) shuts nothing down: its worker must not outlive it."""
    import os
    import signal
    import subprocess
    import sys
    import time
    script = ("import time\nfrom ftc_core.plan_worker import PlanWorker\n"
              "w = PlanWorker()\nw.submit(None)\ntime.sleep(0.5)\n"
              "print(*w._pool._processes, flush=True)\ntime.sleep(60)\n")
    node = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    try:
        pids = [int(x) for x in node.stdout.readline().split()]
        assert pids
        node.send_signal(signal.SIGKILL)
        node.wait(10)
        deadline = time.monotonic() + 10

        def alive(pid):
            try:
                os.kill(pid, 0)
            except ProcessLookupError:
                return False
            # a zombie waiting for its reaper is gone too
            try:
                with open(f"/proc/{pid}/stat") as fh:
                    return fh.read().split(")")[-1].split()[0] != "Z"
            except FileNotFoundError:
                return False
        while any(alive(p) for p in pids) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not any(alive(p) for p in pids), pids
    finally:
        if node.poll() is None:
            node.kill()


def test_the_fork_server_imports_the_planner_below_the_loops_priority():
    """The fork server's own imports (Pinocchio, the planner: ~1 s of a core at the nodes'
    start) run at the worker's niceness, not the loop's; the worker is not lowered twice."""
    import os
    import psutil
    from ftc_core.worker_priority import NICE
    mine = os.nice(0)
    want = max(mine, NICE)
    worker = PlanWorker()
    try:
        assert worker._pool.submit(os.nice, 0).result(timeout=60) == want
        server = [c for c in psutil.Process().children()
                  if "multiprocessing.forkserver" in " ".join(c.cmdline())]
        assert len(server) == 1 and server[0].nice() == want
    finally:
        worker.close()
    assert os.nice(0) == mine       # the caller keeps its own
