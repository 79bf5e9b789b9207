"""Rewrite the method tables generated from the registry (the README's, ``kernels.detect``'s docstring's).

    python -m kernels.methods           # rewrite them
    python -m kernels.methods --check   # exit 1 naming the files whose table is stale, change nothing
"""

import argparse
import sys

from kernels.methods import TABLES, stale_tables, write_tables

ap = argparse.ArgumentParser(prog="python -m kernels.methods", description=__doc__.splitlines()[0])
ap.add_argument("--check", action="store_true", help="only say which tables are stale (exit 1 if any)")
args = ap.parse_args()
if args.check:
    stale = stale_tables()
    print("stale: " + ", ".join(stale) if stale else "every method table is up to date")
    sys.exit(1 if stale else 0)
changed = write_tables()
print("rewrote the method table of " + ", ".join(changed) if changed else
      f"every method table is up to date ({', '.join(path for path, *_ in TABLES)})")
