"""Task-parameterised KMP (thesis 3.2, Algorithm 2): one local KMP per object frame, fused.

Output per sample (O = 10): position p (3), orientation as the 6D representation
r = [R[:, 0], R[:, 1]] (6), gripper opening g (1, 0 closed .. 1 open). A frame with
rotation A and origin v maps outputs by ``M = blockdiag(A, A, A, 1)``, ``b = [v, 0, 0, 0]``:
into the frame ``ζ̃ = Mᵀ (ζ − b)`` (M is orthogonal), back out ``μ = M μ̃ + b``,
``Σ = M Σ̃ Mᵀ``. Because the 6D representation is linear under rotation, a frame change is
exact: no quaternion sign flips and no log-map conventions.

Fusion is the product of Gaussians with full O×O blocks. Since M is orthogonal,
``(M Σ̃ Mᵀ)⁻¹ = M Σ̃⁻¹ Mᵀ``: the local precisions are computed once (training or loading)
and a prediction only rotates them, sums, and inverts the sum once per time step
(batched). Orientation leaves by Gram-Schmidt on the fused 6D vector; quaternions appear
only in the returned poses.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from shared.geometry import quat_to_sixd

from .blas import limited_blas
from .demonstration import Demonstration, resample, shrink_covariances
from .errors import DemonstrationError, FrameError, SkillError
from .frames import (
    GRIPPER,
    OUTPUT_DIM,
    check_frame_poses,
    frame_maps,
    fuse_in_base,
    fuse_in_base_t,
    outputs_to_poses,
    precision_from_cov,
    stack_last,
    to_local,
)
from .gmm import GaussianMixture
from .gmr import gmr
from .kernels import KernelName
from .kmp import KMP

FloatArray = NDArray[np.float64]


@dataclass
class FrameModel:
    """One local KMP of a TP-KMP, with where it came from.

    ``gmm`` is the mixture its reference database was regressed from (kept so the frame
    can be re-sampled at another number of points when combined); ``source`` is
    ``(skill, "self.field")`` for a frame taken from another skill.
    """

    kmp: KMP
    gmm: GaussianMixture | None = None
    name: str = ""
    source: tuple[str, str] | None = None
    manipulated: bool = False
    _precision: FloatArray | None = field(default=None, repr=False)
    _information: FloatArray | None = field(default=None, repr=False)

    def reference_precision(self) -> tuple[FloatArray, FloatArray]:
        """Local precisions Σ̃⁻¹ (N, O, O) and information vectors Σ̃⁻¹ μ̃ (N, O) at the reference inputs."""
        if self._precision is None or self._information is None:
            self._precision = precision_from_cov(self.kmp.ref_cov_)
            self._information = np.einsum("nij,nj->ni", self._precision, self.kmp.ref_mean_)
        return self._precision, self._information


@dataclass
class TrajectoryPrediction:
    """A fused prediction in the robot base frame.

    ``mean`` (N, 10) and ``cov`` (N, 10, 10) are the product of the frames' Gaussians;
    ``poses`` (N, 7) and ``gripper`` (N,) are what the robot executes; ``t`` = ``s`` × duration.
    ``frame_means`` / ``frame_covs`` (P, N, 10[, 10]) are each frame's own prediction mapped
    into the base frame, when asked for.
    """

    s: FloatArray
    t: FloatArray
    mean: FloatArray
    cov: FloatArray
    rotation: FloatArray
    poses: FloatArray
    gripper: FloatArray
    frame_means: FloatArray | None = None
    frame_covs: FloatArray | None = None

    @property
    def position(self) -> FloatArray:
        return self.poses[:, :3]

    @property
    def quaternion(self) -> FloatArray:
        return self.poses[:, 3:7]

    def to_json_dict(self, include_cov: bool = True) -> dict[str, Any]:
        out: dict[str, Any] = {
            "t": self.t.tolist(),
            "position": self.position.tolist(),
            "quaternion": self.quaternion.tolist(),
            "gripper": self.gripper.tolist(),
            "mean": self.mean.tolist(),
        }
        if include_cov:
            out["cov"] = self.cov.tolist()
        return out


class TPKMP:
    """Task-parameterised KMP: ``TPKMP(...).fit(demos)``, then ``.predict(frame_poses)``.

    Parameters (thesis defaults)
    ----------------------------
    n_components: mixture components per frame (26).
    n_points: reference inputs N = linspace(0, 1, N) (150).
    lam, lam_c: KMP regularisation of mean and covariance (0.1; λ_c defaults to λ).
    kernel, length_scale, kernel_variance: the KMP kernel (Matérn 5/2, 0.1, 1).
    samples_per_demo: each demonstration is resampled to this many uniform normalised
        times before the mixture is fitted (100; ``None`` keeps every sample). At 100 Hz a
        demonstration has 1000–2000 samples; resampling keeps the EM cost independent of
        the recording rate and weights demonstrations equally regardless of their length.
        On the synthetic grasp-and-place 100 samples trained in half the CPU time of 200
        (0.22 vs 0.47 s) with the same novel-scene accuracy (worst 1.4 / 2.8 mm vs 1.1 / 3.1 mm).
    cov_shrinkage: β in ``Σ̂_n ← (1 − β) Σ̂_n + β diag(Σ̂_n)`` applied to every GMR reference
        covariance (0.5; 0 is the thesis exactly). With H demonstrations the spread across
        demonstrations has rank ≤ H − 1 in a 10-D output, so each frame looks confident in the
        directions no demonstration happened to vary, and the product of Gaussians then averages
        frames there. Shrinking toward the diagonal keeps every variance (so fusion weights per
        output and the compatibility analysis are unchanged) and damps those spurious
        correlations. Measured on the synthetic grasp-and-place (4 demonstrations, 10 novel
        scenes), worst grasp / place position error: 33 / 110 mm at β = 0, 4.8 / 8.8 mm at 0.1,
        1.4 / 2.8 mm at 0.5; β = 1 (0.4 / 0.2 mm) would make every covariance diagonal.
    reg_covar, max_iter, tol, gmm_init, seed: the mixture's EM settings.
    n_jobs: threads fitting frames in parallel (default: one per core, at most P).
    """

    def __init__(
        self,
        n_components: int = 26,
        n_points: int = 150,
        lam: float = 0.1,
        lam_c: float | None = None,
        kernel: KernelName = "matern52",
        length_scale: float = 0.1,
        kernel_variance: float = 1.0,
        samples_per_demo: int | None = 100,
        cov_shrinkage: float = 0.5,
        reg_covar: float = 1e-6,
        max_iter: int = 50,
        tol: float = 1e-3,
        gmm_init: str = "time_bins",
        seed: int = 0,
        n_jobs: int | None = None,
    ) -> None:
        self.n_components = n_components
        self.n_points = n_points
        self.lam = lam
        self.lam_c = lam_c
        self.kernel = kernel
        self.length_scale = length_scale
        self.kernel_variance = kernel_variance
        self.samples_per_demo = samples_per_demo
        self.cov_shrinkage = cov_shrinkage
        self.reg_covar = reg_covar
        self.max_iter = max_iter
        self.tol = tol
        self.gmm_init = gmm_init
        self.seed = seed
        self.n_jobs = n_jobs

    def hyperparameters(self) -> dict[str, Any]:
        """:meth:`get_params` with λ_c resolved (it defaults to λ)."""
        return {**self.get_params(), "lam_c": self.lam if self.lam_c is None else self.lam_c}

    # -- training -------------------------------------------------------------------------
    def fit(self, demos: Sequence[Demonstration]) -> TPKMP:
        """Train one local KMP per frame on the demonstrations expressed in that frame."""
        with limited_blas():
            return self._fit(demos)

    def _fit(self, demos: Sequence[Demonstration]) -> TPKMP:
        demos = list(demos)
        if not demos:
            raise DemonstrationError("training needs at least one demonstration")
        for i, d in enumerate(demos):
            if not isinstance(d, Demonstration):
                raise DemonstrationError(
                    f"demonstration {i}: expected a Demonstration, got {type(d).__name__}"
                )
        P = demos[0].n_frames
        for i, d in enumerate(demos):
            if d.n_frames != P:
                raise DemonstrationError(
                    f"demonstration {i} has {d.n_frames} frame(s) but demonstration 0 has {P}; "
                    "every demonstration needs the same objects in the same order"
                )
        N = int(self.n_points)
        if N < 2:
            raise SkillError(f"n_points must be at least 2, got {N}")
        if not (0.0 <= float(self.cov_shrinkage) <= 1.0):
            raise SkillError(f"cov_shrinkage must lie in [0, 1], got {self.cov_shrinkage}")
        if self.samples_per_demo is not None and int(self.samples_per_demo) < 2:
            raise SkillError(f"samples_per_demo must be at least 2, got {self.samples_per_demo}")

        per_demo = []
        for d in demos:
            s, zeta = d.outputs()
            if self.samples_per_demo is not None:
                s, zeta = resample(s, zeta, int(self.samples_per_demo))
            M, b = frame_maps(d.frames)
            per_demo.append((s, zeta, M, b))

        s_ref = np.linspace(0.0, 1.0, N)

        def fit_frame(p: int) -> FrameModel:
            X = np.concatenate([np.column_stack([s, to_local(z, M[p], b[p])]) for s, z, M, b in per_demo])
            gmm = GaussianMixture(
                self.n_components,
                max_iter=self.max_iter,
                tol=self.tol,
                reg_covar=self.reg_covar,
                init=self.gmm_init,  # type: ignore[arg-type]
                seed=self.seed,
            ).fit(X)
            mu, sigma = shrink_covariances(*gmr(gmm, s_ref), self.cov_shrinkage)
            kmp = KMP(self.kernel, self.length_scale, self.kernel_variance, self.lam, self.lam_c).fit(
                s_ref, mu, sigma
            )
            return FrameModel(kmp=kmp, gmm=gmm, name=demos[0].frame_names[p])

        # Frames are independent: fit them in parallel threads (LAPACK releases the GIL), each
        # on one BLAS thread; the result does not depend on the number of workers.
        workers = min(P, self.n_jobs if self.n_jobs else (os.cpu_count() or 1))
        if workers > 1:
            with ThreadPoolExecutor(max_workers=workers, thread_name_prefix="tpkmp-frame") as pool:
                frames = list(pool.map(fit_frame, range(P)))
        else:
            frames = [fit_frame(p) for p in range(P)]
        self.frames_ = frames
        self.duration_ = float(np.mean([d.duration for d in demos]))
        self.n_demos_ = len(demos)
        return self

    @classmethod
    def from_frames(cls, frames: Sequence[FrameModel], duration: float, **params: Any) -> TPKMP:
        """A TP-KMP assembled from existing local KMPs (a loaded or combined skill)."""
        if not frames:
            raise SkillError("a TP-KMP needs at least one frame")
        if not (np.isfinite(duration) and duration > 0):
            raise SkillError(f"duration must be positive, got {duration}")
        model = cls(**params)
        model.frames_ = list(frames)
        model.duration_ = float(duration)
        model.n_demos_ = 0
        return model

    def _check_fitted(self) -> None:
        if not hasattr(self, "frames_"):
            raise SkillError("TPKMP is not fitted yet; call fit(demos) first")

    @property
    def n_frames(self) -> int:
        self._check_fitted()
        return len(self.frames_)

    # -- prediction -----------------------------------------------------------------------
    def _reference_stack(self) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray] | None:
        """The frames' cached reference predictions stacked once: ``s``, precisions (P, O·O, N) and
        information vectors (P, O, N) (time last, :func:`stack_last`), means (P, N, O),
        covariances (P, N, O, O); ``None`` when
        the frames are on different grids. Kept until the list of frames (or a frame's KMP)
        changes, so a prediction does not copy the P·N blocks again."""
        key = tuple(f.kmp for f in self.frames_)
        cache = getattr(self, "_stack_cache", None)
        if (
            cache is not None
            and len(cache[0]) == len(key)
            and all(a is b for a, b in zip(cache[0], key, strict=True))
        ):
            return cache[1]
        ref_s = self.frames_[0].kmp.s_
        same_grid = all(
            f.kmp.s_.shape == ref_s.shape and np.array_equal(f.kmp.s_, ref_s) for f in self.frames_
        )
        stack = None
        if same_grid:
            local = [f.reference_precision() for f in self.frames_]
            stack = (
                ref_s,
                *stack_last(np.stack([x[0] for x in local]), np.stack([x[1] for x in local])),
                np.stack([f.kmp.ref_mean_ for f in self.frames_]),
                np.stack([f.kmp.ref_cov_ for f in self.frames_]),
            )
        self._stack_cache = (key, stack)
        return stack

    def local_predictions(self, s: ArrayLike | None = None) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Each frame's own prediction in its frame: s (N,), means (P, N, O), covs (P, N, O, O)."""
        self._check_fitted()
        s_arr = self.frames_[0].kmp.s_ if s is None else np.asarray(s, dtype=np.float64).reshape(-1)
        means, covs = [], []
        for f in self.frames_:
            m, c = f.kmp.predict(s_arr)
            assert c is not None
            means.append(m)
            covs.append(c)
        return s_arr, np.stack(means), np.stack(covs)

    def predict(
        self,
        frames: ArrayLike,
        n_points: int | None = None,
        duration: float | None = None,
        return_frames: bool = False,
    ) -> TrajectoryPrediction:
        """Fused trajectory for the given frame poses (P, 7), in object order.

        ``n_points`` defaults to the reference inputs (fast path: cached local predictions);
        any other number predicts the local KMPs at ``linspace(0, 1, n_points)``.
        ``duration`` (seconds) scales time; default: the demonstrations' mean duration.
        """
        self._check_fitted()
        poses = check_frame_poses(frames, len(self.frames_))
        dur = self.duration_ if duration is None else float(duration)
        if not (np.isfinite(dur) and dur > 0):
            raise SkillError(f"duration must be positive, got {duration}")
        M, b = frame_maps(poses, checked=True)
        cached = self._reference_stack() if n_points is None else None
        if cached is not None:
            s, precs_t, infos_t, lmeans, lcovs_ref = cached
            lcovs = lcovs_ref if return_frames else None
            # one BLAS thread: on a busy machine a threaded product of this size spins for
            # milliseconds (measured 20 ms instead of 0.3 ms under load 6)
            with limited_blas():
                mean, cov = fuse_in_base_t(M, b, precs_t, infos_t)
        else:
            if n_points is None:
                # frames on different grids (a via-point replaced or added an input): predict
                # at every frame's reference inputs, so each via-point time is on the grid
                grid = np.unique(np.concatenate([f.kmp.s_ for f in self.frames_]))
            else:
                if int(n_points) < 2:
                    raise SkillError(f"n_points must be at least 2, got {n_points}")
                grid = np.linspace(0.0, 1.0, int(n_points))
            s, lmeans, lcovs_all = self.local_predictions(grid)
            P, N, O = lmeans.shape
            precs = precision_from_cov(lcovs_all.reshape(P * N, O, O)).reshape(P, N, O, O)
            infos = np.einsum("pnij,pnj->pni", precs, lmeans)
            lcovs = lcovs_all if return_frames else None
            mean, cov = fuse_in_base(M, b, precs, infos)
        R, out_poses, grip = outputs_to_poses(mean)
        fm = fc = None
        if return_frames:
            fm = np.einsum("pij,pnj->pni", M, lmeans) + b[:, None, :]
            assert lcovs is not None
            fc = np.matmul(np.matmul(M[:, None], lcovs), np.swapaxes(M, 1, 2)[:, None])
        return TrajectoryPrediction(
            s=s.copy(),
            t=s * dur,
            mean=mean,
            cov=cov,
            rotation=R,
            poses=out_poses,
            gripper=grip,
            frame_means=fm,
            frame_covs=fc,
        )

    # -- via-points ------------------------------------------------------------------------
    def with_via_point(
        self,
        frame: int,
        s: float,
        pose: ArrayLike,
        frame_pose: ArrayLike | None = None,
        gripper: float | None = None,
        variance: float = 1e-6,
    ) -> TPKMP:
        """A copy whose frame ``frame`` must pass through ``pose`` at normalised time ``s``.

        The via-point is attached to that frame (thesis 3.2, after Knauer et al.): give it
        in the frame's coordinates, or in the base frame together with ``frame_pose`` (the
        object's pose it was specified for); either way it moves with the object.
        ``gripper=None`` leaves the gripper free (large variance at that point).
        """
        self._check_fitted()
        if not 0 <= frame < len(self.frames_):
            raise FrameError(f"frame index {frame} out of range; the skill has {len(self.frames_)} frame(s)")
        if not (np.isfinite(s) and 0.0 <= s <= 1.0):
            raise SkillError(f"via-point time must lie in [0, 1], got {s}")
        p = check_frame_poses(pose, 1, what="via-point pose")[0]
        fm = self.frames_[frame]
        zeta = np.concatenate([p[:3], quat_to_sixd(p[3:7]), [0.0]])
        if frame_pose is not None:
            M, b = frame_maps(check_frame_poses(frame_pose, 1, what="via-point frame pose"))
            zeta = to_local(zeta[None], M[0], b[0])[0]
        sigma = variance * np.eye(OUTPUT_DIM)
        if gripper is None:
            zeta[GRIPPER] = float(fm.kmp.predict([s], return_cov=False)[0][0, GRIPPER])
            sigma[GRIPPER, GRIPPER] = 1.0
        else:
            zeta[GRIPPER] = float(gripper)
        new_kmp = fm.kmp.with_via_points([s], zeta[None], sigma[None])
        frames = list(self.frames_)
        frames[frame] = FrameModel(
            kmp=new_kmp, gmm=fm.gmm, name=fm.name, source=fm.source, manipulated=fm.manipulated
        )
        out = TPKMP.from_frames(frames, self.duration_, **self.get_params())
        out.n_demos_ = getattr(self, "n_demos_", 0)
        return out

    def get_params(self) -> dict[str, Any]:
        return {
            "n_components": self.n_components,
            "n_points": self.n_points,
            "lam": self.lam,
            "lam_c": self.lam_c,
            "kernel": self.kernel,
            "length_scale": self.length_scale,
            "kernel_variance": self.kernel_variance,
            "samples_per_demo": self.samples_per_demo,
            "cov_shrinkage": self.cov_shrinkage,
            "reg_covar": self.reg_covar,
            "max_iter": self.max_iter,
            "tol": self.tol,
            "gmm_init": self.gmm_init,
            "seed": self.seed,
        }
