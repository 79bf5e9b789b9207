"""The puzzles' checker: run a kernel in the CUDA simulator on counted arrays, compare with the spec, print the cost.

How the counting works.  The simulator runs every CUDA thread in turn (as a greenlet, see
``kernels.backend``) and hands the kernel ``FakeCUDAArray`` objects; ``CountingArray`` is one of those
whose ``__getitem__`` / ``__setitem__`` note which simulated thread (the ``blockIdx`` and ``threadIdx``
that the simulator keeps on ``threading.current_thread()``) read or wrote which array, and refuse an index
outside the array
(numpy would wrap a negative one silently; a GPU would read garbage).  ``cuda.shared.array`` is
wrapped the same way while a puzzle runs, so shared-memory traffic is counted too, separately.
"""

from __future__ import annotations

import math
import sys
import threading
import traceback
from collections import defaultdict
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from numba.cuda.simulator import kernel as simulated_kernel
from numba.cuda.simulator import kernelapi  # (the package switched the simulator on before numba was imported)
from numba.cuda.simulator.cudadrv.devicearray import FakeCUDAArray

from kernels import precision
from kernels import reference as ref
from kernels.inputs import exclusion_csr

SHARED = "shared"


class Tally:
    """Per simulated thread (global 1-D index): reads and writes per array name."""

    def __init__(self):
        self.reads = defaultdict(lambda: defaultdict(int))
        self.writes = defaultdict(lambda: defaultdict(int))

    @staticmethod
    def thread() -> int | None:
        t = threading.current_thread()
        if not hasattr(t, "threadIdx"):
            return None  # the host (the checker itself): not counted
        # the launch's block size from its fake cuda module: the same whether the block runs as greenlets or, in
        # the simulator's debug mode, on its own threads
        return t.blockIdx.x * simulated_kernel._kernel_context.blockDim.x + t.threadIdx.x

    def per_thread(self, tid: int) -> tuple[dict, dict]:
        return dict(self.reads.get(tid, {})), dict(self.writes.get(tid, {}))


class OutOfBounds(IndexError):
    pass


class CountingArray(FakeCUDAArray):
    """A simulator device array that counts each thread's loads and stores and refuses out-of-range indices."""

    def __init__(self, ary: np.ndarray, name: str, tally: Tally):
        super().__init__(ary)
        self._name = name
        self._tally = tally

    def _checked(self, idx):
        parts = idx if isinstance(idx, tuple) else (idx,)
        for axis, v in enumerate(parts):
            if isinstance(v, (int, np.integer)) and axis < self._ary.ndim and not 0 <= v < self._ary.shape[axis]:
                tid = Tally.thread()
                raise OutOfBounds(f"thread {tid}: {self._name}[{', '.join(map(str, parts))}] is outside the "
                                  f"array (shape {self._ary.shape}); on a GPU that reads or writes another "
                                  "buffer's memory")
        return idx

    def __getitem__(self, idx):
        ret = self._ary[self._checked(idx)]
        if isinstance(ret, np.ndarray):  # a row: the element access that follows is the load
            return CountingArray(ret, self._name, self._tally)
        tid = Tally.thread()
        if tid is not None:
            self._tally.reads[tid][self._name] += 1
        return ret

    def __setitem__(self, idx, value):
        self._ary[self._checked(idx)] = value
        tid = Tally.thread()
        if tid is not None:
            self._tally.writes[tid][self._name] += 1


@contextmanager
def counted_shared_memory(tally: Tally):
    """While a puzzle runs, ``cuda.shared.array`` hands out counting arrays (one per declaring line, per
    launch, as the simulator does), so shared loads and stores are counted separately from global ones."""
    original = kernelapi.FakeCUDAShared.array
    lock = threading.Lock()

    def array(self, shape, dtype, alignment=None):
        if shape == 0 or alignment is not None:
            return original(self, shape, dtype, alignment)  # dynamic shared memory: not counted
        if isinstance(dtype, kernelapi.types.Type):
            dtype = kernelapi.numpy_support.as_dtype(dtype)
        caller = sys._getframe(1)
        key = (caller.f_code.co_filename, caller.f_lineno)
        with lock:
            res = self._allocations.get(key)
            if res is None:
                res = self._allocations[key] = CountingArray(np.empty(shape, dtype), SHARED, tally)
        return res

    kernelapi.FakeCUDAShared.array = array
    try:
        yield
    finally:
        kernelapi.FakeCUDAShared.array = original


