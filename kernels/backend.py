"""Pick the CUDA backend before numba is imported.

Numba decides once, at its first import, whether ``numba.cuda`` is the real CUDA
target or the CUDA simulator (``NUMBA_ENABLE_CUDASIM=1``).  So the choice has to
be made *before* anything imports numba, which is why ``kernels/__init__.py``
imports this module first.

Rules, in order:

1. ``NUMBA_ENABLE_CUDASIM`` set by the user (to anything) is respected.
2. numba already imported: whatever it chose stands (we cannot change it).
3. Otherwise we ask the CUDA driver directly (``libcuda`` through ctypes, no
   numba involved) whether a GPU is present; if not, we turn the simulator on,
   so every script in this project runs on a CPU-only machine unchanged.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys


def _driver_sees_a_gpu() -> bool:
    for name in ("libcuda.so.1", "libcuda.so", "nvcuda.dll"):
        try:
            lib = ctypes.CDLL(name)
        except OSError:
            continue
        try:
            if lib.cuInit(0) != 0:
                return False
            count = ctypes.c_int(0)
            if lib.cuDeviceGetCount(ctypes.byref(count)) != 0:
                return False
            return count.value > 0
        except AttributeError:
            return False
    return False


FELL_BACK_TO_SIMULATOR = False
if "NUMBA_ENABLE_CUDASIM" not in os.environ and "numba" not in sys.modules:
    if not _driver_sees_a_gpu():
        os.environ["NUMBA_ENABLE_CUDASIM"] = "1"
        FELL_BACK_TO_SIMULATOR = True

import numpy as _np  # noqa: E402

if not hasattr(_np, "row_stack"):
    # numpy 2.5 removed row_stack; numba-cuda 0.30.4 still registers an overload
    # for it while compiling its first kernel (seen on the GPU image, numpy 2.5.2).
    _np.row_stack = _np.vstack

import numba  # noqa: E402  (must come after the choice above)
from numba import cuda  # noqa: E402

IS_SIMULATOR: bool = bool(numba.config.ENABLE_CUDASIM)


def _patch_simulator_shared_arrays() -> None:
    """Make the simulator's ``cuda.shared.array`` thread-safe.

    numba-cuda 0.30.4's simulator finds a block's shared array with an unlocked
    check-then-insert on a dict keyed by the calling line.  Two threads of one
    block can both miss and each allocate their own "shared" array; the scan
    then reads another thread's never-written buffer and returns garbage (seen
    here: about one launch in a few thousand, more with a short GIL switch
    interval).  Same key, same semantics, under a lock.  Blocks now run as
    greenlets in one thread (``_patch_simulator_launches``), which cannot race;
    the lock stays for the simulator's own threads (its debug mode), and the
    patch also hands dynamic shared memory a dtype instance.

    It also gives each block shared memory as a GPU does: the simulator keeps one array a call site for the
    whole launch, so block k found block k - 1's values there and a read before a write passed; now each block
    starts with the array poisoned (``poison``).
    """
    import threading

    import numpy as np
    from numba.cuda.simulator import kernelapi

    lock = threading.Lock()
    original = kernelapi.FakeCUDAShared.array

    def array(self, shape, dtype, alignment=None):
        if isinstance(dtype, kernelapi.types.Type):
            dtype = kernelapi.numpy_support.as_dtype(dtype)
        block = tuple(getattr(threading.current_thread(), "blockIdx", ()))
        if shape == 0 or alignment is not None:
            # dynamic shared memory; the simulator reads dtype.itemsize, so it needs a dtype instance
            if _CONCURRENT.on and shape == 0:  # resident blocks at once: each its own buffer
                with lock:
                    buffers = self.__dict__.setdefault("_dynamic_of", {})
                    if block not in buffers:
                        buffers[block] = np.empty(self._dynshared_size, np.byte)
                        poison(buffers[block])
                count = self._dynshared_size // np.dtype(dtype).itemsize
                return np.frombuffer(buffers[block].data, dtype=np.dtype(dtype), count=count)
            res = original(self, shape, np.dtype(dtype), alignment)
            key = ("dynamic",)
        else:
            caller = sys._getframe(1)
            key = (caller.f_code.co_filename, caller.f_lineno)
            if _CONCURRENT.on:  # resident blocks at once: each its own array
                key = key + (block,)
            with lock:
                res = self._allocations.get(key)
                if res is None:
                    res = self._allocations[key] = np.empty(shape, dtype)
        with lock:
            owners = self.__dict__.setdefault("_block_of", {})  # call site -> the block that last took it
            if owners.get(key) != block:  # the first use by a new block of this launch (blocks run one by one)
                owners[key] = block
                poison(res)
        return res

    def poison(res):
        """What a block finds in shared memory it has not written: garbage on a GPU, not the block before's
        values (the simulator keeps one array a launch) and not zeros.  NaN for floats, 0xA5 bytes (a large
        negative number) for integers, so that a read before a write shows."""
        if res.dtype.kind in "fc":
            res.fill(np.nan)
        else:
            res.view(np.uint8).fill(0xA5)

    kernelapi.FakeCUDAShared.array = array


def _codes(fn):
    """A Python function's code object and those nested in it (comprehensions, inner functions)."""
    codes, out = [fn.__code__], []
    while codes:
        code = codes.pop()
        out.append(code)
        codes.extend(c for c in code.co_consts if hasattr(c, "co_names"))
    return out


