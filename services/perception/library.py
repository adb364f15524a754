"""The model library: what perception knows about each catalogue object, built from its mesh.

For every detectable catalogue object it holds surface samples with outward normals (the ICP
target), the height and footprint (identification by shape and size), the colour (identification
by appearance), the yaw hypotheses the pose search needs, and the object's *measured* yaw
symmetry: the mesh is rotated about its z axis and compared with itself, so an object whose
untextured shape looks the same after a half turn (the potted-meat tin, the cracker box) is
scored and reported as such, whatever its name suggests.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from shared import objects as catalogue

FloatArray = NDArray[np.float64]

#: Extra mean surface distance (m), beyond the sampling noise, under which a rotated mesh counts
#: as the same shape.
SYMMETRY_TOLERANCE = 0.001


@dataclass(frozen=True)
class ObjectModel:
    """Perception's view of one catalogue object (object frame: bottom-face centre, z up)."""

    name: str
    object_class: str  # catalogue name (== name; the wire field of its detections)
    points: FloatArray  # (N, 3) surface samples
    normals: FloatArray  # (N, 3) outward unit normals
    size: FloatArray  # (3,) bounding-box extents
    color: FloatArray  # (3,) RGB 0..1
    #: "cylindrical" (any yaw), "twofold" (yaw and yaw + 180 deg look alike) or "none".
    yaw_symmetry: str
    #: Yaw offsets (rad) tried from the footprint angle; few for boxes, many for the mug.
    yaw_hypotheses: tuple[float, ...]
    #: Indices of points on a part that fixes the yaw of an otherwise round object (mug handle).
    yaw_feature: NDArray[np.int64]

    @property
    def height(self) -> float:
        return float(self.size[2])

    @property
    def report_symmetry(self) -> str:
        """Symmetry as the scene message spells it."""
        return {"cylindrical": "cylindrical", "twofold": "box", "none": "none"}[self.yaw_symmetry]

    def symmetric_yaws(self) -> tuple[float, ...]:
        """Yaw rotations that map the shape onto itself (excluding the continuum of cylinders)."""
        return (0.0, math.pi) if self.yaw_symmetry == "twofold" else (0.0,)


def sample_surface(
    vertices: FloatArray, faces: NDArray[np.int32], n: int, seed: int = 0
) -> tuple[FloatArray, FloatArray]:
    """``n`` area-weighted random surface points of a mesh and their face normals."""
    tri = vertices[faces]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area = 0.5 * np.linalg.norm(cross, axis=1)
    keep = area > 1e-14
    tri, cross, area = tri[keep], cross[keep], area[keep]
    rng = np.random.default_rng(seed)
    idx = rng.choice(len(tri), size=n, p=area / area.sum())
    r1 = np.sqrt(rng.random(n))
    r2 = rng.random(n)
    t = tri[idx]
    pts = (1 - r1)[:, None] * t[:, 0] + (r1 * (1 - r2))[:, None] * t[:, 1] + (r1 * r2)[:, None] * t[:, 2]
    nrm = cross[idx] / np.linalg.norm(cross[idx], axis=1, keepdims=True)
    return pts, nrm


def _orient_outward(points: FloatArray, normals: FloatArray) -> FloatArray:
    """Flip normals that point into the object (robust to inconsistent STL winding).

    A normal points outward when a short step along it leaves the surface cloud's local side:
    it is compared with the direction from the local centroid of a larger neighbourhood.
    """
    tree = cKDTree(points)
    _, nb = tree.query(points, k=24)
    centroid = points[nb].mean(axis=1)
    out = points - centroid
    sign = np.sign(np.sum(out * normals, axis=1))
    sign[sign == 0] = 1.0
    # Where the local centroid is uninformative (flat patches), fall back to the global centre.
    flat = np.linalg.norm(out, axis=1) < 1e-3
    centre = np.array([0.0, 0.0, points[:, 2].mean()])
    g = np.sign(np.sum((points - centre) * normals, axis=1))
    g[g == 0] = 1.0
    sign[flat] = g[flat]
    return normals * sign[:, None]


def measure_yaw_symmetry(
    points: FloatArray, reference: FloatArray, tolerance: float = SYMMETRY_TOLERANCE
) -> str:
    """``cylindrical``, ``twofold`` or ``none`` by comparing the shape with itself rotated about z.

    ``reference`` is an independent surface sample of the same mesh: its mean distance to
    ``points`` is the sampling noise that a perfect symmetry would still show.
    """
    tree = cKDTree(points)
    noise = float(tree.query(reference)[0].mean())
    tolerance = noise + tolerance

    def mismatch(angle: float) -> float:
        c, s = math.cos(angle), math.sin(angle)
        rot = points @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]).T
        return float(tree.query(rot)[0].mean())

    if max(mismatch(a) for a in np.linspace(0.3, math.pi, 8)) < tolerance:
        return "cylindrical"
    if mismatch(math.pi) < tolerance:
        return "twofold"
    return "none"


