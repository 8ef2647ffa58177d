"""Process entry: init, build the node, spin, and end cleanly on SIGINT / SIGTERM."""

from __future__ import annotations

import gc
import os
import signal
import sys
import threading
import time
from typing import Callable, Sequence

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions

from ftc_core.params import ParameterError
from ftc_core.replan import PlanningError

from .dds_env import dds_defaults


DEFAULT_EXECUTOR = "events"


def make_executor(kind: str | None = None):
    """FTC_EXECUTOR=events|single, default events: rclpy's EventsExecutor runs the lockstep
    1.3-1.5x faster than SingleThreadedExecutor (bench/dds.py), which rebuilds its wait set
    from every entity on every wait.  An earlier version saw one shutdown in three abort
    with it ("Destroying callback manager with callbacks remaining", exit -6); with the
    QoS event handlers dropped and signals turned into a stop flag (below) none did in four
    full test runs and 60 stress starts/stops, and ``single`` is kept as the fallback.
    Its ``spin()`` busy-waits (see ``spin``)."""
    kind = kind or os.environ.get("FTC_EXECUTOR", DEFAULT_EXECUTOR)
    if kind == "events":
        from rclpy.experimental import EventsExecutor
        return EventsExecutor()
    if kind != "single":
        raise ValueError(f"FTC_EXECUTOR must be 'single' or 'events', got {kind!r}")
    return SingleThreadedExecutor()


def spin(executor, stop: threading.Event | None = None) -> None:
    """Spin until shutdown or ``stop``.  Not ``executor.spin()``: rclpy 7.1.6's
    EventsExecutor.spin() busy-waits holding the GIL -- no timer fires and no other thread
    runs (this is why the sim never left its start-up wait with it); bounded spin_once
    calls work for both, and bound the reaction to a signal to 0.1 s."""
    ctx = executor.context
    while ctx.ok() and not (stop is not None and stop.is_set()):
        executor.spin_once(timeout_sec=0.1)


def quiet_heap() -> None:
    """Collect once, then freeze what the start made (the model, the messages' types, the
    middleware's objects): the collector never scans those again.  Unfrozen, its full
    collections paused a node 29-42 ms (46 000 objects), several control periods, at
    whatever step they fell on; objects made later are still collected."""
    gc.collect()
    gc.freeze()


def stop_on_signals() -> threading.Event:
    """SIGINT / SIGTERM set the returned event instead of raising KeyboardInterrupt.
    rclpy's own handling raises it wherever the interpreter happens to be -- once inside a
    garbage-collected Task.__del__, where it is "ignored" with a traceback on stderr and
    the node spins on.  A flag checked between spin_once calls ends cleanly."""
    stop = threading.Event()

    def handler(signum, frame):  # noqa: ARG001 - signal API
        stop.set()

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, handler)
    # SIGUSR1 dumps every thread's stack to stderr (the node's log): what a process that does
    # not end on SIGINT is doing (procs.stop_nodes sends it before a kill)
    import faulthandler
    faulthandler.register(signal.SIGUSR1, all_threads=True)
    return stop


class StallWatch:
    """Every thread's stack written to stderr (the node's log) once a callback has run for
    ``after`` seconds: what held a realtime loop, seen while it holds it.  The callback
    marks :meth:`enter` / :meth:`leave` (two assignments); a daemon thread looks every
    ``after / 2`` (faulthandler.dump_traceback_later costs 60 us a callback, this ~0.1)."""

    def __init__(self, after: float, name: str) -> None:
        self.after, self.name = after, name
        self.since: float | None = None
        self.dumps = 0
        self._dumped = False
        threading.Thread(target=self._watch, name="stall-watch", daemon=True).start()

    def enter(self) -> None:
        self._dumped = False
        self.since = time.monotonic()

    def leave(self) -> None:
        self.since = None

    def _watch(self) -> None:
        import faulthandler
        while True:
            time.sleep(self.after / 2)
            since = self.since
            if since is None or self._dumped or time.monotonic() - since < self.after:
                continue
            self._dumped = True
            self.dumps += 1
            # (stamped as ROS log lines are: a stall seen by several nodes at once is the
            # machine's, not one node's)
            print(f"[WARN] [{time.time():.9f}] [{self.name}]: a callback has run for "
                  f"{time.monotonic() - since:.3f} s (the loop answers nothing meanwhile): "
                  "every thread's stack", file=sys.stderr, flush=True)
            faulthandler.dump_traceback(file=sys.stderr, all_threads=True)


