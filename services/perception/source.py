"""Where images come from: the :class:`CameraSource` protocol and what declarations exclude.

A camera source is what perception reads RGB-D frames from, as LeRobot's ``Camera``:
``connect()``, ``read()`` → :class:`Frame` (RGB, metric planar depth, the ideal intrinsics and a
timestamp), ``disconnect()``. Which one runs is configuration (``skillweave perception --camera
NAME``: the module ``services.NAME.camera`` provides ``make_camera_source``); the simulated camera
is the simulation package's ``camera`` module, and a real RGB-D camera would be another module. Nothing here
knows a simulator.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass, replace
from types import ModuleType
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from services.perception.camera import CameraIntrinsics
from services.perception.segmentation import Support, Workspace
from shared import objects as catalogue

FloatArray = NDArray[np.float64]


@dataclass
class Frame:
    """One RGB-D capture."""

    rgb: NDArray[np.uint8]
    depth: NDArray[np.float32]
    intrinsics: CameraIntrinsics  # of the ideal simulated camera (the pipeline uses the calibrated one)
    stamp: float
    render_ms: float  # ms the source took to produce it


@runtime_checkable
class CameraSource(Protocol):
    """An RGB-D camera perception can read (see the module docstring)."""

    @property
    def intrinsics(self) -> CameraIntrinsics:
        """The camera's ideal intrinsics at its image size (the pipeline uses the calibrated one)."""
        ...

    @property
    def is_connected(self) -> bool: ...

    def connect(self) -> None:
        """Open the device (a no-op where there is nothing to open)."""

    def read(self) -> Frame:
        """The next frame (blocking); raises when the camera cannot give one."""
        ...

    def disconnect(self) -> None:
        """Release the device; ``read`` fails afterwards."""


DEFAULT_CAMERA = "sim"


def load_camera_module(name: str = DEFAULT_CAMERA) -> ModuleType:
    """The camera backend ``name``: the module ``services.<name>.camera`` (or a dotted module
    path), which provides ``make_camera_source(bus=None, *, width, height, depth_noise, seed)``
    and may provide ``make_declarations``, ``calibrate`` and ``offline_scene``."""
    module = name if "." in name else f"services.{name}.camera"
    if not all(part.isidentifier() for part in module.split(".")):
        raise ValueError(f"unknown camera {name!r}: give a backend name (sim) or a module path")
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise ValueError(f"unknown camera {name!r}: {exc}") from None


#: How far above a support fixture's top its exclusion box reaches: enough for the depth noise
#: of its top face, little enough to keep what rests on it (the ring's 20 mm wall).
SUPPORT_CLEARANCE = 0.003


def _declared_vertices(d: Any) -> FloatArray:
    """The declared object's mesh vertices in the base frame."""
    from shared.geometry import pose_to_matrix

    verts, _ = catalogue.load_mesh(d.object_class)
    T = pose_to_matrix(d.pose)
    return np.asarray(np.asarray(verts, dtype=np.float64) @ T[:3, :3].T + T[:3, 3])


def declared_exclusions(
    declared: list[Any], margin: float = 0.015, support_clearance: float = SUPPORT_CLEARANCE
) -> list[tuple[tuple[float, float, float], tuple[float, float, float]]]:
    """Axis-aligned base-frame boxes around declared objects: their points are not clustered.

    A support fixture's box stops ``support_clearance`` above its top instead of ``margin``: the
    object lying on it must be kept (a 15 mm margin over the holder's post would cut away most
    of the 20 mm ring on it). Sideways and below, every box has the same ``margin``.
    """
    boxes = []
    for d in declared:
        p = _declared_vertices(d)
        lo = p.min(axis=0) - margin
        hi = p.max(axis=0) + margin
        if catalogue.get(d.object_class).support:
            hi[2] = p[:, 2].max() + support_clearance
        boxes.append((tuple(float(x) for x in lo), tuple(float(x) for x in hi)))
    return boxes  # type: ignore[return-value]


def declared_supports(declared: list[Any]) -> list[Support]:
    """The tops of the declared support fixtures (base frame), from their meshes at their poses.

    Whether a fixture is a support is the catalogue's word (``SceneObject.support``), not the
    declaration's. Where it stands on the table is checked later against the found table plane.
    """
    out = []
    for d in declared:
        if not catalogue.get(d.object_class).support:
            continue
        p = _declared_vertices(d)
        lo, hi = p.min(axis=0), p.max(axis=0)
        out.append(Support((float(lo[0]), float(lo[1])), (float(hi[0]), float(hi[1])), float(hi[2])))
    return out


def declared_workspace(base: Workspace, declared: list[Any]) -> Workspace:
    """``base`` with the declared objects' exclusion boxes and support tops added.

    The one place both the perception service (``PerceptionSystem.set_declared``) and the
    in-process evaluation turn declarations into what the segmenter ignores and what objects
    rest on, so the two cannot drift apart.
    """
    return replace(
        base,
        exclude=tuple(base.exclude) + tuple(declared_exclusions(declared)),
        supports=tuple(base.supports) + tuple(declared_supports(declared)),
    )
