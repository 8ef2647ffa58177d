"""The sampled cycle predictor's inner loop compiled (numba), when numba is installed.

:meth:`~.predictor.SampledCyclePredictor.__call__` (and its friction variant) integrates the 2R passive row under the
sampled drive of one Fig. 3 cycle with ~800 RK4 evaluations; in Python that is ~0.7 ms a
call and a phase-2 decision makes dozens (the landing solve's search), which in a realtime
controller's worker process took 0.2-0.6 s a decision.  Compiled
(:mod:`.fast_drive_kernel`), the same arithmetic in the same order (no fast-math, so no
reassociation or fused multiply-adds; ``cos`` and ``sin`` from the same C library) gives the
same bits.  numba is imported at the first use (0.4 s, and 0.2 s to load the compiled code
from its cache): a process that never predicts a cycle does not pay for it.  Without numba
:func:`kernel` is None and the predictor runs its Python loop.
"""

from __future__ import annotations

_kernels = (None, None)
_loaded = False


def _load():
    global _kernels, _loaded
    if not _loaded:
        _loaded = True
        try:
            from .fast_drive_kernel import drive, drive_with_friction
            _kernels = (drive, drive_with_friction)
        except ImportError:
            pass
    return _kernels


def kernel():
    """The compiled frictionless drive, or None without numba."""
    return _load()[0]


def friction_kernel():
    """The compiled drive under the free joint's Coulomb friction, or None without numba."""
    return _load()[1]


def warm_up() -> None:
    """Load (the first time: compile) the kernels now, not at the first decision."""
    drive, friction = _load()
    if drive is None:
        return
    import numpy as np
    z = np.zeros(8)
    args = (0.0, 0.0, 0, 2, 0.01, 2, 0.0, 1.0, 1.0, z, z, z, 1.0, 1.0, 1.0, 0.0, 1.0, 1.0,
            0.0, 1.0, 1.0)
    drive(*args)
    if friction is not None:
        friction(*args, 0.1)
