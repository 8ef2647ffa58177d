"""Start and stop ftc's node processes (used by ftc_demo, the tests and the benchmarks).

Every process gets ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and the run's ROS_DOMAIN_ID.
"""

from __future__ import annotations

import os
import random
import shutil
import signal
import subprocess
import sys
import time

from .dds_env import dds_defaults

NODES = (("ftc_sim_node", "ftc_sim"), ("ftc_supervisor_node", "ftc_supervisor"),
         ("ftc_controller_node", "ftc_controller"))


def ros_env(domain_id: int | None = None) -> dict[str, str]:
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    dds_defaults(env)
    env["ROS_DOMAIN_ID"] = str(domain_id if domain_id is not None else random.randint(1, 100))
    prefix = os.path.dirname(os.path.dirname(sys.executable))
    env.setdefault("AMENT_PREFIX_PATH", prefix)
    env.setdefault("PYTHONUNBUFFERED", "1")
    return env


def executable(name: str) -> str:
    here = os.path.join(os.path.dirname(sys.executable), name)
    if os.path.exists(here):
        return here
    found = shutil.which(name)
    if not found:
        raise FileNotFoundError(f"{name} not found next to {sys.executable} or on PATH")
    return found


def ros_args(params_file: str, overrides: dict | None = None, sim_time: bool = False) -> list[str]:
    args = ["--ros-args", "--params-file", params_file]
    for k, v in (overrides or {}).items():
        if isinstance(v, bool):
            v = str(v).lower()
        elif isinstance(v, (list, tuple)) and v and all(isinstance(x, str) for x in v):
            v = "[" + ",".join(v) + "]"
        elif isinstance(v, (list, tuple)):
            v = "[" + ",".join(repr(float(x)) for x in v) + "]"
        args += ["-p", f"{k}:={v}"]
    if sim_time:
        args += ["-p", "use_sim_time:=true"]
    return args


def start_nodes(params_file: str, env: dict, overrides: dict | None = None,
                log_dir: str | None = None, which=NODES,
                sim_time: bool = True) -> dict[str, subprocess.Popen]:
    """``which``: (executable, short name[, its own arguments...]) per process; the one whose
    short name is ftc_sim runs on the wall clock, the others on /clock (``sim_time``; else on
    the wall clock too: they read no /clock)."""
    procs = {}
    for exe, short, *own in which:
        out = open(os.path.join(log_dir, f"{short}.log"), "w") if log_dir else subprocess.DEVNULL
        cmd = [executable(exe), *own] + ros_args(params_file, overrides,
                                                 sim_time=sim_time and short != "ftc_sim")
        procs[short] = subprocess.Popen(cmd, env=env, stdout=out, stderr=subprocess.STDOUT)
    return procs


def stop_nodes(procs: dict[str, subprocess.Popen], timeout: float = 10.0) -> dict[str, int]:
    for p in procs.values():
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    codes = {}
    deadline = time.monotonic() + timeout
    for name, p in procs.items():
        try:
            codes[name] = p.wait(max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            # a node that does not end on SIGINT is a bug: say which, then kill it
            print(f"stop_nodes: {name} (pid {p.pid}) did not exit within {timeout:.0f} s of "
                  "SIGINT: its stacks go to its log (SIGUSR1), then it is killed",
                  file=sys.stderr)
            p.send_signal(signal.SIGUSR1)        # ftc_ros.runtime: faulthandler dump
            time.sleep(0.5)
            p.kill()
            codes[name] = p.wait()
    return codes
