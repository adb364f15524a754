"""The API other services call: train, predict, check compatibility, combine; errors are
:class:`~services.skills.errors.SkillError` subclasses whose messages a person can read."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from shared.skill_schema import (
    SchemaError,
    SkillSchema,
    is_skill_name,
    validate_schema,
)

from ..combine import combine_frames
from ..compatibility import CompatibilityReport, analyze_compatibility
from ..demonstration import Demonstration
from ..errors import (
    CompatibilityError,
    SkillError,
    SkillExistsError,
)
from ..frames import check_frame_poses
from ..tpkmp import TPKMP, FrameModel, TrajectoryPrediction
from .modelfile import TPKMP_PARAM_TYPES
from .schemas import combined_name, combined_schema, default_schema
from .skill import Skill
from .store import SkillLibrary, now

FloatArray = NDArray[np.float64]


def _as_library(library: SkillLibrary | str | Path | None) -> SkillLibrary:
    return library if isinstance(library, SkillLibrary) else SkillLibrary(library)


def train_skill(
    library: SkillLibrary | str | Path | None,
    name: str,
    demos: Sequence[Demonstration],
    schema: SkillSchema | Mapping[str, Any] | None = None,
    overwrite: bool = False,
    provenance: Mapping[str, Any] | None = None,
    **params: Any,
) -> Skill:
    """Train a TP-KMP on demonstrations and store it as skill ``name``.

    ``params`` are :class:`TPKMP` parameters (n_components, lam, length_scale, n_points, seed...).
    """
    lib = _as_library(library)
    if not is_skill_name(name):
        raise SchemaError(
            f"skill name {name!r} must be CamelCase and start with 'Skill' (e.g. SkillGraspAndPlace)"
        )
    if lib.exists(name) and not overwrite:
        raise SkillExistsError(f"skill {name} already exists in {lib.path}; delete it or pass overwrite")
    demos = list(demos)
    if not demos:
        raise SkillError("training needs at least one demonstration")
    if schema is None:
        sch = default_schema(name, demos[0].frame_names)
    else:
        sch = schema if isinstance(schema, SkillSchema) else validate_schema(dict(schema))
        if sch.action_name != name:
            raise SchemaError(
                f"the schema's action_name is {sch.action_name!r} but the skill is named {name!r}"
            )
    if len(sch.fields) != demos[0].n_frames:
        raise SchemaError(
            f"the schema lists {len(sch.fields)} object(s) ({', '.join(sch.object_order)}) but the "
            f"demonstrations have {demos[0].n_frames} frame(s)"
        )
    unknown = [k for k in params if k not in TPKMP_PARAM_TYPES]
    if unknown:
        raise SkillError(
            f"unknown training parameter(s) {', '.join(unknown)}; known: {', '.join(TPKMP_PARAM_TYPES)}"
        )
    model = TPKMP(**params).fit(demos)
    info: dict[str, Any] = {
        "kind": "trained",
        "created": now(),
        "demonstrations": [
            {
                "episode_id": d.episode_id,
                "task": d.task,
                "n_samples": int(len(d.t)),
                "duration": d.duration,
                "frames": [
                    {"name": n, "pose": [float(x) for x in p]}
                    for n, p in zip(d.frame_names, d.frames, strict=True)
                ],
            }
            for d in demos
        ],
        "combined_from": [],
    }
    if provenance:
        info.update(dict(provenance))
    skill = Skill(schema=sch, model=model, info=info)
    lib.save(skill, overwrite=overwrite)
    return skill


def predict_skill(
    library: SkillLibrary | str | Path | None,
    name: str,
    frames: Any,
    n_points: int | None = None,
    duration: float | None = None,
    return_frames: bool = False,
) -> TrajectoryPrediction:
    """Predict skill ``name`` for frame poses (list in object order, or mapping field -> pose).

    Returns time ``t`` (N,), ``poses`` (N, 7), ``gripper`` (N,), fused ``mean`` (N, 10) and
    ``cov`` (N, 10, 10) in the robot base frame.
    """
    return (
        _as_library(library)
        .load(name)
        .predict(frames, n_points=n_points, duration=duration, return_frames=return_frames)
    )


def _resolve_sources(lib: SkillLibrary, sources: Sequence[tuple[str, str]]) -> list[tuple[Skill, str, int]]:
    if not sources:
        raise SkillError("a combination needs at least one (skill, field) pair")
    out = []
    for item in sources:
        if not (isinstance(item, (tuple, list)) and len(item) == 2):
            raise SkillError(f"each source must be (skill, 'self.field'), got {item!r}")
        skill_name, fld = str(item[0]), str(item[1])
        skill = lib.load(skill_name)
        out.append((skill, fld, skill.frame_index(fld)))
    return out


def _source_frames(resolved: Sequence[tuple[Skill, str, int]]) -> tuple[list[FrameModel], list[str]]:
    frames, labels = [], []
    for skill, _field, idx in resolved:
        fm = skill.model.frames_[idx]
        canon = f"self.{skill.schema.fields[idx].name}"
        frames.append(
            FrameModel(
                kmp=fm.kmp, gmm=fm.gmm, name=fm.name, source=(skill.name, canon), manipulated=fm.manipulated
            )
        )
        labels.append(f"{skill.name}:{canon}")
    return frames, labels


def check_compatibility(
    library: SkillLibrary | str | Path | None,
    sources: Sequence[tuple[str, str]],
    **kwargs: Any,
) -> CompatibilityReport:
    """Compatibility of frames taken from skills, in order ``[("SkillA", "self.x"), ("SkillB", "self.y")]``.

    ``kwargs`` go to :func:`~services.skills.compatibility.analyze_compatibility` (ratio, tau, max_conflict).
    """
    lib = _as_library(library)
    frames, labels = _source_frames(_resolve_sources(lib, sources))
    return analyze_compatibility(frames, labels, **kwargs)


def combine_skills(
    library: SkillLibrary | str | Path | None,
    sources: Sequence[tuple[str, str]],
    name: str | None = None,
    manipulate: Literal["auto", "on", "off"] = "auto",
    schema: SkillSchema | Mapping[str, Any] | None = None,
    overwrite: bool = False,
    rho_max: float = 30.0,
    buffer: float = 0.05,
    n_points: int | None = None,
    gripper_follows_pose: bool = True,
) -> tuple[Skill, CompatibilityReport]:
    """Build and store a skill from frames of other skills, in order.

    ``manipulate="auto"`` runs the compatibility analysis: compatible frames combine as
    they are, ``needs_manipulation`` applies covariance manipulation, ``incompatible``
    raises :class:`CompatibilityError` (with the report). ``"on"``/``"off"`` force the
    choice (the report is still computed and stored). ``gripper_follows_pose`` gives the
    gripper to the frame most certain of the pose at each time (see
    :func:`~services.skills.combine.gripper_arbitration`).
    """
    if manipulate not in ("auto", "on", "off"):
        raise SkillError(f"manipulate must be 'auto', 'on' or 'off', got {manipulate!r}")
    lib = _as_library(library)
    resolved = _resolve_sources(lib, sources)
    frames, labels = _source_frames(resolved)
    report = analyze_compatibility(frames, labels, n_points=n_points)
    if manipulate == "auto":
        if report.verdict == "incompatible":
            raise CompatibilityError(
                "these frames cannot be combined: " + "; ".join(report.reasons), report.to_dict()
            )
        apply = report.verdict == "needs_manipulation"
    else:
        apply = manipulate == "on"
    canon_sources = [(s.name, f"self.{s.schema.fields[i].name}") for s, _, i in resolved]
    new_name = name or combined_name(canon_sources)
    if not is_skill_name(new_name):
        raise SchemaError(f"skill name {new_name!r} must be CamelCase and start with 'Skill'")
    if any(new_name == s.name for s, _, _ in resolved):
        raise SkillError(f"the combined skill cannot replace one of its sources ({new_name})")
    if lib.exists(new_name) and not overwrite:
        raise SkillExistsError(
            f"skill {new_name} already exists in {lib.path}; choose another name or overwrite"
        )
    if schema is None:
        sch = combined_schema(new_name, [(s.schema, f) for s, f, _ in resolved])
    else:
        sch = schema if isinstance(schema, SkillSchema) else validate_schema(dict(schema))
        if sch.action_name != new_name:
            raise SchemaError(
                f"the schema's action_name is {sch.action_name!r} but the skill is named {new_name!r}"
            )
        if len(sch.fields) != len(frames):
            raise SchemaError(
                f"the schema lists {len(sch.fields)} object(s) but the combination has {len(frames)} frame(s)"
            )
    shrink = float(resolved[0][0].model.cov_shrinkage)
    new_frames = combine_frames(
        frames,
        apply,
        n_points=n_points,
        rho_max=rho_max,
        buffer=buffer,
        cov_shrinkage=shrink,
        gripper_follows_pose=gripper_follows_pose,
    )
    # the longest source's duration: every part then runs at most as fast as it was demonstrated
    # (the mean sped an 18 s insertion up to 15 s, and its spring-loaded press failed at that pace)
    duration = float(max(s.model.duration_ for s, _, _ in resolved))
    params = resolved[0][0].model.get_params()
    params["n_points"] = new_frames[0].kmp.n_points_
    model = TPKMP.from_frames(new_frames, duration, **params)
    info = {
        "kind": "combined",
        "created": now(),
        "combined_from": [{"skill": s, "field": f} for s, f in canon_sources],
        "manipulation": {
            "requested": manipulate,
            "applied": bool(apply),
            "rho_max": rho_max,
            "buffer": buffer,
            "gripper_follows_pose": bool(gripper_follows_pose),
        },
        "compatibility": report.to_dict(),
        "demonstrations": [],
    }
    skill = Skill(schema=sch, model=model, info=info)
    lib.save(skill, overwrite=overwrite)
    return skill, report


def prediction_frames_from_poses(poses: ArrayLike) -> FloatArray:
    """(P, 7) frame poses from anything array-like (helper for callers holding numpy arrays)."""
    return check_frame_poses(poses)
