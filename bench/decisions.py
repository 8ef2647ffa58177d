"""Phase-2 decision time: the compiled cycle predictor against its Python loop.

Side by side in one run, alternating, best of ``--repeat``: each config's offline run with
every phase-2 decision (``PredictiveLaw.decide``) timed, once with the compiled drive
(``ftc_core.phase2.fast_drive``, numba) and once with the Python loop it replaces.  Prints
the median and the slowest decision and their ratios, and checks the two runs' results are
the same bits.

Usage: python bench/decisions.py [--repeat 3] [CONFIG ...]   (default: paper, UR5, Panda)
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from ftc_core.params import load
from ftc_core.phase2 import fast_drive, laws
from ftc_core.scenario import run_offline

HERE = os.path.dirname(__file__)
CONFIGS = [os.path.join(HERE, "..", "config", c)
           for c in ("paper_puma600.yaml", "ur5.yaml", "panda.yaml")]


def timed_run(cfg: str, compiled: bool) -> tuple[np.ndarray, str]:
    """The decisions' times [s] of one offline run, and its result.json as text."""
    times = []
    decide = laws.PredictiveLaw.decide

    def timed(self, t, qB, wB):
        t0 = time.perf_counter()
        try:
            return decide(self, t, qB, wB)
        finally:
            times.append(time.perf_counter() - t0)
    kernel = fast_drive.kernel
    laws.PredictiveLaw.decide = timed
    fast_drive.kernel = kernel if compiled else (lambda: None)
    try:
        result = run_offline(load(cfg)).result
    finally:
        laws.PredictiveLaw.decide = decide
        fast_drive.kernel = kernel
    return np.array(times), json.dumps(result, sort_keys=True, default=str)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("configs", nargs="*", default=CONFIGS)
    args = ap.parse_args()
    if fast_drive.kernel() is None:
        print("numba is not installed: nothing to compare")
        return 1
    fast_drive.warm_up()
    for cfg in args.configs:
        best = {}
        results = set()
        for _ in range(args.repeat):
            for compiled in (True, False):
                t, res = timed_run(cfg, compiled)
                results.add(res)
                old = best.get(compiled)
                if old is None or np.median(t) < np.median(old):
                    best[compiled] = t
        c, p = best[True], best[False]
        print(f"{os.path.basename(cfg):20s} {len(c)} decisions: median {np.median(p) * 1e3:.1f} -> "
              f"{np.median(c) * 1e3:.2f} ms ({np.median(p) / np.median(c):.0f}x), slowest "
              f"{p.max() * 1e3:.1f} -> {c.max() * 1e3:.2f} ms ({p.max() / c.max():.0f}x); "
              f"results {'the same bits' if len(results) == 1 else 'DIFFER'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
