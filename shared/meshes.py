"""Meshes: YCB scans read from STL with trimesh, our own models generated (see shape_mesh).

Used by the object catalogue (:func:`shared.objects.load_mesh`), which re-centres them into the
object frame. ``trimesh`` is imported on first use: it takes ~1.7 s, and most importers of the
catalogue (the agent, the recorder) need no mesh.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

#: Sections of the generated round shapes (a 48-gon: 0.2 % short of the circle's area).
ROUND_SECTIONS = 48


Vec3 = tuple[float, float, float]
Box = tuple[Vec3, Vec3]


@dataclass(frozen=True)
class Annulus:
    """A ring lying flat: axis z, bottom face at z = 0."""

    outer_radius: float
    inner_radius: float
    width: float


@dataclass(frozen=True)
class Cylinder:
    """A solid post: axis z, bottom face at z = 0."""

    radius: float
    height: float


@dataclass(frozen=True)
class Boxes:
    """A union of boxes (``lo``, ``hi`` corners in the object frame)."""

    boxes: tuple[Box, ...]


Shape = Annulus | Cylinder | Boxes


#: vertices equal to this many decimals (m: the µm) are one vertex of a scan
MERGE_DECIMALS = 6


def scan_mesh(path: Path) -> tuple[NDArray[np.float64], NDArray[np.int32]]:
    """Indexed mesh of a YCB STL scan: equal vertices merged, faces that collapse dropped.

    Vertices come in lexicographic order of their µm-rounded coordinates and faces in file
    order, so the arrays do not depend on trimesh's hashing (perception samples by face).
    """
    import trimesh

    try:
        mesh = trimesh.load_mesh(path, file_type="stl", process=False)
    except Exception as e:  # trimesh raises many kinds for a bad file
        raise ValueError(f"{path} is not a readable STL file ({e})") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ValueError(f"{path} is not a readable STL file (no triangles)")
    mesh.merge_vertices(digits_vertex=MERGE_DECIMALS)
    f = np.asarray(mesh.faces)
    mesh.update_faces((f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2]))
    verts = np.asarray(mesh.vertices, dtype=np.float64)
    order = np.lexsort(np.round(verts, MERGE_DECIMALS).T[::-1])
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    return verts[order], rank[np.asarray(mesh.faces)].astype(np.int32)


def _annulus(
    r_out: float, r_in: float, height: float, n: int
) -> tuple[NDArray[np.float64], NDArray[np.int32]]:
    """A closed ring (axis z, bottom at z = 0); ``r_in = 0`` gives a post whose axis vertices
    coincide (merged by the caller)."""
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)
    c, s = np.cos(a), np.sin(a)
    rims = [(r_out, 0.0), (r_out, height), (r_in, 0.0), (r_in, height)]
    verts = np.concatenate([np.stack([r * c, r * s, np.full(n, z)], 1) for r, z in rims])
    i = np.arange(n)
    j = (i + 1) % n
    ob, ot, ib, it = i, n + i, 2 * n + i, 3 * n + i
    obj, otj, ibj, itj = j, n + j, 2 * n + j, 3 * n + j
    quads = [
        [ob, obj, otj], [ob, otj, ot],  # outer wall
        [ib, itj, ibj], [ib, it, itj],  # inner wall
        [ot, otj, itj], [ot, itj, it],  # top
        [ob, ibj, obj], [ob, ib, ibj],  # bottom
    ]  # fmt: skip
    faces = np.stack([np.stack(q, axis=1) for q in quads], axis=1).reshape(-1, 3)
    return verts, faces.astype(np.int32)


def _merged(
    verts: NDArray[np.float64], faces: NDArray[np.int32]
) -> tuple[NDArray[np.float64], NDArray[np.int32]]:
    """Equal vertices (to the µm) merged, in sorted order; faces that collapse dropped."""
    uniq, inverse = np.unique(
        np.round(verts[faces].reshape(-1, 3), MERGE_DECIMALS), axis=0, return_inverse=True
    )
    f = inverse.reshape(-1, 3).astype(np.int32)
    keep = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])
    return uniq.astype(np.float64), f[keep]


def _box(lo: Vec3, hi: Vec3) -> tuple[NDArray[np.float64], NDArray[np.int32]]:
    (x0, y0, z0), (x1, y1, z1) = lo, hi
    v = [
        [x0, y0, z0],
        [x1, y0, z0],
        [x1, y1, z0],
        [x0, y1, z0],
        [x0, y0, z1],
        [x1, y0, z1],
        [x1, y1, z1],
        [x0, y1, z1],
    ]
    f = [[0, 2, 1], [0, 3, 2], [4, 5, 6], [4, 6, 7], [0, 1, 5], [0, 5, 4],
         [1, 2, 6], [1, 6, 5], [2, 3, 7], [2, 7, 6], [3, 0, 4], [3, 4, 7]]  # fmt: skip
    return np.asarray(v, dtype=np.float64), np.asarray(f, dtype=np.int32)


def shape_mesh(shape: Shape) -> tuple[NDArray[np.float64], NDArray[np.int32]]:
    """The mesh of our own model in its object frame (bottom at z = 0), closed and wound outward.

    Generated here, not with ``trimesh.creation``: trimesh's annulus, cylinder and box have the
    same vertices and surface but split each quad along the other diagonal, and perception's
    area-weighted surface samples of the model (its ICP template) then differ — measured: the
    objects posed around the ring holder (tests/perception/test_support.py) dropped from 12/12
    to 11/12.
    """
    if isinstance(shape, Annulus):
        return _annulus(shape.outer_radius, shape.inner_radius, shape.width, ROUND_SECTIONS)
    if isinstance(shape, Cylinder):
        return _merged(*_annulus(shape.radius, 0.0, shape.height, ROUND_SECTIONS))
    parts = [_box(lo, hi) for lo, hi in shape.boxes]
    offsets = np.cumsum([0] + [len(v) for v, _ in parts[:-1]])
    verts = np.concatenate([v for v, _ in parts])
    faces = np.concatenate([f + o for (_, f), o in zip(parts, offsets, strict=True)]).astype(np.int32)
    return verts, faces


def recentre(vertices: NDArray[np.float64]) -> NDArray[np.float64]:
    """Shift so the bounding box is centred in x, y and its bottom lies at z = 0."""
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    return vertices - np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]])
