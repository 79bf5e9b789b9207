"""The registry of detection methods: every module of this package that exports ``METHOD`` is one.

Adding a method is adding one file here (see ``base.Method`` for the three hooks).  ``METHODS`` lists
the names that work on any point cloud, ``TOPOLOGY_METHODS`` those that also need the cloth's grid,
``GRAPH_METHODS`` those whose frame can be captured as one CUDA graph.
"""

from __future__ import annotations

import importlib
import pkgutil

from .base import Frame, Method  # noqa: F401


def _discover() -> dict[str, Method]:
    found = []
    for info in pkgutil.iter_modules(__path__):
        if info.name != "base":
            method = getattr(importlib.import_module(f"{__name__}.{info.name}"), "METHOD", None)
            if isinstance(method, Method):
                found.append(method)
    return {m.name: m for m in sorted(found, key=lambda m: (m.order, m.name))}


REGISTRY: dict[str, Method] = _discover()
METHODS: tuple[str, ...] = tuple(name for name, m in REGISTRY.items() if not m.needs_grid)
TOPOLOGY_METHODS: tuple[str, ...] = tuple(name for name, m in REGISTRY.items() if m.needs_grid)
GRAPH_METHODS: tuple[str, ...] = tuple(name for name, m in REGISTRY.items() if m.graphable)


def get(name) -> Method:
    """The method called ``name``, or ValueError listing the choices."""
    if not isinstance(name, str) or name not in REGISTRY:
        raise ValueError(f"method must be one of {tuple(REGISTRY)}, got {name!r}")
    return REGISTRY[name]
