"""The test suite on a real GPU (``NUMBA_ENABLE_CUDASIM=0``), recorded: ``python -m validation.bench.gpu_tests``.

    python -m validation.bench.gpu_tests --out DIR            # the whole suite, one pytest worker a few cores
    python -m validation.bench.gpu_tests --out DIR -- -k toi  # extra arguments after -- go to pytest

The simulator is not the GPU: a GPU contracts multiply-adds into FMA (other rounding) and runs atomics in no
fixed order, so the suite must also pass where the kernels really run.  This runs it there with the simulator
off and writes ``gpu_tests.json`` into DIR: the device, the date, the commit, the command, how many tests
passed, failed and were skipped, each skip's reason and each failure's first line, and the wall time.  Green
means no failure and every skip's reason naming the simulator or a missing optional extra (the GPU images
lack jupytext, for one); ``green`` in the record says whether that held.  ``--merge FILE --out figures``
copies a device call's record into the committed ``figures/gpu_tests.json``.  On a machine without a GPU
it refuses (exit 2): the simulator's suite is the README's test command.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from pathlib import Path

from validation import cli

ROOT = Path(__file__).resolve().parents[2]
# a skip is allowed when its reason names one of these: the simulator, or an optional extra the machine lacks
ALLOWED_SKIP = re.compile(r"simulator|not installed|needs the .*extra|missing optional|jupytext|no module named",
                          re.IGNORECASE)


def parse_junit(path: Path) -> dict:
    """Counts, skips (test, reason) and failures (test, first line) of a pytest junit XML file."""
    root = ET.parse(path).getroot()
    suites = root.iter("testsuite")
    passed, skipped, failed = 0, [], []
    for suite in suites:
        for case in suite.iter("testcase"):
            if not case.get("name"):  # the unnamed entry an interrupted run leaves for the test it stopped
                continue
            name = f"{case.get('classname', '')}::{case.get('name', '')}"
            skip = case.find("skipped")
            bad = case.find("failure") if case.find("failure") is not None else case.find("error")
            if skip is not None:
                # a module skipped at collection says "collection skipped" and gives its reason in the body
                reason = " ".join(t.strip() for t in (skip.get("message"), skip.text) if t and t.strip())
                skipped.append({"test": name, "reason": reason})
            elif bad is not None:
                failed.append({"test": name, "message": (bad.get("message") or "").strip().splitlines()[:1]})
            else:
                passed += 1
    return {"passed": passed, "failed": len(failed), "skipped": len(skipped), "failures": failed, "skips": skipped}


def verdict(counts: dict) -> dict:
    """Whether a run is green: no failure, and every skip's reason names the simulator or a missing extra."""
    unexplained = [s for s in counts["skips"] if not ALLOWED_SKIP.search(s["reason"])]
    return {"green": counts["failed"] == 0 and not unexplained and counts["passed"] > 0,
            "unexplained_skips": unexplained}


def git_commit() -> str:
    """The commit the suite ran on: ``GIT_COMMIT`` if the caller set it (a device machine's copy of the checkout may
    carry stale git metadata), else ``git rev-parse``."""
    if os.environ.get("GIT_COMMIT"):
        return os.environ["GIT_COMMIT"]
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True,
                              check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def run_pytest(cmd: list[str], env: dict, deadline_s: float | None) -> tuple[int, bool]:
    """pytest's exit status, and whether it was stopped at ``deadline_s``.  At the deadline pytest gets SIGINT, as
    from Ctrl-C, so that it still writes its junit file with the tests that finished; a caller's own hard limit
    (``timeout`` in the session script) would kill it before it wrote anything."""
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdin=subprocess.DEVNULL)
    try:
        return proc.wait(timeout=deadline_s), False
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGINT)
        try:
            return proc.wait(timeout=30), True
        except subprocess.TimeoutExpired:
            proc.kill()
            return proc.wait(), True


