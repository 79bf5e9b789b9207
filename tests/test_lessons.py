"""Every lesson runs as a user would run it (a subprocess, simulator, no terminal) and exits 0; every lesson
refuses bad arguments before doing any work."""

import contextlib
import importlib.util
import io
import os
import re
import runpy
import subprocess
import sys
from pathlib import Path

import pytest

import kernels
from conftest import subprocess_env

ROOT = Path(__file__).resolve().parents[1]
LESSONS = sorted((ROOT / "lessons").glob("[0-9][0-9]_*.py"))

# Seconds each lesson took in the simulator at its default size, inside a run of the whole suite (2 cores, two
# workers; lesson 12 the slowest seen, its PTX compile does not use the simulator); the subprocess timeout is ten
# times that and at least a minute, so a busy machine does not fail the suite.
MEASURED_S = {"01": 5, "02": 4, "03": 3, "04": 3, "05": 1, "06": 2, "07": 5, "08": 5, "09": 13, "10": 5,
              "11": 5, "12": 52, "13": 8, "14": 4}


def test_lessons_exist():
    assert len(LESSONS) >= 8
    assert {p.stem[:2] for p in LESSONS} == set(MEASURED_S), "measure the new lesson's time and add it above"


# lessons that need an optional extra: the module they import, and the extra that installs it
NEEDS = {"14": ("warp", "peers")}


@pytest.mark.parametrize("path", LESSONS, ids=[p.stem for p in LESSONS])
def test_lesson_runs(path, tmp_path):
    module, extra = NEEDS.get(path.stem[:2], (None, None))
    if module and importlib.util.find_spec(module) is None:
        pytest.skip(f"{module} is not installed (the {extra} extra)")
    env = subprocess_env()
    proc = subprocess.run([sys.executable, str(path), "--out", str(tmp_path)], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=max(60, 10 * MEASURED_S[path.stem[:2]]),
                          stdin=subprocess.DEVNULL)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "check passed" in proc.stdout and "CHECK FAILED" not in proc.stdout
    assert kernels.backend_description() in proc.stdout  # it says where it runs
    assert "What you will learn" in proc.stdout  # the run opens with what the lesson teaches
    headings = re.findall(r"^=== (\d+)\. (.+) ===$", proc.stdout, re.M)
    assert len(headings) >= 2 and [int(k) for k, _ in headings] == list(range(1, len(headings) + 1))
    assert list(tmp_path.glob("*.png")) or path.stem.startswith(("05", "06"))


def run_in_process(path, argv):
    """Run a lesson file as __main__ with argv in this process (imports are cached, so a refusal that
    happens before any work costs nothing); returns (exit code, stdout, stderr)."""
    out, err = io.StringIO(), io.StringIO()
    old_argv, old_path = sys.argv, list(sys.path)
    sys.argv = [str(path)] + argv
    sys.path.insert(0, str(path.parent))
    code = 0
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            runpy.run_path(str(path), run_name="__main__")
    except SystemExit as exc:
        code = exc.code
    finally:
        sys.argv, sys.path[:] = old_argv, old_path
    return code, out.getvalue(), err.getvalue()


@pytest.mark.parametrize("path", LESSONS, ids=[p.stem for p in LESSONS])
def test_lesson_refuses_bad_arguments(path, tmp_path):
    code, help_text, _ = run_in_process(path, ["--help"])
    assert code == 0
    minimum = int(re.search(r"at least (\d+)", help_text).group(1))
    bad = [["--n", "-5"], ["--n", "0"], ["--n", "many"], ["--out", str(Path(__file__))]]
    if minimum > 1:
        bad.append(["--n", str(minimum - 1)])
    for argv in bad:
        code, stdout, stderr = run_in_process(path, argv + ["--no-pause"])
        assert code == 2, f"{path.stem} {argv}: exit {code}\n{stdout}\n{stderr}"
        assert stdout == "", f"{path.stem} {argv} did work before refusing:\n{stdout}"
        errors = [line for line in stderr.splitlines() if "error:" in line]
        assert len(errors) == 1 and ("--n" in errors[0] or "--out" in errors[0]), stderr
