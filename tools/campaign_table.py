"""The campaign tables of the README and docs/results.md from committed campaign results.

    .venv/bin/python tools/campaign_table.py --keep DIR [DIR ...]   # from ftc_campaign outputs
    .venv/bin/python tools/campaign_table.py                         # from docs/campaign-results

``--keep`` copies each DIR's summary.md and a compact copy of its records
(docs/campaign-results/<spec>-seed<S>.{md,jsonl}, <spec> the spec file's name); then the
robustness table between the README's campaign markers and the other specs' table between
docs/results.md's arms markers are rewritten from those files (tests/test_docs.py fails
while they differ).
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
RESULTS_MD = ROOT / "docs" / "results.md"
BLOCK = re.compile(r"(<!-- campaign:begin -->\n).*?(<!-- campaign:end -->)", re.S)
ARMS_BLOCK = re.compile(r"(<!-- arms:begin -->\n).*?(<!-- arms:end -->)", re.S)
OTHER_SPECS = ("ur5", "ur10", "panda", "periods")
FIELDS = ("variation", "index", "outcome", "cause", "converged")


def keep(out_dir: pathlib.Path) -> None:
    summary = (out_dir / "summary.md").read_text()
    seed = int(re.search(r", seed (\d+),", summary).group(1))
    stem = re.search(r"^# Campaign `([^`]+)\.yaml`", summary, re.M).group(1)
    # the base as the repository names it, not where the campaign ran
    summary = re.sub(r"base `[^`]*/config/([^`]+)`", r"base `config/\1`", summary)
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / f"{stem}-seed{seed}.md").write_text(summary)
    with open(out_dir / "results.jsonl") as src, \
            open(RESULTS / f"{stem}-seed{seed}.jsonl", "w") as dst:
        for line in src:
            r = json.loads(line)
            rec = {k: r.get(k) for k in FIELDS}
            rec["landed_at"] = (r.get("phase2") or {}).get("landed_at")
            dst.write(json.dumps(rec, sort_keys=True) + "\n")


def seeds(stem: str = "robustness") -> dict[int, list[dict]]:
    out = {}
    for f in sorted(RESULTS.glob(f"{stem}-seed*.jsonl")):
        seed = int(re.search(r"seed(\d+)", f.name).group(1))
        out[seed] = [json.loads(line) for line in f.read_text().splitlines() if line]
    return out


def spec_order(stem: str = "robustness") -> list[str]:
    """A spec's rows, in its order."""
    import yaml
    spec = yaml.safe_load((ROOT / "config" / "campaigns" / f"{stem}.yaml").read_text())
    return [v["name"] for v in spec["variations"]]


def _cell(rs: list[dict]) -> str:
    k, n = sum(r["outcome"] == "recovered" for r in rs), len(rs)
    lo, hi = wilson(k, n)
    return f"{k}/{n} ({100 * lo:.0f}-{100 * hi:.0f} %)"


def _landed_p50(rs: list[dict]) -> str:
    import statistics
    t = [r["landed_at"] for r in rs if r["outcome"] == "recovered" and r.get("landed_at")]
    return f"{statistics.median(t):.1f}" if t else "-"


def arms_table() -> str:
    """The other specs' rows: one line a row, its seeds side by side."""
    lines = ["| spec | row | recovered (95 %), by seed | at the t_f sample | landed p50 [s] |",
             "|---|---|---|---|---|"]
    files = []
    for stem in OTHER_SPECS:
        runs = seeds(stem)
        if not runs:
            continue
        files += [f"`docs/campaign-results/{stem}-seed{s}.md`" for s in runs]
        groups = {s: by_variation(rs, spec_order(stem)) for s, rs in runs.items()}
        for name in spec_order(stem):
            per = [groups[s].get(name, []) for s in runs]
            cells = "; ".join(f"seed {s}: {_cell(rs)}" for s, rs in zip(runs, per))
            tf = " / ".join(str(sum(bool(r["converged"]) for r in rs)) for rs in per)
            landed = " / ".join(_landed_p50(rs) for rs in per)
            lines.append(f"| {stem} | {name} | {cells} | {tf} | {landed} |")
    return "\n".join(lines) + (f"\n\nEvery outcome and its cause: {', '.join(files)}."
                               if files else "")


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
            row.append(_cell(rs))
            tf.append(str(sum(bool(r["converged"]) for r in rs)))
        row.append(" / ".join(tf))
        lines.append("| " + " | ".join(row) + " |")
    files = ", ".join(f"`docs/campaign-results/robustness-seed{s}.md`" for s in runs)
    return "\n".join(lines) + f"\n\nPer seed, every outcome and its cause: {files}."


def render(text: str) -> str:
    return BLOCK.sub(lambda m: m.group(1) + table() + "\n" + m.group(2), text)


def render_results(text: str) -> str:
    return ARMS_BLOCK.sub(lambda m: m.group(1) + arms_table() + "\n" + m.group(2), text)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--keep", nargs="*", default=[], type=pathlib.Path)
    for d in ap.parse_args().keep:
        keep(d)
    README.write_text(render(README.read_text()))
    RESULTS_MD.write_text(render_results(RESULTS_MD.read_text()))