def _reachable_functions(fn) -> list:
    """A kernel's Python function and those of the device functions it calls, directly or through others
    (found by the global names their code uses; one reached through a module attribute is not found)."""
    from numba.cuda.simulator.kernel import FakeCUDAKernel

    found, todo = {id(fn): fn}, [fn]
    while todo:
        f = todo.pop()
        for code in _codes(f):
            for name in code.co_names:
                callee = f.__globals__.get(name)
                if isinstance(callee, FakeCUDAKernel) and id(callee.fn) not in found:
                    found[id(callee.fn)] = callee.fn
                    todo.append(callee.fn)
    return list(found.values())


# ids of the module globals that the running launch has swapped to its fake ``cuda`` module for its whole length
_SWAPPED_FOR_THE_LAUNCH: set = set()


def _patch_simulator_launches() -> None:
    """Run each simulated block's threads as greenlets in the launching thread, with the modules of the
    kernel's device functions swapped to the launch's fake ``cuda`` module once, for the whole launch.

    numba-cuda 0.30.4's simulator starts one Python thread per simulated thread and polls them in a loop
    that holds the GIL; a barrier then costs a GIL hand-over per thread, and each thread's start and join
    about half a millisecond.  It also makes a device function defined in another module see the fake
    ``cuda`` module by swapping that module's ``cuda`` global on entry and back on exit, under a per-module
    lock and a global one (``swapped_cuda_module``), on every device call.  So:

    * a block's threads are greenlets (``_run_block_as_greenlets``): the block runs each in turn up to its
      next barrier or its end, and starts the next round when every live thread has arrived, which is the
      simulator's own rule (threads that have returned do not count), without an OS thread or a lock;
    * the launch swaps, once, the module of every device function its kernel reaches by name
      (``_reachable_functions``) and holds them swapped until it ends; a device call into one of them
      calls the function directly.  One found another way (through a module attribute) still takes the
      simulator's own path, which stays correct.
    """
    import threading

    from numba.cuda.simulator import kernel as sim
    from numba.cuda.simulator import kernelapi

    original_call = sim.FakeCUDAKernel.__call__
    original_push = sim._push_kernel_context
    original_block_run = sim.BlockManager.run
    # the running launch's modules, one function each, per OS thread (the simulator's own state is global, so
    # two threads launching at once fail in it either way; this keeps one launch from taking another's modules)
    local = threading.local()

    def launching() -> list:
        if not hasattr(local, "stack"):
            local.stack = []
        return local.stack

    def __call__(self, *args):
        if self._device or sim._kernel_context:
            if id(self.fn.__globals__) in _SWAPPED_FOR_THE_LAUNCH:
                return self.fn(*args)
            return original_call(self, *args)
        reach = getattr(self, "_reachable_modules", None)
        if reach is None:
            reach = self._reachable_modules = list({id(f.__globals__): f
                                                    for f in _reachable_functions(self.fn)}.values())
        launching().append(reach)
        try:
            return original_call(self, *args)
        finally:
            launching().pop()

    @contextlib.contextmanager
    def push_kernel_context(fake_cuda_module):
        with original_push(fake_cuda_module), contextlib.ExitStack() as swaps:
            stack = launching()
            reach = stack[-1] if stack else []
            for f in reach:
                swaps.enter_context(kernelapi.swapped_cuda_module(f, fake_cuda_module))
            # only modules that now hold this launch's fake module (one still swapped by a launch that raised
            # keeps that launch's: its calls take the simulator's own path)
            ids = {id(f.__globals__) for f in reach if any(v is fake_cuda_module for v in f.__globals__.values())}
            _SWAPPED_FOR_THE_LAUNCH.update(ids)
            try:
                yield
            finally:
                _SWAPPED_FOR_THE_LAUNCH.difference_update(ids)

    def run_block(self, grid_point, *args):
        if self._debug:  # the simulator's debug mode traces each thread: its own threads
            return original_block_run(self, grid_point, *args)
        if _CONCURRENT.on:  # the simulator hands over blocks one by one: gather them, run them all at the last
            _CONCURRENT.pending.append(tuple(grid_point))
            if tuple(grid_point) == tuple(d - 1 for d in self._grid_dim):
                points, _CONCURRENT.pending = _CONCURRENT.pending, []
                _run_grid_concurrently(self._f, self._block_dim, points, args)
            return None
        return _run_block_as_greenlets(self._f, self._block_dim, grid_point, args)

    def yielding(original):
        def atomic(self, *args):
            old = original(self, *args)
            if _CONCURRENT.current is not None:  # another thread, of any resident block, may run now
                _CONCURRENT.wait(_READY)
            return old
        return atomic

    for name, op in list(vars(kernelapi.FakeCUDAAtomic).items()):
        if callable(op) and not name.startswith("_"):
            setattr(kernelapi.FakeCUDAAtomic, name, yielding(op))

    sim.FakeCUDAKernel.__call__ = __call__
    sim._push_kernel_context = push_kernel_context
    sim.BlockManager.run = run_block


