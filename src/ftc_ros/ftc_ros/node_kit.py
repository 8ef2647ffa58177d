"""What the three nodes share: setup, parse-and-step, the stamp rule, step buffers, retried
service calls.  One helper each, so the nodes stay thin adapters over ftc_core."""

from __future__ import annotations

import math
from typing import Callable, Generic, TypeVar

from rclpy.node import Node
from std_msgs.msg import Header

from ftc_core.description import load_arm
from ftc_core.params import ParameterError

from . import qos
from .diagnostics import Diagnostics
from .guard import PublisherGuard
from .mapping import command_order, run_origin_from_msg, run_origin_to_msg, step_of
from .parameters import declare_all
from .run_origin import RunOrigin
from .runtime import StallWatch, wall_timer

# samples a node keeps per stream: as deep as its readers' QoS history, so anything the
# middleware can still deliver late has a place to land
HISTORY = qos.READER.depth
PRUNE_EVERY = 50        # steps between prunes (a scan per step cost 0.1 ms)
# lockstep: in the first steps a sample is lost while one side of a match lags: a reader
# drops the samples of a writer it has not matched yet, though the writer (whose match count
# the graph shows) has matched it -- and a volatile reader never gets them later.  Half of
# the starts lost step 0 or 1 that way and waited for the 1 s re-offer (0.5 s of discovery
# seen on a 2-core machine).  The sim offers the first START_STEPS steps again after
# START_REOFFER_S (sim_node), at most START_FAST_REOFFERS times in a run; the supervisor
# gives a command up as lost only after that many more re-offers in those steps
START_STEPS = 10
START_FAST_REOFFERS = 10
# every node also reports its status on /diagnostics this often (wall clock), as
# diagnostic_updater does: a reader that matched late, or a run that stopped, still sees it
HEARTBEAT_S = 1.0
# a realtime callback that holds the executor this many periods has its stack logged
STALL_DUMP_PERIODS = 10

T = TypeVar("T")


def allowed_publishers(p) -> dict[str, tuple[str, ...]]:
    """Who may publish on each topic (qos.INTERFACES), under the configured node names."""
    name = {"ftc_sim": p["interface.sim_node"], "ftc_controller": p["interface.controller_node"],
            "ftc_supervisor": p["interface.supervisor_node"]}
    out: dict[str, tuple[str, ...]] = {}
    for node, iface in qos.INTERFACES.items():
        for topic in iface["publish"]:
            topic = configured_topic(p, topic)
            out[topic] = out.get(topic, ()) + (name[node],)
    # a ros2_control stack: the broadcaster's /joint_states, the simulator's /clock
    for topic, key in ((qos.TOPIC_STATE, "interface.state_node"),
                       (qos.TOPIC_CLOCK, "interface.clock_node")):
        if p[key]:
            out[topic] = (p[key],)
    return out


def configured_topic(p, topic: str) -> str:
    """The topic's name in this run: an effort controller's command topic is a parameter."""
    return p["interface.command_topic"] if topic == qos.TOPIC_ROS2_CONTROL_COMMAND else topic


def effort_controller_order(p, names: tuple[str, ...]):
    """interface.command_joints as indices into the arm's joints (ftc_ros.mapping.command_order);
    ParameterError (the node does not start) on joints that are not the arm's."""
    try:
        return command_order(names, p["interface.command_joints"])
    except ValueError as exc:
        raise ParameterError("interface.command_joints", str(exc)) from None


