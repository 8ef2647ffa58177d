"""Offline runner speed: simulated seconds per wall second for the paper scenario (goal >= 100x).

Side by side in one run, for the plant's integrators (``sim.integrator``): the full
closed loop (plant, detector, controller), the plant alone replaying the same commands, and
where the time goes; the dopri5 trajectory's distance to the 1 ms RK4 one.  Best of
``--repeat`` runs each (the machine is noisy), alternating.

With ``--coulomb``: a robustness-campaign draw with Coulomb friction on the free joint,
dopri5 throughout against the stiff step where the friction's knee is stiff (sim.stiff).

With ``--floor``: the model calls a step makes, timed alone, beside the full run.

Usage: python bench/offline.py [--repeat 3] [--coulomb] [--floor]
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


def floor(repeat: int) -> None:
    """What 100x leaves for the code around the model (budget 100 us a 10 ms step): the
    Pinocchio and MuJoCo calls one closed-loop step makes (the PFL's M and n, the held
    prediction's four aba, the observers' Coriolis and gravity terms, the plant's two 5 ms
    mj_step) with nothing around them, beside the full run and 100 numpy operations on
    6-vectors; best of ``repeat``."""
    import pinocchio as pin
    p = load(CONFIG).updated(INTEGRATORS["mujoco 5 ms"])
    r = build.model_robot(p)
    m, d = r.model, r.data
    engine = build.simulated_arm(p).plant._engine
    q, v = np.array(p["scenario.q0"]), np.full(6, 0.01)
    tau, z = r.gravity(q), np.zeros(6)
    n = int(round(p["scenario.t_final"] / p["control.period"]))

    def calls():
        for _ in range(n):
            pin.crba(m, d, q)
            pin.rnea(m, d, q, v, z)
            for _ in range(4):
                pin.aba(m, d, q, v, tau)
            pin.computeCoriolisMatrix(m, d, q, v)
            pin.computeGeneralizedGravity(m, d, q)
            engine.hold(q, v, tau, p["control.period"], 2)

    def ops():
        for _ in range(n * 100):
            z + z

    def full():
        run_offline(p)
    for name, f in (("the full run (mujoco 5 ms)", full), ("its model calls alone", calls),
                    ("100 numpy operations a step", ops)):
        best = min(_timed(f) for _ in range(repeat))
        print(f"{name:28}: {best / n * 1e6:6.1f} us a step ({p['scenario.t_final'] / best:5.0f}x "
              "real time if that were all)")


def _timed(f) -> float:
    w = time.perf_counter()
    f()
    return time.perf_counter() - w


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--coulomb", action="store_true",
                    help="only a Coulomb-friction draw: dopri5 throughout vs the stiff step")
    ap.add_argument("--floor", action="store_true",
                    help="only what 100x leaves for the code around the model calls")
    args = ap.parse_args()
    if args.floor:
        floor(args.repeat)
        return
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
