"""Word-level handling of a person's request: normalising, filler removal, spelling repair.

Speech turned into text carries fillers ("uh", "like", "kinda") and typos ("coffe",
"crakers"). The offline planner works on tokens, so it repairs them against the words it
knows (object words from the catalogue, action words, skill names) before anything else.
"""

from __future__ import annotations

import difflib
import functools
import re
from collections.abc import Iterable
from dataclasses import dataclass

#: Words of spoken fillers and politeness that carry no instruction.
FILLERS = frozenset(
    """uh uhm um umm erm er hmm ah oh well like so okay ok kinda sorta basically actually literally just
    please pls plz kindly maybe perhaps really very quickly quick gently carefully now yeah yes hey
    alright""".split()
)

#: Multi-word fillers, removed before tokenising.
_FILLER_PHRASES = re.compile(r"\b(you know|i mean|sort of|kind of)\b")

#: Function words the role parser needs but that are never object names.
STOPWORDS = frozenset(
    """a an the this that these those some any one it its them they their me my mine i we us our you your
    to of for from at by with and or then after before first next finally also too up down out off over
    is are be was were been am do does did can could would will shall should might must want wanna need
    let lets let's there here what which who whom whose why how where when tell show give go make
    in into inside on onto upon atop top of all each both other another""".split()
)

_TOKEN = re.compile(r"[a-z0-9]+(?:[-'][a-z0-9]+)*")


@dataclass(frozen=True)
class Token:
    text: str  # normalised (lower case, repaired)
    raw: str  # as written
    index: int


def singular(word: str) -> str:
    """A crude English singular, enough for object words ("crackers" -> "cracker", "boxes" -> "box")."""
    if len(word) > 4 and word.endswith("ies"):
        return word[:-3] + "y"
    if len(word) > 4 and word.endswith(("xes", "ches", "shes", "sses")):
        return word[:-2]
    if len(word) > 3 and word.endswith("s") and not word.endswith(("ss", "us", "is")):
        return word[:-1]
    return word


def split_camel(name: str) -> list[str]:
    """``SkillGraspAndPlace`` -> ``["skill", "grasp", "and", "place"]``."""
    return [w.lower() for w in re.findall(r"[A-Z]+(?![a-z])|[A-Z]?[a-z]+|[0-9]+", name)]


def words(text: str) -> list[str]:
    """Lower-case word tokens of a text (underscores and CamelCase split)."""
    text = re.sub(r"(?<=[a-z])(?=[A-Z])", " ", text)
    return _TOKEN.findall(text.replace("_", " ").lower())


@functools.cache
def english_words() -> frozenset[str]:
    """Whole words of the embedding model's WordPiece vocabulary: a ~20k word English lexicon.

    A token that is an English word is never "repaired" ("about" is not "abort"). Empty when the
    model package is not installed; repair then relies on the domain vocabulary alone.
    """
    try:
        from .embedding import model_path

        text = (model_path() / "vocab.txt").read_text(encoding="utf-8")
    except Exception:  # noqa: BLE001 - the lexicon is an optional refinement
        return frozenset()
    return frozenset(w for w in text.split() if w.isalpha() and w.isascii() and len(w) > 1)


class SpellingRepair:
    """Repairs misspelt tokens against a vocabulary of words that matter.

    A token is repaired only when it is not itself a known word, is at least four letters
    long and has a close match (``difflib`` ratio >= ``cutoff``); "coffe" -> "coffee",
    "crakers" -> "crackers", but "some" is left alone. Fillers are part of the vocabulary so
    "plase" ends as a filler only when that is the closest word.
    """

    def __init__(self, vocabulary: Iterable[str], cutoff: float = 0.8) -> None:
        self.cutoff = cutoff
        self.vocabulary = sorted(set(vocabulary) | FILLERS | STOPWORDS)
        self._known = frozenset(self.vocabulary) | english_words()

    def repair(self, word: str) -> str:
        if word in self._known or singular(word) in self._known or word.isdigit() or len(word) < 3:
            return word
        vocab = self._vocab_set
        if len(word) == 3:
            # a dropped letter in a short word ("fil" -> "fill", "pur" -> "pour"), when only one
            # word of the vocabulary fits
            fits = {w for w in self._inserted(word) if w in vocab}
            return fits.pop() if len(fits) == 1 else word
        # two letters swapped ("stpo", "spma", "emtpy") score low on difflib's ratio
        swapped = [word[:i] + word[i + 1] + word[i] + word[i + 2 :] for i in range(len(word) - 1)]
        hit = next((w for w in swapped if w in vocab), None)
        if hit is not None:
            return hit
        match = difflib.get_close_matches(word, self.vocabulary, n=1, cutoff=self.cutoff)
        return match[0] if match else word

    @functools.cached_property
    def _vocab_set(self) -> frozenset[str]:
        return frozenset(self.vocabulary) - FILLERS

    @staticmethod
    def _inserted(word: str) -> set[str]:
        letters = "abcdefghijklmnopqrstuvwxyz"
        return {word[:i] + c + word[i:] for i in range(len(word) + 1) for c in letters}


def tokenize(text: str, repair: SpellingRepair | None = None, drop_fillers: bool = True) -> list[Token]:
    """Tokens of a request, repaired and without fillers, indexed in order."""
    out: list[Token] = []
    lowered = text.lower().replace("_", " ")
    if drop_fillers:
        lowered = _FILLER_PHRASES.sub(" ", lowered)
    for raw in _TOKEN.findall(lowered):
        word = repair.repair(raw) if repair is not None else raw
        if drop_fillers and word in FILLERS and word not in ("top",):
            continue
        out.append(Token(text=word, raw=raw, index=len(out)))
    return out
