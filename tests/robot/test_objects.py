"""The object catalogue: sizes match the meshes, names resolve, bad names fail clearly."""

from __future__ import annotations

import numpy as np
import pytest

from shared import objects


@pytest.mark.parametrize("name", objects.names())
def test_mesh_is_recentred_and_matches_declared_size(name: str) -> None:
    v, f = objects.load_mesh(name)
    lo, hi = v.min(axis=0), v.max(axis=0)
    assert abs(lo[2]) < 1e-9  # bottom at z = 0
    assert np.allclose((lo[:2] + hi[:2]) / 2, 0.0, atol=1e-9)  # bbox centred in xy
    assert np.allclose(hi - lo, objects.get(name).size, atol=1e-3)  # within 1 mm of the catalogue
    assert f.min() >= 0 and f.max() < len(v)


def test_ycb_meshes_are_vertex_merged() -> None:
    v, f = objects.load_mesh("cracker_box")
    assert len(v) < len(f)  # triangle soup would have 3 vertices per face
    assert objects.get("cracker_box").mesh_path is not None
    assert objects.get("bearing_ring").mesh_path is None


def test_words_resolve_and_unknown_fail_with_the_known_names() -> None:
    assert objects.resolve("Spam") == "potted_meat_can"
    assert objects.resolve("coffee can") == "master_chef_can"
    assert objects.resolve("quality check station") == "ring_measurement_unit"
    assert "ring_measurement_unit" not in objects.names(detectable_only=True)
    with pytest.raises(objects.UnknownObjectError, match="cracker_box"):
        objects.get("banana")
    with pytest.raises(objects.UnknownObjectError):
        objects.resolve("spaceship")