class FtcNode(Node):
    """A node with ftc's parameter table declared (``self.p``), its control period
    (``self.h``), its time mode (``self.lockstep``), its /diagnostics (``self.diag``) and the
    guard of the topics it reads (``self.subscribe``, ``self.guard``)."""

    def __init__(self, name: str, runtime_params: tuple[str, ...] = ()) -> None:
        """``name``: the node's role in qos.INTERFACES (and its default node name)."""
        super().__init__(name)
        # an effort controller's command topic is guarded only where it is read (ftc_sim as
        # a stack takes any writer's, as a JointGroupEffortController does)
        reads = [t for t in qos.INTERFACES[name]["subscribe"]
                 if t != qos.TOPIC_ROS2_CONTROL_COMMAND]
        self.p = declare_all(self, runtime_params)
        self.h: float = self.p["control.period"]
        self.lockstep: bool = self.p["sim.mode"] == "lockstep"
        arm = load_arm(self.p["robot.urdf"], self.p["robot.tool_frame"])
        self.names: tuple[str, ...] = arm.joint_names   # every message's joint order
        self.diag = Diagnostics(self, name, hardware_id=arm.name)
        self.allowed = allowed_publishers(self.p)
        self.guard = PublisherGuard(self, self.diag, {t: self.allowed[t] for t in reads})
        self.stall = None if self.lockstep else StallWatch(STALL_DUMP_PERIODS * self.h,
                                                           self.get_name())
        self.origin = RunOrigin(self.p["interface.time_origin"])
        self.pub_origin = self.sub_origin = None
        wall_timer(self, HEARTBEAT_S, self.heartbeat)

    def watched(self, callback):
        """callback, in realtime with every thread's stack logged once it has held the
        executor for STALL_DUMP_PERIODS periods (ftc_ros.runtime.StallWatch)."""
        watch = self.stall
        if watch is None:
            return callback

        def run(*args):
            watch.enter()
            try:
                return callback(*args)
            finally:
                watch.leave()
        return run

    def subscribe(self, msg_type, topic: str, callback, qos_profile, tap=None):
        """A subscription that takes samples only from the topic's allowed publisher
        (``tap``: see ftc_ros.guard.Guard.subscription), :meth:`watched`."""
        self.guard.watch(topic, self.allowed[topic])
        return self.guard.subscription(msg_type, topic, self.watched(callback), qos_profile,
                                       tap)

    def heartbeat(self) -> None:
        """Publish the node's status on /diagnostics (each node says what its status is)."""

    def stamped(self, from_msg, msg, what: str, stack_clock: bool = False):
        """Parse msg; (k, fields) with the stamp replaced by the exact sample time k * h (what
        the offline runner uses), or None after counting and logging why it was dropped.
        ``stack_clock``: stamped by the plant (/joint_states), re-based on the run's origin;
        dropped while that is not known (:meth:`origin_missing`)."""
        parsed = self.diag.parse(from_msg, msg, what)
        if parsed is None:
            return None
        t = parsed[0]
        if stack_clock:
            if not self.origin.known and not self.origin_missing(t):
                return None
            t = self.origin.run_time(t)
        k = step_of(t, self.h)
        return k, (k * self.h,) + parsed[1:]

    def origin_missing(self, stamp: float) -> bool:
        """A state stamped ``stamp`` came before the run's origin is known: True if the
        origin is known now (this node fixed it), else the state is dropped."""
        self.diag.count("waiting_for_run_origin")
        return False

    def run_origin_topic(self) -> None:
        """/ftc/run_origin, read and latched (interface.time_origin first_state): an origin
        heard while none is known is taken and latched again, so a restarted peer takes it
        back; another one is another run's, named and ignored."""
        self.pub_origin = self.create_publisher(Header, qos.TOPIC_RUN_ORIGIN, qos.RUN_ORIGIN)
        self.sub_origin = self.subscribe(Header, qos.TOPIC_RUN_ORIGIN, self._on_run_origin,
                                         qos.RUN_ORIGIN)

    def _on_run_origin(self, msg: Header) -> None:
        if self.origin.mode == "zero":
            return
        t0 = self.diag.parse(run_origin_from_msg, msg, qos.TOPIC_RUN_ORIGIN)
        if t0 is None:
            return
        got = self.origin.take(t0)
        if got == "taken":
            self.pub_origin.publish(run_origin_to_msg(t0))
            self.get_logger().info(f"the run's t = 0 is {t0:.6f} s on the stack's clock "
                                   f"({qos.TOPIC_RUN_ORIGIN})")
        elif got == "other":
            self.diag.warn("run_origin_conflict", f"{qos.TOPIC_RUN_ORIGIN} says the run "
                           f"started at {t0:.6f} s, this node's run at "
                           f"{self.origin.stamp:.6f} s: another run's, ignored (start the "
                           "controller and the supervisor of one run together)")

    def fix_run_origin(self, stamp: float) -> None:
        """This node starts the run at ``stamp`` and latches it."""
        self.origin.take(stamp)
        self.pub_origin.publish(run_origin_to_msg(stamp))
        self.get_logger().info(f"the run starts at {stamp:.6f} s on the stack's clock "
                               f"(interface.time_origin first_state), latched on "
                               f"{qos.TOPIC_RUN_ORIGIN}")

    def stamp_ok(self, k: int, expected: int, ahead: float, what: str) -> bool:
        """The stamp rule, the same in every node: see :func:`stamp_problem`.  A bad stamp is
        counted on /diagnostics and logged; True if the sample may be used."""
        problem = stamp_problem(k, expected, ahead)
        if problem is None:
            return True
        where = "older than" if problem == "stamp_backwards" else "too far ahead of"
        self.diag.warn(problem, f"{what} stamped {k * self.h:.3f} s is {where} step "
                       f"{expected} ({expected * self.h:.3f} s): dropped")
        return False


