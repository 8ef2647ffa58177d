"""The supervisor's failure state on disk, so a restarted supervisor neither forgets a failure
nor reports it twice.

A record is {"faults": [Detection.to_dict(), ...], "last_t": sim time of the last sample
seen}.  It is restored only
into the same run: the first sample after the restart must be no older than the newest fault
and no later than last_t + window (a new run starts again at t = 0, before its faults).
Writes are atomic (temp file + rename): a supervisor killed mid-write leaves the old record.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import tempfile
from typing import Sequence

from ftc_core.detector import Detection
from ftc_core.description import load_arm

JOINT_NAMES = load_arm().joint_names   # the default arm's (the nodes pass their own)


def default_state_path(setting: str, environ: dict[str, str] | None = None) -> str | None:
    """'auto' -> $ROS_HOME/ftc/supervisor_domain<id>.json, '' -> None, else the path."""
    env = os.environ if environ is None else environ
    if setting == "":
        return None
    if setting != "auto":
        return os.path.expanduser(setting)
    home = env.get("ROS_HOME") or os.path.join(os.path.expanduser("~"), ".ros")
    return os.path.join(home, "ftc", f"supervisor_domain{env.get('ROS_DOMAIN_ID', '0')}.json")


@dataclasses.dataclass(frozen=True)
class FailureState:
    faults: tuple[Detection, ...]
    last_t: float


def save(path: str, faults: Sequence[Detection], last_t: float,
         names: Sequence[str] = JOINT_NAMES) -> None:
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=os.path.dirname(os.path.abspath(path)), suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as fh:
            json.dump({"faults": [d.to_dict(names) for d in faults],
                       "last_t": float(last_t)}, fh)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def load(path: str, names: Sequence[str] = JOINT_NAMES) -> FailureState | None:
    """The record, or None when there is none or it is unreadable (never raises)."""
    try:
        with open(path, encoding="utf-8") as fh:
            rec = json.load(fh)
        last_t = float(rec["last_t"])
        if not isinstance(rec["faults"], list) or not math.isfinite(last_t):
            return None
        faults = tuple(Detection.from_dict(f, names) for f in rec["faults"])
        return FailureState(faults, last_t)
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return None


def restorable(rec: FailureState | None, t_first: float, window: float) -> bool:
    """True if ``rec`` belongs to the run whose first sample after the restart is t_first."""
    if not rec or not rec.faults:
        return False
    newest = max(d.time for d in rec.faults)
    return newest <= t_first + 1e-9 and t_first <= rec.last_t + window
