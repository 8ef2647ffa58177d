"""Controller compute per control step (p50 / p99 / max), over the whole paper scenario.

Times FaultTolerantController.step (including the predictive law's cycle predictions at the
phase-2 decisions) and the re-plan separately, against the 0.5 ms p99 goal, in one run.
"""

from __future__ import annotations

import os
import time

import numpy as np

from ftc_core import build
from ftc_core.params import load

CONFIG = os.path.join(os.path.dirname(__file__), "..", "config", "paper_puma600.yaml")


def main() -> None:
    p = load(CONFIG)
    plant = build.simulated_arm(p).plant
    model = build.model_robot(p)
    ctrl = build.controller(p, model)
    obs, iso = build.detector(p, model)
    h = p["control.period"]
    n = int(round(p["scenario.t_final"] / h))
    step_t, det_t, phases = [], [], []
    replan_t = None
    tau = np.zeros(6)
    for k in range(n):
        t = k * h
        t0 = time.perf_counter()
        r = obs.update(t, plant.q, plant.v, tau)
        d = iso.update(t, r, tau)
        t1 = time.perf_counter()
        if d is not None:
            ctrl.on_fault(d.joint, t, plant.q, plant.v, d.mode)
            replan_t = time.perf_counter() - t1
        t2 = time.perf_counter()
        tau = ctrl.step(t, plant.q, plant.v)
        step_t.append(time.perf_counter() - t2)
        det_t.append(t1 - t0)
        phases.append(ctrl.phase.value)
        plant.step(tau, h)
    s = np.array(step_t) * 1e3
    dt_ = np.array(det_t) * 1e3
    ph = np.array(phases)
    print(f"controller step over {n} steps [ms]: p50 {np.percentile(s, 50):.3f}  "
          f"p99 {np.percentile(s, 99):.3f}  max {s.max():.2f}   (goal p99 <= 0.5)")
    for name in ("nominal", "phase1", "phase2", "landed"):
        m = ph == name
        if m.any():
            print(f"  {name:8s}: p50 {np.percentile(s[m], 50):.3f}  p99 {np.percentile(s[m], 99):.3f}"
                  f"  max {s[m].max():.2f}  ({m.sum()} steps)")
    print(f"detector update [ms]: p50 {np.percentile(dt_, 50):.3f}  p99 {np.percentile(dt_, 99):.3f}")
    if replan_t is not None:
        print(f"re-plan (once, at the detection) [ms]: {replan_t * 1e3:.0f}")
    print(f"ratio p99 / goal: {np.percentile(s, 99) / 0.5:.2f}; "
          f"steps over 1 ms (a 1 kHz loop's budget): {(s > 1.0).sum()}")


if __name__ == "__main__":
    main()
