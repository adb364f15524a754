"""The skills node: the library's verbs as Zenoh queryables, and skill events.

Thin on purpose: every verb is one call into :mod:`services.skills.library`; engine errors
(unknown skill, wrong frames, bad schema, incompatible frames...) come back as
``{ok: false, error}`` replies naming the problem, never as a crash or a silent timeout.

Queryables (``shared.keys``): ``skills/list`` (Empty → SkillListReply), ``skills/predict``
(PredictRequest → PredictReply: the objects by role, turned into the skill's task frames
here), ``skills/train`` (TrainRequest → DataReply: demonstrations with their frames, or with the scene
at their start, whose task objects become the task frames here, as in prediction),
``skills/combine`` (CombineRequest → DataReply), ``skills/check_compat`` (CompatRequest →
DataReply), ``skills/delete`` (NameRequest → Reply). Events: SkillTrained, SkillCombined,
SkillDeleted. Writes (train, combine, delete) are serialised; predictions run in their own
worker threads so a training never delays them.
"""

from __future__ import annotations

import logging
import os
import signal
import threading
from pathlib import Path
from typing import Any

import numpy as np

from shared.bus import Bus
from shared.cli import wait_until_stopped
from shared.config import SkillsConfig
from shared.messages import (
    MAX_REASON,
    BrokenSkill,
    CombineRequest,
    CompatRequest,
    DataReply,
    Empty,
    NamedFrame,
    NameRequest,
    PlanComputed,
    PredictReply,
    PredictRequest,
    Reply,
    SkillCombined,
    SkillDeleted,
    SkillInfo,
    SkillListReply,
    SkillTrained,
    TrainRequest,
    Trajectory,
)
from shared.skill_schema import SchemaError, is_skill_name, parse_schema

from .errors import CompatibilityError, DemonstrationError, SkillError
from .library import SkillLibrary, check_compatibility, combine_skills, train_skill
from .roles import frames_by_role
from .scene_frames import recorded_frames
from .tpkmp import Demonstration

log = logging.getLogger("skillweave.skills")

ENV_RECORDINGS = "SKILLWEAVE_RECORDINGS"


