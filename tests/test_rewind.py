"""ftc_core.rewind: a controller step taken back and answered again equals the step taken
once with the failure known (what the two-hop lockstep relies on)."""

from __future__ import annotations

import os

import numpy as np
import pytest

from ftc_core import build
from ftc_core.detector import judge
from ftc_core.params import load
from ftc_core.rewind import Rewindable

CONFIG = os.path.join(os.path.dirname(__file__), "..", "config", "paper_puma600.yaml")


def closed_loop(p, t_end: float, tentative: bool, every: int = 50):
    """The offline loop to t_end; ``tentative``: at each detection the controller first
    answers without the failure, the answer is taken back, then it answers knowing it."""
    arm = build.simulated_arm(p)
    model = build.model_robot(p)
    rew = Rewindable(build.controller(p, model), checkpoint_every=every)
    observer, isolator = build.detector(p, model)
    tau = np.zeros(arm.robot.nv)
    taus, undone = [], 0
    for _ in range(int(round(t_end / p["control.period"]))):
        m = arm.measure()
        _, d = judge(observer, isolator, m.t, m.q, m.v, tau)
        if d is not None:
            if tentative:
                rew.call("step", m.t, m.q, m.v)
                assert rew.undo()[0] == "step"
                undone += 1
            rew.call("on_fault", d.joint, m.t, m.q, m.v, d.mode)
        tau = rew.call("step", m.t, m.q, m.v)
        taus.append(tau.copy())
        arm.step(tau)
    return np.array(taus), rew.obj, undone


# noisy sensors: the controller's joint-state estimator and observers run, and a step
# applied twice at one sample would change them (the exact paper scenario would not notice)
NOISY = {"scenario.t_final": 8.0, "sim.noise_position": 1e-6, "sim.noise_velocity": 1e-5}


@pytest.mark.parametrize("every", [1, 7, 50])
def test_an_answer_taken_back_equals_the_one_given_knowing_the_failure(every):
    p = load(CONFIG).updated(NOISY)
    plain, c_plain, _ = closed_loop(p, 8.0, tentative=False, every=every)
    again, c_again, undone = closed_loop(p, 8.0, tentative=True, every=every)
    assert undone == 1
    # through the failure (2.5 s), phase 1 and into phase 2's first cycle: bit for bit
    assert c_again.label == c_plain.label and c_plain.label.startswith("phase2")
    assert np.array_equal(plain, again)


def test_undo_replays_every_call_since_the_checkpoint_but_the_last():
    class Counter:
        def __init__(self):
            self.seen = []

        def add(self, x):
            self.seen.append(x)
            return sum(self.seen)

    rew = Rewindable(Counter(), checkpoint_every=3)
    with pytest.raises(RuntimeError):
        rew.undo()
    buf = np.array([0.0])
    for i in range(5):
        buf[0] = i                       # the caller reuses its buffer
        rew.call("add", buf)
    buf[0] = 99.0
    method, args = rew.undo()
    assert method == "add" and args[0].tolist() == [4.0]      # the value of the call
    # checkpoint after 3 calls, then 2 more: the first is replayed, the second taken back
    assert [float(x[0]) for x in rew.obj.seen] == [0.0, 1.0, 2.0, 3.0]
    assert float(rew.call("add", np.array([10.0]))[0]) == 16.0
    with pytest.raises(ValueError):
        Rewindable(Counter(), checkpoint_every=0)
    plain = Rewindable(Counter(), checkpoint_every=None)    # records nothing: no undo
    assert plain.call("add", 2) == 2 and plain.last_call is None
    with pytest.raises(RuntimeError):
        plain.undo()


def test_an_append_log_deep_copies_as_a_list_of_the_same_entries():
    """A controller's logs of immutable tuples are copied as lists (a checkpoint walked every
    entry: 0.7 ms of 1.7 ms in phase 2); the copy is independent of the original."""
    import copy
    from ftc_core.rewind import AppendLog
    log = AppendLog([(0.0, 1.0, 2.0, True), (0.01, 1.5, 2.5, False)])
    dup = copy.deepcopy({"log": log})["log"]
    assert type(dup) is AppendLog and dup == log and dup is not log
    assert all(a is b for a, b in zip(dup, log))        # entries shared: they are immutable
    dup.append((0.02, 0.0, 0.0, True))
    del dup[:1]
    assert len(log) == 2 and log[0] == (0.0, 1.0, 2.0, True)
