"""Pure message <-> core mapping (no ROS graph needed; tested on their own).

Every ``*_from_msg`` validates and raises :class:`MessageError` with a clear reason; nodes
log it (throttled), report it on /diagnostics and drop the message -- they never die on it.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, Header

from ftc_core.controller import ControllerSummary, Phase, ReplanResult
from ftc_core.detector import Detection
from ftc_core.phase2 import Coupling
from ftc_core.description import load_arm

JOINT_NAMES = load_arm().joint_names   # the default arm's (the nodes pass their own)


class MessageError(ValueError):
    """A malformed message; ``kind`` is a short tag for counting on /diagnostics."""

    def __init__(self, kind: str, message: str) -> None:
        super().__init__(message)
        self.kind = kind


def time_to_msg(t: float) -> Time:
    ns = int(round(t * 1e9))
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def time_from_msg(stamp: Time) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def step_of(t: float, period: float) -> int:
    """The lockstep index of a stamp (stamps are k * period, rounded to ns)."""
    return int(round(t / period))


def _ordered(msg_names: Sequence[str], names: Sequence[str],
             extra: bool = False) -> list[int] | None:
    """The message's index of each of ``names``; None when the message has exactly
    ``names`` in that order (every ftc message: nothing to reorder).  ``extra``: joints
    not in ``names`` are ignored (joint_state_broadcaster appends a gripper's)."""
    if len(msg_names) == len(names) and all(a == b for a, b in zip(msg_names, names)):
        return None
    if len(set(msg_names)) != len(msg_names):
        raise MessageError("duplicate_names", f"duplicated joint names {list(msg_names)}")
    index = {n: i for i, n in enumerate(msg_names)}
    missing = [n for n in names if n not in index]
    if missing:
        raise MessageError("missing_names", f"missing joints {missing} (got {list(msg_names)})")
    unknown = [n for n in msg_names if n not in names]
    if unknown and not extra:
        raise MessageError("unknown_names", f"unknown joints {unknown}")
    return [index[n] for n in names]


def _field(values, order, what: str, n_msg: int, finite: bool = True) -> np.ndarray:
    if len(values) != n_msg:
        raise MessageError("wrong_length",
                           f"{what} has {len(values)} entries for {n_msg} joint names")
    a = np.array(values, dtype=float) if order is None else np.asarray(values, dtype=float)[order]
    if finite and not np.isfinite(a).all():
        raise MessageError("non_finite", f"{what} is not finite: {a.tolist()}")
    return a


# header.frame_id of a /joint_states sample from the sim says how the step that reached it
# was driven: "braked" (the arm was held: its motion says nothing about the actuators, so
# the supervisor does not judge it), "cmd <k>" (the command that answered state k was held;
# in realtime it may be older than the state before), or "" (not known: another publisher).
BRAKED = "braked"


def step_info_from_msg(msg: JointState) -> tuple[bool, int | None]:
    """(braked, step of the command held) of a /joint_states sample; (False, None) if the
    frame_id says neither (a bag of an older ftc, another publisher)."""
    f = msg.header.frame_id
    if f == BRAKED:
        return True, None
    if f.startswith("cmd "):
        try:
            return False, int(f[4:])
        except ValueError:
            pass
    return False, None


def joint_state_to_msg(t: float, q: np.ndarray, v: np.ndarray, effort: np.ndarray,
                       names: Sequence[str] = JOINT_NAMES, braked: bool = False,
                       command_step: int | None = None) -> JointState:
    msg = JointState()
    msg.header.stamp = time_to_msg(t)
    if braked:
        msg.header.frame_id = BRAKED
    elif command_step is not None:
        msg.header.frame_id = f"cmd {command_step}"
    msg.name = list(names)
    msg.position = np.asarray(q, dtype=float).tolist()
    msg.velocity = np.asarray(v, dtype=float).tolist()
    msg.effort = np.asarray(effort, dtype=float).tolist()
    return msg


BROADCASTER_FRAME = "base_link"


def broadcaster_state_to_msg(t: float, q: np.ndarray, v: np.ndarray,
                             names: Sequence[str] = JOINT_NAMES) -> JointState:
    """A /joint_states sample as ros2_control's joint_state_broadcaster publishes it: the
    joints in alphabetical order, frame_id base_link, effort NaN (no effort state
    interface), nothing saying which command was applied."""
    order = sorted(range(len(names)), key=lambda i: names[i])
    msg = JointState()
    msg.header.stamp = time_to_msg(t)
    msg.header.frame_id = BROADCASTER_FRAME
    msg.name = [names[i] for i in order]
    msg.position = np.asarray(q, dtype=float)[order].tolist()
    msg.velocity = np.asarray(v, dtype=float)[order].tolist()
    msg.effort = [math.nan] * len(order)
    return msg


def joint_state_from_msg(msg: JointState, names: Sequence[str] = JOINT_NAMES
                         ) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
    """(t, q, v, effort) in ``names`` order, from a /joint_states sample as ftc_sim or
    ros2_control's joint_state_broadcaster publishes it: any order of the joints, other
    joints (a gripper's) ignored, any frame_id; effort NaN where the hardware has no effort
    state interface, and NaN for every joint where the message has none."""
    if not msg.name:
        raise MessageError("empty", "JointState has no joint names")
    order = _ordered(msg.name, names, extra=True)
    n = len(msg.name)
    q = _field(msg.position, order, "position", n)
    v = _field(msg.velocity, order, "velocity", n)
    e = (_field(msg.effort, order, "effort", n, finite=False) if len(msg.effort)
         else np.full(len(names), np.nan))
    return time_from_msg(msg.header.stamp), q, v, e


# header.frame_id of an effort command: "faults <n>", how many failures the answer accounts
# for.  The two-hop lockstep answers a state before the supervisor's verdict on it; a verdict
# that reports more failures than the answer knew makes the controller answer again, and the
# sim and the supervisor use only an answer that knows every failure of the verdict.
FAULTS_KNOWN = "faults "


def effort_command_to_msg(t: float, tau: np.ndarray, names: Sequence[str] = JOINT_NAMES,
                          faults_known: int | None = None) -> JointState:
    """The controller's answer to the state stamped t: names + effort only (+ how many
    failures it accounts for, in frame_id)."""
    msg = JointState()
    msg.header.stamp = time_to_msg(t)
    if faults_known is not None:
        msg.header.frame_id = f"{FAULTS_KNOWN}{int(faults_known)}"
    msg.name = list(names)
    msg.effort = np.asarray(tau, dtype=float).tolist()
    return msg


def command_order(names: Sequence[str], command_joints: Sequence[str]) -> np.ndarray:
    """The index into ``names`` (the arm's joints) of each of an effort controller's
    ``command_joints`` ([]: the arm's own order).  Raises ValueError unless they are the
    arm's joints, each once: a JointGroupEffortController with other joints would
    reject every command of the wrong length or drive the wrong joints."""
    if not command_joints:
        return np.arange(len(names))
    if len(set(command_joints)) != len(command_joints):
        raise ValueError(f"interface.command_joints names a joint twice: {list(command_joints)}")
    unknown = [j for j in command_joints if j not in names]
    missing = [n for n in names if n not in command_joints]
    if unknown or missing:
        raise ValueError(f"interface.command_joints must be the arm's joints {list(names)} "
                         f"in any order (unknown {unknown}, missing {missing})")
    index = {n: i for i, n in enumerate(names)}
    return np.array([index[j] for j in command_joints])


def effort_array_to_msg(tau: np.ndarray, order: np.ndarray) -> Float64MultiArray:
    """The command as a forward_command_controller takes it: ``data[i]`` the effort of its
    joints[i] (``order`` from :func:`command_order`), no layout.  Raises MessageError on a
    non-finite effort: the controller drops any message with a NaN, holding the last one."""
    a = np.asarray(tau, dtype=float)[order]
    if not np.isfinite(a).all():
        raise MessageError("non_finite", f"effort command is not finite: {a.tolist()}")
    return Float64MultiArray(data=a.tolist())


def effort_array_from_msg(msg: Float64MultiArray, order: np.ndarray) -> np.ndarray:
    """The arm-order efforts of an effort controller's command (the inverse of
    :func:`effort_array_to_msg`); MessageError on a wrong length or a non-finite entry."""
    if len(msg.data) != len(order):
        raise MessageError("wrong_length",
                           f"effort command has {len(msg.data)} entries for {len(order)} joints")
    a = np.asarray(msg.data, dtype=float)
    if not np.isfinite(a).all():
        raise MessageError("non_finite", f"effort command is not finite: {a.tolist()}")
    out = np.empty(len(order))
    out[order] = a
    return out


def effort_command_from_msg(msg: JointState, names: Sequence[str] = JOINT_NAMES
                            ) -> tuple[float, np.ndarray, int | None]:
    """(t, tau, how many failures the answer accounts for -- None: it does not say)."""
    if not msg.name:
        raise MessageError("empty", "effort command has no joint names")
    order = _ordered(msg.name, names)
    n = len(msg.name)
    # position / velocity are not used, but a command that carries non-finite ones is not
    # a sane controller's: malformed
    for what, values in (("position", msg.position), ("velocity", msg.velocity)):
        if len(values):
            _field(values, order, what, n)
    return (time_from_msg(msg.header.stamp), _field(msg.effort, order, "effort", n),
            faults_known_from_msg(msg))


def faults_known_from_msg(msg: JointState) -> int | None:
    """How many failures an effort command accounts for; None if it does not say (a
    command from another controller: it is taken as it is)."""
    f = msg.header.frame_id
    if f.startswith(FAULTS_KNOWN):
        try:
            n = int(f[len(FAULTS_KNOWN):])
        except ValueError:
            raise MessageError("bad_command", f"unreadable effort command frame_id {f!r}") from None
        if n < 0:
            raise MessageError("bad_command", f"effort command frame_id {f!r}: negative count")
        return n
    return None


def clamp_effort(tau: np.ndarray, limit: np.ndarray) -> tuple[np.ndarray, list[int]]:
    """Clamp to the actuator limits; also returns which joints were clamped."""
    out = np.clip(tau, -limit, limit)
    return out, [i for i in range(len(tau)) if out[i] != tau[i]]


def fault_to_msg(d: Detection, names: Sequence[str] = JOINT_NAMES,
                 restored: bool = False) -> DiagnosticStatus:
    """/ftc/fault: ERROR, hardware_id = failed joint, values joint/mode/detected_at/residual/
    threshold (+ restored: a restarted supervisor re-offers a known failure)."""
    name = names[d.joint]
    values = [KeyValue(key="joint", value=name), KeyValue(key="mode", value=d.mode),
              KeyValue(key="detected_at", value=repr(float(d.time))),
              KeyValue(key="residual", value=repr(float(d.residual))),
              KeyValue(key="threshold", value=repr(float(d.threshold)))]
    if restored:
        values.append(KeyValue(key="restored", value="true"))
    return DiagnosticStatus(
        level=DiagnosticStatus.ERROR, name="ftc_supervisor: actuator fault",
        message=f"{name} actuator failed ({d.mode}) at t = {d.time:.3f} s",
        hardware_id=name, values=values)


def fault_from_msg(msg: DiagnosticStatus, names: Sequence[str] = JOINT_NAMES) -> Detection:
    """The Detection carried by a /ftc/fault message."""
    vals = {kv.key: kv.value for kv in msg.values}
    try:
        joint = list(names).index(vals["joint"])
        detected_at = float(vals["detected_at"])
        residual = float(vals.get("residual", "nan"))
        threshold = float(vals.get("threshold", "nan"))
        mode = vals["mode"]
    except (KeyError, ValueError) as exc:
        raise MessageError("bad_fault", f"/ftc/fault message lacks a valid {exc}") from None
    if not math.isfinite(detected_at):
        raise MessageError("bad_fault", "/ftc/fault detected_at is not finite")
    return Detection(joint, detected_at, residual, threshold, mode)


# The supervisor's per-step verdict: Header(stamp = state stamp, frame_id = text), "ok" or
# "fault joint_5 free_swinging 2.51; fault joint_1 free_swinging 10.01" (every known failure,
# so a controller that joins mid-run learns them from the first verdict it gets).
VERDICT_OK = "ok"


def verdict_to_msg(t: float, faults: Sequence[Detection] = (),
                   names: Sequence[str] = JOINT_NAMES) -> Header:
    frame = "; ".join(f"fault {names[d.joint]} {d.mode} {float(d.time)!r}" for d in faults)
    return Header(stamp=time_to_msg(t), frame_id=frame or VERDICT_OK)


def verdict_from_msg(msg: Header, names: Sequence[str] = JOINT_NAMES
                     ) -> tuple[float, list[Detection]]:
    """(stamp, every known failure); residual and threshold are not carried (NaN)."""
    t = time_from_msg(msg.stamp)
    if msg.frame_id == VERDICT_OK:
        return t, []
    out = []
    for item in msg.frame_id.split(";"):
        parts = item.split()
        try:
            if len(parts) != 4 or parts[0] != "fault" or parts[1] not in names:
                raise ValueError
            t_d = float(parts[3])
            if not math.isfinite(t_d):
                raise ValueError
        except ValueError:
            raise MessageError("bad_verdict", f"unreadable verdict {msg.frame_id!r}") from None
        out.append(Detection(list(names).index(parts[1]), t_d, mode=parts[2]))
    return t, out


# /ftc/run_origin: Header(stamp = the stack's time of the run's t = 0, frame_id = RUN_ORIGIN)
RUN_ORIGIN = "run_origin"


def run_origin_to_msg(origin: float) -> Header:
    return Header(stamp=time_to_msg(origin), frame_id=RUN_ORIGIN)


def run_origin_from_msg(msg: Header) -> float:
    if msg.frame_id != RUN_ORIGIN:
        raise MessageError("bad_run_origin", f"frame_id {msg.frame_id!r} is not "
                           f"{RUN_ORIGIN!r}")
    return time_from_msg(msg.stamp)


# ------------------------------------------------- the controller's status on /diagnostics
def summary_to_values(s: ControllerSummary, names: Sequence[str] = JOINT_NAMES) -> dict:
    """The controller's ControllerSummary as /diagnostics key/values (see summary_from_values)."""
    def joint(j):
        return names[j] if j is not None else ""
    values: dict = {"phase": s.label, "cycles": s.cycles,
                    "landed_at": s.landed_at if s.landed_at is not None else "",
                    "driving_joint": joint(s.driving_joint), "failed_joint": joint(s.failed),
                    "phase1_end": s.t_phase1_end if s.t_phase1_end is not None else "",
                    "second_failed_joint": joint(s.second_failed),
                    "brakes_requested": s.brakes_requested, "phase2_note": s.note,
                    "phase2_start_speed": (s.phase2_start_speed
                                           if s.phase2_start_speed is not None else "")}
    if s.q_desired is not None:
        values["q_desired"] = s.q_desired
    rr = s.replan
    if rr is not None:
        values.update({"replan_success": rr.success, "replan_reason": rr.reason,
                       "replan_message": rr.message})
        if rr.coupling is not None:
            values.update({"a2bar": rr.coupling.a2bar, "a3bar": rr.coupling.a3bar,
                           "m_bb": rr.coupling.m_bb, "qB_offset": rr.coupling.qB_offset})
    if s.identified is not None:
        c = s.identified
        values.update({"identified_a2bar": c.a2bar, "identified_a3bar": c.a3bar,
                       "identified_qB_offset": c.qB_offset,
                       "identified_viscous_decay": s.identified_beta})
    return values


def phase_of_label(label: str) -> Phase:
    """'phase2 cycle 3 (coast)' -> Phase.PHASE2; raises MessageError for an unknown one."""
    try:
        return Phase(label.split(" ")[0])
    except ValueError:
        raise MessageError("bad_status", f"unknown controller phase {label!r}") from None


def summary_from_values(vals: dict[str, str], names: Sequence[str] = JOINT_NAMES,
                        events: Sequence[tuple[float, str]] = ()) -> ControllerSummary:
    """The inverse of summary_to_values, from the text values a /diagnostics reader gets."""
    def opt(key, conv=float):
        v = vals.get(key, "")
        return conv(v) if v not in ("", "None") else None

    def joint(text):
        return list(names).index(text)

    rr = None
    if "replan_success" in vals:
        coupling = None
        if "a2bar" in vals:
            coupling = Coupling(float(vals["a2bar"]), float(vals["a3bar"]),
                                float(vals.get("m_bb", vals["a3bar"])), float(vals["qB_offset"]),
                                float("nan"), float("nan"))
        rr = ReplanResult(vals["replan_success"] == "True", vals.get("replan_reason", ""),
                          vals.get("replan_message", ""), coupling=coupling)
    identified = None
    if "identified_a2bar" in vals and rr is not None and rr.coupling is not None:
        identified = Coupling(float(vals["identified_a2bar"]), float(vals["identified_a3bar"]),
                              rr.coupling.m_bb, float(vals["identified_qB_offset"]),
                              float("nan"), float("nan"))
    label = vals.get("phase", Phase.NOMINAL.value)
    return ControllerSummary(
        phase=phase_of_label(label), label=label, n_joints=len(names),
        failed=opt("failed_joint", joint), second_failed=opt("second_failed_joint", joint),
        q_desired=_floats(vals["q_desired"]) if "q_desired" in vals else None,
        t_phase1_end=opt("phase1_end"), driving_joint=opt("driving_joint", joint),
        cycles=int(vals.get("cycles", 0)), landed_at=opt("landed_at"), replan=rr,
        events=tuple(events), note=vals.get("phase2_note", ""),
        phase2_start_speed=opt("phase2_start_speed"), identified=identified,
        identified_beta=opt("identified_viscous_decay") if identified is not None else None)


def _floats(text: str) -> np.ndarray:
    return np.array([float(x) for x in text.strip("[]").split(",") if x.strip()])


def kv(key: str, value) -> KeyValue:
    if isinstance(value, float):
        value = repr(value)
    elif isinstance(value, (list, tuple, np.ndarray)):
        value = "[" + ", ".join(repr(float(x)) for x in value) + "]"
    return KeyValue(key=key, value=str(value))
