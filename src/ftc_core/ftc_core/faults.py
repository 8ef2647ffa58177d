"""Actuator faults: what the plant injects and the supervisor must find."""

from __future__ import annotations

import dataclasses

FAULT_MODES = ("none", "free_swinging", "locked", "torque_loss")


@dataclasses.dataclass
class Fault:
    """An actuator fault: from ``time`` on, joint ``joint`` (0-based) misbehaves per ``mode``.

    free_swinging: the actuator gives zero torque (declutched, as in the paper).
    locked: a brake holds the joint at rest (its velocity is zeroed at onset).
    torque_loss: the actuator delivers ``scale`` x the command.
    """

    joint: int = -1
    time: float = float("inf")
    mode: str = "none"
    scale: float = 0.0

    def __post_init__(self) -> None:
        if self.mode not in FAULT_MODES:
            raise ValueError(f"fault.mode must be one of {', '.join(FAULT_MODES)}, got {self.mode!r}")

    def active(self, t: float) -> bool:
        return self.mode != "none" and self.joint >= 0 and t >= self.time - 1e-12
