"""The part of the table the camera cannot see: the arm, and the objects, hide some of it.

Why: a scene that lists what the camera saw says nothing about what it could not see. In the
demo the arm at its home pose hid the potted-meat tin completely (not even an ``unknown``), and
the agent, seeing one can, moved as if the table held one can. (Measured on that layout: the
tin at (0.50, 0.31) stood straight behind the 21 cm cracker box as the camera looks; not one
of its pixels was visible, with the arm at home or turned away.) So each scene also reports
the table area hidden from the camera, from the depth image alone, so a real RGB-D camera
works the same way:

- every (every ``stride``-th) pixel's ray is intersected with the table plane; those that meet
  the plane inside the workspace are the table the camera looks at;
- such a pixel is hidden *by the robot* when it has no depth return (the robot's pixels are
  removed by the self-filter, as ROS' ``robot_self_filter`` does on a real robot) or its
  return lies higher above the table than ``max_height`` (the workspace's highest object
  point: nothing on the table is that tall, so it is the arm, or a person's hand), and hidden
  *by an object* when its return lies more than ``min_height`` above the table: the table
  point behind it is not seen (the object's own footprint, given as ``occupied`` points, is
  not reported: something is known to stand there);
- isolated no-returns (sensor dropout, 1 % of the pixels) are removed by a morphological
  opening of the pixel mask; the hidden pixels' table points are gathered on a grid of
  ``cell`` metres, which is closed (gaps between pixel footprints), and its connected regions
  no smaller than ``min_area`` are the hidden regions.

A region is where an object can be without the camera seeing it, or seeing only its top:
an object standing in it may be partly visible (then it is in the scene, perhaps as
``unknown``) or not at all.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from services.perception.camera import CameraIntrinsics
from services.perception.segmentation import Workspace
from shared.geometry import invert_transform

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class HiddenRegion:
    """One connected part of the table the camera cannot see (robot base frame, on the table)."""

    lo: tuple[float, float]  # (x, y) min corner of its bounding box
    hi: tuple[float, float]  # (x, y) max corner
    centre: tuple[float, float]  # (x, y) centroid of its area
    area: float  # m²
    by: tuple[str, ...]  # what hides it: "robot" (no return, or above every object), "object"


@dataclass(frozen=True)
class HiddenTable:
    """The table area hidden from the camera: its regions (largest first) and its share."""

    regions: tuple[HiddenRegion, ...]
    #: hidden share of the workspace's table area that the camera's image covers
    fraction: float
    #: m² of the workspace's table area in the image (what ``fraction`` is relative to)
    area_in_view: float


def hidden_table(
    depth: NDArray[np.float32],
    intrinsics: CameraIntrinsics,
    camera_in_base: FloatArray,
    table_in_base: FloatArray,
    workspace: Workspace,
    occupied: FloatArray | None = None,
    min_height: float = 0.015,
    stride: int = 4,
    cell: float = 0.01,
    min_area: float = 0.0015,
    max_regions: int = 8,
) -> HiddenTable:
    """What of the table (inside ``workspace``'s x, y) the camera cannot see; see the module doc.

    ``depth`` is planar metric depth (0 or non-finite: no return), ``camera_in_base`` the
    calibrated camera pose (OpenCV axes), ``table_in_base`` the table frame the segmenter found,
    ``occupied`` (N, 2) base-frame x, y of the points of what stands on the table.
    """
    d = np.asarray(depth, dtype=np.float64)
    if d.shape != (intrinsics.height, intrinsics.width):
        raise ValueError(f"depth image {d.shape} does not match the intrinsics")
    if stride < 1 or cell <= 0:
        raise ValueError("stride must be >= 1 and cell > 0")
    rows = np.arange(0, d.shape[0], stride, dtype=np.float64)
    cols = np.arange(0, d.shape[1], stride, dtype=np.float64)
    sub = d[::stride, ::stride]
    # rays in the table frame: origin o, direction r per pixel (planar depth: point = depth * r)
    cam_t = invert_transform(table_in_base) @ camera_in_base
    R, o = cam_t[:3, :3], cam_t[:3, 3]
    x = (cols - intrinsics.cx) / intrinsics.fx
    y = (rows - intrinsics.cy) / intrinsics.fy
    # r = R @ [x, y, 1], per pixel, as outer sums (no (H, W, 3) temporaries)
    rx = R[0, 0] * x[None, :] + R[0, 1] * y[:, None] + R[0, 2]
    ry = R[1, 0] * x[None, :] + R[1, 1] * y[:, None] + R[1, 2]
    rz = R[2, 0] * x[None, :] + R[2, 1] * y[:, None] + R[2, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        t_table = np.where(rz < -1e-9, -o[2] / rz, np.nan)  # planar depth where the ray meets the table
    # the table points, in the base frame (on the plane)
    tx, ty = o[0] + t_table * rx, o[1] + t_table * ry
    bx = table_in_base[0, 0] * tx + table_in_base[0, 1] * ty + table_in_base[0, 3]
    by = table_in_base[1, 0] * tx + table_in_base[1, 1] * ty + table_in_base[1, 3]
    on_table = (
        np.isfinite(t_table)
        & (bx >= workspace.x[0])
        & (bx <= workspace.x[1])
        & (by >= workspace.y[0])
        & (by <= workspace.y[1])
    )
    ret = np.isfinite(sub) & (sub > 0.0)
    height = np.where(ret, o[2] + np.where(ret, sub, 0.0) * rz, 0.0)
    kernel = np.ones((3, 3), np.uint8)

    def opened(mask: NDArray[np.bool_]) -> NDArray[np.bool_]:
        # sensor dropout and noise: isolated pixels are not a hidden region
        return cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_OPEN, kernel).astype(bool) & on_table

    by_robot_px = opened(on_table & (~ret | (height > workspace.max_height)))
    by_object_px = opened(on_table & ret & (height > min_height) & (height <= workspace.max_height))

    nx = max(1, int(np.ceil((workspace.x[1] - workspace.x[0]) / cell)))
    ny = max(1, int(np.ceil((workspace.y[1] - workspace.y[0]) / cell)))

    def cells(xs: FloatArray, ys: FloatArray) -> NDArray[np.uint8]:
        ix = np.clip(((xs - workspace.x[0]) / cell).astype(np.int64), 0, nx - 1)
        iy = np.clip(((ys - workspace.y[0]) / cell).astype(np.int64), 0, ny - 1)
        grid = np.zeros((nx, ny), np.uint8)
        grid[ix, iy] = 1
        # neighbouring pixels' table points can fall a cell apart (oblique view): close the gaps
        return np.asarray(cv2.morphologyEx(grid, cv2.MORPH_CLOSE, kernel), dtype=np.uint8)

    in_view = cells(bx[on_table], by[on_table])
    robot = cells(bx[by_robot_px], by[by_robot_px]) & in_view
    hidden = (robot | cells(bx[by_object_px], by[by_object_px])) & in_view
    if occupied is not None and len(occupied):
        occ = np.asarray(occupied, dtype=np.float64)
        taken = cv2.dilate(cells(occ[:, 0], occ[:, 1]), kernel)
        hidden[taken > 0] = 0
        robot[taken > 0] = 0
    n_view = int(in_view.sum())
    area_in_view = n_view * cell * cell
    regions: list[HiddenRegion] = []
    if hidden.any():
        n, labels, stats, centroids = cv2.connectedComponentsWithStats(hidden, connectivity=8)
        for k in range(1, n):
            area = float(stats[k, cv2.CC_STAT_AREA]) * cell * cell
            if area < min_area:
                continue
            # stats are (column, row) = (y index, x index) of the (nx, ny) grid
            i0, j0 = int(stats[k, cv2.CC_STAT_TOP]), int(stats[k, cv2.CC_STAT_LEFT])
            i1, j1 = i0 + int(stats[k, cv2.CC_STAT_HEIGHT]), j0 + int(stats[k, cv2.CC_STAT_WIDTH])
            cj, ci = centroids[k]
            mine = labels == k
            by = ("robot",) if robot[mine].any() else ()
            if (robot[mine] == 0).any():
                by = (*by, "object")
            regions.append(
                HiddenRegion(
                    lo=(workspace.x[0] + i0 * cell, workspace.y[0] + j0 * cell),
                    hi=(workspace.x[0] + i1 * cell, workspace.y[0] + j1 * cell),
                    centre=(workspace.x[0] + (ci + 0.5) * cell, workspace.y[0] + (cj + 0.5) * cell),
                    area=area,
                    by=by,
                )
            )
    regions.sort(key=lambda r: -r.area)
    regions = regions[:max_regions]
    fraction = sum(r.area for r in regions) / area_in_view if area_in_view > 0 else 0.0
    return HiddenTable(tuple(regions), float(min(1.0, fraction)), float(area_in_view))