def run_suite(out: Path, workers: int, extra: list[str], deadline_s: float | None = None,
              dist: str = "loadfile") -> dict:
    import kernels

    junit = Path(tempfile.mkdtemp()) / "junit.xml"  # not in out: a device call returns only a few files
    cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-rfs", "--tb=short", "--durations=15",
           f"--junitxml={junit}", *(["-n", str(workers), "--dist", dist] if workers > 1 else []), *extra]
    env = dict(os.environ, NUMBA_ENABLE_CUDASIM="0")
    t0 = time.perf_counter()
    returncode, cut_off = run_pytest(cmd, env, deadline_s)
    seconds = time.perf_counter() - t0
    counts = parse_junit(junit) if junit.exists() else {"passed": 0, "failed": 0, "skipped": 0, "failures": [
        {"test": "(pytest)", "message": [f"exit {returncode}, no junit file"]}], "skips": []}
    judged = verdict(counts)
    if cut_off:  # the tests that finished are recorded; a suite that did not finish is not green
        judged["green"] = False
    return {"device": kernels.device_name(), "date": datetime.date.today().isoformat(), "commit": git_commit(),
            "command": "NUMBA_ENABLE_CUDASIM=0 " + " ".join(["python -m pytest", *cmd[3:]]).replace(str(junit), "..."),
            "workers": workers, "seconds": round(seconds, 1), "pytest_exit": returncode,
            "cut_off_at_s": deadline_s if cut_off else None, **counts, **judged}


def merge(record_file: Path, out: Path) -> Path:
    """Add a device call's record to ``out/gpu_tests.json`` (a list, newest last)."""
    record = json.loads(record_file.read_text())
    out.mkdir(parents=True, exist_ok=True)
    target = out / "gpu_tests.json"
    runs = json.loads(target.read_text()) if target.exists() else []
    runs = [r for r in runs if (r["device"], r["date"], r["commit"]) != (record["device"], record["date"],
                                                                         record["commit"])] + [record]
    target.write_text(json.dumps(runs, indent=1) + "\n")
    return target


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    extra = argv[argv.index("--") + 1:] if "--" in argv else []
    argv = argv[:argv.index("--")] if "--" in argv else argv
    ap = argparse.ArgumentParser(prog="python -m validation.bench.gpu_tests", description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "out" / "gpu_tests")
    ap.add_argument("--workers", type=cli.positive_int, default=8, help="pytest-xdist workers (default 8)")
    ap.add_argument("--dist", choices=("loadfile", "load"), default="loadfile",
                    help="how xdist hands out tests: a file a worker (default), or test by test (a long file spread)")
    ap.add_argument("--deadline", type=cli.positive_int, metavar="S",
                    help="stop pytest after S seconds and record the tests that finished (not green)")
    ap.add_argument("--merge", type=cli.existing_file, help="a gpu_tests.json record of a device call, to add to --out")
    args = ap.parse_args(argv)
    cli.check_output_folder(ap, args.out)
    if args.merge:
        print(f"wrote {merge(args.merge, args.out)}")
        return 0
    import kernels

    if kernels.IS_SIMULATOR:
        ap.error("needs a CUDA GPU (the simulator's suite is the README's test command: NUMBA_ENABLE_CUDASIM=1)")
    record = run_suite(args.out, args.workers, extra, args.deadline, args.dist)
    (args.out / "gpu_tests.json").write_text(json.dumps(record, indent=1) + "\n")
    print(f"{record['device']}: {record['passed']} passed, {record['failed']} failed, {record['skipped']} skipped in "
          f"{record['seconds']} s; green: {record['green']}"
          + (f" (stopped at its deadline, {args.deadline} s)" if record["cut_off_at_s"] else ""))
    for s in record["unexplained_skips"]:
        print(f"  a skip whose reason names neither the simulator nor a missing extra: {s['test']}: {s['reason']}")
    return 0 if record["green"] else 1


if __name__ == "__main__":
    sys.exit(main())
