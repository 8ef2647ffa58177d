"""Imported first by the re-plan's fork server (:data:`ftc_core.plan_worker.PRELOAD`): it
lowers that process's priority before it imports the planner.

The fork server is a fresh interpreter that imports Pinocchio and the planner (~1 s of one
core) while the realtime nodes run their first periods; at the loop's priority that import
would take the core from them.  Preloading is the only code a fork server runs before it forks,
so the priority is set here, on import, and the worker it forks inherits it.  Import it
from nowhere else: the process that imports it gives up its priority.
"""

import os

NICE = 4    # the loop's periods first, but not starved by a busy machine's other work


def lower(to: int = NICE) -> None:
    """This process's niceness raised to ``to`` (never lowered: that needs privileges)."""
    now = os.nice(0)
    if now < to:
        os.nice(to - now)


lower()
