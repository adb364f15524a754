"""Checks of a skill's files as they are read: skill.yaml's shape, and plain YAML-safe data
for writing it."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from shared.skill_schema import (
    MAX_YAML_NESTING,
    flow_nesting,
)

from ..errors import (
    ModelFileError,
)


def read_info(d: Path) -> dict[str, Any]:
    """A skill directory's skill.yaml, checked: a mapping whose ``frames``, ``hyperparameters``
    and ``combined_from`` have the shapes loading relies on (:class:`ModelFileError` otherwise)."""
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


def plain(x: Any) -> Any:
    """YAML-safe plain data (numpy scalars and tuples converted)."""
    if isinstance(x, Mapping):
        return {str(k): plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [plain(v) for v in x]
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    return x
