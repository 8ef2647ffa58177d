"""Real-time settings for a node process, off by default: ``FTC_RT`` names the ones to apply.

``FTC_RT=fifo[:PRIO],gc,mlock,cpu:N,latency[:US]`` (any subset, comma separated):

* ``fifo`` -- ``SCHED_FIFO`` at PRIO (default 50) on every thread of the process: the kernel
  runs the node before every normal process when it wakes (needs root or CAP_SYS_NICE / an
  rtprio limit);
* ``gc`` -- ``gc.freeze()`` then ``gc.disable()``: no collection pause inside the loop (the
  objects alive at start are never scanned again; cyclic garbage made later is not freed);
* ``mlock`` -- ``mlockall(MCL_CURRENT | MCL_FUTURE)``: no page fault on a page swapped out;
* ``cpu:N`` -- pin the process (every thread) to CPU N (``sched_setaffinity``);
* ``latency[:US]`` -- hold ``/dev/cpu_dma_latency`` at US microseconds (default 0) while the
  process lives, as cyclictest does: the kernel's idle governor then keeps every CPU out of
  idle states slower to leave than that (US = 0: it polls instead of halting, e.g. the
  ``haltpoll`` governor of a KVM / Firecracker guest, which halts the vCPU and leaves a
  wake-up to the host).  Machine-wide while held, and idle CPUs then spin: for a dedicated
  machine (needs root).

What each one did (or why it could not) is returned as text for the node's log and
/diagnostics; a setting the machine refuses is reported, never fatal.
"""

from __future__ import annotations

import ctypes
import gc
import os

MCL_CURRENT, MCL_FUTURE = 1, 2
CPU_DMA_LATENCY = "/dev/cpu_dma_latency"
# the open request (PM QoS holds it while the file is open: closed, it is withdrawn)
_latency_fd: int | None = None


def parse(spec: str) -> dict[str, int | None]:
    """'fifo:80,gc' -> {'fifo': 80, 'gc': None}; raises ValueError naming a bad item."""
    out: dict[str, int | None] = {}
    for item in (s.strip() for s in spec.split(",")):
        if not item:
            continue
        name, _, arg = item.partition(":")
        if name not in ("fifo", "gc", "mlock", "cpu", "latency"):
            raise ValueError(f"FTC_RT: unknown setting {name!r} (fifo[:PRIO], gc, mlock, "
                             "cpu:N, latency[:US])")
        if name == "cpu" and not arg:
            raise ValueError("FTC_RT: cpu needs a CPU number, cpu:N")
        try:
            out[name] = int(arg) if arg else None
        except ValueError:
            raise ValueError(f"FTC_RT: {item!r}: {arg!r} is not an integer") from None
    return out


def _threads() -> list[int]:
    """Every thread of this process: the middleware's receive and event threads were made
    at rclpy.init, before the settings are applied, and a policy or an affinity is per
    thread (only threads made later inherit the caller's)."""
    return [int(t) for t in os.listdir("/proc/self/task")]


def apply(spec: str | None = None) -> list[str]:
    """Apply FTC_RT (or ``spec``); one line per setting saying what happened."""
    spec = os.environ.get("FTC_RT", "") if spec is None else spec
    done = []
    for name, arg in parse(spec).items():
        try:
            if name == "fifo":
                prio = 50 if arg is None else arg
                tids = _threads()
                for tid in tids:
                    os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(prio))
                done.append(f"SCHED_FIFO priority {prio} on {len(tids)} threads")
            elif name == "gc":
                gc.collect()
                gc.freeze()
                gc.disable()
                done.append(f"gc frozen ({gc.get_freeze_count()} objects) and disabled")
            elif name == "mlock":
                libc = ctypes.CDLL("libc.so.6", use_errno=True)
                if libc.mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
                    raise OSError(ctypes.get_errno(), os.strerror(ctypes.get_errno()))
                done.append("memory locked (mlockall)")
            elif name == "latency":
                done.append(hold_latency(0 if arg is None else arg))
            else:
                tids = _threads()
                for tid in tids:
                    os.sched_setaffinity(tid, {arg})
                done.append(f"pinned to CPU {arg} ({len(tids)} threads)")
        except (OSError, ValueError) as exc:
            done.append(f"{name}: not applied ({exc})")
    return done


def hold_latency(us: int, path: str = CPU_DMA_LATENCY) -> str:
    """Ask PM QoS for a CPU wake-up latency of at most ``us`` for the rest of the process."""
    global _latency_fd
    if us < 0:
        raise ValueError("must be >= 0 microseconds")
    fd = os.open(path, os.O_WRONLY)
    try:
        os.write(fd, int(us).to_bytes(4, "little", signed=True))
    except OSError:
        os.close(fd)
        raise
    if _latency_fd is not None:
        os.close(_latency_fd)
    _latency_fd = fd
    return f"{path} held at {us} us (idle CPUs poll, machine-wide, while this process lives)"


def release_latency() -> bool:
    """Withdraw the request :func:`hold_latency` made (True if one was held)."""
    global _latency_fd
    if _latency_fd is None:
        return False
    os.close(_latency_fd)
    _latency_fd = None
    return True
