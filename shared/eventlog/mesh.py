"""Light meshes of catalogue objects for the Foxglove object view (a YCB scan decimated by
vertex clustering: no mesh library needed).
"""

from __future__ import annotations

import functools

import numpy as np

#: Object meshes in the Foxglove view are decimated to about this many triangles (a YCB scan
#: has 16,000: 1 MB of doubles per object per scene update).
MESH_TRIANGLES = 1500


@functools.cache
def view_mesh(object_class: str) -> tuple[np.ndarray, np.ndarray] | None:
    """A light mesh ``(vertices (V, 3), indices (3F,))`` of a catalogue object for the view, or
    None when the class has no mesh. Cached: loading and decimating a scan takes ~0.3 s, once."""
    from shared import objects

    try:
        verts, faces = objects.load_mesh(object_class)
    except (KeyError, FileNotFoundError, OSError, ValueError):
        return None
    verts, faces = decimate(np.asarray(verts, float), np.asarray(faces, np.int64), MESH_TRIANGLES)
    return verts, faces.reshape(-1).astype(np.uint32)


def decimate(verts: np.ndarray, faces: np.ndarray, target: int) -> tuple[np.ndarray, np.ndarray]:
    """Vertex clustering: merge the vertices of each cell of a grid, drop faces that collapse;
    the grid is refined until just under ``target`` faces remain (no mesh library needed)."""
    if len(faces) <= target:
        return verts, faces
    lo, hi = verts.min(axis=0), verts.max(axis=0)
    extent = float(np.max(hi - lo)) or 1.0
    best: tuple[np.ndarray, np.ndarray] | None = None
    for cells in (8, 12, 16, 20, 24, 32, 40, 48, 64):
        cell = np.minimum(np.floor((verts - lo) / (extent / cells)).astype(np.int64), cells)
        _, cluster = np.unique(
            (cell[:, 0] * (cells + 1) + cell[:, 1]) * (cells + 1) + cell[:, 2], return_inverse=True
        )
        cluster = cluster.reshape(-1)
        n = int(cluster.max()) + 1
        centres = np.zeros((n, 3))
        np.add.at(centres, cluster, verts)
        centres /= np.bincount(cluster, minlength=n)[:, None]
        f = cluster[faces]
        keep = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])
        f = f[keep]
        _, first = np.unique(np.sort(f, axis=1) @ np.array([n * n, n, 1], np.int64), return_index=True)
        f = f[np.sort(first)]  # each triangle once (its winding kept)
        if len(f) > target:
            break
        best = (centres, f)
    if best is None:
        return verts, faces[:target]
    used = np.unique(best[1])
    remap = np.full(len(best[0]), -1, np.int64)
    remap[used] = np.arange(len(used))
    return best[0][used], remap[best[1]]
