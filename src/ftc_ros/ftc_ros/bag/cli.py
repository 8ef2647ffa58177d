"""What the bag CLIs share."""

from __future__ import annotations

import sys


def _fail(prog: str, msg: str, code: int = 2) -> int:
    print(f"{prog}: error: {msg}", file=sys.stderr)
    return code
