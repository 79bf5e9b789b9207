"""Measurements on cloth shapes, in numpy only: triangle angles, how far one final shape is from another, and the
partly folded sheet the quadtree is studied on.  The tasks call them on their runs; ``assemble`` calls
``add_deviations`` on the final shapes the tasks hand back (shapes never go into report.json, their numbers do).
"""

from __future__ import annotations

import numpy as np

from validation.grids import flat_grid, grid_springs, triangulate_grid

GOOD_REFERENCE = 0.35  # R/L: the run in the paper's good band every other is compared with (its middle)


def triangle_angles_deg(x: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(f, 3) interior angles in degrees of each triangle of ``faces`` at positions ``x``."""
    p = x[faces]  # (f, 3, 3)
    out = np.empty(faces.shape, float)
    for k in range(3):
        a, b, c = p[:, k], p[:, (k + 1) % 3], p[:, (k + 2) % 3]
        u, v = b - a, c - a
        cos = np.einsum("ij,ij->i", u, v) / np.maximum(np.linalg.norm(u, axis=1) * np.linalg.norm(v, axis=1), 1e-300)
        out[:, k] = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
    return out


def angle_record(x: np.ndarray, faces: np.ndarray, nx: int, ny: int) -> dict:
    """The largest triangle angle of a final shape two ways: the mesh's own faces (split once, on the rest shape)
    and each quad split along its shorter diagonal in this shape (Fig. 11's rule applied now); and the share of
    obtuse triangles of the second."""
    fixed = triangle_angles_deg(x, faces).max(axis=1)
    split = triangle_angles_deg(x, triangulate_grid(x, nx, ny)).max(axis=1)
    return {"max_angle_deg": float(fixed.max()), "max_angle_split_deg": float(split.max()),
            "obtuse_share_split": float(np.mean(split > 90.0 + 1e-9))}


def deviation(x: np.ndarray, ref: np.ndarray, rest_length: float) -> tuple[float, float]:
    """(median, 95th percentile) over particles of |x - ref| / L."""
    d = np.linalg.norm(np.asarray(x) - np.asarray(ref), axis=1) / rest_length
    return float(np.median(d)), float(np.quantile(d, 0.95))


def reference_radius(radii) -> float | None:
    """The radius of the good band [0.3, 0.4) nearest its middle, which every run of a scene is compared with."""
    good = [r for r in radii if 0.3 - 1e-12 <= r < 0.4]
    return min(good, key=lambda r: (abs(r - GOOD_REFERENCE), r)) if good else None


def add_deviations(records, shapes: dict, key: str = "R_over_L", reference=reference_radius) -> None:
    """Give each record (a scene run at one ``key`` value, its final shape in ``shapes[(scene, value)]`` as
    (x, rest length)) its deviation from its scene's reference run (``reference`` of the scene's values):
    ``dev_median_over_L``, ``dev_p95_over_L``, ``dev_reference_<key>`` (None where the scene has no reference)."""
    ref_key = "dev_reference_R" if key == "R_over_L" else f"dev_reference_{key}"
    for scene in dict.fromkeys(r["scene"] for r in records):
        rs = [r for r in records if r["scene"] == scene]
        ref_value = reference([r[key] for r in rs if (scene, r[key]) in shapes])
        for r in rs:
            r[ref_key], r["dev_median_over_L"], r["dev_p95_over_L"] = None, None, None
            if ref_value is None or (scene, r[key]) not in shapes:
                continue
            x, rest = shapes[(scene, r[key])]
            ref, _ = shapes[(scene, ref_value)]
            r[ref_key] = ref_value
            r["dev_median_over_L"], r["dev_p95_over_L"] = deviation(x, ref, rest)


def partly_folded_sheet(n: int, folded_share: float, spacing: float = 0.01, gap: float = 1.2, fall: float = 1.0):
    """A sheet of about n particles in two layers of one row-major grid (the hierarchy's topology: nx x 2ny), the
    upper layer ``gap`` L above the lower and falling ``fall`` L in the step (onto it: Fig. 12's sheet), slid
    sideways so that only
    ``folded_share`` of the cloth lies over the other layer: a large frame where part of the cloth touches itself
    and the rest only its neighbours (the quadtree's case).  (x0, x1, springs, (nx, 2 ny))."""
    nx = max(2, int(round(np.sqrt(n / 2))))
    ny = max(2, int(round(n / 2 / nx)))
    width = (nx - 1) * spacing
    lower = flat_grid(nx, ny, spacing)
    # slid by (1 - share) of the width: the layers overlap over share of their width, so that share of the
    # cloth's particles lie over or under the other layer
    upper = flat_grid(nx, ny, spacing, z=gap * spacing) + [spacing / 2 + (1.0 - folded_share) * width, 0.0, 0.0]
    x0 = np.concatenate([lower, upper])
    x1 = np.concatenate([lower, upper - [0.0, 0.0, fall * spacing]])
    springs = np.concatenate([grid_springs(nx, ny), grid_springs(nx, ny) + nx * ny])
    return x0, x1, springs, (nx, 2 * ny)


def subsampled(shape: dict, target: int = 60) -> dict:
    """A final shape's grid subsampled to about target x target particles (a picture of a million particles
    still draws), keeping its first and last rows and columns."""
    nx, ny = shape["nx"], shape["ny"]
    ix = np.unique(np.r_[np.arange(0, nx, max(1, nx // target)), nx - 1])
    iy = np.unique(np.r_[np.arange(0, ny, max(1, ny // target)), ny - 1])
    ids = (iy[:, None] * nx + ix[None, :]).ravel()
    return {"x": np.asarray(shape["x"], np.float32)[ids], "nx": len(ix), "ny": len(iy),
            "rest_length": shape["rest_length"]}


def save_shapes(path, shapes: dict) -> None:
    """``shapes`` {(kind, scene, value): shape} into one .npz (each subsampled): what ``--merge`` and the final-shape
    pictures read back with ``load_shapes``."""
    arrays = {}
    for (kind, scene, value), shape in shapes.items():
        small = subsampled(shape)
        key = f"{kind}|{scene}|{value!r}"
        arrays[key + "|x"] = small["x"]
        arrays[key + "|grid"] = np.array([small["nx"], small["ny"]], np.int64)
        arrays[key + "|L"] = np.array(small["rest_length"])
    np.savez_compressed(path, **arrays)


def load_shapes(path) -> dict:
    out = {}
    with np.load(path) as data:
        for name in data.files:
            if not name.endswith("|x"):
                continue
            key = name[:-2]
            kind, scene, value = key.split("|")
            nx, ny = (int(v) for v in data[key + "|grid"])
            out[(kind, scene, float(value))] = {"x": data[name], "nx": nx, "ny": ny,
                                                "rest_length": float(data[key + "|L"])}
    return out