ORDER_SEED = 0x5EED  # the simulated threads' order between barriers (``_run_block_as_greenlets``)
_READY, _RUNNING, _AT_BARRIER, _DONE = range(4)  # a simulated thread's state in ``_run_grid_concurrently``
# what the simulator's kernel API reads from ``threading.current_thread()``; a greenlet block sets them
_THREAD_NAMES = ("threadIdx", "blockIdx", "thread_id", "syncthreads", "syncthreads_count", "syncthreads_and",
                 "syncthreads_or")


def _become(me, block, point, block_dim) -> None:
    """Make the launching OS thread ``me`` look, to the simulator's kernel API, like thread ``point`` of ``block``."""
    me.blockIdx = _Dim3(*block)
    me.threadIdx = _Dim3(*point)
    me.thread_id = point[0] + block_dim[0] * (point[1] + block_dim[1] * point[2])


@contextlib.contextmanager
def _thread_api(me, barrier, votes_of):
    """Install on ``me`` the barrier and the three votes that simulated threads call, and put back what ``me``
    held when the block or launch ends.  ``votes_of()``: the running thread's block's vote array."""
    saved = {k: me.__dict__[k] for k in _THREAD_NAMES if k in me.__dict__}

    def vote(value, reduce):
        votes = votes_of()
        votes[tuple(me.threadIdx)] = value
        barrier()
        result = reduce(votes)
        barrier()  # nobody votes again before the whole block has read this vote
        return result

    try:
        me.syncthreads = barrier
        me.syncthreads_count = lambda v: int(vote(v, _np.count_nonzero))
        me.syncthreads_and = lambda v: 1 if vote(v, _np.all) else 0
        me.syncthreads_or = lambda v: 1 if vote(v, _np.any) else 0
        yield
    finally:
        for k in _THREAD_NAMES:
            me.__dict__.pop(k, None)
        me.__dict__.update(saved)


class _ConcurrentBlocks:
    """The concurrent-blocks mode's settings (``concurrent_blocks``) and the running launch's scheduler."""

    def __init__(self):
        self.on, self.resident, self.seed = False, 3, 1
        self.pending = []  # the launch's blocks so far (the simulator hands them over one by one)
        self.current = None  # the record of the simulated thread running now; None in the scheduler
        self.wait = None  # hands the running thread's turn back to the scheduler, in a given state


_CONCURRENT = _ConcurrentBlocks()


@contextlib.contextmanager
def concurrent_blocks(resident: int = 3, seed: int = 1):
    """While active, each simulated launch runs its blocks at once, as a GPU does, instead of one after another.

    Blocks start in a random order (seeded: a run is reproducible), ``resident`` at a time, each taking its
    place as one ends; a scheduler runs one ready thread of any resident block at a time, picked at random, up
    to its next barrier or atomic.  So a block that reads what another block of the same launch writes sees it
    half done, and one that waits for another (a scan's look-back) really waits.  Shared memory is each block's
    own.  A spin on a plain load never yields and would hang: wait on an atomic.  Slower than the default one
    block at a time, so tests use it where blocks talk to each other.  On a GPU it changes nothing."""
    if not IS_SIMULATOR:
        yield
        return
    if isinstance(resident, bool) or not isinstance(resident, int) or resident < 1:
        raise ValueError(f"resident must be an integer >= 1, got {resident!r}")
    saved = (_CONCURRENT.on, _CONCURRENT.resident, _CONCURRENT.seed)
    _CONCURRENT.on, _CONCURRENT.resident, _CONCURRENT.seed = True, resident, int(seed)
    try:
        yield
    finally:
        _CONCURRENT.on, _CONCURRENT.resident, _CONCURRENT.seed = saved
        _CONCURRENT.pending = []


