"""python -m lessons.puzzles [NAME ...] [--solutions] [--seed S] [--list]: check the collision puzzles."""

from __future__ import annotations

import argparse
import importlib
import sys
import time

from lessons import puzzles as _simulator  # noqa: F401  (switches the CUDA simulator on before numba)

# one module per stage of the pipeline, in the order the paper builds them
MODULES = ("p1_bounds", "p2_count_unbalanced", "p3_count_balanced", "p4_scan", "p5_emit_paper", "p6_emit_direct",
           "p7_toi", "p8_grid_walk")


def load_all():
    return [importlib.import_module(f"lessons.puzzles.{m}").PUZZLE for m in MODULES]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m lessons.puzzles", description="Check the collision puzzles (lessons/puzzles/p*.py) in the CUDA "
                                             "simulator: yours against the numpy spec, then fresh random sizes.")
    ap.add_argument("names", nargs="*", metavar="NAME", help="puzzles to check, by name or number (default: all)")
    ap.add_argument("--solutions", action="store_true", help="check the project's own kernels instead of yours")
    ap.add_argument("--seed", type=int, default=None, help="seed of the random cases (default: a fresh one)")
    ap.add_argument("--list", action="store_true", help="list the puzzles and exit")
    args = ap.parse_args(argv)
    from lessons.puzzles._check import check

    puzzles = load_all()
    if args.list:
        for k, p in enumerate(puzzles, 1):
            print(f"{k}. {p.name}: {p.title}  ({MODULES[k - 1]}.py)")
        return 0
    chosen = puzzles
    if args.names:
        by_key = {p.name: p for p in puzzles}
        by_key.update({str(k): p for k, p in enumerate(puzzles, 1)})
        by_key.update({m: p for m, p in zip(MODULES, puzzles)})
        unknown = [n for n in args.names if n not in by_key]
        if unknown:
            ap.error(f"no puzzle {', '.join(unknown)}; the puzzles are: {', '.join(p.name for p in puzzles)}")
        chosen = [by_key[n] for n in args.names]
    seed = args.seed if args.seed is not None else int(time.time_ns() % 2**32)
    results = {}
    for p in chosen:
        start = time.perf_counter()
        results[p.name] = check(p, p.solution if args.solutions else p.kernel, seed)
        print(f"{'PASS' if results[p.name] else 'FAIL'} {p.name} ({time.perf_counter() - start:.1f} s)")
    failed = [k for k, ok in results.items() if not ok]
    whose = "solutions" if args.solutions else "puzzles"
    print(f"\n{len(results) - len(failed)} of {len(results)} {whose} pass"
          + (f"; still to solve: {', '.join(failed)}" if failed and not args.solutions else "")
          + (f"; FAILED: {', '.join(failed)}" if failed and args.solutions else ""))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
