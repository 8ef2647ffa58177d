"""The README's campaign table from committed campaign results.

    .venv/bin/python tools/campaign_table.py --keep DIR [DIR ...]   # from ftc_campaign outputs
    .venv/bin/python tools/campaign_table.py                         # from docs/campaign-results

``--keep`` copies each DIR's summary.md and a compact copy of its records
(docs/campaign-results/robustness-seed<S>.{md,jsonl}); then the table between the README's
campaign markers is rewritten from those files (tests/test_docs.py fails while they differ).
"""

from __future__ import annotations

import argparse
import json
import pathlib
import re
import shutil

from ftc_core.campaign.summary import by_variation, wilson

ROOT = pathlib.Path(__file__).resolve().parent.parent
RESULTS = ROOT / "docs" / "campaign-results"
README = ROOT / "README.md"
BLOCK = re.compile(r"(<!-- campaign:begin -->\n).*?(<!-- campaign:end -->)", re.S)
FIELDS = ("variation", "index", "outcome", "cause", "converged")


def keep(out_dir: pathlib.Path) -> None:
    seed = int(re.search(r", seed (\d+),", (out_dir / "summary.md").read_text()).group(1))
    RESULTS.mkdir(parents=True, exist_ok=True)
    shutil.copy(out_dir / "summary.md", RESULTS / f"robustness-seed{seed}.md")
    with open(out_dir / "results.jsonl") as src, \
            open(RESULTS / f"robustness-seed{seed}.jsonl", "w") as dst:
        for line in src:
            r = json.loads(line)
            rec = {k: r.get(k) for k in FIELDS}
            rec["landed_at"] = (r.get("phase2") or {}).get("landed_at")
            dst.write(json.dumps(rec, sort_keys=True) + "\n")


def seeds() -> dict[int, list[dict]]:
    out = {}
    for f in sorted(RESULTS.glob("robustness-seed*.jsonl")):
        seed = int(re.search(r"seed(\d+)", f.name).group(1))
        out[seed] = [json.loads(line) for line in f.read_text().splitlines() if line]
    return out


def spec_order() -> list[str]:
    """The robustness spec's rows, in its order."""
    import yaml
    spec = yaml.safe_load((ROOT / "config" / "campaigns" / "robustness.yaml").read_text())
    return [v["name"] for v in spec["variations"]]


def table() -> str:
    runs = seeds()
    groups = {s: by_variation(rs, spec_order()) for s, rs in runs.items()}
    names = list(next(iter(groups.values()))) if groups else []
    head = ["row"] + [f"seed {s}: recovered (95 %)" for s in runs] + ["at the t_f sample"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name in names:
        row = [name]
        tf = []
        for s in runs:
            rs = groups[s].get(name, [])
            k, n = sum(r["outcome"] == "recovered" for r in rs), len(rs)
            lo, hi = wilson(k, n)
            row.append(f"{k}/{n} ({100 * lo:.0f}-{100 * hi:.0f} %)")
            tf.append(str(sum(bool(r["converged"]) for r in rs)))
        row.append(" / ".join(tf))
        lines.append("| " + " | ".join(row) + " |")
    files = ", ".join(f"`docs/campaign-results/robustness-seed{s}.md`" for s in runs)
    return "\n".join(lines) + f"\n\nPer seed, every outcome and its cause: {files}."


def render(text: str) -> str:
    return BLOCK.sub(lambda m: m.group(1) + table() + "\n" + m.group(2), text)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--keep", nargs="*", default=[], type=pathlib.Path)
    for d in ap.parse_args().keep:
        keep(d)
    README.write_text(render(README.read_text()))
