"""ftc_sim's two clocks (``sim.mode``), one strategy each: when a step runs, under which
command.

LockstepClock: step k+1 is computed only when the controller has answered state k and
(sim.wait_for_supervisor) the supervisor has judged it, the answer knowing every failure
the verdict reports; a state left unanswered is offered again.  The run equals offline.
RealtimeClock: a wall timer at control.period holds the last command; a command older
than sim.command_timeout is lost and the brakes hold the arm until commands resume; late
steps are counted; with sim.early_step a step is integrated when its command arrives.

A clock owns its state and its timer; the node (:class:`~ftc_sim.sim_node.SimNode`) owns
the arm, the topics and the reports, and calls :meth:`SimClock.on_command` and
:meth:`SimClock.on_verdict` with what its readers took.
"""

from __future__ import annotations

from collections import deque
import dataclasses
import time

import numpy as np
from rclpy.duration import Duration

from ftc_core.arm import SimulatedArm
from ftc_ros import qos
from ftc_ros.diagnostics import qos_problems
from ftc_ros.node_kit import INF, START_FAST_REOFFERS, START_STEPS

from .plant_io import MAX_CATCHUP, slip_steps
from .start import Action, FirstStateAck, StartHandshake, start_missing

# lockstep start: the expected readers must stay matched this long before step 0 goes out,
# so that their own side of the matching (which the sim cannot query) has completed
START_SETTLE_S = 0.2
# step 0's state acknowledged by every matched reader before step 1 (one whose side
# matched late would otherwise miss the first steps once they leave the writer's history,
# qos.STATE); a reader that never acknowledges holds the start no longer than this
START_ACK_TIMEOUT_S = 5.0
JOINT_STATE_TYPE = "sensor_msgs/msg/JointState"
START_REPORT_S = 5.0   # while the start waits, say for what this often
# lockstep: a step that has waited this long is offered again (a lost sample, a restart)
REOFFER_AFTER_S = 1.0
# realtime: state 0 is offered this often until the clock starts (readers that match late);
# lockstep: the first steps too (node_kit.START_STEPS)
START_REOFFER_S = 0.1
# realtime: ticks the reported state delay is taken over (10 s at 10 ms)
STATE_DELAY_WINDOW = 1000


