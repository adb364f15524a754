"""Grounding words to detected objects: "the box" -> ``cracker_box``, "the coffee" -> ``master_chef_can``.

A scene object is named by its scene name (``master_chef_can_2``), by the words the catalogue
(:mod:`shared.objects`) lists for its class (name, class, synonyms) and by its attributes
("red", "small"). A mention is a run of tokens naming objects; its candidates are the
detected objects it fits. Words that name a catalogue object the camera did not detect are
kept as a mention with no candidates, so the agent can say "I don't see a mug" instead of
guessing.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np

from shared import objects as catalogue
from shared.messages import SceneObject

from .text import STOPWORDS, Token, singular, words

#: Tokens after which "can" is the verb, not the object.
_MODAL_FOLLOWERS = frozenset({"you", "i", "we", "u", "it", "he", "she", "they", "robot", "sara"})

#: Ordinal words that pick one of several instances of the same object: "the second can".
_ORDINALS = {"first": 0, "second": 1, "third": 2}

#: Spatial words that pick among candidates by position in the robot base frame (x forward from
#: the robot, y to the robot's left): word -> (axis, pick the largest?).
_SPATIAL = {
    "left": (1, True),
    "leftmost": (1, True),
    "right": (1, False),
    "rightmost": (1, False),
    "front": (0, False),
    "near": (0, False),
    "nearest": (0, False),
    "closest": (0, False),
    "closer": (0, False),
    "back": (0, True),
    "far": (0, True),
    "farthest": (0, True),
    "further": (0, True),
    "farther": (0, True),
}


@dataclass(frozen=True)
class ObjectWords:
    """Every way of naming one detected object."""

    name: str
    object_class: str  # catalogue name (shared.objects), or "unknown"
    phrases: frozenset[tuple[str, ...]]  # full names: ("cracker", "box"), ("cheez-it",), ("box",)
    heads: frozenset[str]  # single tokens inside multi-word names ("cracker" of "cracker box")
    attributes: frozenset[str]


@dataclass(frozen=True)
class Mention:
    """Tokens ``start..end`` (exclusive) of the request that name an object."""

    text: str
    start: int
    end: int
    candidates: tuple[str, ...]  # detected objects it fits, best first
    catalogue_names: tuple[str, ...] = ()  # catalogue objects it names (detected or not)
    exact: bool = True  # matched a full name rather than a head word

    @property
    def ambiguous(self) -> bool:
        return len(self.candidates) > 1

    @property
    def undetected(self) -> bool:
        return not self.candidates


def _phrases_of(words_list: Iterable[str]) -> set[tuple[str, ...]]:
    out: set[tuple[str, ...]] = set()
    for w in words_list:
        toks = tuple(singular(t) for t in words(w))
        if toks:
            out.add(toks)
    return out


def object_words(obj: SceneObject) -> ObjectWords:
    """The vocabulary of one detected object (catalogue words plus its own scene name)."""
    phrases = _phrases_of([obj.name, obj.object_class.replace("_", " ")])
    base = obj.name
    if base[-2:-1] == "_" and base[-1:].isdigit():
        base = base[:-2]
    phrases |= _phrases_of([base])
    attrs: set[str] = set()
    entry = catalogue.CATALOGUE.get(obj.object_class) or catalogue.CATALOGUE.get(base)
    if entry is not None:
        phrases |= _phrases_of(entry.words)
        attrs |= {singular(a) for a in entry.attributes}
    heads = {t for p in phrases if len(p) > 1 for t in p if t not in STOPWORDS and not t.isdigit()}
    return ObjectWords(
        name=obj.name,
        object_class=obj.object_class,
        phrases=frozenset(phrases),
        heads=frozenset(heads),
        attributes=frozenset(attrs),
    )


def catalogue_words() -> dict[str, ObjectWords]:
    """Vocabulary of every catalogue object (to recognise names of objects not detected)."""
    out = {}
    for entry in catalogue.CATALOGUE.values():
        phrases = _phrases_of(entry.words)
        heads = {t for p in phrases if len(p) > 1 for t in p if t not in STOPWORDS}
        out[entry.name] = ObjectWords(
            entry.name,
            entry.name,
            frozenset(phrases),
            frozenset(heads),
            frozenset(singular(a) for a in entry.attributes),
        )
    return out


def vocabulary(scene: Sequence[SceneObject] = ()) -> set[str]:
    """Every token that can be part of an object name (for spelling repair)."""
    vocab: set[str] = set()
    for ow in list(catalogue_words().values()) + [object_words(o) for o in scene]:
        for p in ow.phrases:
            vocab.update(p)
        vocab.update(ow.attributes)
    # plural forms too, so "crackers" is not "repaired" to "cracker"
    vocab |= {w + "s" for w in list(vocab) if w.isalpha()}
    return vocab


@dataclass
class Grounder:
    """Finds object mentions in tokens and the detected objects each one fits."""

    scene: Sequence[SceneObject]
    _scene_words: list[ObjectWords] = field(init=False)
    _cat_words: dict[str, ObjectWords] = field(init=False)
    _max_len: int = field(init=False)

    def __post_init__(self) -> None:
        self._scene_words = [object_words(o) for o in self.scene]
        self._cat_words = catalogue_words()
        lens = [len(p) for ow in self._scene_words + list(self._cat_words.values()) for p in ow.phrases]
        self._max_len = max(lens, default=1)

    @property
    def scene_words(self) -> list[ObjectWords]:
        return list(self._scene_words)

    @property
    def names(self) -> list[str]:
        return [o.name for o in self.scene]

    def _all_attributes(self) -> set[str]:
        return {a for ow in self._scene_words + list(self._cat_words.values()) for a in ow.attributes}

    def find_mentions(self, tokens: Sequence[Token]) -> list[Mention]:
        """Object mentions in order, longest names first; adjectives before a name narrow it."""
        toks = [singular(t.text) for t in tokens]
        raw = [t.text for t in tokens]
        attrs = self._all_attributes()
        out: list[Mention] = []
        i = 0
        while i < len(toks):
            if raw[i] == "can" and (i == 0 or (i + 1 < len(toks) and raw[i + 1] in _MODAL_FOLLOWERS)):
                i += 1
                continue
            best: tuple[int, list[str], list[str], bool] | None = None
            for n in range(min(self._max_len, len(toks) - i), 0, -1):
                phrase = tuple(toks[i : i + n])
                scene_hits = [ow.name for ow in self._scene_words if phrase in ow.phrases]
                cat_hits = [ow.name for ow in self._cat_words.values() if phrase in ow.phrases]
                if scene_hits or cat_hits:
                    best = (n, scene_hits, cat_hits, True)
                    break
            if best is None and toks[i] not in STOPWORDS and toks[i] not in attrs:
                scene_hits = [ow.name for ow in self._scene_words if toks[i] in ow.heads]
                cat_hits = [ow.name for ow in self._cat_words.values() if toks[i] in ow.heads]
                if scene_hits or cat_hits:
                    best = (1, scene_hits, cat_hits, False)
            if best is None:
                i += 1
                continue
            n, scene_hits, cat_hits, exact = best
            # adjectives right before the name ("the small can", "the red one") narrow the candidates
            start = i
            adjectives: list[str] = []
            j = i - 1
            while j >= 0 and toks[j] in attrs and not any(m.end > j for m in out):
                adjectives.insert(0, toks[j])
                start = j
                j -= 1
            scene_hits = self._narrow(scene_hits, adjectives)
            ordinal = toks[start - 1] if start > 0 and toks[start - 1] in _ORDINALS else None
            if ordinal is not None and len(scene_hits) > 1 and self._same_object(scene_hits):
                k = _ORDINALS[ordinal]
                scene_hits = [sorted(scene_hits)[k]] if k < len(scene_hits) else scene_hits
            if len(scene_hits) > 1:
                # "the left can", "the can on the right", "the nearest box"
                window = toks[max(0, start - 2) : start] + toks[i + n : i + n + 4]
                spatial = next((w for w in window if w in _SPATIAL), None)
                if spatial is not None:
                    scene_hits = [self._extreme(scene_hits, *_SPATIAL[spatial])]
            text = " ".join(raw[start : i + n])
            out.append(
                Mention(
                    text=text,
                    start=start,
                    end=i + n,
                    candidates=tuple(scene_hits),
                    catalogue_names=tuple(cat_hits),
                    exact=exact,
                )
            )
            i += n
        return self._compounds(out)

    def _category(self, name: str) -> str | None:
        cls = next((o.object_class for o in self.scene if o.name == name), name)
        try:
            return catalogue.get(cls).category
        except catalogue.UnknownObjectError:
            return None

    def _compounds(self, mentions: list[Mention]) -> list[Mention]:
        """Two names side by side that call one kind of thing are one object, the first (the
        modifier) deciding which: "coffee tin" is the coffee can, though "tin" alone is the
        spam; "spam tin" stays the spam. Names of different kinds stay two mentions."""
        out: list[Mention] = []
        for m in mentions:
            prev = out[-1] if out else None
            if prev is None or prev.end != m.start:
                out.append(m)
                continue
            kinds_prev = {self._category(c) for c in prev.candidates or prev.catalogue_names} - {None}
            kinds_m = {self._category(c) for c in m.candidates or m.catalogue_names} - {None}
            if not kinds_prev or not kinds_prev & kinds_m:
                out.append(m)
                continue
            both = tuple(c for c in prev.candidates if c in m.candidates)
            both_cat = tuple(c for c in prev.catalogue_names if c in m.catalogue_names)
            out[-1] = Mention(
                text=f"{prev.text} {m.text}",
                start=prev.start,
                end=m.end,
                candidates=both or prev.candidates,
                catalogue_names=both_cat or prev.catalogue_names,
                exact=prev.exact,
            )
        return out

    def _same_object(self, names: Sequence[str]) -> bool:
        classes = {o.object_class for o in self.scene if o.name in names}
        return len(classes) == 1

    def _extreme(self, names: Sequence[str], axis: int, largest: bool) -> str:
        poses = {o.name: float(np.asarray(o.pose)[axis]) for o in self.scene if o.name in names}
        return max(poses, key=poses.__getitem__) if largest else min(poses, key=poses.__getitem__)

    def _narrow(self, names: list[str], adjectives: Sequence[str]) -> list[str]:
        if not adjectives:
            return names
        by_name = {ow.name: ow for ow in self._scene_words}
        kept = [
            n
            for n in names
            if all(a in by_name[n].attributes or any(a in p for p in by_name[n].phrases) for a in adjectives)
        ]
        return kept or names

    def attribute_mentions(self, tokens: Sequence[Token]) -> list[Mention]:
        """ "The red one", "the blue thing": an attribute followed by a placeholder noun."""
        toks = [singular(t.text) for t in tokens]
        out = []
        for i, t in enumerate(toks[:-1]):
            if toks[i + 1] in ("one", "thing", "object", "item") and t in self._all_attributes():
                hits = [ow.name for ow in self._scene_words if t in ow.attributes]
                out.append(Mention(text=f"{t} {toks[i + 1]}", start=i, end=i + 2, candidates=tuple(hits)))
        return out

    def objects_fitting(self, text: str) -> list[str]:
        """Detected objects whose names or attributes share words with ``text`` (a field description)."""
        want = {singular(w) for w in words(text)} - STOPWORDS
        scored = []
        for ow in self._scene_words:
            vocab = {t for p in ow.phrases for t in p} | ow.attributes
            hits = len(want & vocab)
            if hits:
                scored.append((hits, ow.name))
        scored.sort(key=lambda x: -x[0])
        return [n for _, n in scored]

    def resolve_name(self, value: str) -> list[str]:
        """Detected objects a tool argument names: the exact scene name, or a unique full name."""
        if value in self.names:
            return [value]
        norm = "_".join(words(value))
        if norm in self.names:
            return [norm]
        phrase = tuple(singular(t) for t in words(value) if t not in ("the", "a", "an"))
        return [ow.name for ow in self._scene_words if phrase in ow.phrases]