@dataclass
class Case:
    """One launch: the kernel's arguments in order (arrays and scalars), which of them are outputs, the grid."""
    n: int
    args: dict  # name -> np.ndarray or scalar, in the kernel's argument order
    outputs: tuple[str, ...]
    threads: int
    block: int
    what: str = ""
    extra: dict = field(default_factory=dict)  # what the spec needs beyond the arguments


@dataclass
class Run:
    outputs: dict
    tally: Tally
    error: str | None = None


def launch(kernel, case: Case) -> Run:
    """Run ``kernel`` on fresh copies of the case's arrays (outputs keep their poison), counting every access."""
    tally = Tally()
    arrays = {k: CountingArray(np.array(v, copy=True), k, tally) if isinstance(v, np.ndarray) else v
              for k, v in case.args.items()}
    blocks = max(1, math.ceil(case.threads / case.block))
    error = None
    try:
        with counted_shared_memory(tally):
            kernel[blocks, case.block](*arrays.values())
    except Exception as exc:  # the student's kernel may raise anything: report it, never crash the checker
        last = traceback.extract_tb(exc.__traceback__)[-1]
        error = f"{type(exc).__name__}: {exc} (at {last.filename.split('/')[-1]}:{last.lineno})"
    return Run({k: arrays[k]._ary for k in case.outputs}, tally, error)


# --- comparisons -------------------------------------------------------------------------------------

def exact(got: np.ndarray, want: np.ndarray) -> np.ndarray:
    """Indices of the rows that differ (NaN equals nothing: a poisoned entry never passes)."""
    got = np.asarray(got)
    want = np.asarray(want)
    if got.shape != want.shape:
        return np.arange(max(len(got), len(want)))
    bad = got != want
    return np.flatnonzero(bad.reshape(len(got), -1).any(axis=1)) if got.ndim > 1 else np.flatnonzero(bad)


def times_agree(got, want, ambiguous, rel_far=None, far=None, atol=1e-4):
    """Rows whose time of impact differs: inf must be inf, a time within atol (rel_far for ``far`` rows);
    ``ambiguous`` rows (contact within float32 rounding of the boundary) may be either."""
    got = np.asarray(got, np.float64)
    want = np.asarray(want, np.float64)
    if got.shape != want.shape:
        return np.arange(max(len(got), len(want)))
    with np.errstate(invalid="ignore"):
        return _times_differ(got, want, ambiguous, rel_far, far, atol)


def _times_differ(got, want, ambiguous, rel_far, far, atol):
    same_kind = np.isinf(got) == np.isinf(want)
    close = np.where(np.isfinite(got) & np.isfinite(want), np.abs(got - want) <= atol, np.isinf(got) & np.isinf(want))
    if far is not None:
        rel = np.abs(got - want) <= rel_far * np.maximum(np.abs(want), 1e-30)
        close = np.where(far, np.where(np.isfinite(want), rel, np.isinf(got)), close)
    ok = (same_kind & close) | ambiguous
    ok &= ~np.isnan(got)
    return np.flatnonzero(~ok)


# --- random inputs --------------------------------------------------------------------------------------

def awkward_sizes(rng: np.random.Generator, low: int, high: int, block: int, count: int = 3) -> list[int]:
    """Fresh sizes in [low, high]: one odd, one even, the rest either; none a multiple of the block."""
    pool = [n for n in range(low, high + 1) if n % block]
    odd = [n for n in pool if n % 2]
    even = [n for n in pool if not n % 2]
    sizes = [int(rng.choice(odd)), int(rng.choice(even))]
    while len(sizes) < count:
        sizes.append(int(rng.choice(pool)))
    return sizes


