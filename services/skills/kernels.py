"""Scalar kernels over the KMP input (normalised time), thesis eq. 3.17.

Matérn ν = 5/2 is the default: its sample paths are twice differentiable, smooth enough
for an impedance controller, without the squared-exponential's over-smoothing of sharp
approach phases. Both are stationary: ``k(s, s) = variance``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import SkillError

FloatArray = NDArray[np.float64]

KernelName = Literal["matern52", "squared_exponential"]
KERNEL_CODES: dict[str, int] = {"matern52": 0, "squared_exponential": 1}
KERNEL_NAMES: dict[int, str] = {v: k for k, v in KERNEL_CODES.items()}

_SQRT5 = float(np.sqrt(5.0))


@dataclass(frozen=True)
class Kernel:
    """``k(s_i, s_j)`` with length scale ℓ and variance h."""

    name: KernelName = "matern52"
    length_scale: float = 0.1
    variance: float = 1.0

    def __post_init__(self) -> None:
        if self.name not in KERNEL_CODES:
            raise SkillError(f"unknown kernel {self.name!r}; use one of {', '.join(KERNEL_CODES)}")
        if not (np.isfinite(self.length_scale) and self.length_scale > 0):
            raise SkillError(f"kernel length scale must be positive, got {self.length_scale}")
        if not (np.isfinite(self.variance) and self.variance > 0):
            raise SkillError(f"kernel variance must be positive, got {self.variance}")

    def __call__(self, a: ArrayLike, b: ArrayLike) -> FloatArray:
        """Gram matrix ``(len(a), len(b))`` for one-dimensional inputs."""
        a = np.asarray(a, dtype=np.float64).reshape(-1)
        b = np.asarray(b, dtype=np.float64).reshape(-1)
        r = np.abs(a[:, None] - b[None, :])
        return self.of_distance(r)

    def of_distance(self, r: FloatArray) -> FloatArray:
        ell, h = self.length_scale, self.variance
        if self.name == "matern52":
            x = _SQRT5 * r / ell
            return h * (1.0 + x + x * x / 3.0) * np.exp(-x)
        return h * np.exp(-0.5 * (r / ell) ** 2)

    def diag(self, a: ArrayLike) -> FloatArray:
        """``k(s, s)`` for each input (the variance, as both kernels are stationary)."""
        return np.full(np.asarray(a).reshape(-1).shape, self.variance)