def _yaw_feature(points: FloatArray, yaw_symmetry: str) -> NDArray[np.int64]:
    """Points far outside the object's round core (the mug's handle); empty for other shapes."""
    if yaw_symmetry != "none":
        return np.zeros(0, dtype=np.int64)
    r = np.linalg.norm(points[:, :2] - np.median(points[:, :2], axis=0), axis=1)
    core = np.percentile(r, 60)
    feature = np.nonzero(r > core * 1.25)[0]
    # Only meaningful when the feature is a small part (a handle), not a box's corners.
    if len(feature) > 0.15 * len(points):
        return np.zeros(0, dtype=np.int64)
    return feature.astype(np.int64)


def _hypotheses(yaw_symmetry: str, size: FloatArray, has_feature: bool) -> tuple[float, ...]:
    if yaw_symmetry == "cylindrical":
        return (0.0,)
    if has_feature:
        return tuple(k * math.pi / 6 for k in range(12))  # round with a handle: try all around
    aspect = max(size[0], size[1]) / max(min(size[0], size[1]), 1e-6)
    if aspect > 1.2:  # a box-like footprint: its rectangle fixes the yaw up to quarter turns
        return tuple(k * math.pi / 2 for k in range(4))
    return tuple(k * math.pi / 6 for k in range(12))  # round-ish with a feature (mug)


def surface_area(vertices: FloatArray, faces: NDArray[np.int32]) -> float:
    tri = vertices[faces]
    return float(0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum())


def build_model(name: str, spacing: float = 0.003, seed: int = 0) -> ObjectModel:
    """Model of ``name`` with surface samples about ``spacing`` apart.

    The spacing matters: distances to a sampled surface overestimate the true point-to-surface
    distance by up to half the spacing, which would make large objects look like poor fits.
    """
    obj = catalogue.get(name)
    verts, faces = catalogue.load_mesh(name)
    n_points = int(np.clip(surface_area(np.asarray(verts), np.asarray(faces)) / spacing**2, 1000, 20000))
    pts, nrm = sample_surface(np.asarray(verts), np.asarray(faces), n_points, seed=seed)
    nrm = _orient_outward(pts, nrm)
    size = verts.max(axis=0) - verts.min(axis=0)
    ref, _ = sample_surface(np.asarray(verts), np.asarray(faces), n_points, seed=seed + 1)
    sym = measure_yaw_symmetry(pts, ref)
    declared = {"cylindrical": "cylindrical", "box": "twofold"}.get(obj.symmetry)
    if declared is not None and sym == "none":
        sym = declared  # the catalogue asserts a symmetry the scan only approximates
    feature = _yaw_feature(pts, sym)
    return ObjectModel(
        name=name,
        object_class=name,
        points=pts,
        normals=nrm,
        size=np.asarray(size, dtype=np.float64),
        color=np.asarray(obj.color[:3], dtype=np.float64),
        yaw_symmetry=sym,
        yaw_hypotheses=_hypotheses(sym, size, len(feature) > 0),
        yaw_feature=feature,
    )


class ModelLibrary:
    """All detectable catalogue objects as :class:`ObjectModel` (built once, cached)."""

    def __init__(self, names: list[str] | None = None, spacing: float = 0.003) -> None:
        chosen = names if names is not None else catalogue.names(detectable_only=True)
        for n in chosen:
            if not catalogue.get(n).detectable:
                raise ValueError(
                    f"{n!r} is declared-only (not detectable); it cannot be in the model library"
                )
        self.models: dict[str, ObjectModel] = {n: _cached_model(n, spacing) for n in chosen}

    def __getitem__(self, name: str) -> ObjectModel:
        try:
            return self.models[name]
        except KeyError:
            raise catalogue.UnknownObjectError(
                f"{name!r} is not in the model library; known: {', '.join(self.models)}"
            ) from None

    def __iter__(self):  # type: ignore[no-untyped-def]
        return iter(self.models.values())

    def __len__(self) -> int:
        return len(self.models)


@functools.cache
def _cached_model(name: str, spacing: float) -> ObjectModel:
    return build_model(name, spacing)
