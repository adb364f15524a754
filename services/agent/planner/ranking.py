"""Which skill a request asks for: a profile of every schema (concepts, texts to embed,
preconditions) and a score per skill from action-word coverage, embedding similarity and
how well its fields can be filled."""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from shared.skill_schema import SkillSchema

from .. import lexicon
from ..embedding import Embedder
from ..grounding import Grounder, Mention
from ..text import Token, singular, split_camel, words
from .roles import Assignment, assign_fields, field_roles, typed


@dataclass(frozen=True)
class SkillProfile:
    schema: SkillSchema
    concepts: frozenset[str]
    texts: tuple[str, ...]
    requires_held: bool


#: The planner's cached profile and text embeddings of a schema.
ProfileOf = Callable[[SkillSchema], tuple[SkillProfile, np.ndarray]]


def _sentences(text: str) -> list[str]:
    return [s.strip() for s in re.split(r"(?<=[.!?])\s+", text) if s.strip()]


def _motion_part(sentence: str) -> str:
    """A sentence without its precondition clauses (those that say what is assumed or already so)."""
    clauses = re.split(r"(?<=[,;:])\s+", sentence)
    kept = [c for c in clauses if not re.search(r"assum|already|precondition", c, flags=re.IGNORECASE)]
    return " ".join(kept).strip()


#: Words after which an action is what the skill does NOT do ("without lifting it").
_NEGATORS = frozenset({"without", "not", "never", "no", "nor"})


def _affirmed(tokens: list[str]) -> list[str]:
    """Tokens less the action words a negation governs ("without lifting it" does not grasp)."""
    out: list[str] = []
    skip = 0
    for t in tokens:
        if t in _NEGATORS:
            skip = 2
            continue
        if skip:
            skip -= 1
            continue
        out.append(t)
    return out


def skill_profile(schema: SkillSchema) -> SkillProfile:
    """What the planner reads out of a schema: concepts, texts to embed, preconditions."""
    name_words = [w for w in split_camel(schema.action_name) if w != "skill"]
    expl = schema.explanation.lower()
    requires_held = _requires_held(expl)
    # gripper handling is part of every motion, not what the skill is about
    explanation = re.sub(
        r"\b(open|opens|opening|close|closes|closing|closed)\s+(the\s+|its\s+)?(gripper|fingers|jaws|hand)\b"
        r"|\b(with\s+)?(open|opened|closed)\s+(gripper|fingers|jaws|hand)\b"
        r"|\b(gripper|fingers|jaws|hand)\s+(open|opens|close|closes|release|releases)\b",
        "releases",
        schema.explanation,
        flags=re.IGNORECASE,
    )
    # "the station's opening" is a place, not the action of opening something
    explanation = re.sub(r"\b(the|its|an|\w+'s)\s+opening\b", r"\1 slot", explanation, flags=re.IGNORECASE)
    # a precondition ("assumes the ring is held", "with the ring already in hand, ...") is not
    # the motion: drop the clause that states it, keep the rest of its sentence
    body = [c for c in (_motion_part(s) for s in _sentences(explanation)) if c]
    verb_tokens = [singular(w) for w in name_words] + name_words + _affirmed(words(" ".join(body)))
    for f in schema.fields:  # what a field is for says what the skill does with it, too
        verb_tokens += words(f.name) + _affirmed(words(f.description))
    concepts = set(lexicon.concepts_of(verb_tokens, relations=False))
    rel_tokens = name_words + [w for f in schema.fields for w in words(f.name + " " + f.description)]
    concepts |= {c for c in lexicon.concepts_of(rel_tokens) if c in lexicon.RELATIONS}
    if requires_held:
        concepts.discard("grasp")
    if "grasp" in concepts:
        concepts.add("move")  # what is grasped is carried somewhere
    elif "move" in concepts and ("on" in concepts or "place" in concepts):
        concepts.add("grasp")  # what is carried and set down somewhere is picked up first
    for syn in schema.synonyms:
        concepts |= lexicon.concepts_of(words(syn))
    texts = tuple([" ".join(name_words)] + body + list(schema.synonyms))
    return SkillProfile(schema=schema, concepts=frozenset(concepts), texts=texts, requires_held=requires_held)


_HELD = re.compile(
    r"\b(already|assumes?|assuming)\b[^.]*\b(hold|holds|holding|held|grasped|in (its|the) gripper)\b"
    r"|\b(held|holding)\b[^.]*\b(in|by|between) (its|the) (gripper|fingers|hand)\b"
    r"|\balready\b[^.]*\bin (its |the )?(hand|gripper|fingers)\b"
)


def _requires_held(text: str) -> bool:
    """Whether a skill's text says the robot must already hold the object when it starts."""
    return bool(_HELD.search(text)) or any(p in text for p in lexicon.HELD_PRECONDITION)


def score(
    profile: ProfileOf,
    embedder: Embedder,
    semantic_weight: float,
    sentence: str,
    concepts: set[str],
    skills: dict[str, SkillSchema],
    grounder: Grounder,
    tokens: Sequence[Token],
    mentions: list[Mention],
    exclude: Mapping[tuple[str, str], frozenset[str]] | None = None,
) -> dict[str, tuple[float, float, float, Assignment]]:
    profiles = {n: profile(s) for n, s in skills.items()}
    n_skills = len(skills)
    df = {c: sum(c in p.concepts for p, _ in profiles.values()) for c in concepts}
    weight = {
        c: math.log((n_skills + 1) / (df[c] + 0.5)) * (0.5 if c in lexicon.RELATIONS else 1.0)
        for c in concepts
    }
    total_w = sum(weight.values())
    query = embedder.encode([sentence])[0]
    out = {}
    for name, (prof, vecs) in profiles.items():
        cov = sum(weight[c] for c in concepts if c in prof.concepts) / total_w if total_w > 0 else 0.0
        sim = float(np.max(vecs @ query)) if len(vecs) else 0.0
        refused = {f: objs for (skill, f), objs in (exclude or {}).items() if skill == name}
        assign = assign_fields(skills[name], grounder, tokens, mentions, refused)
        fit = -0.25 * len(assign.missing) - 0.2 * len(assign.unused)
        fit -= 0.5 * sum(
            1
            for f in field_roles(skills[name], grounder)
            if f.name in assign.missing and not f.fits and typed(skills[name], f.name)
        )
        score = cov + semantic_weight * sim + fit
        out[name] = (score, cov, sim, assign)
    return out
