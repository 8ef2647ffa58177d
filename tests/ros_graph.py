"""Helpers for tests that start node processes: own domain id, loopback only, clean up."""

from __future__ import annotations

import itertools
import os
import random

from ftc_ros.collect import Monitor
from ftc_ros.procs import ros_env, start_nodes, stop_nodes

CONFIG = os.path.join(os.path.dirname(__file__), "..", "config", "paper_puma600.yaml")
_ids = itertools.count(random.randint(0, 40))


def fresh_domain_id() -> int:
    """A domain id per test: this run's base (from .ci/run or conftest) plus a counter."""
    base = int(os.environ.get("ROS_DOMAIN_ID", "120"))
    # pytest-xdist (make test runs 2 workers): each worker its own slice of 101..230 (Fast
    # DDS takes ids up to 232), so two tests running at once never share a domain
    worker = os.environ.get("PYTEST_XDIST_WORKER", "gw0")
    size = 130 // int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
    return 101 + int(worker[2:]) * size + (base + next(_ids)) % size


def assert_states_equal(mon, traj, tol: float = 1e-9) -> None:
    """The monitored /joint_states (q, qdot at every step) equal a trajectory to tol."""
    import numpy as np
    keys = sorted(mon.states)
    q = np.array([mon.states[k][1] for k in keys])
    v = np.array([mon.states[k][2] for k in keys])
    assert q.shape == traj.q.shape
    assert np.max(np.abs(q - traj.q)) <= tol
    assert np.max(np.abs(v - traj.v)) <= tol


class Graph:
    """Start nodes on their own domain with an in-process monitor; always clean up."""

    def __init__(self, tmp_path, overrides=None, which=None, domain_id=None, streams=None,
                 config=CONFIG, before_start=None, sim_time=True):
        """``before_start(monitor)``: runs before any node starts (a service the nodes must
        find, offered from the monitor, is then discovered with the whole start-up to do it)."""
        import rclpy

        from ftc_core.build import joint_names
        from ftc_core.params import load
        self.config = config
        names = joint_names(load(config))
        self.domain_id = domain_id if domain_id is not None else fresh_domain_id()
        self.env = ros_env(self.domain_id)
        self.env["ROS_HOME"] = os.path.join(str(tmp_path), "ros_home")  # supervisor state file
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=self.domain_id)
        self.mon = (Monitor(context=self.context, names=names) if streams is None
                    else Monitor(context=self.context, streams=streams, names=names))
        self.overrides = dict(overrides or {})
        self.tmp = tmp_path
        kwargs = {} if which is None else {"which": which}
        if before_start is not None:
            before_start(self.mon)
        self.procs = start_nodes(config, self.env, self.overrides, log_dir=str(tmp_path),
                                 sim_time=sim_time, **kwargs)

    def start(self, exe: str, short: str, log_name: str, restart: bool = False) -> None:
        """(Re)start one node process, logging to log_name in the test's directory; a
        restart after a kill with a participant id of its own (dds_env.restart_profile)."""
        import subprocess

        from ftc_ros.dds_env import restart_profile
        from ftc_ros.procs import executable, ros_args
        out = open(os.path.join(self.tmp, log_name), "w")
        cmd = [executable(exe)] + ros_args(self.config, self.overrides, sim_time=short != "ftc_sim")
        env = dict(self.env, FASTRTPS_DEFAULT_PROFILES_FILE=restart_profile(str(self.tmp))) \
            if restart else self.env
        self.procs[short] = subprocess.Popen(cmd, env=env, stdout=out, stderr=subprocess.STDOUT)

    def kill(self, short: str) -> None:
        import signal
        p = self.procs[short]
        p.send_signal(signal.SIGKILL)
        p.wait(10)

    def logs(self) -> str:
        out = []
        for f in sorted(os.listdir(self.tmp)):
            if f.endswith(".log"):
                with open(os.path.join(self.tmp, f)) as fh:
                    out.append(f"== {f}\n{fh.read()[-3000:]}")
        return "\n".join(out)

    def close(self):
        import rclpy
        codes = stop_nodes(self.procs)
        self.mon.close()
        rclpy.shutdown(context=self.context)
        return codes


def stack_overrides(names) -> dict:
    """ftc_sim as a ros2_control stack, the nodes on its interface (the effort controller's
    joints sorted, as a controllers.yaml lists them; the answer to the state before applied:
    one period late)."""
    return {"sim.mode": "realtime", "sim.interface": "ros2_control",
            "interface.commands": "ros2_control", "interface.command_joints": sorted(names),
            "control.command_delay": 1}


def finish_stack_run(g, timeout: float = 60.0) -> tuple[dict, str]:
    """Spin until the stack has finished and the controller reports its phase; close the
    graph (every node exits 0, no traceback); the stack's last report and that phase."""
    try:
        assert g.mon.spin_until(lambda: g.mon.diag.get("ftc_sim", {}).get(
            "finished") == "True", timeout), g.logs()
        g.mon.spin_until(lambda: "phase1" in g.mon.diag.get("ftc_controller", {}).get(
            "phase", ""), 5)
        sim = dict(g.mon.diag["ftc_sim"])
        phase = g.mon.diag["ftc_controller"]["phase"]
    finally:
        codes = g.close()
    assert set(codes.values()) == {0} and "Traceback" not in g.logs(), g.logs()
    return sim, phase