def random_frame(rng: np.random.Generator, n: int, radius: float = 0.05, overlaps_per_particle: float = 2.0,
                 touching=()):
    """n moving particles (float32) with a few box overlaps each, per-particle radii, and an exclusion table
    that removes about a quarter of the overlapping pairs (so skipping it fails); nothing is zero.

    ``touching``: pairs (i, j) placed so that their boxes certainly overlap and never excluded, for a case
    a checker must not leave to chance (the offset n / 2 of an even n, say)."""
    box_side = 2.0 * radius + 0.1
    side = (n * (2 * box_side) ** 3 / (8 * overlaps_per_particle)) ** (1 / 3)
    x0 = rng.uniform(0.1, 0.1 + side, (n, 3))
    x1 = x0 + rng.normal(0.0, 0.05, (n, 3))
    for i, j in touching:
        x0[j] = x0[i] + rng.uniform(-0.5, 0.5, 3) * radius
        x1[j] = x1[i] + rng.uniform(-0.5, 0.5, 3) * radius
    r = rng.uniform(0.8 * radius, 1.2 * radius, n)
    x0, x1, r = x0.astype(np.float32), x1.astype(np.float32), r.astype(np.float32)
    lo, hi = (b.astype(np.float32) for b in ref.swept_sphere_bounds(x0, x1, r))
    cand = ref.candidate_pairs(lo.astype(np.float64), hi.astype(np.float64))
    forced = {tuple(sorted(p)) for p in touching}
    allowed = np.array([tuple(c) not in forced for c in cand.tolist()], bool).reshape(len(cand))
    pick = (rng.random(len(cand)) < 0.25) & allowed
    if allowed.any() and not pick.any():
        pick[rng.choice(np.flatnonzero(allowed))] = True
    exclude = cand[pick]
    excl_off, excl_nbr = exclusion_csr(exclude, n)
    return dict(x0=x0, x1=x1, radius=r, lo=lo, hi=hi, excl_off=excl_off, excl_nbr=excl_nbr, exclude=exclude)


def slots_in_walk_order(lo, hi, exclude, balanced: bool) -> np.ndarray:
    """Spec of the emit passes: primitive by primitive, its candidates in the order its partner walk meets
    them ((i + k) mod n, k = 1, 2, ...), each written as (min, max)."""
    n = len(lo)
    lo = np.asarray(lo, np.float64)
    hi = np.asarray(hi, np.float64)
    banned = {tuple(sorted(map(int, p))) for p in np.asarray(exclude).reshape(-1, 2)}
    slots = []
    for i, partners in enumerate(ref.partner_lists(n, balanced)):
        if len(partners) == 0:
            continue
        hits = partners[ref.aabb_gap(lo, hi, i, partners) <= 0]
        slots += [(min(i, j), max(i, j)) for j in hits if (min(i, j), max(i, j)) not in banned]
    return np.array(slots, np.int64).reshape(-1, 2)


def pair_times(x0, x1, radius, pairs):
    """Per pair: the float64 time of impact at R_a + R_b, the earliest time the device may report (the same
    spheres inflated by the pair's certified float32 bound, ``kernels.precision``: the device's times are
    conservative, early by at most that), and whether the pair is within float64 rounding of touching."""
    a, b = pairs[:, 0], pairs[:, 1]
    x0 = np.asarray(x0, np.float64)
    x1 = np.asarray(x1, np.float64)
    r = np.asarray(radius, np.float64)
    contact = r[a] + r[b]
    mag = precision.magnitudes(x0, x1, r)  # the puzzles' coordinates are used as given: origin 0
    inflated = contact + precision.contact_bound(mag[a], mag[b])
    t = ref.swept_sphere_toi(x0[a], x1[a], x0[b], x1[b], contact / 2)
    early = ref.swept_sphere_toi(x0[a], x1[a], x0[b], x1[b], inflated / 2)
    ambiguous = boundary_band(x0[a] - x0[b], (x1[a] - x0[a]) - (x1[b] - x0[b]), contact, band=1e-6)
    return t, early, ambiguous


def certified_times_agree(got, t_ref, t_early, ambiguous, atol=2e-5):
    """Rows whose time is wrong for a certified float32 emit: never late (at most t_ref + atol), never before
    the inflated spheres touch (t_early - atol), inf only where float64 finds no contact; an extra contact
    (t_ref inf) only where the inflated spheres do touch."""
    got = np.asarray(got, np.float64)
    if got.shape != t_ref.shape:
        return np.arange(max(len(got), len(t_ref)))
    with np.errstate(invalid="ignore"):
        upper = np.where(np.isfinite(t_ref), t_ref, 1.0) + atol
        finite_ok = np.isfinite(got) & np.isfinite(t_early) & (got >= t_early - atol) & (got <= upper)
        inf_ok = np.isinf(got) & (np.isinf(t_ref) | ambiguous)
    return np.flatnonzero(~(finite_ok | inf_ok))


