"""A timer that ends the process with a given exit code without needing the GIL.

Why: rclpy's ``Node.destroy_node`` can hang after a clean stop (in any of the nodes),
inside its C++ ``destroy_when_not_in_use`` -- which holds the GIL,
so a ``threading.Timer`` that would end the process never runs (the stack dumps showed it
still waiting).  A POSIX timer with ``SIGEV_THREAD`` makes glibc start a native thread that
calls ``_exit(code)`` when it expires: no Python, no GIL.  ``faulthandler`` (also GIL-free)
dumps every thread's stack to stderr just before, so the log says what hung.

``_exit`` is called as ``void (*)(union sigval)``: a union of an int and a pointer is passed
in the first integer register on x86-64 and aarch64, which is where ``_exit`` reads its int.
Elsewhere (or if libc lacks ``timer_create``) this falls back to a Python thread, which ends
a hang that releases the GIL only.
"""

from __future__ import annotations

import ctypes
import faulthandler
import os
import platform
import sys
import threading

SIGEV_THREAD = 2
CLOCK_MONOTONIC = 1
# how long before the exit the stacks are dumped [s]
DUMP_LEAD_S = 0.5


class _Sigval(ctypes.Union):
    _fields_ = [("sival_int", ctypes.c_int), ("sival_ptr", ctypes.c_void_p)]


class _Sigevent(ctypes.Structure):
    # glibc, 64-bit: sigval, signo, notify, then a 48-byte union whose _sigev_thread member
    # is {function, attributes}; 64 bytes in all
    _fields_ = [("sigev_value", _Sigval), ("sigev_signo", ctypes.c_int),
                ("sigev_notify", ctypes.c_int), ("sigev_notify_function", ctypes.c_void_p),
                ("sigev_notify_attributes", ctypes.c_void_p), ("_pad", ctypes.c_byte * 32)]


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


class _Itimerspec(ctypes.Structure):
    _fields_ = [("it_interval", _Timespec), ("it_value", _Timespec)]


def native_supported() -> bool:
    return (sys.platform.startswith("linux") and ctypes.sizeof(ctypes.c_void_p) == 8
            and platform.machine() in ("x86_64", "aarch64", "AMD64", "arm64"))


class ExitTimer:
    """``start()`` arms it, ``cancel()`` disarms it; expired, it dumps the stacks to stderr
    and ends the process with ``code``.  ``native`` says whether a GIL-holding hang is
    covered."""

    def __init__(self, seconds: float, code: int):
        self.seconds = float(seconds)
        self.code = int(code)
        self.native = False
        self._timer_id: ctypes.c_void_p | None = None
        self._thread: threading.Timer | None = None
        self._libc = None

    def start(self) -> "ExitTimer":
        sys.stdout.flush()
        sys.stderr.flush()
        faulthandler.dump_traceback_later(max(0.05, self.seconds - DUMP_LEAD_S), exit=False)
        if native_supported():
            try:
                self._start_native()
                self.native = True
                return self
            except (OSError, AttributeError):
                pass
        self._thread = threading.Timer(self.seconds, os._exit, args=(self.code,))
        self._thread.daemon = True
        self._thread.start()
        return self

    def _start_native(self) -> None:
        libc = ctypes.CDLL(None, use_errno=True)
        ev = _Sigevent()
        ev.sigev_value.sival_int = self.code
        ev.sigev_notify = SIGEV_THREAD
        ev.sigev_notify_function = ctypes.cast(libc._exit, ctypes.c_void_p).value
        tid = ctypes.c_void_p()
        if libc.timer_create(CLOCK_MONOTONIC, ctypes.byref(ev), ctypes.byref(tid)) != 0:
            raise OSError(ctypes.get_errno(), "timer_create")
        spec = _Itimerspec()
        spec.it_value.tv_sec = int(self.seconds)
        spec.it_value.tv_nsec = int(round((self.seconds % 1.0) * 1e9))
        if libc.timer_settime(tid, 0, ctypes.byref(spec), None) != 0:
            err = ctypes.get_errno()
            libc.timer_delete(tid)
            raise OSError(err, "timer_settime")
        self._libc, self._timer_id = libc, tid

    def cancel(self) -> None:
        faulthandler.cancel_dump_traceback_later()
        if self._timer_id is not None:
            self._libc.timer_delete(self._timer_id)
            self._timer_id = None
        if self._thread is not None:
            self._thread.cancel()
            self._thread = None
