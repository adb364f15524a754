"""Declared objects: things the camera cannot detect, placed by a config file.

The ring measurement unit (thesis 5.2.3) is fixed to the table and looks like nothing in the
model library, so instead of being detected it is declared with its pose in YAML
(``services/perception/declared.yaml`` ships the default; ``--declared FILE`` replaces it).
Each entry is validated: the name must be in the catalogue, the pose 7 finite numbers with a
non-zero quaternion, and unknown keys are rejected with a message that names them.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import NDArray

from shared import objects as catalogue
from shared.geometry import normalize_quat

DEFAULT_DECLARED = "declared.yaml"


class DeclaredObjectError(ValueError):
    """A declared-objects file that cannot be used."""


@dataclass(frozen=True)
class DeclaredObject:
    name: str  # unique in the scene
    object_class: str  # catalogue name
    pose: NDArray[np.float64]  # [x, y, z, qx, qy, qz, qw] in the base frame


def parse_declared(doc: Any, source: str = "declared objects") -> list[DeclaredObject]:
    if doc is None:
        return []
    if not isinstance(doc, dict):
        raise DeclaredObjectError(
            f"{source}: expected a mapping with key 'objects', got {type(doc).__name__}"
        )
    extra = set(doc) - {"objects"}
    if extra:
        raise DeclaredObjectError(f"{source}: unknown keys {sorted(extra)} (only 'objects' is allowed)")
    items = doc.get("objects") or []
    if not isinstance(items, list):
        raise DeclaredObjectError(f"{source}: 'objects' must be a list")
    out: list[DeclaredObject] = []
    seen: set[str] = set()
    for i, item in enumerate(items):
        where = f"{source}: objects[{i}]"
        if not isinstance(item, dict):
            raise DeclaredObjectError(f"{where}: expected a mapping with 'name' and 'pose'")
        extra = set(item) - {"name", "object_class", "pose"}
        if extra:
            raise DeclaredObjectError(
                f"{where}: unknown keys {sorted(extra)} (allowed: name, object_class, pose)"
            )
        if "name" not in item or "pose" not in item:
            raise DeclaredObjectError(f"{where}: needs 'name' and 'pose'")
        name = str(item["name"])
        cls = str(item.get("object_class", name))
        try:
            catalogue.get(cls)
        except catalogue.UnknownObjectError as exc:
            raise DeclaredObjectError(f"{where}: {exc}") from None
        try:
            pose = np.asarray(item["pose"], dtype=np.float64)
        except (TypeError, ValueError):
            raise DeclaredObjectError(f"{where}: pose must be 7 numbers, got {item['pose']!r}") from None
        if pose.shape != (7,) or not np.all(np.isfinite(pose)):
            raise DeclaredObjectError(
                f"{where}: pose must be 7 finite numbers [x y z qx qy qz qw], got {item['pose']!r}"
            )
        try:
            pose[3:] = normalize_quat(pose[3:])
        except ValueError:
            raise DeclaredObjectError(f"{where}: pose has a zero quaternion") from None
        if name in seen:
            raise DeclaredObjectError(f"{where}: name {name!r} declared twice")
        seen.add(name)
        out.append(DeclaredObject(name, cls, pose))
    return out


def load_declared(path: str | Path | None = None) -> list[DeclaredObject]:
    """Declared objects from ``path`` (default: the file shipped with the package)."""
    if path is None:
        text = resources.files("services.perception").joinpath(DEFAULT_DECLARED).read_text()
        source = f"services/perception/{DEFAULT_DECLARED}"
    else:
        p = Path(path)
        if not p.is_file():
            raise DeclaredObjectError(f"no declared-objects file at {p}")
        text, source = p.read_text(), str(p)
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise DeclaredObjectError(f"{source}: not valid YAML: {exc}") from None
    return parse_declared(doc, source)
