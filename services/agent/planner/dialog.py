"""Finishing a plan or asking: an object that is not there, an ambiguous one, a field nobody
named (each a question with a :class:`Pending`), and the answer to an earlier question."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence

from shared.messages import SceneObject
from shared.skill_schema import SkillSchema

from .. import lexicon
from ..grounding import Grounder
from ..text import STOPWORDS, Token, singular, split_camel, words
from .plans import Pending, Plan, call, describe, say
from .ranking import ProfileOf
from .roles import Assignment


def finish(
    name: str,
    assign: Assignment,
    skills: dict[str, SkillSchema],
    grounder: Grounder,
    text: str,
    refused: Mapping[str, frozenset[str]] | None = None,
) -> Plan:
    """The skill call, or the question or message that stands in for it. ``refused``: field ->
    objects validation refused for it this turn (never offered again for that field)."""
    schema = skills[name]
    if assign.undetected:
        m = assign.undetected[0]
        what = m.text if not m.catalogue_names else m.catalogue_names[0].replace("_", " ")
        seen = ", ".join(grounder.names) or "no objects at all"
        return say(f"I cannot see the {what} on the table, so I will not move. I can see: {seen}.", "message")
    if assign.ambiguous:
        fname, m, cands = assign.ambiguous[0]
        options = " or ".join(cands)
        question = (
            f"There is more than one {m.text} here. Which one do you mean for "
            f"{fname.replace('_', ' ')}: {options}?"
        )
        return _ask_object(question, name, assign, fname, cands, text)
    unknown = unknown_object_words(text, grounder)
    if assign.missing and unknown:
        seen = ", ".join(grounder.names) or "no objects at all"
        return say(
            f"I cannot see any {unknown} on the table, so I will not move. I can see: {seen}.", "message"
        )
    if assign.missing:
        fname = assign.missing[0]
        desc = schema.field(fname).description
        left_out = (refused or {}).get(fname, frozenset())
        choices = tuple(n for n in grounder.names if n not in left_out and n not in assign.values.values())
        if left_out and not choices:
            return say(
                f"None of the objects I can see can be the {fname.replace('_', ' ')} for "
                f"{describe(schema)} ({', '.join(sorted(left_out))} cannot), so I will not move. "
                f"I can see: {', '.join(grounder.names) or 'nothing'}.",
                "message",
            )
        seen = ", ".join(choices if left_out else grounder.names) or "nothing"
        question = (
            f"For {describe(schema)} I need to know the {fname.replace('_', ' ')} "
            f"({desc.rstrip('.')}). "
            f"Which object is it? I can see: {seen}."
        )
        asked = choices if left_out else tuple(grounder.names)
        return _ask_object(question, name, assign, fname, asked, text)
    args = {f.name: assign.values[f.name] for f in schema.fields}
    return Plan([call(name, **args)], "motion")


def _ask_object(
    question: str, skill: str, assign: Assignment, field_name: str, candidates: tuple[str, ...], text: str
) -> Plan:
    """Ask which object fills ``field_name``; the answer finishes the plan (:func:`resolve_pending`)."""
    return Plan(
        [call("TellUserAMessage", message=question)],
        "clarification",
        pending=Pending(
            "object",
            skill=skill,
            assignment=assign.values,
            field_name=field_name,
            candidates=candidates,
            text=text,
        ),
    )


def resolve_pending(
    profile: ProfileOf,
    replan: Callable[[str, dict[str, SkillSchema], Sequence[SceneObject]], Plan],
    pending: Pending,
    tokens: list[Token],
    grounder: Grounder,
    skills: dict[str, SkillSchema],
    scene: Sequence[SceneObject],
) -> Plan | None:
    toks = [t.text for t in tokens]
    if pending.kind == "object" and pending.skill in skills and pending.field_name:
        chosen: list[str] = []
        raw = " ".join(toks)
        for c in pending.candidates:
            if c.replace("_", " ") in raw or c in raw:
                chosen.append(c)
        if not chosen:
            for m in grounder.find_mentions(tokens) + grounder.attribute_mentions(tokens):
                chosen += [c for c in m.candidates if c in pending.candidates]
            chosen = list(dict.fromkeys(chosen))
        ordinal = {"first": 0, "second": 1, "last": -1}
        if not chosen:
            for w, k in ordinal.items():
                if w in toks and pending.candidates:
                    chosen = [pending.candidates[k]]
        if len(chosen) != 1:
            return None
        values = dict(pending.assignment)
        values[pending.field_name] = chosen[0]
        schema = skills[pending.skill]
        if all(values.get(f.name) for f in schema.fields):
            return Plan([call(pending.skill, **{f.name: values[f.name] for f in schema.fields})], "motion")
        return None
    if pending.kind == "skill":
        best = None
        for c in pending.candidates:
            if c not in skills:
                continue
            prof, _ = profile(skills[c])
            if (
                lexicon.concepts_of(toks) & prof.concepts - set(lexicon.RELATIONS)
                or c.lower() in "".join(toks)
                or " ".join(split_camel(c)[1:]) in " ".join(toks)
            ):
                best = c if best is None else "two"
        if best and best != "two":
            sub = replan(pending.text, {best: skills[best]}, scene)
            return sub
    return None


def unknown_object_words(text: str, grounder: Grounder) -> str | None:
    """A noun after a determiner that names no object at all ("the banana")."""
    toks = words(text)
    known = lexicon.all_words() | STOPWORDS
    for i, t in enumerate(toks[:-1]):
        if t in ("the", "a", "an", "my", "that", "this"):
            nxt = toks[i + 1]
            if nxt in known or nxt in ("one", "thing", "object"):
                continue
            if grounder.find_mentions([Token(singular(nxt), nxt, 0)]):
                continue
            return nxt
    return None
