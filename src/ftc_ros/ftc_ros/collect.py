"""Collect a run's streams (live from DDS, or from a bag) and turn them into result.json.

:class:`Collector` takes messages; :class:`Monitor` is an in-process node that feeds one
from live subscriptions; ``ftc_ros.bag.report.collect`` feeds one from a bag; :func:`report`
builds the result from either.
"""

from __future__ import annotations

import time
from typing import Sequence

import numpy as np

from ftc_core import build
from ftc_core.description import load_arm
from ftc_core.detector import Detection
from ftc_core.params import Params
from ftc_core.results import Trajectory, build_result

from . import qos
from .mapping import (MessageError, effort_command_from_msg, fault_from_msg,
                      joint_state_from_msg, run_origin_from_msg, summary_from_values,
                      time_from_msg)


class Collector:
    """The streams a report needs, fed from live subscriptions or from a bag."""

    def __init__(self, names: Sequence[str] | None = None) -> None:
        """``names``: the arm's joints (build.joint_names); None: the default arm's."""
        self.names = tuple(names) if names is not None else load_arm().joint_names
        self.states: dict[float, tuple] = {}
        self.truth: dict[float, tuple] = {}
        self.cmds: dict[float, np.ndarray] = {}      # the last answer to each state
        # (t, failures known) of each answer given again: a verdict reported a new failure
        self.answered_again: list[tuple[float, int | None]] = []
        self.faults: list[Detection] = []
        self.diag: dict[str, dict[str, str]] = {}
        self.events: list[tuple[float, str]] = []
        self.timeline: list[tuple[float, str, str]] = []
        self.messages: dict[str, list[str]] = {}      # each node's /diagnostics messages
        self.dropped = 0
        # the stack's time of the run's t = 0 (/ftc/run_origin): the plant's stamps less it
        # are on the run's time, as ftc's own topics are
        self.origin = 0.0

    def _parse(self, from_msg, msg):
        try:
            return from_msg(msg, names=self.names)
        except MessageError:
            self.dropped += 1
            return None

    def on_state(self, msg) -> None:
        s = self._on_run_time(self._parse(joint_state_from_msg, msg))
        if s is not None:
            self.states[round(s[0], 6)] = s

    def on_truth(self, msg) -> None:
        """The sim's ground truth (published when its sensors are noisy)."""
        s = self._on_run_time(self._parse(joint_state_from_msg, msg))
        if s is not None:
            self.truth[round(s[0], 6)] = s

    def _on_run_time(self, s):
        return s if s is None or not self.origin else (s[0] - self.origin,) + tuple(s[1:])

    def on_origin(self, msg) -> None:
        """/ftc/run_origin (interface.time_origin first_state): the states held so far,
        and all later, re-based on it."""
        try:
            t0 = run_origin_from_msg(msg)
        except MessageError:
            self.dropped += 1
            return
        if self.origin:
            return                      # the run's, taken once
        self.origin = t0
        for held in (self.states, self.truth):
            rebased = [self._on_run_time(s) for s in held.values()]
            held.clear()
            held.update((round(s[0], 6), s) for s in rebased)

    def on_cmd(self, msg) -> None:
        c = self._parse(effort_command_from_msg, msg)
        if c is None:
            return
        key = round(c[0], 6)
        if key in self.cmds and c[2] is not None and not np.array_equal(self.cmds[key], c[1]):
            self.answered_again.append((key, c[2]))
        self.cmds[key] = c[1]

    def on_fault(self, msg) -> None:
        f = self._parse(fault_from_msg, msg)
        if f is None:
            return
        if not any(f.joint == g.joint and f.time == g.time for g in self.faults):
            self.faults.append(f)
            self.timeline.append((f.time, "fault", msg.message))

    def on_diag(self, msg) -> None:
        t = time_from_msg(msg.header.stamp)
        for st in msg.status:
            vals = {kv.key: kv.value for kv in st.values}
            old = self.diag.get(st.name, {})
            self.diag[st.name] = vals
            msgs = self.messages.setdefault(st.name, [])
            if not msgs or msgs[-1] != st.message:
                msgs.append(st.message)
                del msgs[:-500]
            if st.name == "ftc_controller" and vals.get("phase") != old.get("phase"):
                self.events.append((t, vals.get("phase")))
                self.timeline.append((t, "phase", vals.get("phase", "")))
            if st.name == "ftc_supervisor" and vals.get("replan") and vals.get("replan") != old.get("replan"):
                self.timeline.append((t, "replan", vals["replan"]))

    def last_time(self) -> float:
        return max(self.states) if self.states else -1.0


