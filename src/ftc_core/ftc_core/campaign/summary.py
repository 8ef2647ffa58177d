"""``DIR/summary.md`` and its figures, from the records of ``results.jsonl`` alone."""

from __future__ import annotations

import collections
import math
import os
from typing import Iterable

import numpy as np

from .outcome import OUTCOMES

Z95 = 1.959963984540054


def wilson(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """95 % Wilson score interval of a rate k/n (sound at k = 0 or k = n, unlike k/n +- ...)."""
    if n == 0:
        return (0.0, 1.0)
    ph = k / n
    den = 1 + z * z / n
    center = (ph + z * z / (2 * n)) / den
    half = z * math.sqrt(ph * (1 - ph) / n + z * z / (4 * n * n)) / den
    return (max(0.0, center - half), min(1.0, center + half))


def _fmt(xs: list[float], fn, spec: str = "{:.1e}") -> str:
    return spec.format(fn(xs)) if xs else "-"


def by_variation(records: Iterable[dict], order: Iterable[str] = ()) -> dict[str, list[dict]]:
    """Records per variation, in the spec's order (``order``), then any others by name."""
    rank = {name: i for i, name in enumerate(order)}
    out: dict[str, list[dict]] = {}
    for r in sorted(records, key=lambda r: (rank.get(r["variation"], len(rank)),
                                            r["variation"], r["index"])):
        out.setdefault(r["variation"], []).append(r)
    return out


def rate_table(groups: dict[str, list[dict]]) -> str:
    """Markdown: per variation, recovered with its 95 % interval, the other outcomes, errors."""
    shown = [o for o in OUTCOMES[1:] if any(r["outcome"] == o for rs in groups.values()
                                             for r in rs)]
    head = ["variation", "n", "recovered", "95 % interval"] + shown + [
        "at the t_f sample", "landed p50 [s]", "abs(qB-qB^d) p50 / max [rad]",
        "abs(qdot_B) max [rad/s]", "delay p50 / max [ms]"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, rs in groups.items():
        n = len(rs)
        k = sum(r["outcome"] == "recovered" for r in rs)
        lo, hi = wilson(k, n)
        eq = [r["errors"]["qB"] for r in rs if r.get("errors")]
        ew = [r["errors"]["qB_dot"] for r in rs if r.get("errors")]
        dl = [r["fault"]["detection_delay"] * 1e3 for r in rs
              if r.get("fault") and r["fault"].get("detection_delay") is not None]
        row = [name, str(n), f"{k} ({100 * k / n:.0f} %)", f"{100 * lo:.0f}-{100 * hi:.0f} %"]
        row += [str(sum(r["outcome"] == o for r in rs)) for o in shown]
        landed = [r["phase2"]["landed_at"] for r in rs if r["outcome"] == "recovered"
                  and (r.get("phase2") or {}).get("landed_at") is not None]
        row += [str(sum(bool(r.get("converged")) for r in rs)),
                _fmt(landed, np.median, "{:.1f}")]
        row += [f"{_fmt(eq, np.median)} / {_fmt(eq, max)}", _fmt(ew, max),
                f"{_fmt(dl, np.median, '{:.0f}')} / {_fmt(dl, max, '{:.0f}')}"]
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)


def causes(records: Iterable[dict]) -> list[tuple[int, str, str, list[str]]]:
    """(count, outcome, cause, variations) of every run not recovered, most frequent first."""
    c: dict[tuple[str, str], list[str]] = collections.defaultdict(list)
    for r in records:
        if r["outcome"] not in ("recovered", "nominal"):
            c[(r["outcome"], r["cause"])].append(r["variation"])
    rows = [(len(v), o, cause, sorted(set(v))) for (o, cause), v in c.items()]
    return sorted(rows, key=lambda x: (-x[0], x[1], x[2]))


def varied_parameters(records: list[dict]) -> dict[str, list[int | None]]:
    """Parameters whose drawn values differ between records: name -> elements that vary
    ([None] for a scalar)."""
    values: dict[str, list] = collections.defaultdict(list)
    for r in records:
        for k, v in r["overrides"].items():
            values[k].append(v)
    out: dict[str, list[int | None]] = {}
    for k, vs in values.items():
        nums = [v for v in vs if isinstance(v, (int, float)) and not isinstance(v, bool)]
        if len(nums) == len(vs) and len(set(nums)) > 1:
            out[k] = [None]
        elif all(isinstance(v, list) for v in vs) and len({len(v) for v in vs}) == 1:
            arr = np.array(vs, dtype=float)
            cols = [j for j in range(arr.shape[1]) if np.ptp(arr[:, j]) > 0]
            if cols:
                out[k] = cols
    return out


def write_figures(out_dir: str, groups: dict[str, list[dict]]) -> list[str]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    names = list(groups)
    # recovery rate per variation with its interval
    fig, ax = plt.subplots(figsize=(max(5, 1.2 * len(names)), 3.5))
    ks = [sum(r["outcome"] == "recovered" for r in groups[n]) for n in names]
    ns = [len(groups[n]) for n in names]
    rates = [k / n for k, n in zip(ks, ns)]
    ci = [wilson(k, n) for k, n in zip(ks, ns)]
    ax.bar(names, rates, color="tab:green", alpha=0.7)
    ax.errorbar(names, rates, yerr=[[max(0.0, r - lo) for r, (lo, _) in zip(rates, ci)],
                                    [max(0.0, hi - r) for r, (_, hi) in zip(rates, ci)]],
                fmt="none", ecolor="k", capsize=4)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("recovered (95 % interval)")
    ax.tick_params(axis="x", rotation=30)
    fig.tight_layout()
    fig.savefig(os.path.join(out_dir, "rates.png"), dpi=110)
    plt.close(fig)
    written.append("rates.png")
    # final error distributions
    fig, axs = plt.subplots(1, 3, figsize=(12, 3.5))
    for ax, key, goal, label in ((axs[0], "qB", 2e-3, "|qB - qB^d| at t_f [rad]"),
                                 (axs[1], "qB_dot", 5e-5, "|qdot_B| at t_f [rad/s]"),
                                 (axs[2], "p_mm", 0.5, "||p - p^d|| at t_f [mm]")):
        for j, n in enumerate(names):
            ys = [max(r["errors"][key], 1e-16) for r in groups[n] if r.get("errors")]
            ax.scatter(np.full(len(ys), j) + np.linspace(-0.2, 0.2, len(ys)), ys, s=10)
        ax.axhline(goal, color="r", ls="--", lw=1, label="goal")
        ax.set_yscale("log")
        ax.set_xticks(range(len(names)), names, rotation=30, ha="right")
        ax.set_title(label, fontsize=9)
    axs[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(os.path.join(out_dir, "errors.png"), dpi=110)
    plt.close(fig)
    written.append("errors.png")
    # final |qB - qB^d| against each varied parameter
    records = [r for rs in groups.values() for r in rs]
    colours = {"recovered": "tab:green", "failed to converge": "tab:red",
               "not recoverable": "tab:gray", "false detection": "tab:purple",
               "not detected": "tab:orange", "crashed": "k", "nominal": "tab:blue"}
    for name, cols in varied_parameters(records).items():
        cols = cols[:6]
        fig, axs = plt.subplots(1, len(cols), figsize=(3.6 * len(cols), 3.2), squeeze=False)
        for ax, j in zip(axs[0], cols):
            for outcome, colour in colours.items():
                pts = [(r["overrides"][name] if j is None else r["overrides"][name][j],
                        max(r["errors"]["qB"], 1e-16)) for r in records
                       if name in r["overrides"] and r.get("errors") and r["outcome"] == outcome]
                if pts:
                    x, y = zip(*pts)
                    ax.scatter(x, y, s=10, color=colour, label=outcome)
            ax.axhline(2e-3, color="r", ls="--", lw=1)
            ax.set_yscale("log")
            ax.set_xlabel(name if j is None else f"{name}[{j}]", fontsize=8)
        axs[0][0].set_ylabel("|qB - qB^d| at t_f [rad]")
        axs[0][0].legend(fontsize=7)
        fig.tight_layout()
        fname = f"vs_{name.replace('.', '_')}.png"
        fig.savefig(os.path.join(out_dir, fname), dpi=110)
        plt.close(fig)
        written.append(fname)
    return written


def write_summary(out_dir: str, spec, records: list[dict], figures: bool = True) -> str:
    groups = by_variation(records, [v.name for v in spec.variations])
    lines = [f"# Campaign `{os.path.basename(spec.path)}`", "",
             f"base `{spec.base}`, seed {spec.seed}, {len(records)} scenarios, "
             f"{sum(r['wall_s'] for r in records):.0f} s of scenario time; "
             "recovered: parked over the last 3 s on the plant's true state (at every "
             "sample |qB - qB^d| <= 2e-3 rad, |qA - qA^d| <= 1e-4 rad, ||p - p^d|| <= "
             "0.5 mm; rms |qdot_B| <= 5e-5 rad/s); 'at the t_f sample': the same goals "
             "at t_f alone (|qdot_B| at that sample), the paper's test; errors at t_f.", "",
             rate_table(groups), "", "## Why not recovered", ""]
    rows = causes(records)
    if rows:
        lines += ["| count | outcome | cause | variations |", "|---|---|---|---|"]
        lines += [f"| {n} | {o} | {c or '-'} | {', '.join(v)} |" for n, o, c, v in rows]
    else:
        lines.append("every scenario recovered")
    if figures:
        names = write_figures(out_dir, groups)
        lines += ["", "## Figures", ""] + [f"![{n}]({n})" for n in names]
    text = "\n".join(lines) + "\n"
    with open(os.path.join(out_dir, "summary.md"), "w", encoding="utf-8") as fh:
        fh.write(text)
    return text
