"""The library directory: list, load (checked, cached until the files change on disk), save
(atomically), delete."""

from __future__ import annotations

import datetime as _dt
import hashlib
import io
import shutil
import uuid
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from shared.skill_schema import (
    SchemaError,
    is_skill_name,
    load_schema,
)

from ..errors import (
    ModelFileError,
    SkillError,
    SkillExistsError,
    UnknownSkillError,
)
from .modelfile import model_from_arrays, model_to_arrays
from .skill import Skill
from .validation import plain, read_info

ENV_LIBRARY = "SKILLWEAVE_SKILLS"


def default_library_path() -> Path:
    """``$SKILLWEAVE_SKILLS``, else ``./skills`` (:func:`shared.config.skills_dir`)."""
    from shared.config import skills_dir

    return skills_dir()


_SKILL_FILES = ("schema.yaml", "model.npz", "skill.yaml")


def _stamp(d: Path) -> tuple[int, ...]:
    """What identifies the version of a skill's files on disk without reading them.

    Modification time in nanoseconds, inode and size of each file: :meth:`SkillLibrary.save`
    writes a new directory and renames it into place, so a re-trained, combined or rebuilt
    skill has new inodes even when its files are written within the file system's time
    resolution of the old ones (by this process or another: the CLI, ``skills rebuild``).
    """
    out: list[int] = []
    for f in _SKILL_FILES:
        st = (d / f).stat()
        out.extend((st.st_mtime_ns, st.st_ino, st.st_size))
    return tuple(out)


def read_model_bytes(path: Path) -> bytes:
    """The bytes of a model.npz (one place, so tests can count the reads a load makes)."""
    return path.read_bytes()


def now() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds").replace("+00:00", "Z")


class SkillLibrary:
    """The ``skills/`` directory: ``list()``, ``load(name)``, ``save(skill)``, ``delete(name)``."""

    def __init__(self, path: str | Path | None = None) -> None:
        self.path = Path(path) if path is not None else default_library_path()
        # name -> (stamp of its three files, the loaded skill): a prediction of a skill loaded
        # before costs three stat calls and no read (the skills service holds one library)
        self._cache: dict[str, tuple[tuple[int, ...], Skill]] = {}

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
        the files' modification time, inode and size, so listing again is cheap.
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
                info = read_info(d)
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
            stamp = _stamp(d)
        except OSError:
            raise ModelFileError(f"skill {name} in {self.path} is incomplete (missing skill.yaml)") from None
        hit = self._cache.get(name)
        if hit is not None and hit[0] == stamp:
            return hit[1]
        schema = load_schema(d / "schema.yaml")
        if schema.action_name != name:
            raise ModelFileError(f"{d / 'schema.yaml'} names the skill {schema.action_name!r}, not {name!r}")
        info = read_info(d)
        raw = read_model_bytes(d / "model.npz")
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
            info.setdefault("created", now())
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
                yaml.safe_dump(plain(info), sort_keys=False, width=100), encoding="utf-8"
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
        skill.info = read_info(final)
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
