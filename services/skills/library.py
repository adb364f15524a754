"""The skill library on disk and the calls other services make on it.

Layout (one directory per skill, the directory name is the schema's ``action_name``)::

    skills/<SkillName>/schema.yaml   what the agent reads (thesis appendix B format, validated)
    skills/<SkillName>/model.npz     the TP-KMP: numbers only (np.savez, loaded allow_pickle=False)
    skills/<SkillName>/skill.yaml    provenance: demonstrations, hyper-parameters, combined_from,
                                     compatibility report, created, sha256 of model.npz

The library directory is ``--library DIR``, else ``$SKILLWEAVE_SKILLS``, else ``./skills``.
A skill is written into a temporary directory and renamed into place, so a reader never
sees half a skill. The functions at the bottom (:func:`train_skill`, :func:`predict_skill`,
:func:`combine_skills`, :func:`check_compatibility`) are the API the agent, the skills
service and the end-to-end demo use; they raise :class:`~services.skills.errors.SkillError`
subclasses whose messages can be shown to a person as they are.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import io
import re
import shutil
import uuid
import zipfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import yaml
from numpy.typing import ArrayLike, NDArray

from shared.config import skills_dir
from shared.skill_schema import (
    MAX_YAML_NESTING,
    SchemaError,
    SkillSchema,
    flow_nesting,
    is_skill_name,
    load_schema,
    validate_schema,
)

from .combine import CompatibilityReport, analyze_compatibility, combine_frames
from .errors import (
    CompatibilityError,
    FrameError,
    ModelFileError,
    SkillError,
    SkillExistsError,
    UnknownSkillError,
)
from .gmm import GaussianMixture
from .kmp import KMP
from .plausibility import check_duration, check_frames
from .tpkmp import TPKMP, Demonstration, FrameModel, TrajectoryPrediction, check_frame_poses

FloatArray = NDArray[np.float64]

MODEL_FORMAT = 1
ENV_LIBRARY = "SKILLWEAVE_SKILLS"

_TPKMP_PARAM_TYPES: dict[str, type] = {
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


def default_library_path() -> Path:
    """``$SKILLWEAVE_SKILLS``, else ``./skills`` (:func:`shared.config.skills_dir`)."""
    return skills_dir()


def _now() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds").replace("+00:00", "Z")


# ---------------------------------------------------------------------------------------
# model.npz
# ---------------------------------------------------------------------------------------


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
        if k in _TPKMP_PARAM_TYPES and v is not None:
            kind = _TPKMP_PARAM_TYPES[k]
            try:
                clean[k] = kind(v)
            except (TypeError, ValueError, OverflowError):
                raise ModelFileError(
                    f"skill.yaml: hyperparameter {k} = {v!r} is not a {kind.__name__}"
                ) from None
    model = TPKMP.from_frames(frames, duration, **clean)
    return model


# ---------------------------------------------------------------------------------------
# Skills and the library
# ---------------------------------------------------------------------------------------


@dataclass
class Skill:
    """A loaded skill: its schema, its TP-KMP and its provenance (skill.yaml)."""

    schema: SkillSchema
    model: TPKMP
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def name(self) -> str:
        return self.schema.action_name

    @property
    def n_frames(self) -> int:
        return self.model.n_frames

    @property
    def fields(self) -> list[str]:
        return self.schema.field_names

    def frame_index(self, field_name: str) -> int:
        try:
            return self.schema.frame_index(field_name)
        except SchemaError as exc:
            raise FrameError(str(exc)) from None

    def order_frames(self, frames: Any) -> FloatArray:
        """Frame poses (P, 7) in object order from a list of poses, of ``{name, pose}`` items,
        or a mapping ``field -> pose`` (``"object_to_grasp"`` or ``"self.object_to_grasp"``)."""
        P = self.n_frames
        fields = self.fields
        if isinstance(frames, Mapping):
            keyed = {
                (k[5:] if isinstance(k, str) and k.startswith("self.") else k): v for k, v in frames.items()
            }
            missing = [f for f in fields if f not in keyed]
            unknown = [k for k in keyed if k not in fields]
            if unknown:
                raise FrameError(
                    f"{self.name} has no field(s) {', '.join(map(repr, unknown))}; "
                    f"its frames are {', '.join(fields)}"
                )
            if missing:
                raise FrameError(
                    f"{self.name} needs a pose for {', '.join(missing)} (frames: {', '.join(fields)})"
                )
            items = [keyed[f] for f in fields]
        else:
            try:
                items = list(frames)
            except TypeError:
                raise FrameError("frames must be a list of poses or a mapping field -> pose") from None
            items = [
                it["pose"] if isinstance(it, Mapping) and "pose" in it else getattr(it, "pose", it)
                for it in items
            ]
            if len(items) != P:
                raise FrameError(
                    f"{self.name} has {P} frame(s) ({', '.join('self.' + f for f in fields)}) "
                    f"but {len(items)} frame pose(s) were given"
                )
        return check_frames(check_frame_poses(items, P, what=self.name), what=self.name, names=fields)

    def predict(
        self,
        frames: Any,
        n_points: int | None = None,
        duration: float | None = None,
        return_frames: bool = False,
    ) -> TrajectoryPrediction:
        """The trajectory for these frames. Frames must be finite, within reach of this cell and
        carry unit quaternions (near-unit ones are normalised); ``duration`` must be positive and
        at most :data:`~services.skills.plausibility.MAX_DURATION_S` (see
        :mod:`services.skills.plausibility` for why)."""
        return self.model.predict(
            self.order_frames(frames),
            n_points=n_points,
            duration=check_duration(duration),
            return_frames=return_frames,
        )

    def summary(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "schema": self.schema.to_dict(),
            "n_frames": self.n_frames,
            "combined_from": [f"{c['skill']}:{c['field']}" for c in self.info.get("combined_from", [])],
            "created": self.info.get("created"),
        }


class SkillLibrary:
    """The ``skills/`` directory: ``list()``, ``load(name)``, ``save(skill)``, ``delete(name)``."""

    def __init__(self, path: str | Path | None = None) -> None:
        self.path = Path(path) if path is not None else default_library_path()
        self._cache: dict[str, tuple[tuple[float, ...], Skill]] = {}

    def __repr__(self) -> str:
        return f"SkillLibrary({str(self.path)!r})"

    def _dir(self, name: str) -> Path:
        if not isinstance(name, str) or not is_skill_name(name):
            raise UnknownSkillError(
                f"{name!r} is not a skill name (Skill + CamelCase, letters and digits only)"
            )
        return self.path / name

    def names(self) -> list[str]:
        """The skill directories holding a schema and a model (what can be loaded)."""
        return [
            n
            for n in self._skill_dirs()
            if (self.path / n / "schema.yaml").is_file() and (self.path / n / "model.npz").is_file()
        ]

    def _skill_dirs(self) -> list[str]:
        """Every directory that is (or was meant to be) a skill, complete or not."""
        if not self.path.is_dir():
            return []
        return sorted(
            p.name
            for p in self.path.iterdir()
            if p.is_dir()
            and is_skill_name(p.name)
            and any((p / f).exists() for f in ("schema.yaml", "model.npz", "skill.yaml"))
        )

    def exists(self, name: str) -> bool:
        return is_skill_name(name) and name in self.names()

    def _unknown(self, name: str) -> UnknownSkillError:
        have = self.names()
        return UnknownSkillError(
            f"no skill named {name!r} in {self.path}"
            + (f" (have: {', '.join(have)})" if have else " (the library is empty)")
        )

    def list(self, verify: bool = True) -> list[dict[str, Any]]:
        """Summaries (name, schema, n_frames, combined_from, created).

        With ``verify`` (the default) each skill is loaded as a prediction would load it
        (:meth:`verify`), so a truncated model.npz or a malformed skill.yaml shows up here as
        ``{"name", "error"}`` instead of as a skill that fails when used. Loads are cached by
        file modification time, so listing again is cheap.
        """
        out: list[dict[str, Any]] = []
        for name in self._skill_dirs():
            d = self.path / name
            try:
                missing = [f for f in ("schema.yaml", "model.npz", "skill.yaml") if not (d / f).is_file()]
                if missing:
                    raise ModelFileError(
                        f"skill {name} in {self.path} is incomplete (missing {', '.join(missing)})"
                    )
                if verify:
                    self.load(name)
                schema = load_schema(d / "schema.yaml")
                info = self._read_info(d)
            except (SchemaError, SkillError) as exc:
                out.append({"name": name, "error": str(exc)})
                continue
            out.append(
                {
                    "name": name,
                    "schema": schema.to_dict(),
                    "n_frames": len(schema.fields),
                    "combined_from": [f"{c['skill']}:{c['field']}" for c in info.get("combined_from", [])],
                    "created": info.get("created"),
                }
            )
        return out

    def verify(self, name: str | None = None) -> dict[str, str | None]:
        """``{skill: None if it loads, else why not}`` for one skill or every skill directory.

        Loading checks everything a prediction relies on: schema.yaml valid and naming the
        skill, skill.yaml a valid mapping, model.npz matching its recorded checksum and holding
        every array the model needs. Nothing raises: the reasons are for a person to read.
        """
        out: dict[str, str | None] = {}
        for n in [name] if name is not None else self._skill_dirs():
            try:
                self.load(n)
                out[n] = None
            except (SkillError, SchemaError) as exc:
                out[n] = str(exc)
        return out

    @staticmethod
    def _read_info(d: Path) -> dict[str, Any]:
        p = d / "skill.yaml"
        try:
            text = p.read_text(encoding="utf-8")
            if flow_nesting(text) > MAX_YAML_NESTING:
                raise RecursionError
            info = yaml.safe_load(text)
        except OSError as exc:
            raise ModelFileError(f"cannot read {p}: {exc.strerror}") from None
        except UnicodeDecodeError as exc:
            raise ModelFileError(f"{p} is not UTF-8 text (byte {exc.start})") from None
        except yaml.YAMLError as exc:
            raise ModelFileError(f"{p} is not valid YAML: {exc}") from None
        except RecursionError:
            raise ModelFileError(f"{p} is not valid YAML: nested too deeply") from None
        if not isinstance(info, dict):
            raise ModelFileError(f"{p} must be a mapping")
        frames = info.get("frames")
        if frames is not None and not (isinstance(frames, list) and all(isinstance(f, dict) for f in frames)):
            raise ModelFileError(f"{p}: 'frames' must be a list of mappings")
        hyper = info.get("hyperparameters")
        if hyper is not None and not isinstance(hyper, dict):
            raise ModelFileError(f"{p}: 'hyperparameters' must be a mapping")
        combined = info.get("combined_from")
        if combined is not None and not (
            isinstance(combined, list)
            and all(isinstance(c, dict) and {"skill", "field"} <= set(c) for c in combined)
        ):
            raise ModelFileError(f"{p}: 'combined_from' must be a list of {{skill, field}} mappings")
        return info

    def load(self, name: str) -> Skill:
        """The skill, checked (see :meth:`verify`); every problem with its files raises
        :class:`ModelFileError` / :class:`SchemaError` naming the file, never another exception."""
        try:
            return self._load(name)
        except (SkillError, SchemaError):
            raise
        except RecursionError:
            raise ModelFileError(
                f"skill {name} in {self.path}: a file is nested too deeply to read"
            ) from None
        except Exception as exc:  # noqa: BLE001 - files on disk are input: zip, yaml, numpy raise anything
            raise ModelFileError(
                f"skill {name} in {self.path} cannot be loaded ({type(exc).__name__}: {exc})"
            ) from None

    def _load(self, name: str) -> Skill:
        d = self._dir(name)
        if not (d / "model.npz").is_file() or not (d / "schema.yaml").is_file():
            if name in self._skill_dirs():  # there, but a file is gone: say so, not "no such skill"
                missing = [f for f in ("schema.yaml", "model.npz", "skill.yaml") if not (d / f).is_file()]
                raise ModelFileError(
                    f"skill {name} in {self.path} is incomplete (missing {', '.join(missing)})"
                )
            raise self._unknown(name)
        try:
            stamp = tuple((d / f).stat().st_mtime for f in ("schema.yaml", "model.npz", "skill.yaml"))
        except OSError:
            raise ModelFileError(f"skill {name} in {self.path} is incomplete (missing skill.yaml)") from None
        hit = self._cache.get(name)
        if hit is not None and hit[0] == stamp:
            return hit[1]
        schema = load_schema(d / "schema.yaml")
        if schema.action_name != name:
            raise ModelFileError(f"{d / 'schema.yaml'} names the skill {schema.action_name!r}, not {name!r}")
        info = self._read_info(d)
        raw = (d / "model.npz").read_bytes()
        digest = hashlib.sha256(raw).hexdigest()
        if info.get("model_sha256") not in (None, digest):
            raise ModelFileError(
                f"{d / 'model.npz'} does not match the checksum in skill.yaml (corrupt or replaced)"
            )
        try:
            with np.load(io.BytesIO(raw), allow_pickle=False) as z:
                arrays = {k: z[k] for k in z.files}
        except (ValueError, OSError, EOFError, zipfile.BadZipFile) as exc:  # truncated: BadZipFile
            raise ModelFileError(
                f"{d / 'model.npz'} cannot be read ({type(exc).__name__}: {exc}); "
                "the file is corrupt or truncated"
            ) from None
        frame_info = info.get("frames") or []
        if len(frame_info) != len(schema.fields):
            raise ModelFileError(
                f"skill {name}: schema has {len(schema.fields)} field(s) but skill.yaml lists "
                f"{len(frame_info)} frame(s)"
            )
        model = model_from_arrays(arrays, frame_info, info.get("hyperparameters") or {})
        skill = Skill(schema=schema, model=model, info=info)
        self._cache[name] = (stamp, skill)
        return skill

    def save(self, skill: Skill, overwrite: bool = False) -> Path:
        """Write a skill atomically; refuses to replace an existing one unless ``overwrite``."""
        name = skill.name
        final = self._dir(name)
        if skill.model.n_frames != len(skill.schema.fields):
            raise SkillError(
                f"{name}: the schema lists {len(skill.schema.fields)} object(s) "
                f"({', '.join(skill.schema.object_order)}) but the model has {skill.model.n_frames} "
                "frame(s)"
            )
        if final.exists() and not overwrite:
            raise SkillExistsError(f"skill {name} already exists in {self.path}; delete it or pass overwrite")
        self.path.mkdir(parents=True, exist_ok=True)
        tmp = self.path / f".tmp-{name}-{uuid.uuid4().hex[:8]}"
        tmp.mkdir()
        try:
            buf = io.BytesIO()
            savez: Any = np.savez
            savez(buf, **model_to_arrays(skill.model))
            raw = buf.getvalue()
            (tmp / "model.npz").write_bytes(raw)
            (tmp / "schema.yaml").write_text(skill.schema.to_yaml(), encoding="utf-8")
            info = dict(skill.info)
            info["name"] = name
            info.setdefault("created", _now())
            info["model_sha256"] = hashlib.sha256(raw).hexdigest()
            info["frames"] = [
                {
                    "field": f"self.{fld}",
                    "name": fm.name,
                    **({"source": {"skill": fm.source[0], "field": fm.source[1]}} if fm.source else {}),
                    "manipulated": fm.manipulated,
                    "n_points": fm.kmp.n_points_,
                    "kernel": fm.kmp.kernel,
                    "length_scale": float(fm.kmp.length_scale),
                    "lam": float(fm.kmp.lam),
                    "lam_c": fm.kmp.lam_c_,
                }
                for fld, fm in zip(skill.schema.field_names, skill.model.frames_, strict=True)
            ]
            info["hyperparameters"] = skill.model.hyperparameters()
            info["duration"] = float(skill.model.duration_)
            (tmp / "skill.yaml").write_text(
                yaml.safe_dump(_plain(info), sort_keys=False, width=100), encoding="utf-8"
            )
            if final.exists():
                trash = self.path / f".trash-{name}-{uuid.uuid4().hex[:8]}"
                final.rename(trash)
                tmp.rename(final)
                shutil.rmtree(trash, ignore_errors=True)
            else:
                tmp.rename(final)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        skill.info = self._read_info(final)
        self._cache.pop(name, None)
        return final

    def delete(self, name: str) -> None:
        d = self._dir(name)
        if not d.is_dir():
            raise self._unknown(name)
        trash = self.path / f".trash-{name}-{uuid.uuid4().hex[:8]}"
        d.rename(trash)
        shutil.rmtree(trash, ignore_errors=True)
        self._cache.pop(name, None)


def _plain(x: Any) -> Any:
    """YAML-safe plain data (numpy scalars and tuples converted)."""
    if isinstance(x, Mapping):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    return x


# ---------------------------------------------------------------------------------------
# Schemas made by the engine
# ---------------------------------------------------------------------------------------

_SNAKE_BAD = re.compile(r"[^a-z0-9]+")


def default_schema(name: str, frame_names: Sequence[str]) -> SkillSchema:
    """A valid schema when none is given: fields ``object_1..P`` named after the demonstrations' objects."""
    pf = {}
    for i, fn in enumerate(frame_names):
        pf[f"object_{i + 1}"] = {
            "type": "str",
            "description": (
                f"The object used as frame {i + 1} (in the demonstrations: {fn}). "
                "Choose an object from the list of detected objects."
            ),
        }
    return validate_schema(
        {
            "action_name": name,
            "explanation": (
                f"A skill learned from demonstrations with {len(frame_names)} object(s), used in the order "
                + ", ".join(f"object_{i + 1}" for i in range(len(frame_names)))
                + ". No description was given when it was trained."
            ),
            "possible_fields": pf,
            "object_order": [f"self.object_{i + 1}" for i in range(len(frame_names))],
        }
    )


