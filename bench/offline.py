"""Offline runner speed: simulated seconds per wall second for the paper scenario (goal >= 100x).

Side by side in one run, for the plant's integrators (``sim.integrator``): the full
closed loop (plant, detector, controller), the plant alone replaying the same commands, and
where the time goes; the dopri5 trajectory's distance to the 1 ms RK4 one.  Best of
``--repeat`` runs each (the machine is noisy), alternating.

With ``--coulomb``: a robustness-campaign draw with Coulomb friction on the free joint,
dopri5 throughout against the stiff step where the friction's knee is stiff (sim.stiff).

Usage: python bench/offline.py [--repeat 3] [--coulomb]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from ftc_core import build
from ftc_core.params import load
from ftc_core.plant import Plant
from ftc_core.robot import Robot
from ftc_core.scenario import run_offline

CONFIG = os.path.join(os.path.dirname(__file__), "..", "config", "paper_puma600.yaml")
INTEGRATORS = {"rk4 1 ms": {"sim.integrator": "rk4"},
               "dopri5 1e-9": {"sim.integrator": "dopri5", "sim.tolerance": 1e-9},
               # MuJoCo's compiled RK4 (mujoco_plant): at 1 ms, and at the coarsest step
               # whose run stays within the goal's 1e-6 rad of the 1 ms RK4 one
               "mujoco 1 ms": {"sim.integrator": "mujoco", "sim.dt": 1e-3},
               "mujoco 5 ms": {"sim.integrator": "mujoco", "sim.dt": 5e-3}}


def plant_alone(p, taus) -> tuple[float, int]:
    """Wall seconds of the bare plant loop under the recorded commands, and its model
    evaluations."""
    plant = Plant(Robot(), np.array(p["scenario.q0"]), dt=p["sim.dt"],
                  faults=build.plant_faults(p), integrator=p["sim.integrator"],
                  tolerance=p["sim.tolerance"])
    w = time.perf_counter()
    for tau in taus:
        plant.step(tau, p["control.period"])
    return time.perf_counter() - w, plant.evaluations


SPEC = os.path.join(os.path.dirname(__file__), "..", "config", "campaigns", "robustness.yaml")


def coulomb_draw():
    """The robustness campaign's first Coulomb-friction draw (seed 11): the link sticks."""
    from ftc_core.campaign.spec import load_spec
    s = next(s for s in load_spec(SPEC).scenarios() if "coulomb" in s.variation)
    return load(s.base).updated(s.overrides)


def coulomb(repeat: int) -> None:
    """The Coulomb draw under dopri5 throughout and with the stiff step (sim.stiff), best of
    ``repeat`` alternating; the two runs' distance and outcome."""
    p = coulomb_draw()
    wall = {False: [], True: []}
    outs = {}
    for _ in range(repeat):
        for stiff in (False, True):
            w = time.perf_counter()
            outs[stiff] = run_offline(p.updated({"sim.stiff": stiff}))
            wall[stiff].append(time.perf_counter() - w)
    a, b = outs[False], outs[True]
    t_f = p["scenario.t_final"]
    d = np.max(np.abs(a.traj.q - b.traj.q))
    dv = np.max(np.abs(a.traj.v - b.traj.v))
    for stiff, out in outs.items():
        r = out.result
        print(f"coulomb draw, {'stiff step' if stiff else 'dopri5 only'}: {min(wall[stiff]):5.2f} s "
              f"({t_f / min(wall[stiff]):4.1f}x real time); converged {r['converged']}, landed at "
              f"{r['phase2'].get('landed_at')} s")
    print(f"coulomb draw: the stiff step {min(wall[False]) / min(wall[True]):.1f}x faster; "
          f"max |q_stiff - q_dopri5| {d:.1e} rad, |qdot| {dv:.1e} rad/s")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--coulomb", action="store_true",
                    help="only a Coulomb-friction draw: dopri5 throughout vs the stiff step")
    args = ap.parse_args()
    if args.coulomb:
        coulomb(args.repeat)
        return
    base = load(CONFIG)
    t_f = base["scenario.t_final"]
    full = {k: [] for k in INTEGRATORS}
    alone = {k: [] for k in INTEGRATORS}
    evals, outs = {}, {}
    for _ in range(args.repeat):
        for name, over in INTEGRATORS.items():
            p = base.updated(over)
            w = time.perf_counter()
            outs[name] = run_offline(p)
            full[name].append(time.perf_counter() - w)
            wall, evals[name] = plant_alone(p, outs[name].traj.tau_cmd[:-1])
            alone[name].append(wall)
    ref = outs["rk4 1 ms"].traj
    for name in INTEGRATORS:
        f, a = min(full[name]), min(alone[name])
        d = np.max(np.abs(outs[name].traj.q - ref.q))
        print(f"{name:12}: full run {f:5.2f} s -> {t_f / f:5.1f}x real time; plant alone "
              f"{a:5.2f} s -> {t_f / a:5.1f}x ({evals[name]} model evaluations); controller + "
              f"detector {(f - a) / f:4.0%} of the run; max |q - q_rk4 1 ms| {d:.1e} rad")
    r = "rk4 1 ms"
    for name in list(INTEGRATORS)[1:]:
        print(f"{name} vs rk4: full run {min(full[r]) / min(full[name]):.2f}x faster, plant "
              f"alone {min(alone[r]) / min(alone[name]):.2f}x; closed loop ({name}) vs the bare "
              f"rk4 plant loop: {min(alone[r]) / min(full[name]):.2f} (goal > 1)")
    best = t_f / min(min(v) for v in full.values())
    print(f"goal 100x: {'met' if best >= 100 else 'NOT met'} (best {best:.1f}x, "
          f"{best / 100:.2f} of the goal)")


if __name__ == "__main__":
    main()
