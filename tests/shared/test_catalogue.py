"""The object catalogue as data (``shared/objects.yaml``): every object has the numbers it had
when the catalogue was code (``data/catalogue_before.json``, generated once from
``shared/objects.py`` at commit 7071c2f), meshes read with trimesh match the old ones, the file
ships with the package, an object is one entry, and a bad entry fails naming where."""

from __future__ import annotations

import fnmatch
import json
import re
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from shared import objects as catalogue

ROOT = Path(__file__).resolve().parents[2]
BEFORE = json.loads((Path(__file__).parent / "data" / "catalogue_before.json").read_text())
TOL = 1e-12


def _assert_same(actual: Any, expected: Any, where: str) -> None:
    """Equal strings/bools/None exactly, numbers within 1e-12, sequences and dicts element-wise."""
    if isinstance(expected, dict):
        assert isinstance(actual, dict) and set(actual) == set(expected), where
        for k in expected:
            _assert_same(actual[k], expected[k], f"{where}.{k}")
    elif isinstance(expected, list):
        assert isinstance(actual, tuple | list) and len(actual) == len(expected), where
        for i, (a, e) in enumerate(zip(actual, expected, strict=True)):
            _assert_same(a, e, f"{where}[{i}]")
    elif isinstance(expected, bool) or expected is None or isinstance(expected, str):
        assert actual == expected and type(actual) is type(expected), f"{where}: {actual!r} != {expected!r}"
    else:
        assert isinstance(actual, float | int) and not isinstance(actual, bool), where
        assert abs(actual - expected) <= TOL, f"{where}: {actual!r} != {expected!r}"


def test_every_object_has_the_numbers_it_had_as_code() -> None:
    assert list(catalogue.CATALOGUE) == list(BEFORE["objects"])  # same objects, same order
    for name, expected in BEFORE["objects"].items():
        obj = catalogue.get(name)
        own = ("words", "mesh_file", "attributes")
        fields = {k: getattr(obj, k) for k in expected if k not in own}
        _assert_same(fields, {k: v for k, v in expected.items() if k not in own}, name)
        # the attributes it had, in order; since then only the role kinds the agent's role fit
        # reads (issue 15: graspable, fixed, container) may have been added, as data
        had = list(expected["attributes"])
        assert list(obj.attributes[: len(had)]) == had, f"{name}.attributes"
        assert set(obj.attributes[len(had) :]) <= {"graspable", "fixed", "container"}, name
        _assert_same(obj.words, expected["words"], f"{name}.words")
        _assert_same(None if obj.mesh_path is None else obj.mesh_path.name, expected["mesh_file"], name)
    for const, value in BEFORE["constants"].items():
        _assert_same(getattr(catalogue, const), value, const)
    assert catalogue.names() == BEFORE["names"]
    assert catalogue.names(detectable_only=True) == BEFORE["names_detectable"]
    _assert_same(catalogue.measurement_unit_boxes(), BEFORE["measurement_unit_boxes"], "unit boxes")


def test_task_frames_are_unchanged() -> None:
    """25 poses per object (10 upright at random yaws, 15 at random orientations)."""
    for name, case in BEFORE["task_frames"].items():
        for pose, frame in zip(case["poses"], case["frames"], strict=True):
            np.testing.assert_allclose(catalogue.task_frame(name, pose), frame, rtol=0, atol=TOL)


@pytest.mark.parametrize("name", list(BEFORE["meshes"]))
def test_meshes_match_the_hand_parsed_ones(name: str) -> None:
    """Scans: the same vertices in the same order and the same faces; vertices within 1e-6 m (the
    old parser rounded them to the µm; measured: 7.5e-9 m). Our own models are generated as
    before: the same bounds, area and enclosed volume (to the float)."""
    v, f = catalogue.load_mesh(name)
    ref = BEFORE["meshes"][name]
    assert (len(v), len(f)) == (ref["n_vertices"], ref["n_faces"])
    assert v.dtype == np.float64 and f.dtype == np.int32 and not v.flags.writeable
    np.testing.assert_allclose(v.min(axis=0), ref["lo"], rtol=0, atol=1e-6)
    np.testing.assert_allclose(v.max(axis=0), ref["hi"], rtol=0, atol=1e-6)
    np.testing.assert_allclose(v.mean(axis=0), ref["mean_vertex"], rtol=0, atol=1e-6)
    tri = v[f]
    area = float(np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum() / 2)
    volume = float(np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6)
    # relative 1e-5: the old ring holder's vertices were rounded to the µm on a 25 mm radius
    assert area == pytest.approx(ref["area"], rel=1e-5)
    assert volume == pytest.approx(ref["volume"], rel=1e-5)
    # closed and consistently wound wherever the old mesh was (all our own models)
    if catalogue.get(name).shape is not None:
        directed = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
        assert len(np.unique(directed, axis=0)) == len(directed)


