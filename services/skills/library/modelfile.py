"""``model.npz``: every number of a fitted TP-KMP as flat arrays, and the model back from them
(checked: format, frame count, hyper-parameter types; :class:`ModelFileError` otherwise)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import (
    ModelFileError,
    SkillError,
)
from ..gmm import GaussianMixture
from ..kmp import KMP
from ..tpkmp import TPKMP, FrameModel

FloatArray = NDArray[np.float64]


MODEL_FORMAT = 1


#: TP-KMP parameters a skill.yaml may hold, with their types (training accepts exactly these).
TPKMP_PARAM_TYPES: dict[str, type] = {
    "n_components": int,
    "n_points": int,
    "lam": float,
    "lam_c": float,
    "kernel": str,
    "length_scale": float,
    "kernel_variance": float,
    "samples_per_demo": int,
    "cov_shrinkage": float,
    "reg_covar": float,
    "max_iter": int,
    "tol": float,
    "gmm_init": str,
    "seed": int,
}


def model_to_arrays(model: TPKMP) -> dict[str, FloatArray]:
    """Every number of a fitted TP-KMP, flat, for ``np.savez``."""
    out: dict[str, FloatArray] = {
        "format": np.array([MODEL_FORMAT], dtype=np.int64),
        "duration": np.array([model.duration_]),
        "n_frames": np.array([len(model.frames_)], dtype=np.int64),
    }
    for p, f in enumerate(model.frames_):
        for key, arr in f.kmp.get_state().items():
            out[f"f{p}_{key}"] = np.asarray(arr)
        out[f"f{p}_flags"] = np.array([int(f.manipulated), int(f.gmm is not None)], dtype=np.int64)
        if f.gmm is not None:
            out[f"f{p}_gmm_weights"] = f.gmm.weights_
            out[f"f{p}_gmm_means"] = f.gmm.means_
            out[f"f{p}_gmm_covs"] = f.gmm.covariances_
    return out


def model_from_arrays(
    arrays: Mapping[str, Any], frame_info: Sequence[Mapping[str, Any]], params: Mapping[str, Any]
) -> TPKMP:
    try:
        fmt = int(np.asarray(arrays["format"])[0])
        if fmt != MODEL_FORMAT:
            raise ModelFileError(f"model format {fmt} is not supported (this version reads {MODEL_FORMAT})")
        P = int(np.asarray(arrays["n_frames"])[0])
        duration = float(np.asarray(arrays["duration"])[0])
        if P != len(frame_info):
            raise ModelFileError(f"model.npz has {P} frames but skill.yaml lists {len(frame_info)}")
        frames = []
        for p in range(P):
            state = {
                k: arrays[f"f{p}_{k}"] for k in ("s", "mu", "sigma", "alpha", "ref_mean", "ref_cov", "hyper")
            }
            kmp = KMP.from_state(state)
            flags = np.asarray(arrays[f"f{p}_flags"])
            gmm = None
            if int(flags[1]):
                gmm = GaussianMixture.from_params(
                    arrays[f"f{p}_gmm_weights"], arrays[f"f{p}_gmm_means"], arrays[f"f{p}_gmm_covs"]
                )
            info = frame_info[p]
            src = info.get("source")
            source = (str(src["skill"]), str(src["field"])) if isinstance(src, Mapping) else None
            frames.append(
                FrameModel(
                    kmp=kmp,
                    gmm=gmm,
                    name=str(info.get("name", f"frame_{p + 1}")),
                    source=source,
                    manipulated=bool(int(flags[0])),
                )
            )
    except KeyError as exc:
        raise ModelFileError(f"model.npz lacks array {exc.args[0]!r}") from None
    except SkillError as exc:
        if isinstance(exc, ModelFileError):
            raise
        raise ModelFileError(f"model.npz is inconsistent: {exc}") from None
    clean: dict[str, Any] = {}
    for k, v in params.items():
        if k in TPKMP_PARAM_TYPES and v is not None:
            kind = TPKMP_PARAM_TYPES[k]
            try:
                clean[k] = kind(v)
            except (TypeError, ValueError, OverflowError):
                raise ModelFileError(
                    f"skill.yaml: hyperparameter {k} = {v!r} is not a {kind.__name__}"
                ) from None
    model = TPKMP.from_frames(frames, duration, **clean)
    return model
