"""One scenario of a campaign run offline, and what became of it.

``run_scenario`` is what a worker executes (a local process or a Dask worker): it takes a
:class:`Scenario`, needs nothing else, and returns one JSON-able record -- the line it gets in
``results.jsonl``.
"""

from __future__ import annotations

import os
import socket
import time
import traceback

from .. import build
from ..results import GOAL_P, GOAL_QA, GOAL_QB, GOAL_QB_DOT
from .spec import Scenario

OUTCOMES = ("recovered", "not recoverable", "failed to converge", "not detected",
            "false detection", "nominal", "crashed")
# fields of a record that depend on where and when it ran, not on the scenario
RUN_FIELDS = ("wall_s", "worker")


def _expected_mode(p) -> str:
    if p["fault.mode"] == "torque_loss" and p["fault.scale"] == 0.0:
        return "free_swinging"   # delivering none of the command is swinging free
    return p["fault.mode"]


def classify(p, result: dict) -> tuple[str, str, str]:
    """(outcome, cause, reason): the outcome, a short tag to count, and a sentence."""
    injected = build.joint_names(p)[p["fault.joint"] - 1] if p["fault.joint"] else None
    dets = result.get("detections") or []
    n_faults = (1 if p["fault.joint"] else 0) + (1 if p["fault.second_joint"] else 0)
    if injected is None:
        if dets:
            d = dets[0]
            return ("false detection", f"detected {d['joint']} with no failure",
                    f"{d['joint']} {d['mode']} reported at {d['time']:.3f} s, nothing failed")
        return "nominal", "", ""
    if not dets:
        return "not detected", "not detected", "no residual crossed its threshold"
    first = dets[0]
    if first["joint"] != injected:
        return ("false detection", "wrong joint",
                f"{first['joint']} reported at {first['time']:.3f} s, {injected} failed")
    if first["time"] < p["fault.time"]:
        return ("false detection", "before the failure",
                f"{first['joint']} reported at {first['time']:.3f} s, before the failure at "
                f"{p['fault.time']:.3f} s")
    if first["mode"] != _expected_mode(p):
        return ("false detection", f"mode {first['mode']} for {_expected_mode(p)}",
                f"{injected} classified {first['mode']}, the failure was {_expected_mode(p)}")
    if len(dets) > n_faults:
        extra = dets[n_faults]
        return ("false detection", "false second failure",
                f"{extra['joint']} reported failed at {extra['time']:.3f} s during the recovery")
    rr = result.get("replan") or {}
    if not rr.get("success"):
        msg = rr.get("message") or ""
        # the message's first clause names the joint and the why, without the numbers
        return ("not recoverable", msg.split(" (")[0][:90] or rr.get("reason") or "no re-plan",
                msg[:300])
    if result["recovered"]:
        return "recovered", "", ""
    pk = result.get("parked") or {}
    missed = [name for name, val, goal in (("qB", pk.get("qB_max"), GOAL_QB),
                                          ("qB_dot", pk.get("qB_dot_rms"), GOAL_QB_DOT),
                                          ("qA", pk.get("qA_max"), GOAL_QA),
                                          ("p", (pk.get("p_mm_max") or 0) * 1e-3, GOAL_P))
              if val is None or val > goal]
    p2 = result.get("phase2") or {}
    note = p2.get("note") or ""
    tag = "; held by friction" if p2.get("held_replans") else "; settled" if note else ""
    nan = float("nan")
    return ("failed to converge", "missed " + ", ".join(missed) + tag,
            f"over the last {pk.get('window_s', nan):.1f} s: |qB - qB^d| <= "
            f"{pk.get('qB_max', nan):.2e} rad, rms |qdot_B| {pk.get('qB_dot_rms', nan):.2e} "
            f"rad/s, |qA - qA^d| <= {pk.get('qA_max', nan):.2e} rad, ||p - p^d|| <= "
            f"{pk.get('p_mm_max', nan):.3f} mm" + (f"; {note}" if note else ""))


def record(sc: Scenario, wall: float, p=None, result: dict | None = None,
           crash: BaseException | None = None) -> dict:
    """The results.jsonl line of a scenario that ran (p, result) or crashed."""
    rec = {"variation": sc.variation, "index": sc.index, "overrides": sc.overrides,
           "outcome": "crashed", "cause": "", "reason": "", "errors": None,
           "converged": False, "parked": None, "fault": None, "detections": [], "replan": None,
           "phase2": None, "t_final": None, "wall_s": wall,
           "worker": f"{socket.gethostname()}:{os.getpid()}"}
    if crash is not None or result is None:
        exc = crash or RuntimeError("no result")
        rec["cause"] = type(exc).__name__
        rec["reason"] = traceback.format_exception_only(type(exc), exc)[-1].strip()[:300]
        return rec
    rec["outcome"], rec["cause"], rec["reason"] = classify(p, result)
    f = result["fault"]
    p2 = result["phase2"]
    rec.update(errors=result.get("errors"), converged=result["converged"],
               parked=result.get("parked"),
               fault={"joint": f["joint"], "injected_at": f["injected_at"],
                      "detected_joint": f["detected_joint"], "detected_at": f["detected_at"],
                      "detection_delay": f["detection_delay"]},
               detections=result.get("detections") or [],
               replan=(result.get("replan") or {}).get("reason"),
               phase2={"driving_joint": p2["driving_joint"], "landed_at": p2["landed_at"],
                       "cycles": p2["cycles"], "note": p2.get("note", ""),
                       "qdot_B_at_start": p2.get("qdot_B_at_start"),
                       "held_replans": p2.get("held_replans", 0)},
               t_final=result["t_final"],
               saturated_samples=result.get("saturated_samples", 0))
    return rec


def run_scenario(sc: Scenario) -> dict:
    """Run one scenario offline; never raises (a crash is a finding, recorded as one)."""
    from ..params import load
    from ..scenario import run_offline

    t0 = time.perf_counter()
    try:
        p = load(sc.base).updated(sc.overrides)
        result = run_offline(p).result
    except Exception as exc:  # noqa: BLE001 - reported in the record, the campaign goes on
        return record(sc, time.perf_counter() - t0, crash=exc)
    return record(sc, time.perf_counter() - t0, p, result)
