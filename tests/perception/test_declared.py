"""Declared objects: the shipped file loads; bad files are rejected with a message that says why."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from services.perception.declared import DeclaredObjectError, load_declared, parse_declared
from services.perception.system import declared_to_message


def test_shipped_declaration_holds_the_measurement_unit_and_the_ring_holder() -> None:
    decl = load_declared()
    assert [d.object_class for d in decl] == ["ring_measurement_unit", "ring_holder"]
    msg = declared_to_message(decl[0])
    assert msg.source == "declared" and msg.confidence == 1.0
    from shared import objects

    assert np.allclose(msg.size, objects.get("ring_measurement_unit").size)
    # the holder is a support (objects rest on its top), from the catalogue, not the YAML
    assert [objects.get(d.object_class).support for d in decl] == [False, True]


@pytest.mark.parametrize(
    "doc, message",
    [
        ({"objects": [{"name": "spaceship", "pose": [0, 0, 0, 0, 0, 0, 1]}]}, "spaceship"),
        ({"objects": [{"name": "bowl", "pose": [0, 0, 0]}]}, "7 finite numbers"),
        ({"objects": [{"name": "bowl", "pose": [0, 0, float("nan"), 0, 0, 0, 1]}]}, "7 finite numbers"),
        ({"objects": [{"name": "bowl", "pose": [0, 0, 0, 0, 0, 0, 0]}]}, "zero quaternion"),
        ({"objects": [{"name": "bowl", "pose": "here"}]}, "7 numbers"),
        ({"objects": [{"name": "bowl", "pose": [0, 0, 0, 0, 0, 0, 1], "colour": "red"}]}, "colour"),
        ({"things": []}, "unknown keys"),
        ({"objects": [{"pose": [0, 0, 0, 0, 0, 0, 1]}]}, "needs 'name'"),
        (
            {
                "objects": [
                    {"name": "bowl", "pose": [0, 0, 0, 0, 0, 0, 1]},
                    {"name": "bowl", "pose": [1, 0, 0, 0, 0, 0, 1]},
                ]
            },
            "twice",
        ),
        ([1, 2], "mapping"),
    ],
)
def test_bad_declarations_are_rejected(doc: object, message: str) -> None:
    with pytest.raises(DeclaredObjectError, match=message):
        parse_declared(doc)


def test_unreadable_files(tmp_path: Path) -> None:
    with pytest.raises(DeclaredObjectError, match="no declared-objects file"):
        load_declared(tmp_path / "missing.yaml")
    p = tmp_path / "bad.yaml"
    p.write_text("objects: [ {name: bowl, pose: [1, 2")
    with pytest.raises(DeclaredObjectError, match="not valid YAML"):
        load_declared(p)
    q = tmp_path / "quat.yaml"
    q.write_text("objects:\n  - name: bowl\n    pose: [0.5, 0, 0, 0, 0, 0, 2]\n")
    assert np.allclose(load_declared(q)[0].pose[3:], [0, 0, 0, 1])  # normalised