def stamp_problem(k: int, expected: int, ahead: float) -> str | None:
    """A sample of step k, where ``expected`` is the next step the node needs and it can hold
    ``ahead`` steps beyond it: ``stamp_backwards`` if k < expected, ``stamp_jump`` if
    k > expected + ahead (not this run's, or from a clock that jumped), else None."""
    if k < expected:
        return "stamp_backwards"
    if k > expected + ahead:
        return "stamp_jump"
    return None


class StepBuffer(dict, Generic[T]):
    """step -> sample, pruned now and then to the last ``depth`` steps."""

    def __init__(self, depth: int = HISTORY) -> None:
        super().__init__()
        self.depth = depth

    def prune(self, k: int) -> None:
        if k % PRUNE_EVERY:
            return
        for old in [j for j in self if j < k - self.depth]:
            del self[old]


class RetryingCall:
    """Call a service, retrying while it is not there yet, the call fails, or the answer says
    to retry (``retry_if``); gives up after ``max_attempts`` (``on_give_up``)."""

    def __init__(self, node: Node, client, make_request: Callable[[], object],
                 on_result: Callable[[object], None], on_give_up: Callable[[str], None],
                 retry_delay: float, max_attempts: int,
                 retry_if: Callable[[object], bool] = lambda res: False) -> None:
        self.node, self.client = node, client
        self.make_request, self.on_result, self.on_give_up = make_request, on_result, on_give_up
        self.retry_delay, self.max_attempts, self.retry_if = retry_delay, max_attempts, retry_if
        self.attempts = 0

    def start(self) -> None:
        self.attempts += 1
        if self.attempts > self.max_attempts:
            self.on_give_up(f"{self.client.srv_name} did not answer after "
                            f"{self.max_attempts} attempts")
            return
        if not self.client.service_is_ready():
            self._later()
            return
        self.client.call_async(self.make_request()).add_done_callback(self._done)

    def _done(self, fut) -> None:
        try:
            res = fut.result()
        except Exception as exc:  # noqa: BLE001 - report, never die
            self.node.get_logger().error(f"{self.client.srv_name} call failed: {exc}")
            self._later()
            return
        if self.retry_if(res):
            self._later()
            return
        self.on_result(res)

    def _later(self) -> None:
        if self.attempts >= self.max_attempts:
            self.start()            # gives up
            return
        timer = None

        def fire():
            timer.cancel()
            self.node.destroy_timer(timer)
            self.start()

        timer = wall_timer(self.node, self.retry_delay, fire)


INF = math.inf
