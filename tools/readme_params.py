"""Rewrite docs/parameters.md's table from ftc_core.params.SPECS:
``.venv/bin/python tools/readme_params.py`` (tests/test_docs.py fails while they differ)."""

from __future__ import annotations

import pathlib
import re

from ftc_core.params import markdown_table

README = pathlib.Path(__file__).resolve().parent.parent / "docs" / "parameters.md"
BLOCK = re.compile(r"(<!-- params:begin -->\n).*?(<!-- params:end -->)", re.S)


def render(text: str) -> str:
    return BLOCK.sub(lambda m: m.group(1) + markdown_table() + "\n" + m.group(2), text)


if __name__ == "__main__":
    README.write_text(render(README.read_text()))
