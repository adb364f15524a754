"""Meshes with trimesh: YCB scans read from STL, our own models as trimesh primitives.

Used by the object catalogue (:func:`shared.objects.load_mesh`), which re-centres them into the
object frame. ``trimesh`` is imported on first use: it takes ~1.7 s, and most importers of the
catalogue (the agent, the recorder) need no mesh.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    import trimesh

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


def shape_mesh(shape: Shape) -> trimesh.Trimesh:
    """A trimesh primitive of our own model in its object frame (bottom at z = 0)."""
    import trimesh

    if isinstance(shape, Annulus):
        m = trimesh.creation.annulus(
            r_min=shape.inner_radius, r_max=shape.outer_radius, height=shape.width, sections=ROUND_SECTIONS
        )
        m.apply_translation([0.0, 0.0, shape.width / 2])
        return m
    if isinstance(shape, Cylinder):
        m = trimesh.creation.cylinder(radius=shape.radius, height=shape.height, sections=ROUND_SECTIONS)
        m.apply_translation([0.0, 0.0, shape.height / 2])
        return m
    boxes = trimesh.util.concatenate([trimesh.creation.box(bounds=np.asarray(b)) for b in shape.boxes])
    assert isinstance(boxes, trimesh.Trimesh)  # a concatenation of meshes is a mesh
    return boxes


def recentre(vertices: NDArray[np.float64]) -> NDArray[np.float64]:
    """Shift so the bounding box is centred in x, y and its bottom lies at z = 0."""
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    return vertices - np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]])
