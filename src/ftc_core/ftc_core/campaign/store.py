"""``DIR/results.jsonl``: one record a line, written as each scenario finishes.

A line is flushed and synced before the next scenario is counted done, so a killed campaign
loses only what was running; a torn last line (the kill came mid-write) is dropped on resume.
"""

from __future__ import annotations

import json
import os

from .spec import Scenario

Key = tuple[str, int]


class ResumeError(ValueError):
    """DIR holds results that are not this spec's."""


class ResultStore:
    def __init__(self, out_dir: str) -> None:
        os.makedirs(out_dir, exist_ok=True)
        self.path = os.path.join(out_dir, "results.jsonl")

    def load(self) -> dict[Key, dict]:
        """The records already written; a torn line is cut off the file."""
        if not os.path.exists(self.path):
            return {}
        done: dict[Key, dict] = {}
        good_bytes = 0
        with open(self.path, "rb") as fh:
            for raw in fh:
                try:
                    rec = json.loads(raw)
                    key = (rec["variation"], int(rec["index"]))
                except (ValueError, KeyError, TypeError):
                    break
                if not raw.endswith(b"\n"):
                    break
                done[key] = rec
                good_bytes += len(raw)
        if good_bytes != os.path.getsize(self.path):
            with open(self.path, "r+b") as fh:
                fh.truncate(good_bytes)
        return done

    def append(self, rec: dict) -> None:
        line = json.dumps(rec, sort_keys=True, allow_nan=True) + "\n"
        with open(self.path, "a", encoding="utf-8") as fh:
            fh.write(line)
            fh.flush()
            os.fsync(fh.fileno())


def pending(scenarios: list[Scenario], done: dict[Key, dict]) -> list[Scenario]:
    """The scenarios still to run; refuses a DIR written by another spec or seed."""
    by_key = {s.key: s for s in scenarios}
    for key, rec in done.items():
        sc = by_key.get(key)
        if sc is None:
            raise ResumeError(f"results.jsonl holds {key[0]!r} index {key[1]}, which this spec "
                              "does not draw: use another --out for another spec")
        if json.loads(json.dumps(sc.overrides)) != rec["overrides"]:
            raise ResumeError(f"results.jsonl drew other values for {key[0]!r} index {key[1]} "
                              "(another seed, base or spec): use another --out")
    return [s for s in scenarios if s.key not in done]