def test_the_catalogue_file_ships_as_package_data() -> None:
    """``pip install`` finds it: pyproject's package-data patterns cover it, and it loads as a
    package resource (not by a path relative to the source tree)."""
    package_data = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]
    patterns = [*package_data.get("*", []), *package_data.get("shared", [])]
    assert any(fnmatch.fnmatch(catalogue.CATALOGUE_FILE, p) for p in patterns), patterns
    assert (ROOT / "shared" / catalogue.CATALOGUE_FILE).is_file()
    assert catalogue.load_catalogue() == catalogue.CATALOGUE


def _catalogue_text() -> dict[str, Any]:
    data: dict[str, Any] = yaml.safe_load((ROOT / "shared" / catalogue.CATALOGUE_FILE).read_text())
    return data


def test_a_new_object_is_one_entry(tmp_path: Path) -> None:
    data = _catalogue_text()
    data["objects"]["pipe_stub"] = {
        "category": "pipe",
        "shape": {"annulus": {"outer_radius": 0.02, "inner_radius": 0.015, "width": 0.1}},
        "density": 2700.0,
        "symmetry": "cylindrical",
        "color": [0.8, 0.8, 0.8, 1.0],
        "synonyms": ["pipe", "tube"],
        "detectable": True,
        "description": "an aluminium pipe stub",
    }
    path = tmp_path / "objects.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    cat = catalogue.load_catalogue(path)
    pipe = cat["pipe_stub"]
    assert pipe.size == pytest.approx((0.04, 0.04, 0.1))
    assert pipe.mass == pytest.approx(np.pi * (0.02**2 - 0.015**2) * 0.1 * 2700.0, rel=1e-12)
    assert pipe.extra == {"outer_radius": 0.02, "inner_radius": 0.015, "width": 0.1}
    assert pipe.friction == (1.0, 0.005, 0.0001)  # the file's default
    assert pipe.words == ("pipe stub", "pipe", "pipe", "tube") and not pipe.support
    assert list(cat)[:-1] == list(catalogue.CATALOGUE)


BAD_ENTRIES = [
    ({"mass": None}, "bowl: give either mass or density"),
    ({"density": 100.0}, "bowl: give either mass or density"),
    ({"symmetry": "round"}, "objects.bowl.symmetry: Input should be 'none', 'cylindrical' or 'box'"),
    ({"colour": [1, 0, 0, 1]}, "objects.bowl.colour: Extra inputs are not permitted"),
    ({"color": [1.5, 0, 0, 1]}, "objects.bowl.color.0: Input should be less than or equal to 1"),
    ({"size": [0.1, 0.1]}, "objects.bowl.size"),
    ({"size": None}, "a YCB scan needs its size"),
    ({"ycb_id": 24}, "objects.bowl.ycb_id: Input should be a valid string"),
    ({"detectable": "yes"}, "objects.bowl.detectable: Input should be a valid boolean"),
    ({"synonyms": ["Bowl"]}, "objects.bowl.synonyms.0: String should match pattern"),
    ({"shape": {"cylinder": {"radius": 0.08, "height": 0.05}}}, "give either ycb_id"),
    (
        {"ycb_id": None, "shape": {"annulus": {"outer_radius": 0.02, "inner_radius": 0.03, "width": 0.01}}},
        "inner_radius must be smaller than outer_radius",
    ),
    (
        {"ycb_id": None, "size": None, "shape": {"cylinder": {"radius": 0.02}}},
        "objects.bowl.shape.cylinder.height: Field required",
    ),
    (
        {"ycb_id": None, "shape": {"cylinder": {"radius": 0.02, "height": 0.05}}},
        "objects.bowl: size [0.1615, 0.1612, 0.055] disagrees with the shape's [0.04, 0.04, 0.05]",
    ),
    (
        {"ycb_id": None, "size": None, "shape": {"boxes": [[[0, 0, 0], [0.1, 0.1, 0.1]]]}},
        "must be centred in x, y with its bottom at z = 0",
    ),
]


@pytest.mark.parametrize(("change", "message"), BAD_ENTRIES)
def test_a_bad_entry_fails_naming_the_entry_and_key(
    tmp_path: Path, change: dict[str, Any], message: str
) -> None:
    data = _catalogue_text()
    entry = data["objects"]["bowl"]
    for k, v in change.items():
        if v is None:
            entry.pop(k, None)
        else:
            entry[k] = v
    path = tmp_path / "objects.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    with pytest.raises(catalogue.CatalogueError) as err:
        catalogue.load_catalogue(path)
    assert str(path) in str(err.value) and message in str(err.value), str(err.value)
    assert "Traceback" not in str(err.value) and "pydantic" not in str(err.value)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("objects: [", "not valid YAML"),
        ("objects: {}", "objects: Dictionary should have at least 1 item"),
        ("objects: {Bowl_2: {}}", "objects.Bowl_2.[key]: String should match pattern"),
        ("- just a list", "Input should be a valid dictionary"),
    ],
)
def test_a_bad_file_fails_clearly(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "objects.yaml"
    path.write_text(text)
    with pytest.raises(catalogue.CatalogueError, match=re.escape(message)):
        catalogue.load_catalogue(path)
    with pytest.raises(catalogue.CatalogueError, match="cannot read"):
        catalogue.load_catalogue(tmp_path / "missing.yaml")
