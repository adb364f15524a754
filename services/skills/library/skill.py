"""A loaded skill: its schema, its TP-KMP and its provenance; frames ordered by field name."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from shared.skill_schema import (
    SchemaError,
    SkillSchema,
)

from ..errors import (
    FrameError,
)
from ..frames import check_frame_poses
from ..plausibility import check_duration, check_frames
from ..tpkmp import TPKMP, TrajectoryPrediction

FloatArray = NDArray[np.float64]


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
