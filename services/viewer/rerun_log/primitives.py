"""Small conversions for drawing: entity names, labels, catalogue meshes, covariance
ellipsoids, poses as transforms, evenly spread indices."""

import functools

import numpy as np
import rerun as rr

from shared import objects as catalogue
from shared.geometry import matrix_to_quat


def entity_name(name: str) -> str:
    """A name made safe as one entity-path part (object and skill names may contain anything)."""
    return rr.escape_entity_path_part(name) if name else "_"


def covariance_ellipsoids(cov: np.ndarray, sigma: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
    """Half-sizes (N, 3) and quaternions (N, 4, xyzw) of the ``sigma`` ellipsoids of 3x3 covariances.

    Eigen-decomposition: the axes are the eigenvectors, the half-lengths ``sigma * sqrt(λ)``.
    Tiny negative eigenvalues from round-off are clipped to zero; the eigenvector basis is made
    right-handed so it is a rotation.
    """
    cov = np.asarray(cov, dtype=float)
    if cov.ndim != 3 or cov.shape[1:] != (3, 3):
        raise ValueError(f"covariances must have shape (N, 3, 3), got {cov.shape}")
    sym = 0.5 * (cov + np.transpose(cov, (0, 2, 1)))
    eigvals, eigvecs = np.linalg.eigh(sym)
    half = sigma * np.sqrt(np.clip(eigvals, 0.0, None))
    det = np.linalg.det(eigvecs)
    eigvecs[:, :, 2] *= np.where(det < 0, -1.0, 1.0)[:, None]
    quats = np.stack([matrix_to_quat(R) for R in eigvecs]) if len(eigvecs) else np.zeros((0, 4))
    return half, quats


def catalogue_name(object_class: str, name: str) -> str | None:
    """The catalogue entry an object is drawn as: its class, else its name, else ``None`` (unknown)."""
    for candidate in (object_class, name):
        if candidate in catalogue.CATALOGUE:
            return candidate
    return None


@functools.cache
def object_mesh(name: str) -> rr.Mesh3D:
    """The catalogue mesh of ``name`` (YCB scan or our own model) as a shaded, coloured ``Mesh3D``."""
    from services.viewer.robot_model import vertex_normals

    vertices, faces = catalogue.load_mesh(name)
    color = tuple(int(round(255 * c)) for c in catalogue.get(name).color[:3])
    return rr.Mesh3D(
        vertex_positions=np.asarray(vertices, dtype=np.float32),
        triangle_indices=np.asarray(faces, dtype=np.uint32),
        vertex_normals=vertex_normals(np.asarray(vertices), np.asarray(faces, dtype=np.int64)).astype(
            np.float32
        ),
        albedo_factor=color,
    )


def short_label(name: str) -> str:
    """An object's label: its name with spaces (``master chef can 2``), nothing appended."""
    return name.replace("_", " ")


def pose_transform(pose: np.ndarray) -> rr.Transform3D:
    """A ``[x, y, z, qx, qy, qz, qw]`` pose as a rerun transform (child in parent)."""
    pose = np.asarray(pose, dtype=np.float64)
    return rr.Transform3D(translation=pose[:3], quaternion=rr.Quaternion(xyzw=pose[3:]))


def subsample_indices(n: int, k: int) -> np.ndarray:
    """At most ``k`` indices spread evenly over ``range(n)``, first and last included."""
    if n <= 0 or k <= 0:
        return np.zeros(0, dtype=int)
    if n <= k:
        return np.arange(n)
    return np.unique(np.round(np.linspace(0, n - 1, k)).astype(int))
