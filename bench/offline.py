"""Offline runner speed: simulated seconds per wall second for the paper scenario (goal >= 100x).

Also times the plant alone and the controller alone in the same run, so the ratio of where the
time goes is measured side by side on this (noisy, 2-core) machine.
"""

from __future__ import annotations

import os
import time

import numpy as np

from ftc_core.params import load
from ftc_core.plant import Plant
from ftc_core.robot import Robot
from ftc_core.scenario import run_offline

CONFIG = os.path.join(os.path.dirname(__file__), "..", "config", "paper_puma600.yaml")


def main() -> None:
    p = load(CONFIG)
    t_f = p["scenario.t_final"]
    w0 = time.perf_counter()
    out = run_offline(p)
    wall = time.perf_counter() - w0
    # the plant alone over the same 35 s with the recorded commands
    r = Robot()
    plant = Plant(r, np.array(p["scenario.q0"]), dt=p["sim.dt"])
    w1 = time.perf_counter()
    for tau in out.traj.tau_cmd[:-1]:
        plant.step(tau, p["control.period"])
    plant_wall = time.perf_counter() - w1
    print(f"full offline run : {wall:7.2f} s wall for {t_f:.0f} s simulated -> {t_f / wall:6.1f}x real time")
    print(f"plant alone      : {plant_wall:7.2f} s wall -> {t_f / plant_wall:6.1f}x real time")
    print(f"controller+detector share of the run: {(wall - plant_wall) / wall:5.1%}")
    print(f"goal 100x: {'met' if t_f / wall >= 100 else 'NOT met'} (ratio {t_f / wall / 100:.2f} of goal)")


if __name__ == "__main__":
    main()
