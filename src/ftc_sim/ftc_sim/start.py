"""How ftc_sim starts a run: the start handshake as a small state machine, without ROS.

Lockstep: step 0 goes out once every participant (:func:`start_missing`) has been matched
for ``settle_s`` (their own side of the matching, which the sim cannot query, completes
meanwhile): WAITING -> SETTLING -> RUNNING.
Realtime: state 0 is offered (again every ``reoffer_s``) until what the run needs has
answered it, or ``timeout`` has passed; then the wall clock starts: OFFERING -> RUNNING.
Both: step 1 waits until every matched /joint_states reader has acknowledged state 0
(:class:`FirstStateAck`), so that none matched too late to see the run's first steps.
"""

from __future__ import annotations

import dataclasses
import enum

from ftc_ros import qos


class Phase(enum.Enum):
    WAITING = "waiting"      # lockstep: a participant is missing
    SETTLING = "settling"    # lockstep: all matched, staying so for settle_s
    OFFERING = "offering"    # realtime: state 0 out, its answers awaited
    RUNNING = "running"      # the clock runs


class Action(enum.Enum):
    """What the sim does after a realtime start's tick."""
    WAIT = "wait"            # state 0 stays out
    REOFFER = "reoffer"      # state 0 out again (a reader that matched late)
    START = "start"          # everything answered: the clock starts
    START_WITHOUT = "start_without"   # the timeout: the clock starts, brakes on


@dataclasses.dataclass
class StartHandshake:
    settle_s: float
    reoffer_s: float
    phase: Phase = Phase.WAITING
    since: float | None = None       # wall time the phase was entered
    offered: float | None = None     # realtime: first offer of state 0 (wall)
    reoffered: float = 0.0           # ... and the last one

    @property
    def running(self) -> bool:
        return self.phase is Phase.RUNNING

    def lockstep(self, now: float, missing: list[str]) -> bool:
        """One look at the participants; True when step 0 is to go out now."""
        if self.running:
            return False
        if missing:
            self.phase, self.since = Phase.WAITING, None
        elif self.phase is Phase.WAITING:
            self.phase, self.since = Phase.SETTLING, now
        elif now - self.since >= self.settle_s:
            self.phase, self.since = Phase.RUNNING, now
            return True
        return False

    def offer(self, now: float) -> bool:
        """Realtime: True if state 0 is to be offered for the first time now."""
        if self.phase is not Phase.WAITING:
            return False
        self.phase, self.since = Phase.OFFERING, now
        self.offered = self.reoffered = now
        return True

    def realtime(self, now: float, missing: list[str], timeout: float) -> Action:
        """Realtime, after :meth:`offer`: what the start does with what is still missing."""
        if missing and now - self.offered < timeout:
            if now - self.reoffered >= self.reoffer_s:
                self.reoffered = now
                return Action.REOFFER
            return Action.WAIT
        self.phase, self.since = Phase.RUNNING, now
        return Action.START_WITHOUT if missing else Action.START


@dataclasses.dataclass
class FirstStateAck:
    """State 0 acknowledged by every matched /joint_states reader, or given up on after
    ``timeout_s`` (a reader that never acknowledges holds the start no longer)."""
    timeout_s: float
    acked: bool = False
    gave_up: bool = False

    def check(self, all_acked: bool, now: float, since: float) -> bool:
        if not self.acked:
            if all_acked:
                self.acked = True
            elif now - since > self.timeout_s:
                self.acked = self.gave_up = True
        return self.acked


def start_missing(matched_readers: int, expected_readers: int, compatible_readers: int,
                  command: tuple[int, int], verdict: tuple[int, int] | None) -> list[str]:
    """What lockstep step 0 still waits for: the expected /joint_states readers, and every
    other compatible reader the graph shows (a recorder started by hand), matched; and a
    controller and (``verdict`` not None) a supervisor publishing, *matched* with this
    node's readers -- ``command`` and ``verdict`` are (publishers in the graph, matched).
    The graph lists a writer before this node's reader has matched it, and a reader drops
    the samples of a writer it has not matched (the other side's lag, which this node
    cannot see, is what START_STEPS covers)."""
    need = max(expected_readers, compatible_readers)
    missing = []
    if matched_readers < need:
        missing.append(f"{qos.TOPIC_STATE} readers: {matched_readers} matched of {need} "
                       f"({compatible_readers} in the graph, {expected_readers} expected)")
    for counts, topic, who in ((command, qos.TOPIC_COMMAND, "the controller"),
                               (verdict, qos.TOPIC_VERDICT, "the supervisor")):
        if counts is None:
            continue
        in_graph, matched = counts
        if in_graph < 1:
            missing.append(f"a {topic} publisher ({who})")
        elif matched < 1:
            missing.append(f"{topic}: {in_graph} publisher(s) in the graph, none matched yet")
    return missing
