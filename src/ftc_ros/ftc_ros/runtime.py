"""Process entry: init, build the node, spin, and end cleanly on SIGINT / SIGTERM."""

from __future__ import annotations

import os
import sys
from typing import Callable

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

from ftc_core.params import ParameterError
from ftc_core.replan import PlanningError


def make_executor():
    """FTC_EXECUTOR=single|events.  Default single: with EventsExecutor the sim never left
    its start-up wait here (rclpy 7.1.6), so it is opt-in until that is understood."""
    kind = os.environ.get("FTC_EXECUTOR", "single")
    if kind == "events":
        from rclpy.experimental import EventsExecutor
        return EventsExecutor()
    return SingleThreadedExecutor()


def run(make_node: Callable[[], "rclpy.node.Node"], argv: list[str] | None = None) -> int:
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    argv = sys.argv if argv is None else argv
    rclpy.init(args=argv)
    executor = make_executor()   # before the node: a signal during start-up finds it whole
    node = None
    code = 0
    try:
        node = make_node()
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ParameterError, PlanningError, ValueError) as exc:
        print(f"{os.path.basename(argv[0])}: error: {exc}", file=sys.stderr)
        code = 2
    except Exception:  # noqa: BLE001 - a signal can invalidate the context mid-call
        if rclpy.ok():
            raise
    finally:
        if node is not None:
            try:
                close = getattr(node, "close", None)
                if close:
                    close()
                node.destroy_node()
                executor.shutdown()
            except Exception:  # noqa: BLE001 - shutting down, nothing left to protect
                pass
        if rclpy.ok():
            rclpy.shutdown()
    return code