class SimClock:
    """What both clocks share: the start, the throughput, the counters reported."""

    def __init__(self, node) -> None:
        self.node = node
        self.start = StartHandshake(START_SETTLE_S, START_REOFFER_S)
        self.ack = FirstStateAck(START_ACK_TIMEOUT_S)
        self.t_wall0: float | None = None       # the clock's start (wall)
        self.t_wall_steady: float | None = None  # lockstep: step START_STEPS reached
        self.t_wall_end: float | None = None
        self.t_state_out = 0.0                  # the last state published (wall)

    @property
    def started(self) -> bool:
        return self.start.running

    def on_command(self, k: int, tau: np.ndarray, known: int | None) -> None:
        raise NotImplementedError

    def on_verdict(self, k: int, failures: int) -> None:
        raise NotImplementedError

    def tick(self) -> None:
        """The clock's timer."""
        raise NotImplementedError

    def forget_early(self) -> None:
        """The plant changed (faults set at run time): nothing integrated ahead holds."""

    def stepped(self, k: int, now: float) -> None:
        """Step k reached at ``now`` (wall)."""

    def first_state_acked(self, since: float | None = None) -> bool:
        """Step 0's state acknowledged by every matched /joint_states reader (or given up
        on START_ACK_TIMEOUT_S after ``since``, default the start)."""
        if self.ack.acked:
            return True
        node = self.node
        ok = self.ack.check(node.pub_state.wait_for_all_acked(Duration(seconds=0)),
                            time.monotonic(), self.t_wall0 if since is None else since)
        if self.ack.gave_up:
            node.get_logger().warning(
                f"step 0 not acknowledged by every {qos.TOPIC_STATE} reader within "
                f"{START_ACK_TIMEOUT_S:.0f} s; going on (a reader may miss the first steps)")
        return ok

    def missing_participants(self) -> list[str]:
        """What the start waits for from the graph (:func:`~ftc_sim.start.start_missing`)."""
        node = self.node
        need_subs = node.p["sim.expected_subscribers"] or (2 if node.wait_sup else 1)
        readers = node.get_subscriptions_info_by_topic(qos.TOPIC_STATE)
        compatible = len(readers) - len(qos_problems(qos.STATE, JOINT_STATE_TYPE, readers, True))
        return start_missing(
            node.pub_state.get_subscription_count(), need_subs, compatible,
            (node.count_publishers(qos.TOPIC_COMMAND), node.sub_cmd.get_publisher_count()),
            (node.count_publishers(qos.TOPIC_VERDICT), node.sub_verdict.get_publisher_count())
            if node.wait_sup else None)

    def achieved_hz(self, steady: bool = False) -> float:
        """Steps per wall second since step 0 (lockstep: the protocol's throughput), or
        (``steady``, lockstep) since step START_STEPS: the rate without the start (matching,
        the acknowledgement of step 0), which costs a run a fixed time whatever its length."""
        t0, k0 = self.t_wall0, 0
        if steady:
            t0, k0 = self.t_wall_steady, START_STEPS
        k = self.node.k
        if t0 is None or k <= k0:
            return 0.0
        # (a report after the end -- the heartbeat -- keeps the rate of the run)
        t1 = self.t_wall_end if self.t_wall_end is not None else time.monotonic()
        return (k - k0) / max(t1 - t0, 1e-9)

    def counters(self) -> dict:
        """The clock's part of the sim's /diagnostics report."""
        return {"late_steps": 0, "stale_steps": 0, "held_steps": 0, "early_steps": 0}

    def rates(self) -> dict:
        return {"achieved_hz": self.achieved_hz(), "steady_hz": self.achieved_hz(steady=True),
                "behind_steps": 0}


