"""``ftc_campaign``: run a campaign of offline scenarios, on this machine or a Dask cluster.

    ftc_campaign --spec config/campaign.yaml --out out/campaign [--workers N]
                 [--scheduler tcp://HOST:8786] [--params-file F] [--seed S]

Results stream to DIR/results.jsonl as each scenario finishes; the same command on the same
DIR resumes and skips what is done.  DIR/summary.md and its PNGs are written at the end.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import multiprocessing as mp
import os
import shutil
import sys
import time
from typing import Callable, Iterator

from .outcome import record, run_scenario
from .spec import Scenario, SpecError, load_spec
from .store import ResultStore, ResumeError, pending
from .summary import write_summary


def run_local(scenarios: list[Scenario], workers: int) -> Iterator[dict]:
    """Processes on this machine; records as they finish."""
    if workers == 1:
        for sc in scenarios:
            yield run_scenario(sc)
        return
    # spawn: a worker imports ftc afresh instead of inheriting this process's state
    with cf.ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn")) as pool:
        futs = {pool.submit(run_scenario, sc): sc for sc in scenarios}
        try:
            for fut in cf.as_completed(futs):
                try:
                    yield fut.result()
                except cf.process.BrokenProcessPool as exc:
                    # a worker died (out of memory, a signal): that scenario is a crash
                    yield record(futs[fut], 0.0, crash=exc)
        finally:
            for f in futs:
                f.cancel()


def run_dask(scenarios: list[Scenario], address: str) -> Iterator[dict]:
    """A Dask distributed cluster.  The scheduler re-runs the tasks of a worker that dies,
    and a scenario is a pure function of its record, so a re-run gives the same result."""
    from distributed import Client, as_completed

    with Client(address, timeout="30s") as client:
        futs = {client.submit(run_scenario, sc, key=f"ftc-{sc.variation}-{sc.index}",
                              pure=False): sc for sc in scenarios}
        for fut in as_completed(list(futs)):
            try:
                yield fut.result()
            except Exception as exc:  # noqa: BLE001 - e.g. KilledWorker: the task killed
                yield record(futs[fut], 0.0, crash=exc)  # three workers, a finding
            fut.release()


def _progress(total: int, done: int, quiet: bool) -> Callable[[dict], None]:
    if quiet:
        return lambda rec: None
    from tqdm import tqdm
    bar = tqdm(total=total, initial=done, unit="scenario", file=sys.stderr, smoothing=0.1,
               dynamic_ncols=True)
    counts: dict[str, int] = {}

    def tick(rec: dict) -> None:
        counts[rec["outcome"]] = counts.get(rec["outcome"], 0) + 1
        bar.set_postfix_str(", ".join(f"{k} {v}" for k, v in sorted(counts.items())))
        bar.update(1)
        if bar.n >= total:
            bar.close()
    return tick


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="ftc_campaign", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--spec", required=True, help="campaign spec (YAML)")
    ap.add_argument("--out", required=True, help="output directory (rerun on it to resume)")
    ap.add_argument("--params-file", help="base params file (instead of the spec's base)")
    ap.add_argument("--seed", type=int, help="seed (instead of the spec's): other draws")
    ap.add_argument("--workers", type=int, default=0,
                    help="local processes (default: one per core)")
    ap.add_argument("--scheduler", help="Dask scheduler address, e.g. tcp://HOST:8786")
    ap.add_argument("--no-figures", action="store_true", help="summary.md without PNGs")
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    args = ap.parse_args(argv)
    if args.workers < 0:
        ap.error("--workers must be >= 0")
    try:
        spec = load_spec(args.spec, args.params_file, args.seed)
        scenarios = spec.scenarios()
    except SpecError as exc:
        print(f"ftc_campaign: error: {exc}", file=sys.stderr)
        return 2
    store = ResultStore(args.out)
    try:
        done = store.load()
        todo = pending(scenarios, done)
    except ResumeError as exc:
        print(f"ftc_campaign: error: {args.out}: {exc}", file=sys.stderr)
        return 2
    shutil.copyfile(spec.path, os.path.join(args.out, "spec.yaml"))
    where = (f"Dask scheduler {args.scheduler}" if args.scheduler else
             f"{args.workers or os.cpu_count()} local processes")
    print(f"ftc_campaign: {len(scenarios)} scenarios, {len(done)} already in "
          f"{store.path}, {len(todo)} to run on {where}", file=sys.stderr)
    tick = _progress(len(scenarios), len(done), args.quiet)
    t0 = time.perf_counter()
    runner = (run_dask(todo, args.scheduler) if args.scheduler
              else run_local(todo, args.workers or os.cpu_count() or 1))
    try:
        for rec in runner:
            store.append(rec)
            done[(rec["variation"], rec["index"])] = rec
            tick(rec)
    except KeyboardInterrupt:
        print(f"\nftc_campaign: interrupted: {len(done)} of {len(scenarios)} scenarios are in "
              f"{store.path}; the same command resumes", file=sys.stderr)
        return 130
    wall = time.perf_counter() - t0
    text = write_summary(args.out, spec, list(done.values()), figures=not args.no_figures)
    print(text)
    print(f"ftc_campaign: {len(todo)} scenarios run in {wall:.0f} s wall; wrote "
          f"{args.out}/results.jsonl and summary.md", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