def boundary_band(d0, dv, contact, band=1e-4):
    """Relative motions whose contact is within float32 rounding of the decision: closest approach, start
    distance or the distance at t = 1 equal to the contact distance within ``band`` of the scene's scale."""
    zero = np.zeros_like(d0)
    closest = ref.min_distance(d0, d0 + dv, zero, zero)
    start = np.linalg.norm(d0, axis=-1)
    end = np.linalg.norm(d0 + dv, axis=-1)
    scale = band * (1.0 + start + np.linalg.norm(dv, axis=-1))
    return (np.abs(closest - contact) <= scale) | (np.abs(start - contact) <= scale) | (np.abs(end - contact) <= scale)


# --- the puzzle ------------------------------------------------------------------------------------------

@dataclass
class Puzzle:
    name: str
    title: str
    kernel: object  # yours: the module-level kernel in the puzzle file
    solution: object  # the project's own kernel (kernels/...)
    make_case: Callable[[np.random.Generator, int], Case]
    spec: Callable[[Case], dict]  # expected outputs, name -> array
    visible: Callable[[], list[Case]]  # small fixed cases printed as "yours vs spec"
    sizes: Callable[[np.random.Generator], list[int]]  # fresh awkward sizes
    compare: Callable[[Case, str, np.ndarray, np.ndarray], np.ndarray] | None = None
    explain: str = ""  # what the spec is, in one or two lines

    def differences(self, case: Case, run: Run) -> list[str]:
        if run.error:
            return [f"your kernel raised {run.error}"]
        want = self.spec(case)
        problems = []
        for name, expected in want.items():
            got = run.outputs[name]
            bad = self.compare(case, name, got, expected) if self.compare else exact(got, expected)
            if len(bad):
                k = int(bad[0])
                shown_got = got[k] if k < len(got) else "(missing)"
                shown_want = expected[k] if k < len(expected) else "(nothing)"
                problems.append(f"{name}: {len(bad)} of {len(expected)} entries differ; first at [{k}]: "
                                f"yours {_fmt(shown_got)}, spec {_fmt(shown_want)}")
        return problems


def _fmt(v) -> str:
    a = np.asarray(v)
    if a.ndim == 0:
        return f"{a.item():.6g}" if a.dtype.kind == "f" else str(a.item())
    return "(" + ", ".join(_fmt(x) for x in a) + ")"


def side_by_side(puzzle: "Puzzle", case: Case, run: Run, want: dict, limit: int = 24) -> str:
    lines = []
    for name, expected in want.items():
        got = run.outputs[name]
        bad = set(int(k) for k in (puzzle.compare(case, name, got, expected) if puzzle.compare
                                   else exact(got, expected)))
        rows = max(len(got), len(expected))
        cells = [(_fmt(got[k]) if k < len(got) else "-", _fmt(expected[k]) if k < len(expected) else "(not checked)")
                 for k in range(min(rows, limit))]
        width = max([len("yours"), len("spec")] + [max(len(g), len(w)) for g, w in cells])
        lines.append(f"  {name}, yours vs spec:\n    {'':5} {'yours':>{width}}  {'spec':>{width}}")
        for k, (g, w) in enumerate(cells):
            lines.append(f"    [{k:3d}] {g:>{width}}  {w:>{width}}{'  <-- differs' if k in bad else ''}")
        if rows > limit:
            lines.append(f"    ... {rows - limit} more")
    return "\n".join(lines)


def inputs_text(case: Case, max_entries: int = 48) -> str:
    """The kernel's inputs, small ones in full (so the visible case can be worked by hand)."""
    lines = ["  inputs:"]
    for name, v in case.args.items():
        if name in case.outputs:
            continue
        if isinstance(v, np.ndarray) and v.size > max_entries:
            lines.append(f"    {name}: {v.dtype} array of shape {v.shape}")
        else:
            text = np.array2string(np.asarray(v), precision=4, separator=", ", max_line_width=110)
            lines.append(f"    {name} = " + text.replace("\n", "\n" + " " * (len(name) + 7)))
    return "\n".join(lines)


