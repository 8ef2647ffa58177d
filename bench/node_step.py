"""Each node's own work per lockstep step, in process: its callbacks fed the paper run's
messages (no DDS delivery, no other node), side by side with the ftc_core calls they make.

Each message goes through the node's subscription callback (the publisher guard, then the
handler), as the executor would call it.  One node per child process (its own domain, so
nothing matches): the sim answers commands
and verdicts (its plant steps, its state goes out), the supervisor judges states with their
commands, the controller answers states and verdicts (and re-plans once).  The main
thread's CPU per step (``time.thread_time``: the DDS threads left out) of the callbacks is
printed next to the core's own per-step calls timed in the same process on the same inputs
(the plant step; the observer and isolator; the controller step), so the difference is what
the adapter costs: message mapping, the publisher guard, bookkeeping, the publish itself.

``sim.record``: the sim with the recorder composed into its process (its own messages and
the ones it takes written to the bag; the ones it does not take subscribed, idle here).

Usage: python bench/node_step.py [--steps 3500] [--repeat 3]
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
CONFIG = os.path.join(HERE, "..", "config", "paper_puma600.yaml")


def _messages(steps: int):
    """The paper run's states, commands and verdicts (the offline runner's)."""
    from ftc_core.params import load
    from ftc_core.scenario import run_offline
    p = load(CONFIG).updated({"scenario.t_final": steps * 0.01})
    out = run_offline(p)
    return p, out


def _node(kind: str, steps: int, domain: int, q) -> None:
    import rclpy
    from ftc_ros.dds_env import dds_defaults
    from ftc_ros.mapping import effort_command_to_msg, joint_state_to_msg, verdict_to_msg
    dds_defaults(os.environ)
    p, out = _messages(steps)
    tr, det = out.traj, out.detection
    names = [f"joint_{i}" for i in range(1, 7)]
    h = p["control.period"]
    n = len(tr.t) - 1

    def faults(k):
        return [det] if det is not None and k * h >= det.time - 1e-9 else []

    states = [joint_state_to_msg(tr.t[k], tr.q_measured[k], tr.v_measured[k], tr.tau_applied[k],
                                 names=names, command_step=k - 1 if k else None) for k in range(n)]
    cmds = [effort_command_to_msg(tr.t[k], tr.tau_cmd[k], names=names, faults_known=len(faults(k)))
            for k in range(n)]
    verdicts = [verdict_to_msg(tr.t[k], faults(k), names=names) for k in range(n)]
    record = kind == "sim.record"       # the sim with the recorder composed into it
    if record:
        import tempfile
        from rclpy.serialization import serialize_message
        kind = "sim"
        bag = os.path.join(tempfile.mkdtemp(prefix="ftc_node_step_"), "run.mcap")
        # its subscriptions are raw (the recorder keeps the bytes)
        verdicts, cmds = ([serialize_message(m) for m in ms] for ms in (verdicts, cmds))
    rclpy.init(args=["ftc_" + kind, "--ros-args", "--params-file", CONFIG, "-p",
                     f"scenario.t_final:={steps * h}"]
               + (["-p", f"sim.record:={bag}"] if record else []), domain_id=domain)
    node_cpu = np.zeros(n)
    # per node: its class, then the two topics it is fed each step and their messages
    feeds = {"sim": ("ftc_sim.sim_node", "SimNode", ("/ftc/supervisor/step", verdicts),
                     ("/ftc/effort_command", cmds)),
             "supervisor": ("ftc_supervisor.supervisor_node", "SupervisorNode",
                            ("/joint_states", states), ("/ftc/effort_command", cmds)),
             "controller": ("ftc_controller.controller_node", "ControllerNode",
                            ("/joint_states", states), ("/ftc/supervisor/step", verdicts))}
    module, cls, (topic_a, msgs_a), (topic_b, msgs_b) = feeds[kind]
    try:
        import importlib
        node = getattr(importlib.import_module(module), cls)()
        if kind == "sim":
            node.started = node.start_acked = True      # the start handshake is not timed
            node.t_wall0 = time.monotonic()
        elif kind == "supervisor":
            node._request_replan = lambda: None       # no controller to call
        cb = {s_.topic_name: s_.callback for s_ in node.subscriptions}
        on_a, on_b = cb[topic_a], cb[topic_b]
        for k in range(n):
            c = time.thread_time()
            on_a(msgs_a[k])
            on_b(msgs_b[k])
            node_cpu[k] = time.thread_time() - c
        done = {"sim": lambda: node.k == n, "supervisor": lambda: node.next_k == n,
                "controller": lambda: len(node.answers) > 0}[kind]
        assert done(), f"{kind} did not answer every step"
        for other in getattr(node, "companions", ()):
            other.close()
            other.destroy_node()
        node.destroy_node()
    finally:
        rclpy.shutdown()
    core = _core(kind, p, out)
    q.put(("sim.record" if record else kind, node_cpu, core))


def _core(kind: str, p, out) -> np.ndarray:
    """The ftc_core calls of that node alone, per step, on the same inputs."""
    from ftc_core import build
    from ftc_core.detector import judge
    tr, det = out.traj, out.detection
    n = len(tr.t) - 1
    cpu = np.zeros(n)
    if kind == "sim":
        arm = build.simulated_arm(p)
        for k in range(n):
            c = time.thread_time()
            arm.step(tr.tau_cmd[k])
            arm.measure()
            cpu[k] = time.thread_time() - c
    elif kind == "supervisor":
        obs, iso = build.detector(p, build.model_robot(p))
        tau = np.zeros(tr.q.shape[1])
        for k in range(n):
            c = time.thread_time()
            judge(obs, iso, tr.t[k], tr.q_measured[k], tr.v_measured[k], tau)
            cpu[k] = time.thread_time() - c
            tau = tr.tau_cmd[k]
    else:
        ctrl = build.controller(p, build.model_robot(p))
        for k in range(n):
            c = time.thread_time()
            if det is not None and abs(tr.t[k] - det.time) < 1e-9:
                ctrl.on_fault(det.joint, tr.t[k], tr.q_measured[k], tr.v_measured[k], det.mode)
            ctrl.step(tr.t[k], tr.q_measured[k], tr.v_measured[k])
            cpu[k] = time.thread_time() - c
    return cpu


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=3500)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    sys.path.insert(0, os.path.join(HERE, "..", "tests"))
    from ros_graph import fresh_domain_id
    ctx = mp.get_context("spawn")
    best: dict[str, tuple] = {}
    for _ in range(args.repeat):
        for kind in ("sim", "sim.record", "supervisor", "controller"):
            q = ctx.Queue()
            proc = ctx.Process(target=_node, args=(kind, args.steps, fresh_domain_id(), q))
            proc.start()
            _, node_cpu, core = q.get(timeout=600)
            proc.join(60)
            if kind not in best or node_cpu.sum() < best[kind][0].sum():
                best[kind] = (node_cpu, core)
    print(f"per lockstep step, main-thread CPU, best of {args.repeat} (median / mean [us]):")
    for kind, (node_cpu, core) in best.items():
        a, b = node_cpu * 1e6, core * 1e6
        print(f"  {kind:10}: callbacks {np.median(a):6.0f} / {a.mean():6.0f}; ftc_core alone "
              f"{np.median(b):6.0f} / {b.mean():6.0f}; the adapter {np.median(a) - np.median(b):6.0f}"
              f" / {a.mean() - b.mean():6.0f} ({(a.mean() - b.mean()) / a.mean():.0%} of the callbacks)")


if __name__ == "__main__":
    main()
