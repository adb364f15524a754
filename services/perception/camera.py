"""The RGB-D camera model: pinhole intrinsics, depth sensor noise, back-projection (no simulator).

Depth is metric *planar* depth (distance along the optical axis), so back-projection is the
plain pinhole inverse; everything uses the OpenCV convention (``z`` forward, ``y`` down). The
MuJoCo rendering of the simulated camera is the simulation package's ``camera`` module; why
its principal point is the centre of the pixel grid, ``((W - 1) / 2, (H - 1) / 2)``, and
``fx = fy = (H / 2) / tan(fovy / 2)`` (:meth:`CameraIntrinsics.from_fovy`) is told there.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics of an image of ``width`` x ``height`` pixels (no distortion)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"image size must be positive, got {self.width}x{self.height}")
        vals = (self.fx, self.fy, self.cx, self.cy)
        if not all(math.isfinite(v) for v in vals) or self.fx <= 0 or self.fy <= 0:
            raise ValueError(f"invalid intrinsics fx={self.fx} fy={self.fy} cx={self.cx} cy={self.cy}")

    @classmethod
    def from_fovy(cls, width: int, height: int, fovy_deg: float) -> CameraIntrinsics:
        """Intrinsics of a MuJoCo camera with vertical field of view ``fovy_deg``."""
        if not 0.0 < fovy_deg < 180.0:
            raise ValueError(f"fovy must be in (0, 180) degrees, got {fovy_deg}")
        f = (height / 2.0) / math.tan(math.radians(fovy_deg) / 2.0)
        return cls(width, height, f, f, (width - 1) / 2.0, (height - 1) / 2.0)

    @classmethod
    def from_matrix(cls, K: Any, width: int, height: int) -> CameraIntrinsics:
        K = np.asarray(K, dtype=np.float64)
        if K.shape != (3, 3):
            raise ValueError(f"intrinsic matrix must be 3x3, got shape {K.shape}")
        return cls(width, height, float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]))

    @property
    def matrix(self) -> FloatArray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def project(self, points_cam: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Pixel coordinates ``(u, v)`` of camera-frame points (z forward)."""
        z = points_cam[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = self.fx * points_cam[:, 0] / z + self.cx
            v = self.fy * points_cam[:, 1] / z + self.cy
        return u, v


def backproject(
    depth: NDArray[Any], intrinsics: CameraIntrinsics, stride: int = 1
) -> tuple[FloatArray, NDArray[np.int64]]:
    """Camera-frame points of every valid depth pixel, and their flat pixel indices.

    ``depth`` is planar metric depth (metres); 0, negative or non-finite means no return.
    ``stride`` > 1 subsamples rows and columns (faster, coarser).
    """
    d = np.asarray(depth)
    if d.ndim != 2 or d.shape != (intrinsics.height, intrinsics.width):
        raise ValueError(
            f"depth image of shape {d.shape} where {(intrinsics.height, intrinsics.width)} is expected"
        )
    if stride < 1:
        raise ValueError("stride must be >= 1")
    rows = np.arange(0, d.shape[0], stride)
    cols = np.arange(0, d.shape[1], stride)
    sub = d[np.ix_(rows, cols)].astype(np.float64)
    valid = np.isfinite(sub) & (sub > 0.0)
    r, c = np.nonzero(valid)
    z = sub[r, c]
    v = rows[r].astype(np.float64)
    u = cols[c].astype(np.float64)
    pts = np.stack(
        [(u - intrinsics.cx) * z / intrinsics.fx, (v - intrinsics.cy) * z / intrinsics.fy, z], axis=1
    )
    flat = rows[r].astype(np.int64) * d.shape[1] + cols[c].astype(np.int64)
    return pts, flat


@dataclass(frozen=True)
class DepthNoise:
    """A real RGB-D sensor's depth errors: axial noise ``sigma = a * z**2`` and random dropout.

    Defaults follow a structured-light sensor: 2 mm at 1 m, 1 % of pixels without return.
    """

    sigma_at_1m: float = 0.002
    dropout: float = 0.01

    def __post_init__(self) -> None:
        if not (self.sigma_at_1m >= 0 and math.isfinite(self.sigma_at_1m)):
            raise ValueError("sigma_at_1m must be a finite non-negative number")
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError("dropout must be in [0, 1)")

    def apply(self, depth: NDArray[np.float32], rng: np.random.Generator) -> NDArray[np.float32]:
        out = depth.astype(np.float64)
        valid = out > 0
        out[valid] += rng.normal(0.0, 1.0, size=int(valid.sum())) * self.sigma_at_1m * out[valid] ** 2
        out[rng.random(out.shape) < self.dropout] = 0.0
        return out.astype(np.float32)
