"""Device certification of the time of impact, as a benchmark record (issue 33, item 5).

    python -m validation.bench.certify [--cases 10000000] [--batch 1000000] [--seed 20270105] [--workers 8]
                                       [--out out/bench]

On the device, batch by batch (each batch its own seed, recorded): far-closing, grazing swept-sphere pairs
(``validation.toi_cases.closing_cases``, the cases ``tests/test_toi.py`` holds the kernel to), rounded to float32,
their certified time of impact computed by the kernels' own device functions (``kernels.toi.certified_toi``:
``swept_sphere_toi`` with ``contact_distance_certified``, as every method's emit), then judged against float64 on
the same float32 inputs, exactly where float64 is unsure (``validation.toi_cases.judge``) in ``--workers``
processes while the device computes the next batch.  Counted: ``missed`` (a contact float64 sees within the step
that the device reports as none), ``late`` (a device time after float64's first contact by more than
``TOI_SLACK``), and beside them ``early`` (before even the spheres inflated by the pair's contact bound touch) and
``beyond_bound`` (a contact the inflated spheres never make).

The record (``kind: "certification"``, ``cases``, ``missed``, ``late``, ``early``, ``beyond_bound``, ``touches``,
``seeds``, ``device``, ``date``, ``started``, ``seconds``) goes into ``DIR/bench.json`` beside the benchmark's
(``validation.bench.records.write_certification``; in the simulator ``DIR/bench_simulator.json``, never beside GPU
records), rewritten after every batch, so a run cut off still says how far it got (``complete: false``).
Exit status 1 when any of the four counts is non-zero.  The simulator runs the kernel as Python, one thread a case:
give it a few hundred cases (``--cases 200``).
"""

from __future__ import annotations

import argparse
import datetime
import os
import sys
import time
from concurrent.futures import Executor, Future, ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

import numpy as np
from tqdm import tqdm

import kernels
from kernels import toi
from validation import cli
from validation.bench.records import CERTIFICATION, certification_counts, write_certification
from validation.toi_cases import as_device_inputs, closing_cases, judge

DEFAULT_SEED = 20270105
FAILURES = ("missed", "late", "early", "beyond_bound")
COUNTED = ("touches", "hit") + FAILURES


def device_toi(x0i, x1i, x0j, x1j, radius) -> np.ndarray:
    """The device's certified time of impact of each row (the one call a planted-error test replaces)."""
    return toi.certified_toi(x0i, x1i, x0j, x1j, radius)


def judged_counts(got, cases32) -> dict:
    """The counts of one chunk (``judge``'s, summed): what a worker process returns."""
    return judge(got, cases32).counts()


class Inline(Executor):
    """``--workers 0``: judge in this process (the tests, the simulator)."""

    def submit(self, fn, /, *args, **kwargs):
        f = Future()
        f.set_result(fn(*args, **kwargs))
        return f


def parse_args(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog="python -m validation.bench.certify", description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=cli.positive_int, default=10_000_000, help="pairs in all (default 1e7)")
    ap.add_argument("--batch", type=cli.positive_int, default=1_000_000,
                    help="pairs a batch: generated, computed on the device and judged together (default 1e6)")
    ap.add_argument("--seed", type=cli.nonnegative_int, default=DEFAULT_SEED,
                    help="batch k draws from numpy's default_rng(seed + k) (the seeds are recorded)")
    ap.add_argument("--workers", type=cli.nonnegative_int, default=None,
                    help="processes judging against float64 (0: in this one; default: up to 8 on a GPU, 0 in the "
                         "simulator)")
    ap.add_argument("--out", type=Path, default=Path("out") / "bench", help="folder of bench.json")
    return ap.parse_args(argv)


def certify(cases: int, batch: int, seed: int, out: Path, workers: int | None = None, progress: bool = True) -> dict:
    """Run the certification (see the module docstring); returns the record it wrote last."""
    sim = kernels.IS_SIMULATOR
    if workers is None:
        workers = 0 if sim else min(8, os.cpu_count() or 1)
    started = datetime.datetime.now()
    rec = {"kind": CERTIFICATION, "device": kernels.device_name(), "date": started.date().isoformat(),
           "started": started.isoformat(timespec="seconds"), "simulator": sim, "planned": cases, "batch": batch,
           "cases": 0, **{k: 0 for k in COUNTED}, "seeds": [], "seconds": 0.0, "complete": False,
           "cases_from": "validation.toi_cases.closing_cases", "toi": "kernels.toi.certified_toi"}
    t0 = time.perf_counter()
    chunk = max(1, min(batch, 250_000))  # what one worker judges at a time
    pool = Inline() if workers == 0 else ProcessPoolExecutor(workers, mp_context=get_context("spawn"))
    pending: list[tuple[int, Future]] = []
    bar = tqdm(total=cases, unit="case", desc="certify", disable=not progress, smoothing=0.1)

    def collect(block: bool) -> None:
        while pending and (block or pending[0][1].done()):
            size, future = pending.pop(0)
            for k, v in future.result().items():
                rec[k] += v
            rec["cases"] += size
            bar.update(size)
            bar.set_postfix(missed=rec["missed"], late=rec["late"])

    try:
        for k, start in enumerate(range(0, cases, batch)):
            size = min(batch, cases - start)
            rec["seeds"].append(seed + k)
            cases32 = as_device_inputs(closing_cases(np.random.default_rng(seed + k), size))
            got = device_toi(*cases32)
            for a in range(0, size, chunk):
                part = tuple(v[a:a + chunk] for v in cases32)
                pending.append((len(part[0]), pool.submit(judged_counts, got[a:a + chunk], part)))
            collect(block=len(pending) > 4 * max(workers, 1))  # the device runs ahead of the judges, within bounds
            rec["seconds"] = round(time.perf_counter() - t0, 3)
            write_certification(out, rec, sim)
        collect(block=True)
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
        bar.close()
    rec["complete"] = rec["cases"] == cases
    rec["seconds"] = round(time.perf_counter() - t0, 3)
    rec["path"] = str(write_certification(out, rec, sim))
    return rec


def failed(rec: dict) -> bool:
    return any(rec[k] for k in FAILURES) or not rec["complete"]


def main(argv=None) -> int:
    args = parse_args(argv)
    print(kernels.backend_description())
    rec = certify(args.cases, args.batch, args.seed, args.out, args.workers)
    print(f"{'FAILED' if failed(rec) else 'certified'}: {certification_counts(rec)} on {rec['device']} "
          f"({rec['touches']:,} contacts float64 sees, {rec['hit']:,} device hits), {rec['seconds']:.1f} s, "
          f"seeds {rec['seeds'][0]}..{rec['seeds'][-1]}; wrote {rec.pop('path')}")
    return 1 if failed(rec) else 0


if __name__ == "__main__":
    sys.exit(main())