class LockstepClock(SimClock):
    """Step k+1 when state k is answered (see the module docstring)."""

    def __init__(self, node) -> None:
        super().__init__(node)
        self.cmds: dict[int, tuple[np.ndarray, int | None]] = {}   # tau, failures known
        self.verdicts: dict[int, int] = {}                          # step -> failures
        self.start_reoffers = 0
        node.create_timer(0.02, self.tick)

    def on_command(self, k: int, tau: np.ndarray, known: int | None) -> None:
        # the command of the current step only (an older one is a re-send of an answer
        # already applied, a newer one cannot be the controller's answer)
        node = self.node
        if k >= node.k and node.stamp_ok(k, node.k, 0, "command"):
            self.cmds[k] = (tau, known)      # an answer again replaces the first
            self.try_step()

    def on_verdict(self, k: int, failures: int) -> None:
        if k == self.node.k:
            self.verdicts[k] = failures
            self.try_step()

    def stepped(self, k: int, now: float) -> None:
        if k == START_STEPS:
            self.t_wall_steady = now

    def try_step(self) -> None:
        # a stray publisher on an input: no step until it has gone (its samples are dropped,
        # and one that slipped in before the graph showed it must not be applied now)
        node = self.node
        while (self.started and not node.finished and self.answered(node.k)
               and not node.guard.intruded() and self.first_state_acked()):
            k = node.k
            tau, _ = self.cmds.pop(k)
            self.verdicts.pop(k, None)
            node.advance(tau, k)

    def answered(self, k: int) -> bool:
        """Step k may go: a command for it and (wait_for_supervisor) the verdict on it, the
        command knowing every failure the verdict reports (or not saying: another
        controller's)."""
        if k not in self.cmds:
            return False
        if not self.node.wait_sup:
            return True
        known = self.cmds[k][1]
        return k in self.verdicts and (known is None or known >= self.verdicts[k])

    def tick(self) -> None:
        node = self.node
        if not self.started:
            self._start()
            return
        if node.rec is not None:
            node.rec.flush()
        if node.finished:
            return
        self.try_step()                # a stray publisher that held the step has left
        waited = time.monotonic() - node.last_progress
        fast = node.k < START_STEPS and self.start_reoffers < START_FAST_REOFFERS
        if waited <= (START_REOFFER_S if fast else REOFFER_AFTER_S):
            return
        # a lost sample or a restarted participant: offer the current state again
        node.last_progress = time.monotonic()
        missing = ", ".join(self.waiting_for())
        if fast:
            # the start's matching race (START_STEPS): not a fault, no warning
            self.start_reoffers += 1
            node.get_logger().info(f"step {node.k}: waiting for {missing} at the start (a "
                                   "writer that matched late): offering the state again")
        else:
            node.diag.warn("waiting", f"step {node.k}: still waiting for {missing}; "
                           "re-publishing the state")
            node.report(f"waiting for {missing}", node.diag.WARN)
        node.publish_state()

    def _start(self) -> None:
        node = self.node
        now = time.monotonic()
        missing = self.missing_participants()
        if missing and now - node.last_progress > START_REPORT_S:
            node.last_progress = now
            node.get_logger().info("lockstep: step 0 waits for " + "; ".join(missing))
        if not self.start.lockstep(now, missing):
            return
        node.last_progress = self.t_wall0 = now
        node.get_logger().info(
            f"lockstep: step 0 with {node.pub_state.get_subscription_count()} "
            f"{qos.TOPIC_STATE} readers matched "
            f"({len(node.get_subscriptions_info_by_topic(qos.TOPIC_STATE))} in the graph)")
        node.publish_state()
        node.report("started")

    def waiting_for(self) -> list[str]:
        """What the current step waits for."""
        node = self.node
        k = node.k
        return [n for n, ok in ((f"controller command ({node.controller_missing()})",
                                 k in self.cmds),
                                ("supervisor verdict", not node.wait_sup or k in self.verdicts),
                                ("a controller answer that knows the verdict's "
                                 f"{self.verdicts.get(k)} failure(s)",
                                 self.answered(k) or k not in self.cmds
                                 or k not in self.verdicts),
                                (f"every {qos.TOPIC_STATE} reader to acknowledge step 0",
                                 self.ack.acked)) if not ok]


@dataclasses.dataclass(frozen=True)
class EarlyStep:
    """A realtime step integrated when its command came in (sim.early_step)."""

    k: int                  # the step it starts from
    tau: np.ndarray         # the command held (the object: a newer command is another)
    brakes: bool
    arm: SimulatedArm       # the arm one step on, its reading taken
    clamped: list[int]
    out: list               # the next state's messages: (publisher, bytes)

    def fits(self, k: int, tau: np.ndarray, brakes: bool) -> bool:
        """Whether the tick's step from k is this one (the same command object: it answered
        the same state)."""
        return k == self.k and tau is self.tau and brakes == self.brakes


