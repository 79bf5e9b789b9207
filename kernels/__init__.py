"""GPU particle-based self-collision detection for cloth (Ji & Liu 2011), in Numba CUDA.

Importing this package picks the CUDA backend first (see ``backend``): a real
GPU when the driver reports one, otherwise the CUDA simulator.
"""

from .backend import IS_SIMULATOR, backend_description, device_name  # noqa: F401  (must be first)
from .detect import (GRAPH_METHODS, METHODS, TOPOLOGY_METHODS, DetectResult, DeviceDetectResult,  # noqa: E402,F401
                     ExclusionTable, Workspace, block_sizes, detect, launch_detection)
from .triangles import TriangleResult, detect_triangles  # noqa: E402,F401

__all__ = ["detect", "launch_detection", "block_sizes", "DetectResult", "DeviceDetectResult", "Workspace", "ExclusionTable", "METHODS", "TOPOLOGY_METHODS",
           "GRAPH_METHODS", "detect_triangles", "TriangleResult", "IS_SIMULATOR", "device_name", "backend_description"]