def _run_grid_concurrently(fn, block_dim, points, args) -> None:
    """Run the blocks ``points`` of one launch at once (``concurrent_blocks``): one greenlet a thread, in the
    launching thread; a thread runs until it waits at a barrier, calls an atomic or returns, and a block's
    barrier opens when all its live threads wait there (threads that returned do not count, as in
    ``_run_block_as_greenlets``).  A thread that raises ends the launch: the others started are released into
    an abort error and the first error is raised, naming its thread and block."""
    import threading

    from greenlet import getcurrent, greenlet

    c = _CONCURRENT
    me = threading.current_thread()
    scheduler = getcurrent()
    rng = _np.random.default_rng([len(points), c.seed, ORDER_SEED])
    queue = [points[k] for k in rng.permutation(len(points))]
    threads, votes, resident = {}, {}, []  # per block: [thread point, greenlet, state, block point] records
    aborted = False

    def wait(state):
        c.current[2] = state
        scheduler.switch()
        if aborted:
            raise RuntimeError("abort flag set while waiting")

    def barrier():
        if aborted:
            raise RuntimeError("abort flag set on syncthreads call")
        wait(_AT_BARRIER)

    def become(record):
        _become(me, record[3], record[0], block_dim)

    with _thread_api(me, barrier, lambda: votes[c.current[3]]):
        c.wait = wait
        try:
            while queue or resident:
                while queue and len(resident) < c.resident:
                    block = queue.pop()
                    threads[block] = [[point, greenlet(lambda: fn(*args), parent=scheduler), _READY, block]
                                      for point in _np.ndindex(*block_dim)]
                    votes[block] = _np.zeros(block_dim, dtype=_np.bool_)
                    resident.append(block)
                ready = [record for block in resident for record in threads[block] if record[2] == _READY]
                if not ready:
                    raise RuntimeError(f"{fn.__name__}: every resident block's threads are waiting (deadlock)")
                record = ready[rng.integers(len(ready))]
                become(record)
                record[2], c.current = _RUNNING, record
                try:
                    record[1].switch()
                except Exception as exc:
                    aborted = True
                    c.current = None
                    for block in resident:
                        for other in threads[block]:
                            if other[1]:  # started and not dead: waiting, which now raises
                                become(other)
                                c.current = other
                                try:
                                    other[1].switch()
                                except Exception:
                                    pass  # its abort error, or what its clean-up raised: the first error stands
                    raise _named(exc, record[0], record[3]) from None
                finally:
                    c.current = None
                if record[1].dead:
                    record[2] = _DONE
                live = [r for r in threads[record[3]] if r[2] != _DONE]
                if live and all(r[2] == _AT_BARRIER for r in live):
                    for r in live:
                        r[2] = _READY
                if not live:
                    resident.remove(record[3])
                    del threads[record[3]], votes[record[3]]
        finally:
            c.current, c.wait = None, None


