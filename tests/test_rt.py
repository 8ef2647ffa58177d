"""FTC_RT: real-time settings for node processes, off by default."""

from __future__ import annotations

import gc
import os
import subprocess

import pytest

from ftc_ros import rt


def test_parse_names_each_setting_and_refuses_unknown_ones():
    assert rt.parse("fifo:80, gc,mlock,cpu:1") == {"fifo": 80, "gc": None, "mlock": None,
                                                   "cpu": 1}
    assert rt.parse("") == {}
    for bad, why in (("turbo", "unknown setting 'turbo'"), ("cpu", "cpu needs a CPU number"),
                     ("fifo:high", "is not an integer")):
        with pytest.raises(ValueError, match=why):
            rt.parse(bad)


def _in_child(code: str) -> subprocess.CompletedProcess:
    """Run ``code`` in a child Python (FTC_RT unset), so this process keeps its scheduler,
    GC, memory and PM QoS requests."""
    return subprocess.run([os.sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=60, env={**os.environ, "FTC_RT": ""})


def test_apply_reports_what_it_did_in_a_child_process():
    """In a child, so the test process keeps its scheduler, GC and memory."""
    # a thread started before (as rclpy.init starts the middleware's) is pinned too
    code = ("import gc, os, threading; from ftc_ros import rt; "
            "ev = threading.Event(); th = threading.Thread(target=ev.wait); th.start(); "
            "print('|'.join(rt.apply('gc,cpu:0'))); "
            "print(gc.isenabled(), sorted(os.sched_getaffinity(0)), "
            "sorted(os.sched_getaffinity(th.native_id))); ev.set()")
    out = _in_child(code)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.strip().splitlines()
    assert "gc frozen" in lines[0] and "pinned to CPU 0" in lines[0]
    assert lines[1] == "False [0] [0]"
    assert gc.isenabled()


def test_latency_holds_cpu_dma_latency_while_the_process_lives():
    """In a child: the request is read back as the machine's current limit while held (the
    file reads the aggregate of all requests), or refused with a reason where not allowed."""
    code = ("import os; from ftc_ros import rt\n"
            "def limit():\n"
            "    fd = os.open(rt.CPU_DMA_LATENCY, os.O_RDONLY)\n"
            "    try: return int.from_bytes(os.read(fd, 4), 'little', signed=True)\n"
            "    finally: os.close(fd)\n"
            "before = limit(); print(rt.apply('latency')[0]); print(limit())\n"
            "print(rt.release_latency(), limit() == before, rt.release_latency())")
    out = _in_child(code)
    if not os.access(rt.CPU_DMA_LATENCY, os.W_OK):
        assert "latency: not applied" in out.stdout, out.stdout + out.stderr
        return
    assert out.returncode == 0, out.stderr
    line, value, released = out.stdout.strip().splitlines()
    assert "held at 0 us" in line and value == "0"
    # withdrawn: the limit is what it was before (and a second release has nothing to do)
    assert released == "True True False"
    with pytest.raises(ValueError, match="is not an integer"):
        rt.parse("latency:low")
    assert rt.parse("latency:20") == {"latency": 20}


def test_a_bad_ftc_rt_stops_a_node_with_exit_2(tmp_path):
    from ftc_ros.procs import executable, ros_args, ros_env
    from ros_graph import CONFIG, fresh_domain_id
    env = {**ros_env(fresh_domain_id()), "FTC_RT": "turbo"}
    res = subprocess.run([executable("ftc_supervisor_node")] + ros_args(CONFIG, {}),
                         env=env, capture_output=True, text=True, timeout=60)
    assert res.returncode == 2 and "unknown setting 'turbo'" in res.stderr
    assert "Traceback" not in res.stderr
