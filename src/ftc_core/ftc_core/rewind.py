"""A deterministic object whose last call can be taken back.

The two-hop lockstep answers state k before the supervisor's verdict on it; when that verdict
reports a new failure, the controller must answer state k again as if it had known the
failure first (what the offline runner does).  Its step has already changed its state
(filters, observers, the integral action, the law), so the step is taken back: the object
is restored from a checkpoint and the calls recorded since are replayed, all but the last.
Replaying the same inputs through deterministic code gives the same state, bit for bit.

A deep copy of a controller costs 0.3-0.9 ms (paper scenario; its logs are AppendLogs,
copied as lists), two to five control steps of work, so a checkpoint is taken every
``checkpoint_every`` calls, not every step, and taking a step back replays at most that many
calls (once per failure).  ``checkpoint_every=None`` records nothing (a realtime controller, which never
takes a step back, pays no copy).
"""

from __future__ import annotations

import copy
from typing import Any, Generic, TypeVar

import numpy as np

T = TypeVar("T")


class AppendLog(list):
    """A list of immutable entries (tuples of numbers): a deep copy copies the list, not the
    entries, which deepcopy would walk one by one -- a controller's checkpoint in phase 2
    spent 0.7 ms of its 1.7 ms on 190 such (t, q, w, at_rest) tuples."""

    def __deepcopy__(self, memo: dict) -> "AppendLog":
        return type(self)(self)


def _frozen(a: Any) -> Any:
    # the object may keep a reference to an input array (the last measurement): the call and
    # its replay must see the values of the call, not what the caller's buffer holds later
    return a.copy() if isinstance(a, np.ndarray) else a


class Rewindable(Generic[T]):
    """Wraps ``obj``; :meth:`call` runs and records a method call, :meth:`undo` takes the
    last one back.  ``obj`` must be deterministic and deep-copyable (a Robot is shared by
    the copies: it is the model, its data buffer is scratch)."""

    def __init__(self, obj: T, checkpoint_every: int | None = 50) -> None:
        if checkpoint_every is not None and checkpoint_every < 1:
            raise ValueError("checkpoint_every must be >= 1 (or None: no undo)")
        self.every = checkpoint_every
        self._obj = obj
        self._checkpoint = copy.deepcopy(obj) if checkpoint_every is not None else None
        self._calls: list[tuple[str, tuple]] = []

    @property
    def obj(self) -> T:
        return self._obj

    def call(self, method: str, *args: Any) -> Any:
        if self.every is None:
            return getattr(self._obj, method)(*args)
        if len(self._calls) >= self.every:
            self._checkpoint = copy.deepcopy(self._obj)
            self._calls.clear()
        frozen = tuple(_frozen(a) for a in args)
        self._calls.append((method, frozen))
        return getattr(self._obj, method)(*frozen)

    @property
    def last_call(self) -> tuple[str, tuple] | None:
        return self._calls[-1] if self._calls else None

    def undo(self) -> tuple[str, tuple]:
        """Take the last call back (only the last: one step, since the last checkpoint);
        returns it.  The wrapped object is replaced: read it again from :attr:`obj`."""
        if not self._calls:
            raise RuntimeError("nothing to undo since the last checkpoint")
        last = self._calls.pop()
        obj = copy.deepcopy(self._checkpoint)
        for method, args in self._calls:
            getattr(obj, method)(*args)
        self._obj = obj
        return last