class SkillsService:
    """Serves one skill library on the bus of one robot id."""

    def __init__(
        self, bus: Bus, library: SkillLibrary, recordings: str | os.PathLike[str] = "recordings"
    ) -> None:
        self.bus = bus
        self.library = library
        self.recordings = Path(recordings)
        self._write_lock = threading.Lock()
        k = bus.keys
        bus.queryable(k.skills_list, Empty, self._list)
        bus.queryable(k.skills_predict, PredictRequest, self._predict, workers=2)
        bus.queryable(k.skills_train, TrainRequest, self._train)
        bus.queryable(k.skills_combine, CombineRequest, self._combine)
        bus.queryable(k.skills_check_compat, CompatRequest, self._check_compat)
        bus.queryable(k.skills_delete, NameRequest, self._delete)

    # -- verbs ------------------------------------------------------------------------------
    def _list(self, _req: Empty) -> Reply:
        infos = []
        broken = []
        for item in self.library.list():
            if "error" in item:
                log.warning("skill %s is broken: %s", item["name"], item["error"])
                broken.append(BrokenSkill(name=item["name"], error=item["error"][:MAX_REASON]))
                continue
            infos.append(
                SkillInfo(
                    name=item["name"],
                    schema=item["schema"],
                    n_frames=item["n_frames"],
                    combined_from=item["combined_from"],
                    created=item["created"],
                )
            )
        return SkillListReply(skills=infos, broken=broken)

    def _predict(self, req: PredictRequest) -> Reply:
        try:
            skill = self.library.load(req.skill)
            # by role, never by position; the task-frame rule is applied here and only here
            frames = frames_by_role(skill.name, skill.fields, req.objects)
            pred = skill.predict(frames.poses, n_points=req.n_points, duration=req.duration)
        except (SkillError, SchemaError) as exc:
            return PredictReply(ok=False, error=str(exc))
        traj = Trajectory(
            t=pred.t,
            pose=pred.poses,
            gripper=pred.gripper,
            position_cov=np.ascontiguousarray(pred.cov[:, :3, :3]),
        )
        try:  # the plan, for the live view and the event log (the frames it was predicted in)
            named = [
                NamedFrame(name=n or r, pose=p)
                for r, n, p in zip(frames.roles, frames.names, frames.poses, strict=True)
            ]
            self.bus.emit(PlanComputed(skill=skill.name, frames=named, trajectory=traj))
        except Exception:  # noqa: BLE001 - a report must never fail the prediction
            log.exception("could not publish PlanComputed")
        return PredictReply(trajectory=traj, mean=pred.mean, cov=pred.cov)

    def _demos_from_episodes(self, episodes: list[str]) -> list[Demonstration]:
        """Demonstrations named by recording paths or episode ids, read only inside the recordings
        folder: a caller on the bus must not make this process read ``/`` or follow a symlink
        or ``..`` out of it (issue 11, 7). Relative paths are taken inside the folder."""
        from .recordings import files_inside, load_demos_mcap

        if not self.recordings.is_dir():
            raise DemonstrationError(f"no recordings folder {self.recordings}; skills/train reads only there")

        def looks_like_path(e: str) -> bool:
            return (
                "/" in e
                or os.sep in e
                or e.endswith(".mcap")
                or e in (".", "..")
                or os.path.lexists(self.recordings / e)  # a name in the folder, a symlink included
            )

        paths = files_inside(self.recordings, [e for e in episodes if looks_like_path(e)])
        ids = [e for e in episodes if not looks_like_path(e)]
        demos = load_demos_mcap(paths, warn=log.warning) if paths else []
        if ids:
            root = self.recordings.resolve()
            inside = [f for f in sorted(self.recordings.rglob("*.mcap")) if f.resolve().is_relative_to(root)]
            by_id = {d.episode_id: d for d in load_demos_mcap(inside, warn=log.warning)} if inside else {}
            missing = [e for e in ids if e not in by_id]
            if missing:
                raise DemonstrationError(
                    f"no usable DemonstrationRecorded for episode(s) {', '.join(missing)} "
                    f"in {self.recordings}"
                )
            demos += [by_id[e] for e in ids]
        return demos

    def _train(self, req: TrainRequest) -> Reply:
        try:
            if not is_skill_name(req.name):
                raise SchemaError(f"skill name {req.name!r} must be CamelCase and start with 'Skill'")
            if req.demos and req.episodes:
                raise DemonstrationError("give demonstrations or episodes, not both")
            if req.demos:
                demos = []
                for i, d in enumerate(req.demos):
                    # the frames as given, else the task frames of the task's objects in its scene
                    names, poses = recorded_frames(d.task, d.frames, d.scene, what=f"demonstration {i}")
                    demos.append(
                        Demonstration.create(
                            d.t,
                            d.pose,
                            poses,
                            d.gripper,
                            frame_names=names,
                            episode_id=d.episode_id,
                            task=d.task,
                            label=f"demonstration {i}",
                        )
                    )
            elif req.episodes:
                demos = self._demos_from_episodes(list(req.episodes))
            else:
                raise DemonstrationError("a train request needs demonstrations or episodes")
            schema = parse_schema(req.schema_yaml) if req.schema_yaml else None
            hyper: dict[str, Any] = dict(req.hyper)
            overwrite = bool(hyper.pop("overwrite", False))
            with self._write_lock:
                skill = train_skill(
                    self.library,
                    req.name,
                    demos,
                    schema=schema,
                    overwrite=overwrite,
                    provenance={"source": {"bus": "skills/train", "episodes": list(req.episodes)}},
                    **hyper,
                )
        except (SkillError, SchemaError, TypeError) as exc:
            return DataReply(ok=False, error=str(exc))
        hp = {k: v for k, v in skill.model.hyperparameters().items() if isinstance(v, (int, float, str))}
        self.bus.emit(
            SkillTrained(
                name=skill.name,
                n_demos=len(demos),
                episodes=[d.episode_id for d in demos if d.episode_id],
                hyper=hp,
                schema_yaml=skill.schema.to_yaml(),
            )
        )
        return DataReply(
            data={
                "name": skill.name,
                "n_demos": len(demos),
                "n_frames": skill.n_frames,
                "schema": skill.schema.to_dict(),
            }
        )

    def _combine(self, req: CombineRequest) -> Reply:
        try:
            schema = parse_schema(req.schema_yaml) if req.schema_yaml else None
            with self._write_lock:
                skill, report = combine_skills(
                    self.library,
                    [(str(s[0]), str(s[1])) for s in req.sources],
                    name=req.name,
                    manipulate=req.manipulate,
                    schema=schema,
                )
        except CompatibilityError as exc:
            return DataReply(ok=False, error=str(exc), data={"report": exc.report})
        except (SkillError, SchemaError) as exc:
            return DataReply(ok=False, error=str(exc))
        applied = bool(skill.info["manipulation"]["applied"])
        sources = [(c["skill"], c["field"]) for c in skill.info["combined_from"]]
        self.bus.emit(
            SkillCombined(
                name=skill.name, sources=sources, manipulated=applied, schema_yaml=skill.schema.to_yaml()
            )
        )
        return DataReply(
            data={
                "name": skill.name,
                "manipulated": applied,
                "report": report.to_dict(),
                "schema": skill.schema.to_dict(),
            }
        )

    def _check_compat(self, req: CompatRequest) -> Reply:
        try:
            report = check_compatibility(self.library, [(str(s[0]), str(s[1])) for s in req.sources])
        except (SkillError, SchemaError) as exc:
            return DataReply(ok=False, error=str(exc))
        return DataReply(data=report.to_dict())

    def _delete(self, req: NameRequest) -> Reply:
        try:
            with self._write_lock:
                self.library.delete(req.name)
        except SkillError as exc:
            return Reply(ok=False, error=str(exc))
        self.bus.emit(SkillDeleted(name=req.name))
        return Reply()


def main(conf: SkillsConfig) -> int:
    """``skillweave skills serve``: run until SIGTERM / Ctrl-C."""
    library = SkillLibrary(conf.library)
    recordings = str(conf.recordings)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    with Bus.from_config("skills", conf, ready=False) as bus:
        SkillsService(bus, library, recordings)
        bus.mark_ready()  # the verbs are declared: health says ready from here on
        n = len(library.names())
        log.info("serving %d skill(s) from %s", n, library.path)
        print(
            f"skills: serving {n} skill(s) from {library.path} on sw/{bus.keys.robot_id}/skills/* "
            "(Ctrl-C stops)",
            flush=True,
        )
        wait_until_stopped(stop)
    return 0