def _camel_stem(name: str) -> str:
    return name[5:] if name.startswith("Skill") else name


def combined_name(sources: Sequence[tuple[str, str]]) -> str:
    stems: list[str] = []
    for skill, _ in sources:
        st = _camel_stem(skill)
        if not stems or stems[-1] != st:
            stems.append(st)
    name = "Skill" + "Then".join(stems)
    return name[:64]


def combined_schema(name: str, parts: Sequence[tuple[SkillSchema, str]]) -> SkillSchema:
    """A schema for a combination: the chosen fields in order, descriptions and explanations merged."""
    pf: dict[str, dict[str, str]] = {}
    order = []
    sentences = []
    for schema, fld in parts:
        spec = schema.field(fld)
        key = spec.name
        k = 2
        while key in pf:
            key = f"{spec.name}_{k}"
            k += 1
        pf[key] = {"type": "str", "description": spec.description}
        order.append(f"self.{key}")
        sentences.append(f"from {schema.action_name} (its {spec.name}): {schema.explanation}")
    explanation = (
        "A combination of skills, used in this order. "
        + " Then, ".join(f"{i + 1}. {s}" for i, s in enumerate(sentences))
    )[:3990]
    return validate_schema(
        {"action_name": name, "explanation": explanation, "possible_fields": pf, "object_order": order}
    )


# ---------------------------------------------------------------------------------------
# The API other services call
# ---------------------------------------------------------------------------------------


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
    unknown = [k for k in params if k not in _TPKMP_PARAM_TYPES]
    if unknown:
        raise SkillError(
            f"unknown training parameter(s) {', '.join(unknown)}; known: {', '.join(_TPKMP_PARAM_TYPES)}"
        )
    model = TPKMP(**params).fit(demos)
    info: dict[str, Any] = {
        "kind": "trained",
        "created": _now(),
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

    ``kwargs`` go to :func:`~services.skills.combine.analyze_compatibility` (ratio, tau, max_conflict).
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
        "created": _now(),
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
