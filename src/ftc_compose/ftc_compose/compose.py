"""ftc_compose: several of ftc's nodes in one process, spun by one executor.

    ftc_compose [sim] [supervisor] [controller] --ros-args --params-file FILE [...]

ROS 2 composition for rclpy, which has no component container: the nodes are the same
classes ``ftc_sim_node``, ``ftc_supervisor_node`` and ``ftc_controller_node`` run, under the
same names, and still talk over DDS (one participant: Fast DDS hands a sample to a reader
of the same process without the shared-memory transport's wake-ups). What changes is the
scheduling: their callbacks take turns on one thread instead of three processes sharing the
cores (a lockstep run on 2 cores: bench/dds.py --only-compose). A lockstep run is the same
run as with three processes, and as offline, to 1e-9.

Without roles, all three. The supervisor and the controller run on the sim's /clock
(``use_sim_time`` true for them, false for the sim: what the separate processes are given,
whatever the wildcard says); a ``-p NODE:use_sim_time:=...`` of the user's wins. A realtime
sim is not composed with the controller: its re-plan (0.1-0.4 s in one callback) would stop
the plant's clock, which in its own process runs on (braking the arm) -- exit 2, before
anything is built.
"""

from __future__ import annotations

import sys
from typing import Callable

ROS_ARGS = "--ros-args"
# role -> (node name, the module and class of its node)
ROLES: dict[str, tuple[str, str, str]] = {
    "sim": ("ftc_sim", "ftc_sim.sim_node", "SimNode"),
    "supervisor": ("ftc_supervisor", "ftc_supervisor.supervisor_node", "SupervisorNode"),
    "controller": ("ftc_controller", "ftc_controller.controller_node", "ControllerNode"),
}
USAGE = ("usage: ftc_compose [sim] [supervisor] [controller] --ros-args --params-file FILE "
         "[-p NAME:=VALUE ...]\n"
         "  runs the named ftc nodes in this process (default: all three), spun by one "
         "executor")


def parse_roles(args: list[str]) -> list[str]:
    """The roles named before ``--ros-args`` (all three when none), in ROLES' order: the
    sim first, so its parameters are checked before the others are built."""
    bad = [a for a in args if a not in ROLES]
    if bad:
        raise ValueError(f"unknown node {bad[0]!r}: choose from {', '.join(ROLES)}")
    dup = sorted({a for a in args if args.count(a) > 1})
    if dup:
        raise ValueError(f"{dup[0]} named twice: one node per role in a process")
    return [r for r in ROLES if r in args] if args else list(ROLES)


def split_argv(argv: list[str]) -> tuple[list[str], list[str]]:
    """(this program's own arguments, the ROS arguments from ``--ros-args`` on)."""
    if ROS_ARGS in argv:
        i = argv.index(ROS_ARGS)
        return argv[1:i], argv[i:]
    return argv[1:], []


def clock_args(roles: list[str]) -> list[str]:
    """Per-node ``use_sim_time`` as the separate processes get it, put before the user's
    own arguments.  rcl applies its parameter rules per node key in the order each key
    first appears, and a later value of the same key replaces the earlier: the wildcard's
    key first makes every node's own rule win over any wildcard value (the params file's, a
    ``-p use_sim_time:=...``), and a ``-p NODE:use_sim_time:=...`` of the user's replace ours."""
    out = [ROS_ARGS, "-p", "use_sim_time:=false"]
    for r in roles:
        out += ["-p", f"{ROLES[r][0]}:use_sim_time:={'false' if r == 'sim' else 'true'}"]
    return out


def realtime_conflict(roles: list[str], sim_mode: str) -> str | None:
    """Why these roles cannot share a process in ``sim_mode``, or None."""
    if sim_mode != "lockstep" and "sim" in roles and "controller" in roles:
        return ("sim.mode realtime with the sim and the controller in one process: the "
                "controller's re-plan (0.1-0.4 s in one callback) would stop the plant's clock; "
                "run the controller in its own process (ftc_compose sim supervisor)")
    return None


def configured_sim_mode() -> str | None:
    """``sim.mode`` as the sim would read it (its own rules and the wildcard's), asked of a
    short-lived node under the sim's name before the sim is built -- the sim's construction
    opens what it was given (``sim.record``'s bag, truncating a file of that name), which a
    refused configuration must leave alone.  None if the value is not a string: the sim's
    own checks then name the error."""
    from rclpy.node import Node

    from ftc_core.params import SPEC_BY_NAME
    probe = Node(ROLES["sim"][0], start_parameter_services=False)
    try:
        value = probe.declare_parameter("sim.mode", SPEC_BY_NAME["sim.mode"].default).value
    except Exception:  # noqa: BLE001 - a value of the wrong type: SimNode reports it
        return None
    finally:
        probe.destroy_node()
    return value if isinstance(value, str) else None


def factories(roles: list[str]) -> list[Callable]:
    """One node factory per role, importing only the nodes asked for."""
    import importlib

    def factory(role: str) -> Callable:
        _, module, cls = ROLES[role]

        def make():
            if role == "sim":
                why = realtime_conflict(roles, configured_sim_mode() or "lockstep")
                if why:
                    raise ValueError(why)
            return getattr(importlib.import_module(module), cls)()
        return make
    return [factory(r) for r in roles]


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv if argv is None else argv)
    own, ros = split_argv(argv)
    if "-h" in own or "--help" in own:
        print(USAGE)
        return 0
    try:
        roles = parse_roles(own)
    except ValueError as exc:
        print(f"ftc_compose: error: {exc}\n{USAGE}", file=sys.stderr)
        return 2
    from ftc_ros.runtime import run
    return run(factories(roles), [argv[0], *clock_args(roles), *ros])


if __name__ == "__main__":
    raise SystemExit(main())
