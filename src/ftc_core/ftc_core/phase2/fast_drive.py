"""The sampled cycle predictor's inner loop compiled (numba), when numba is installed.

:meth:`~.predictor.SampledCyclePredictor.__call__` integrates the 2R passive row under the
sampled drive of one Fig. 3 cycle (frictionless, or with the free joint's stick-slip) with
~800 RK4 evaluations: ~0.7 ms a call in Python, and a phase-2 decision makes dozens (the
landing solve's search), which sets how far ahead a realtime controller must ask for it.
Compiled (:mod:`.fast_drive_kernel`), the same arithmetic in the same order (no fast-math,
so no reassociation or fused multiply-adds; ``cos`` and ``sin`` from the same C library)
gives the same bits.  numba is imported at the first use (0.4 s, and 0.2 s to load the
compiled code from its cache): a process that never predicts a cycle does not pay for it.
Without numba :func:`kernel` is None and the predictor runs its Python loop.
"""

from __future__ import annotations

_kernel = None
_loaded = False


def kernel():
    """The compiled drive (frictionless, or under Coulomb friction: its last argument), or
    None without numba."""
    global _kernel, _loaded
    if not _loaded:
        _loaded = True
        try:
            from .fast_drive_kernel import drive
            _kernel = drive
        except ImportError:
            pass
    return _kernel


def warm_up() -> None:
    """Load (the first time: compile) the kernel now, not at the first decision."""
    drive = kernel()
    if drive is None:
        return
    import numpy as np
    z = np.zeros(8)
    for c in (0.0, 0.1):
        drive(0.0, 0.0, 0, 2, 0.01, 2, 0.0, 1.0, 1.0, z, z, z, 1.0, 1.0, 1.0, 0.0, 1.0, 1.0,
              0.0, 1.0, 1.0, c)