def cost_table(case: Case, tally: Tally, limit: int = 16) -> str:
    """Each thread's loads and stores (global memory per array; shared memory as 'shared'), runs of threads
    with the same cost folded into one line."""
    def row(tid):
        reads, writes = tally.per_thread(tid)
        g_reads = sum(v for k, v in reads.items() if k != SHARED)
        g_writes = sum(v for k, v in writes.items() if k != SHARED)
        detail = " ".join(f"{k} {v}" for k, v in sorted(reads.items()) if k != SHARED)
        wdetail = " ".join(f"{k} {v}" for k, v in sorted(writes.items()) if k != SHARED)
        shared = (f" | shared {reads.get(SHARED, 0)} loads, {writes.get(SHARED, 0)} stores"
                  if SHARED in reads or SHARED in writes else "")
        return f"{g_reads:4d} loads ({detail or '-'}), {g_writes:3d} stores ({wdetail or '-'}){shared}"

    launched = max(1, math.ceil(case.threads / case.block)) * case.block
    lines, start, shown = [], 0, 0
    rows = [row(t) for t in range(launched)]
    while start < launched and shown < limit:
        end = start
        while end + 1 < launched and rows[end + 1] == rows[start]:
            end += 1
        label = f"thread {start}" if end == start else f"threads {start}-{end}"
        lines.append(f"    {label:>15}: {rows[start]}")
        start, shown = end + 1, shown + 1
    if start < launched:
        lines.append(f"    ... threads {start}-{launched - 1} not shown")
    return "\n".join(lines)


def totals(tally: Tally, launched: int) -> tuple[int, int, int]:
    """(most global loads by one thread, all global loads, all global stores)."""
    per = [sum(v for k, v in tally.reads.get(t, {}).items() if k != SHARED) for t in range(launched)]
    stores = sum(v for t in range(launched) for k, v in tally.writes.get(t, {}).items() if k != SHARED)
    return max(per, default=0), sum(per), stores


def check(puzzle: Puzzle, kernel, seed: int, out=print, verbose: bool = True) -> bool:
    """The whole check of one puzzle with ``kernel``: the visible cases, then fresh awkward sizes."""
    out(f"\n=== {puzzle.name}: {puzzle.title} ===")
    if puzzle.explain and verbose:
        out(puzzle.explain)
    for case in puzzle.visible():
        run = launch(kernel, case)
        want = puzzle.spec(case)
        out(f"\nvisible case: {case.what} ({case.threads} threads of {case.block} a block)")
        if verbose:
            out(inputs_text(case))
        if run.error:
            out(f"  your kernel raised {run.error}")
        elif verbose:
            out(side_by_side(puzzle, case, run, want))
        problems = puzzle.differences(case, run)
        if verbose:
            out("  cost, per thread:")
            out(cost_table(case, run.tally))
            launched = max(1, math.ceil(case.threads / case.block)) * case.block
            mine = totals(run.tally, launched)
            if kernel is not puzzle.solution and not problems:
                theirs = totals(launch(puzzle.solution, case).tally, launched)
                out(f"  yours: at most {mine[0]} global loads a thread, {mine[1]} loads and {mine[2]} stores in all; "
                    f"the project's kernel: {theirs[0]}, {theirs[1]} and {theirs[2]}")
        if problems:
            out("FAIL on the visible case: " + "; ".join(problems))
            out("(fix the visible case first: the random sizes are not tried)")
            return False
    rng = np.random.default_rng(seed)
    sizes = puzzle.sizes(rng)
    results = []
    for n in sizes:
        case = puzzle.make_case(rng, n)
        problems = puzzle.differences(case, launch(kernel, case))
        results.append((case, problems))
        if problems:
            out(f"FAIL on a random case: {case.what} (seed {seed}; replay with --seed {seed}): " + "; ".join(problems))
            return False
    out(f"random cases (seed {seed}): " + "; ".join(c.what for c, _ in results) + ": all equal the spec")
    return True