class Monitor(Collector):
    """An in-process node that records the streams a report needs."""

    def __init__(self, node_name: str = "ftc_monitor", context=None,
                 streams=("state", "cmd", "fault", "diag"),
                 names: Sequence[str] | None = None) -> None:
        super().__init__(names)
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Header

        self.node = rclpy.create_node(node_name, context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        # an observer must not lose samples when it falls behind: a deep reader history
        # (compatible with the writers' QoS; history depth is the reader's own choice)
        deep = QoSProfile(depth=10000, reliability=qos.STATE.reliability,
                          durability=qos.STATE.durability)   # + the history it matched late
        deep_diag = QoSProfile(depth=10000, reliability=qos.DIAGNOSTICS.reliability,
                               durability=qos.DIAGNOSTICS.durability)
        self._observed: dict[str, tuple] = {}     # topic -> (type, callback, subscription)
        self._publisher_counts: dict[str, int] = {}
        if "state" in streams:
            self._observe(JointState, qos.TOPIC_STATE, self.on_state, deep)
            self._observe(JointState, qos.TOPIC_TRUTH, self.on_truth, deep)
            self.node.create_subscription(Header, qos.TOPIC_RUN_ORIGIN, self.on_origin,
                                          qos.RUN_ORIGIN)
        if "cmd" in streams:
            self._observe(JointState, qos.TOPIC_COMMAND, self.on_cmd, deep)
        if "fault" in streams:
            self.node.create_subscription(DiagnosticStatus, qos.TOPIC_FAULT, self.on_fault,
                                          qos.FAULT)
        if "diag" in streams:
            self.node.create_subscription(DiagnosticArray, qos.TOPIC_DIAGNOSTICS, self.on_diag,
                                          deep_diag)

        self.node.create_timer(0.2, self._adapt)

    def _observe(self, msg_type, topic: str, callback, profile) -> None:
        from .runtime import drop_event_handlers
        sub = self.node.create_subscription(msg_type, topic, callback, profile)
        drop_event_handlers(self.node, [sub])     # a mismatch is met by _adapt, not logged
        self._observed[topic] = (msg_type, callback, sub)

    def _adapt(self) -> None:
        """A stream whose publishers offer less than the deep transient_local history asked
        (a ros2_control stack's joint_state_broadcaster: volatile) is read with what they
        offer (:func:`ftc_ros.qos.mismatched`)."""
        for topic, (msg_type, callback, sub) in list(self._observed.items()):
            offered = qos.mismatched(self.node, topic, sub.qos_profile, self._publisher_counts)
            if offered:
                self.node.destroy_subscription(sub)
                self._observe(msg_type, topic, callback,
                              qos.observer(offered, sub.qos_profile.depth))

    def spin_until(self, predicate, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.05)
            if predicate():
                return True
        return False

    def close(self) -> None:
        self.executor.remove_node(self.node)
        self.executor.shutdown()
        self.node.destroy_node()


def report(p: Params, source: Collector, wall: float | None = None
           ) -> tuple[dict, Trajectory]:
    """result.json of a DDS run and its trajectory, from what a collector holds.  Judged on
    the plant's true state: the sim's ground truth where it published one (noisy sensors),
    else /joint_states (exact sensors: the same numbers)."""
    keys = sorted(source.states)
    truth = source.truth if source.truth else source.states
    t = np.array([source.states[k][0] for k in keys])
    q = np.array([truth[k][1] if k in truth else source.states[k][1] for k in keys])
    v = np.array([truth[k][2] if k in truth else source.states[k][2] for k in keys])
    e = np.array([source.states[k][3] for k in keys])
    q_m = np.array([source.states[k][1] for k in keys])
    v_m = np.array([source.states[k][2] for k in keys])
    tau = np.array([source.cmds.get(k, np.zeros(len(source.names))) for k in keys])
    traj = Trajectory(t, q, v, tau, e, np.zeros_like(q), [], q_m, v_m)
    summary = summary_from_values(source.diag.get("ftc_controller", {}), names=source.names,
                                  events=source.events)
    det = source.faults[0] if source.faults else None
    res = build_result(p, build.plant_robot(p), summary, traj, det, build.plant_faults(p)[0])
    res["transport"] = "dds-lockstep" if p["sim.mode"] == "lockstep" else "dds-realtime"
    sup = source.diag.get("ftc_supervisor", {})
    res["supervisor_replan"] = sup.get("replan")
    if wall:
        res["wall_time_s"] = wall
        res["real_time_factor"] = float(t[-1] / wall) if len(t) else None
    return res, traj