def _run_block_as_greenlets(fn, block_dim, grid_point, args) -> None:
    """Run one simulated block: one greenlet per thread, in the launching thread, rounds from barrier to barrier.

    Each round switches to every live thread in turn, in a seeded random order; a thread runs until it waits at a
    barrier or returns.
    When the round ends every live thread is at the barrier, so the next round releases them all.  The
    simulator's kernel API reads ``threadIdx``, ``blockIdx`` and the barriers from the current thread, so
    they are set on it before each switch and restored when the block ends.

    A thread that raises ends the block, as in the simulator: the threads waiting at a barrier are released
    into an abort error (each with its own ``threadIdx``, so its ``finally`` blocks see the right thread;
    every later barrier raises too, so none can wait again), those not started never start, and the first
    error is raised, naming its thread and block.
    """
    import threading

    from greenlet import getcurrent, greenlet

    me = threading.current_thread()
    scheduler = getcurrent()
    votes = _np.zeros(block_dim, dtype=_np.bool_)  # syncthreads_count / and / or: one vote per thread
    aborted = False

    def barrier():
        if aborted:
            raise RuntimeError("abort flag set on syncthreads call")
        scheduler.switch()
        if aborted:
            raise RuntimeError("abort flag set on syncthreads clear")

    def become(point):
        _become(me, grid_point, point, block_dim)

    with _thread_api(me, barrier, lambda: votes):
        live = [(point, greenlet(lambda: fn(*args), parent=scheduler)) for point in _np.ndindex(*block_dim)]
        # each round visits the live threads in a new order, seeded by the block so that a run is reproducible.  On a
        # GPU no thread runs first: in index order thread 0 always wrote before the others read, so a missing barrier
        # after its write (a ticket, a carry) passed every test
        order = _np.random.default_rng([*(int(c) for c in grid_point), ORDER_SEED])
        while live:
            waiting = []
            for index in order.permutation(len(live)):
                point, thread = live[index]
                become(point)
                try:
                    thread.switch()
                except Exception as exc:
                    aborted = True
                    for other_point, other in live:
                        if other:  # started and not dead: waiting at a barrier, which now raises
                            become(other_point)
                            try:
                                other.switch()
                            except Exception:
                                pass  # its abort error, or what its clean-up raised: the first error stands
                    raise _named(exc, point, grid_point) from None
                if not thread.dead:
                    waiting.append((point, thread))
            live = waiting


def _named(exc: Exception, point, grid_point) -> Exception:
    """The simulator's message for an error in a simulated thread: which thread of which block raised it."""
    where = f"tid={list(point)} ctaid={list(grid_point)}"
    try:
        named = type(exc)(f"{where}: {exc}" if str(exc) else where)
    except Exception:
        return exc
    return named.with_traceback(exc.__traceback__)


if IS_SIMULATOR:
    from numba.cuda.simulator.kernelapi import Dim3 as _Dim3

    _patch_simulator_shared_arrays()
    _patch_simulator_launches()


def device_name() -> str:
    """Human-readable name of the device the kernels run on."""
    if IS_SIMULATOR:
        return "CUDA simulator (CPU)"
    name = cuda.get_current_device().name
    return name.decode() if isinstance(name, bytes) else str(name)


def backend_description() -> str:
    """One line saying where kernels run, and why (for scripts to print)."""
    if not IS_SIMULATOR:
        return f"running on GPU: {device_name()}"
    why = ("no CUDA GPU was found, so the CUDA simulator was switched on"
           if FELL_BACK_TO_SIMULATOR else "NUMBA_ENABLE_CUDASIM=1 is set")
    return f"running in the CUDA simulator on the CPU ({why}); sizes are kept small and timings are not GPU timings"


def register_cap(variable: str, default: int | None) -> int | None:
    """A kernel's register cap: the environment variable ``variable`` if set (an integer from 16 to 255, or 0
    for none: the compiler's own choice), else ``default``.  A cap trades spills for occupancy, so it is a
    measured setting (``figures/PERF_NOTES.md``), and the variable lets one run measure the other side."""
    text = os.environ.get(variable)
    if text is None:
        return default
    try:
        value = int(text)
    except ValueError:
        value = -1
    if value != 0 and not 16 <= value <= 255:
        raise ValueError(f"{variable} must be 0 (no cap) or a register count from 16 to 255, got {text!r}")
    return value or None


def switch(variable: str, default: bool) -> bool:
    """A kernel's on/off setting: the environment variable ``variable`` if set ("1" on, "0" off), else
    ``default``.  Like ``register_cap``, for one run to measure the other side of a measured choice; Numba reads
    a module's global when it compiles, so the setting is fixed for the process and costs no branch."""
    text = os.environ.get(variable)
    if text is None:
        return default
    if text not in ("0", "1"):
        raise ValueError(f"{variable} must be 0 (off) or 1 (on), got {text!r}")
    return text == "1"


def choice(variable: str, default: int, allowed: tuple) -> int:
    """A kernel's setting among a few integers: the environment variable ``variable`` if set, else ``default``
    (fixed for the process, like ``switch``)."""
    text = os.environ.get(variable)
    if text is None:
        return default
    if text not in {str(a) for a in allowed}:
        raise ValueError(f"{variable} must be one of {', '.join(map(str, allowed))}, got {text!r}")
    return int(text)


def jit_kernel(max_registers: int | None = None):
    """``cuda.jit`` with at most ``max_registers`` registers a thread (None: no cap).  The simulator's jit takes
    no such option and has no registers to cap, so it gets plain ``cuda.jit``."""
    if IS_SIMULATOR or max_registers is None:
        return cuda.jit
    return cuda.jit(max_registers=max_registers)
