"""Telling the person what the camera cannot see, instead of acting as if the scene were complete.

Perception reports the part of the table hidden from its camera (``Scene.hidden``: behind the
objects, or under the arm). In the demo the potted-meat tin stood straight behind the cracker
box; the agent saw one can and, asked to "put the crackers on the can", moved to it. When a
request names a kind of object ("the can") of which a catalogue class is not in the scene, and
a hidden region is large enough to hold one, the agent says so and asks rather than moving.
"""

from __future__ import annotations

from collections.abc import Sequence

from shared import objects as catalogue
from shared.messages import HiddenTable, SceneObject

from .grounding import Grounder
from .text import tokenize


def hidden_note(text: str, scene: Sequence[SceneObject], hidden: HiddenTable | None) -> str | None:
    """A sentence saying where an object the request may mean could be hidden, or ``None``.

    Only objects the request's words name (its mentions' catalogue classes) and that the scene
    lacks count, and only a hidden region whose area is at least the smallest such object's
    footprint: an exact name of a visible object ("the coffee can") gives no note.
    """
    if hidden is None or not hidden.regions:
        return None
    seen = {o.object_class for o in scene}
    for mention in Grounder(scene).find_mentions(tokenize(text)):
        unseen = [c for c in mention.catalogue_names if c not in seen]
        if not unseen:
            continue
        need = min(float(catalogue.get(c).size[0] * catalogue.get(c).size[1]) for c in unseen)
        region = next((r for r in hidden.regions if r.area >= need), None)
        if region is None:
            continue
        by = "by the arm" if "robot" in region.by else "behind the objects on it"
        x, y = region.centre
        what = mention.text if mention.candidates else unseen[0].replace("_", " ")
        other = "another " if mention.candidates else "the "
        return (
            f"Part of the table near ({x:.2f}, {y:.2f}) is hidden from my camera {by}, "
            f"so there may be {other}{what} there that I cannot see."
        )
    return None