class RealtimeClock(SimClock):
    """A wall timer at control.period (see the module docstring)."""

    def __init__(self, node) -> None:
        super().__init__(node)
        self.last_cmd = np.zeros(node.robot.nv)
        self.last_cmd_wall: float | None = None
        self.last_cmd_k = -1
        self.verdict_0 = False               # the supervisor judged state 0
        # sim.early_step: the next step integrated when its command came in
        self.early: EarlyStep | None = None
        self.early_steps = 0        # ... and taken by the tick
        self.late_steps = 0
        self.stale_steps = 0
        self.held_steps = 0      # on-time steps run without their state's answer
        self.slipped_steps = 0   # steps the clock slipped by (plant_io.slip_steps)
        # how long after its tick's time on the timer each tick's state was out [s]
        self.state_delays: deque[float] = deque(maxlen=STATE_DELAY_WINDOW)
        self.timer = node.create_timer(node.h, node.watched(self.tick))

    def on_command(self, k: int, tau: np.ndarray, known: int | None) -> None:
        if not self.node.stamp_ok(k, self.last_cmd_k, INF, "command"):
            return
        self.last_cmd_k = k
        self.last_cmd, self.last_cmd_wall = tau, time.monotonic()
        self._step_early()

    def on_verdict(self, k: int, failures: int) -> None:
        if not self.started and k == 0:
            self.verdict_0 = True

    def forget_early(self) -> None:
        self.early = None

    def _step_early(self) -> None:
        """sim.early_step: integrate the next step under the command just in, so that the
        tick only publishes it.  The tick takes it if it holds the same command with the
        same brakes (no newer command, none timed out, no stray publisher)."""
        node = self.node
        self.early = None
        if (not node.p["sim.early_step"] or not self.started or node.finished
                or node.guard.intruded(qos.TOPIC_COMMAND)):
            return
        tau, brakes, command_step = self.last_cmd, node.brake_hold, self.last_cmd_k
        arm, clamped = node.arm.ahead(tau, brakes)
        # the state's messages made now too: mapping and serializing them after the
        # period's sleep sat between the tick and the state
        self.early = EarlyStep(node.k, tau, brakes, arm, clamped,
                               node.state_out(arm, brakes, command_step, serialized=True))

    def missing(self) -> list[str]:
        """What the clock still waits for: the lockstep start's participants, the
        controller's answer to state 0 (its command path matched), the supervisor's verdict
        on it (wait_for_supervisor), every reader's acknowledgement of it."""
        node = self.node
        missing = self.missing_participants()
        if self.last_cmd_k < 0:
            missing.append(f"the controller's answer to state 0 ({node.controller_missing()})"
                           if node.count_publishers(qos.TOPIC_COMMAND) else
                           "the controller's answer to state 0")
        if node.wait_sup and not self.verdict_0:
            missing.append("the supervisor's verdict on state 0")
        if not self.first_state_acked(since=self.start.offered):
            missing.append(f"every {qos.TOPIC_STATE} reader to acknowledge state 0")
        return missing

    def _start(self, now: float) -> None:
        """Offer state 0 (again every START_REOFFER_S) until everything the run needs has
        answered it, then start the wall clock.  A clock started at once ran the scenario
        on the brakes while discovery was still matching the command path."""
        node = self.node
        if self.start.offer(now):
            node.publish_state()
        timeout = node.p["sim.start_timeout"]
        missing = self.missing() if timeout > 0 else []
        action = self.start.realtime(now, missing, timeout)
        if action in (Action.WAIT, Action.REOFFER):
            if action is Action.REOFFER:
                node.publish_state()
            if now - node.last_progress > START_REPORT_S:
                node.last_progress = now
                node.get_logger().info("realtime: the clock waits for " + "; ".join(missing))
            node.last_report = ("waiting for " + "; ".join(missing), None)
            return
        if action is Action.START_WITHOUT:
            node.get_logger().warning(
                f"realtime: the clock starts without {'; '.join(missing)} (sim.start_timeout "
                f"{timeout:g} s): the brakes hold the arm until commands come")
        else:
            node.get_logger().info(f"realtime: state 0 answered after "
                                   f"{now - self.start.offered:.2f} s; the clock starts")
        self.t_wall0 = now
        if self.last_cmd_k == 0:
            self.last_cmd_wall = now      # the answer to state 0 holds while the arm is there
        node.report("started")

    def tick(self) -> None:
        node = self.node
        now = time.monotonic()
        # this tick's time on the timer: the callback runs later by the wake-up
        until = self.timer.time_until_next_call()
        t_tick = now if until is None else now + until * 1e-9 - node.h
        if not self.started:
            self._start(now)
            return
        if node.finished:
            return
        # absolute deadlines: sim time k*h follows the wall clock; a late timer tick runs the
        # steps that are due (holding the last command) and counts them as late
        n_due = self._due(now)              # the tick nearest to now
        if n_due <= node.k:
            return
        timeout = node.p["sim.command_timeout"]
        behind = slip_steps(n_due - node.k, timeout, node.h)
        if behind:
            # the sim itself fell behind (a blocked publish): the world waits
            n_due -= behind
            self.slipped_steps += behind
            node.diag.warn("slipped", f"ftc_sim fell {(behind + 1) * node.h:.3f} s behind the "
                           "wall clock (its own stall): the simulated arm waited for it")
        late = n_due - node.k > 1          # a whole period was missed: catch up, and say so
        # a stray publisher on the command topic: brake, as on a lost controller
        intruded = node.guard.intruded(qos.TOPIC_COMMAND)
        # (a controller that answered the newest state has nothing to answer: not lost)
        fresh = (self.last_cmd_wall is not None and not intruded
                 and (now - self.last_cmd_wall <= timeout or self.last_cmd_k >= node.k))
        stale_why = None
        arm = node.arm
        if fresh:
            if arm.brakes_engaged and not node.brake_hold:
                node.get_logger().info("commands resumed: brakes released")
            arm.brakes_engaged = node.brake_hold
            tau = self.last_cmd
        else:
            if not arm.brakes_engaged and node.k > 0:
                stale_why = ("unexpected publisher on " + qos.TOPIC_COMMAND if intruded
                             else node.controller_missing())
                node.diag.warn("stale_command", f"no fresh effort command ({stale_why}): "
                               "brakes engaged")
            arm.brakes_engaged = node.k > 0 or self.last_cmd_wall is None
            tau = np.zeros(node.robot.nv)
        # at most MAX_CATCHUP steps a tick: a plant that integrates slower than real time (a
        # flailing arm under dopri5) made one tick catch up for seconds, and the node missed
        # SIGINT; what is not run now is run late by the next ticks
        for i in range(MAX_CATCHUP):
            if node.k >= n_due or node.finished:
                break
            if late:
                self.late_steps += 1
            if not fresh:
                self.stale_steps += 1
            if 0 <= self.last_cmd_k < node.k and not late:
                self.held_steps += 1
            early, self.early = self.early, None
            command_step = self.last_cmd_k if fresh else None
            if early is not None and early.fits(node.k, tau, node.arm.brakes_engaged):
                self.early_steps += 1
            else:
                early = None
            node.advance(tau, command_step, early)
            if i == 0:
                self.state_delays.append(self.t_state_out - t_tick)
        if stale_why is not None:
            # after the catch-up: a report of achieved_hz must carry the late steps behind it
            node.report(f"stale command ({stale_why}): brakes engaged", node.diag.WARN)

    def counters(self) -> dict:
        return {"late_steps": self.late_steps, "stale_steps": self.stale_steps,
                "held_steps": self.held_steps, "early_steps": self.early_steps,
                "slipped_steps": self.slipped_steps}

    def behind_steps(self) -> int:
        """The steps the wall clock has made due that are not run yet (a report in the
        middle of a stall: they are run, and counted late, by the next ticks), so that
        late_steps + behind_steps is the whole shortfall of achieved_hz."""
        if self.t_wall0 is None or self.node.finished:
            return 0
        return max(0, int((time.monotonic() - self.t_wall0) / self.node.h)
                   - self.slipped_steps - self.node.k)

    def _due(self, now: float) -> int:
        """The step due at ``now``: the wall clock's since the start, less the slipped ones
        (achieved_hz keeps the whole wall time)."""
        return int(round((now - self.t_wall0) / self.node.h)) - self.slipped_steps

    def rates(self) -> dict:
        return {**super().rates(), "behind_steps": self.behind_steps(), **self.state_delay()}

    def state_delay(self) -> dict[str, float]:
        """The median and p99 of how long after its tick's time on the timer each tick's
        state was out (the wake-up, the step's work, the publish), last 1000 ticks."""
        if not self.state_delays:
            return {}
        p50, p99 = np.percentile(self.state_delays, (50, 99)) * 1e3
        return {"state_delay_p50_ms": round(float(p50), 3),
                "state_delay_p99_ms": round(float(p99), 3)}
