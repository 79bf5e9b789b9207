"""Save, load and export simulation frames.

A frame is one step: ``x0`` (start), ``x1`` (end) and the faces.  Frames are
stored losslessly as ``.npz``; for looking at them, ``export_mesh`` writes any
format meshio knows (``.obj``, ``.ply``, ...) through meshio rather than a
hand-written writer, so every mesh viewer opens the result.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np


def save_frame(path, x0, x1, faces) -> Path:
    path = Path(path)
    np.savez_compressed(path, x0=np.asarray(x0, np.float64), x1=np.asarray(x1, np.float64),
                        faces=np.asarray(faces, np.int64))
    return path if path.suffix == ".npz" else path.with_suffix(path.suffix + ".npz")


def load_frame(path):
    with np.load(path) as data:
        return data["x0"], data["x1"], data["faces"]


def export_mesh(path, x, faces) -> Path:
    """Write positions x (n, 3) and triangles to path; the suffix picks the format.

    The points and faces are checked first (finite (n, 3) points, (f, 3) integer faces indexing them): a
    viewer given an out-of-range index shows garbage or crashes, far from the cause.
    """
    import meshio  # here, not at the module's top: a run that writes no mesh (a GPU image without meshio) needs none

    from kernels.inputs import as_points
    from kernels.triangles import as_faces

    points = as_points("x", x)
    faces = as_faces(faces, len(points)).astype(np.int64)
    path = Path(path)
    meshio.write(path, meshio.Mesh(points, [("triangle", faces)]))
    return path


def read_mesh(path):
    """(points float64, faces int64) of a triangle mesh file (PLY, OBJ, ...)."""
    import meshio

    mesh = meshio.read(path)
    tris = [c.data for c in mesh.cells if c.type == "triangle"]
    if not tris:
        raise ValueError(f"{path} holds no triangles")
    return np.asarray(mesh.points, np.float64), np.concatenate(tris).astype(np.int64)
