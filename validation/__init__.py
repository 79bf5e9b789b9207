"""Validation of the particle method: references, checks, scenes and the report."""

import kernels  # noqa: F401  (first: it picks the CUDA backend before numba is imported)