def drop_event_handlers(node, entities=None) -> int:
    """Remove the default QoS event handlers (incompatible QoS / type) rclpy attaches to every
    publisher and subscription: two waitables each, which SingleThreadedExecutor walks on
    every wait -- 16 of them on the supervisor, a large share of its per-message overhead.
    ``Diagnostics.check_qos`` reports incompatible peers instead.  FTC_QOS_EVENTS=1 keeps
    rclpy's handlers.  Returns how many were removed."""
    if os.environ.get("FTC_QOS_EVENTS", "0") == "1":
        return 0
    ents = entities if entities is not None else list(node.publishers) + list(node.subscriptions)
    n = 0
    for ent in ents:
        for h in list(getattr(ent, "event_handlers", ())):
            node.remove_waitable(h)
            h.destroy()
            n += 1
        ent.event_handlers = []
    return n


def run(make_node: Callable[[], "rclpy.node.Node"] | Sequence[Callable[[], "rclpy.node.Node"]],
        argv: list[str] | None = None) -> int:
    """Run one node (``make_node``: a factory) or several composed into this process (a
    sequence of factories, built in order, spun by one executor: ``ftc_compose``)."""
    makers = list(make_node) if isinstance(make_node, (list, tuple)) else [make_node]
    dds_defaults(os.environ)      # read by the middleware when rclpy.init creates it
    argv = sys.argv if argv is None else argv
    stop = stop_on_signals()
    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    try:
        executor = make_executor()   # before the node: a signal during start-up finds it whole
        from . import rt
        rt.parse(os.environ.get("FTC_RT", ""))     # a bad FTC_RT: exit 2 before anything
    except ValueError as exc:
        print(f"{os.path.basename(argv[0])}: error: {exc}", file=sys.stderr)
        rclpy.shutdown()
        return 2
    nodes: list = []          # every node built so far, with the ones each hosts
    code = 0
    try:
        try:
            for make in makers:
                node = make()
                nodes += [node, *companions(node)]
        except (ParameterError, PlanningError, ValueError) as exc:
            # a bad configuration: one clear line (a ValueError later, while spinning, is
            # a bug and keeps its traceback)
            print(f"{os.path.basename(argv[0])}: error: {exc}", file=sys.stderr)
            code = 2
        else:
            if not stop.is_set():
                for n in nodes:
                    drop_event_handlers(n)
                    executor.add_node(n)
                from . import rt
                quiet_heap()
                for line in rt.apply():        # FTC_RT: off unless asked for
                    nodes[0].get_logger().info(f"realtime: {line}")
                spin(executor, stop)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:  # noqa: BLE001 - a signal can invalidate the context mid-call
        if rclpy.ok():
            raise
    finally:
        if nodes:
            for n in nodes:
                close = getattr(n, "close", None)
                try:
                    if close:
                        close()      # the node's own work (a bag's summary): no time limit
                except Exception:  # noqa: BLE001 - shutting down, nothing left to protect
                    pass
            _rclpy_teardown(executor, nodes, code)
        if rclpy.ok():
            rclpy.shutdown()
    return code


# how long the rclpy teardown may take after the node closed its own work [s] (the test
# harness kills a node 10 s after SIGINT)
TEARDOWN_GRACE_S = 5.0


def companions(node) -> list:
    """The nodes ``node`` hosts in its process (``companions``: a recorder composed into the
    sim), spun by the same executor, closed after it."""
    return list(getattr(node, "companions", ()))


def _rclpy_teardown(executor, nodes: list, code: int) -> None:
    """Destroy the node and shut rclpy down, bounded by TEARDOWN_GRACE_S.  rclpy's
    destroy_node has hung here after a clean stop (CI, all three nodes once each, inside
    destroy_when_not_in_use, holding the GIL): then ``ExitTimer`` dumps the stacks to stderr
    ("Timeout ...") and ends the process with the node's exit code from a native thread."""
    from .exit_timer import ExitTimer
    timer = ExitTimer(TEARDOWN_GRACE_S, code).start()
    try:
        # the executor first: an EventsExecutor destroyed after its node aborts
        # ("Destroying callback manager with callbacks remaining")
        for node in nodes:
            try:
                executor.remove_node(node)
            except Exception:  # noqa: BLE001 - one built but never added (a bad config)
                pass
        executor.shutdown()
        for node in nodes:
            node.destroy_node()
    except Exception:  # noqa: BLE001 - shutting down, nothing left to protect
        pass
    try:
        if rclpy.ok():
            rclpy.shutdown()
    finally:
        timer.cancel()


def wall_timer(node, period: float, callback):
    """A timer on the steady clock: watchdogs and retries must fire when /clock stops --
    that is when they are needed (a node with use_sim_time would wait for sim time)."""
    from rclpy.clock import Clock, ClockType
    return node.create_timer(period, callback, clock=Clock(clock_type=ClockType.STEADY_TIME))
