"""Compile every kernel of the ``kernels`` package for a real GPU (sm_90 PTX), without a GPU.

    NUMBA_ENABLE_CUDASIM=0 python -m validation.bench.compile_check [KERNEL ...]

The simulator runs kernels as Python, so it accepts code a GPU compiler rejects (an atomic on a type the
hardware lacks, a math function libdevice does not have, a type that does not unify).  GPU time is
scarce, so this compiles each kernel for compute capability 9.0 from argument types like the ones the
methods pass (``numba.typeof`` of small host arrays: C-contiguous, as device arrays are), and exits 1
naming the kernels that fail.  ``tests/test_compile.py`` runs it in a fresh interpreter.

The examples live beside what they compile: each method's ``compile_examples()`` (``kernels.methods``:
the kernels its hooks launch) and each kernel module's module-level ``compile_examples()`` (kernels no
method launches), found by walking the package; a kernel of the package with neither fails the check by
name.  Named kernels (``KERNEL ...``) compile only those.

It also reads each kernel's PTX for float64 arithmetic.  Numba types a bare literal such as ``1.0`` as
float64, so ``rest * (1.0 + stretch)`` on float32 data compiles to float64 on a GPU (half the float32 rate on
an H100, far less on other cards), while the simulator under NumPy 2 keeps float32: the GPU would then run a
different computation from the one the tests checked.  Every kernel must be float32 only, except those in
``FLOAT64_BY_DESIGN``, which must still contain float64 (an entry that no longer does is stale, and shows
that the reading finds what it looks for).
"""

from __future__ import annotations

import importlib
import pkgutil
import sys
import time

from validation.bench.ptx import compile_ptx, compile_without_a_gpu


# kernels whose float64 arithmetic is on purpose, and why
FLOAT64_BY_DESIGN = {
    "bounds_and_cell_size": "box sides in float64, where the difference of two float32 is exact (spatial_hash)",
    "hash_cells": "cell coordinates from float64 box centres, exact for float32 corners (spatial_hash)",
    "hash_cells_runs": "the same cell coordinates as hash_cells, another bucket of them (spatial_hash_runs)",
}


def float64_instructions(ptx: str) -> list[str]:
    """The PTX instructions (not declarations or comments) that work on float64 (``.f64`` in their type)."""
    instructions = [line.strip() for line in ptx.splitlines()]
    # an instruction starts with its opcode or a predicate (@%p); declarations start with '.', labels with '$'
    instructions = [line for line in instructions if line[:1].isalpha() or line.startswith("@")]
    return [line for line in instructions if ".f64" in line]


def kernel_modules():
    """Every module of the ``kernels`` package, imported (``pkgutil``), in a fixed order; not ``__main__`` modules,
    which are commands (``python -m kernels.methods``)."""
    import kernels

    return [importlib.import_module(info.name) for info in pkgutil.walk_packages(kernels.__path__, "kernels.")
            if not info.name.endswith(".__main__")]


def cases() -> dict:
    """{kernel: example arguments} for every kernel the compile check compiles: each registered method's
    (``Method.compile_examples``), then each kernel module's own ``compile_examples()`` (kernels of no method:
    the scan's, the cloth's, the triangles', the roofline's, the harnesses')."""
    from kernels.methods import compile_examples

    found = dict(compile_examples())
    for module in kernel_modules():
        of_module = getattr(module, "compile_examples", None)
        if callable(of_module) and getattr(of_module, "__module__", None) == module.__name__:  # its own, not imported
            for kernel, args in of_module().items():
                found.setdefault(kernel, args)
    return found


def uncovered_kernels(covered) -> list[str]:
    """Kernels (``@cuda.jit``, not device functions) of the ``kernels`` package that ``cases`` leaves out."""
    names = set()
    for module in kernel_modules():
        for name, obj in vars(module).items():
            options = getattr(obj, "targetoptions", None)
            if (options is not None and not options.get("device") and hasattr(obj, "py_func")
                    and obj.py_func.__module__ == module.__name__):
                names.add(f"{module.__name__}.{name}")
    return sorted(names - {f"{k.py_func.__module__}.{k.py_func.__name__}" for k in covered})


def main(argv=None) -> int:
    """Compile every kernel of ``cases`` (or those named in ``argv``); 0 if all compile as float32 only."""
    argv = sys.argv[1:] if argv is None else argv
    try:
        compile_without_a_gpu()
    except RuntimeError as exc:
        print(exc, file=sys.stderr)
        return 2
    failed = []
    every = cases()
    for name in [] if argv else uncovered_kernels(every):  # a new kernel must be compiled here too
        failed.append(name)
        print(f"FAILED {name}: a kernel without a compile example (add one to the compile_examples() of the method "
              f"that launches it, or of its own module if no method does)")
    chosen = {k: a for k, a in every.items() if not argv or k.py_func.__name__ in argv}
    for missing in sorted(set(argv) - {k.py_func.__name__ for k in chosen}):
        failed.append(missing)
        print(f"FAILED {missing}: no kernel of that name has a compile example")
    for kernel, args in chosen.items():
        name = kernel.py_func.__name__
        t = time.perf_counter()
        try:
            ptx = compile_ptx(kernel, args)
        except Exception as exc:  # report every kernel, not just the first
            failed.append(name)
            print(f"FAILED {name}: {type(exc).__name__}: {str(exc).splitlines()[0][:300]}")
            continue
        wide = float64_instructions(ptx)
        if wide and name not in FLOAT64_BY_DESIGN:
            failed.append(name)
            print(f"FAILED {name}: {len(wide)} float64 instructions, e.g. '{wide[0]}' (a bare float literal? use "
                  f"np.float32 constants, or add it to FLOAT64_BY_DESIGN with the reason)")
            continue
        if not wide and name in FLOAT64_BY_DESIGN:
            failed.append(name)
            print(f"FAILED {name}: listed in FLOAT64_BY_DESIGN but has no float64 instruction (a stale entry)")
            continue
        print(f"ok {name} ({time.perf_counter() - t:.1f} s{', float64 by design' if wide else ''})")
    print(f"{len(failed)} of {len(chosen)} kernels failed to compile for sm_90 as float32 "
          f"({', '.join(failed)})" if failed else
          f"all {len(chosen)} kernels compile for sm_90, float32 only but "
          f"{len(FLOAT64_BY_DESIGN.keys() & {k.py_func.__name__ for k in chosen})} by design")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
