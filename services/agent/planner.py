"""The embedded offline planner: plain language -> tool calls, with no model server.

It reads a request the way the thesis' VLM was asked to (appendix A), with small parts that
can be checked one by one:

1. words: fillers dropped, typos repaired against the words that matter (:mod:`.text`);
2. intent: greetings and questions are answered with TellUserAMessage and never move the
   robot; "stop" / "start" map to StopRobot / StartRobot;
3. skill: every skill is scored by how much of the request's action words its own schema
   covers (concepts weighted by how rare they are among the skills) plus the cosine
   similarity of MiniLM sentence embeddings of the request and the schema's texts, and by
   whether its object roles can be filled; two skills within a margin -> a question;
4. roles: "put X on Y", "pour X into Y", "fill Y with X", "I want X on Y" split the request
   into the moved object and the target; fields are filled in that order and by what their
   descriptions say (a "container" field prefers a detected container);
5. grounding: names, synonyms and attributes of detected objects (:mod:`.grounding`); two
   fitting objects -> a question, an object that was not detected -> a clear message;
6. combination: an explicit "combine A and B using ..." request, or a request whose actions
   no single skill covers but frames of two skills do (e.g. "pick up the ring and do a quality
   check", or a skill that assumes the robot already holds the object the person mentions),
   gives CombineSkills.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from shared.messages import SceneObject, ToolCall
from shared.skill_schema import SkillSchema

from . import lexicon
from .embedding import Embedder, shared_embedder
from .grounding import Grounder, Mention, vocabulary
from .text import STOPWORDS, SpellingRepair, Token, singular, split_camel, tokenize, words

Outcome = Literal["motion", "clarification", "message", "no_skill", "combination", "control", "failed"]


@dataclass
class Pending:
    """A question the planner asked and the plan it would finish with the answer."""

    kind: Literal["object", "skill"]
    skill: str | None = None
    assignment: dict[str, str] = field(default_factory=dict)
    field_name: str | None = None
    candidates: tuple[str, ...] = ()
    text: str = ""


@dataclass
class Plan:
    calls: list[ToolCall]
    outcome: Outcome
    pending: Pending | None = None
    scores: dict[str, float] = field(default_factory=dict)
    #: after CombineSkills: plan the same request again with the new skill
    replan_after_combine: bool = False


@dataclass(frozen=True)
class FieldRole:
    name: str
    role: Literal["moved", "target"]
    fits: tuple[str, ...]  # detected objects the description names (empty: anything goes)


@dataclass(frozen=True)
class SkillProfile:
    schema: SkillSchema
    concepts: frozenset[str]
    texts: tuple[str, ...]
    requires_held: bool


_MOVED_WORDS = {
    "grasp",
    "grasped",
    "pick",
    "picked",
    "stack",
    "stacked",
    "lift",
    "lifted",
    "carry",
    "carried",
    "move",
    "moved",
    "hand",
    "held",
    "insert",
    "inserted",
    "pour",
    "poured",
}
_TARGET_WORDS = {
    "target",
    "place",
    "base",
    "container",
    "destination",
    "location",
    "unit",
    "where",
    "into",
    "onto",
    "station",
    "receiver",
    "bin",
    "tray",
    "goal",
}


def _sentences(text: str) -> list[str]:
    return [s.strip() for s in re.split(r"(?<=[.!?])\s+", text) if s.strip()]


def skill_profile(schema: SkillSchema) -> SkillProfile:
    """What the planner reads out of a schema: concepts, texts to embed, preconditions."""
    name_words = [w for w in split_camel(schema.action_name) if w != "skill"]
    expl = schema.explanation.lower()
    requires_held = _requires_held(expl)
    # gripper handling is part of every motion, not what the skill is about
    explanation = re.sub(
        r"\b(open|opens|opening|close|closes|closing)\s+(the\s+|its\s+)?gripper\b",
        "releases",
        schema.explanation,
        flags=re.IGNORECASE,
    )
    body = [
        s
        for s in _sentences(explanation)
        if not ("assum" in s.lower() or "already" in s.lower())  # a precondition, not the motion
    ]
    verb_tokens = [singular(w) for w in name_words] + name_words + words(" ".join(body))
    for f in schema.fields:
        verb_tokens += words(f.name)
    concepts = set(lexicon.concepts_of(verb_tokens, relations=False))
    rel_tokens = name_words + [w for f in schema.fields for w in words(f.name + " " + f.description)]
    concepts |= {c for c in lexicon.concepts_of(rel_tokens) if c in lexicon.RELATIONS}
    if requires_held:
        concepts.discard("grasp")
    if "grasp" in concepts:
        concepts.add("move")  # what is grasped is carried somewhere
    for syn in schema.synonyms:
        concepts |= lexicon.concepts_of(words(syn))
    texts = tuple([" ".join(name_words)] + body + list(schema.synonyms))
    return SkillProfile(schema=schema, concepts=frozenset(concepts), texts=texts, requires_held=requires_held)


_HELD = re.compile(
    r"\b(already|assumes?|assuming)\b[^.]*\b(hold|holds|holding|held|grasped|in (its|the) gripper)\b"
    r"|\b(held|holding)\b[^.]*\b(in|by) (its|the) gripper\b"
)


def _requires_held(text: str) -> bool:
    """Whether a skill's text says the robot must already hold the object when it starts."""
    return bool(_HELD.search(text)) or any(p in text for p in lexicon.HELD_PRECONDITION)


def field_roles(schema: SkillSchema, grounder: Grounder) -> list[FieldRole]:
    """Which fields take the moved object and which the target, and what each may be."""
    out = []
    n = len(schema.fields)
    for i, f in enumerate(schema.fields):
        name_w = set(words(f.name))
        desc_w = set(words(f.description))
        if name_w & _MOVED_WORDS - {"insert", "inserted", "pour", "poured"}:
            role: Literal["moved", "target"] = "moved"
        elif name_w & _TARGET_WORDS or (desc_w & {"where", "into", "container", "base", "onto"}):
            role = "target"
        elif desc_w & {"grasped", "grasp", "picked", "lifted", "stacked"} and "where" not in desc_w:
            role = "moved"
        else:
            role = "moved" if (i == 0 and n > 1) else "target"
        fits = _best_fitting(grounder, f.name.replace("_", " ") + " " + f.description)
        out.append(FieldRole(f.name, role, tuple(fits)))
    return out


def _best_fitting(grounder: Grounder, text: str) -> list[str]:
    """Detected objects that the words of a field most specifically describe."""
    want = (
        {singular(w) for w in words(text)}
        - STOPWORDS
        - {"object", "name", "detected", "list", "choose", "robot", "grasped", "used", "should", "thing"}
    )
    best: list[str] = []
    top = 0
    for ow in grounder.scene_words:
        vocab = {t for p in ow.phrases for t in p} | ow.attributes
        hits = len(want & vocab)
        if hits > top:
            best, top = [ow.name], hits
        elif hits == top and hits > 0:
            best.append(ow.name)
    return best


@dataclass
class Assignment:
    skill: str
    values: dict[str, str]
    missing: list[str]
    ambiguous: list[tuple[str, Mention, tuple[str, ...]]]
    unused: list[Mention]
    undetected: list[Mention]


class OfflinePlanner:
    """Plain-language requests to tool calls with sentence embeddings and role rules; no server.

    ``margin``: two skills whose scores differ by less are "about equally" fitting (-> a
    question). ``min_semantic``: below this cosine similarity and with no action word in
    common, no skill covers the request.
    """

    name = "offline"

    def __init__(
        self,
        embedder: Embedder | None = None,
        margin: float = 0.12,
        min_semantic: float = 0.42,
        semantic_weight: float = 0.6,
    ) -> None:
        self.margin = margin
        self.min_semantic = min_semantic
        self.semantic_weight = semantic_weight
        self._embedder = embedder
        self._profiles: dict[str, tuple[SkillSchema, SkillProfile, np.ndarray]] = {}

    @property
    def embedder(self) -> Embedder:
        if self._embedder is None:
            self._embedder = shared_embedder()
        return self._embedder

    # -- profiles ---------------------------------------------------------------------------
    def _profile(self, schema: SkillSchema) -> tuple[SkillProfile, np.ndarray]:
        cached = self._profiles.get(schema.action_name)
        if cached is None or cached[0] != schema:
            prof = skill_profile(schema)
            vecs = self.embedder.encode(list(prof.texts))
            cached = (schema, prof, vecs)
            self._profiles[schema.action_name] = cached
        return cached[1], cached[2]

    # -- entry point ------------------------------------------------------------------------
    def plan(
        self,
        text: str,
        skills: dict[str, SkillSchema],
        scene: Sequence[SceneObject],
        pending: Pending | None = None,
        allow_combine: bool = True,
    ) -> Plan:
        grounder = Grounder(scene)
        vocab = vocabulary(scene) | lexicon.all_words()
        for s in skills.values():
            vocab |= set(split_camel(s.action_name)) | set(words(s.explanation))
            for f in s.fields:
                vocab |= set(words(f.name + " " + f.description))
        repair = SpellingRepair(vocab)
        tokens = tokenize(text, repair)
        toks = [t.text for t in tokens]
        if not toks:
            return _say("I did not catch that. What would you like me to do?", "clarification")

        if pending is not None:
            done = self._resolve_pending(pending, tokens, grounder, skills, scene)
            if done is not None:
                return done

        raw_first = next(iter(tokenize(text, repair, drop_fillers=False)), None)
        if raw_first is not None and raw_first.text in lexicon.GREETINGS:
            tokens_g = [raw_first, *tokens] if tokens and tokens[0].text != raw_first.text else tokens
            toks_g = [t.text for t in tokens_g]
            if not lexicon.concepts_of(toks_g) and not Grounder(scene).find_mentions(tokens_g):
                return _say("Hello! I am the robot arm. " + self._capabilities(skills), "message")

        control = self._control(toks)
        if control is not None:
            return control

        combo = self._explicit_combination(text, toks, skills, grounder) if allow_combine else None
        if combo is not None:
            return combo

        concepts = lexicon.concepts_of(toks)
        action_concepts = concepts - set(lexicon.RELATIONS)
        chat = self._conversation(toks, action_concepts, skills, grounder)
        if chat is not None:
            return chat
        if not skills:
            return Plan(
                [
                    _call(
                        "NoToolsAvailable",
                        why_cannot_do_anything=(
                            "I have not learned any skill yet. Teach me one with a few demonstrations first."
                        ),
                    )
                ],
                "no_skill",
            )

        mentions = grounder.find_mentions(tokens) + grounder.attribute_mentions(tokens)
        mentions.sort(key=lambda m: m.start)
        mentions = _dedupe(mentions)
        sentence = " ".join(toks)
        scored = self._score(sentence, toks, concepts, skills, grounder, tokens, mentions)
        ranked = sorted(scored.items(), key=lambda kv: -kv[1][0])
        scores = {k: round(v[0], 3) for k, v in scored.items()}
        best_name, (best_score, best_cov, best_sim, best_assign) = ranked[0]

        # nothing covers the request
        best_concepts = self._profile(skills[best_name])[0].concepts
        if (
            (best_cov <= 0.0 and best_sim < self.min_semantic)
            or best_score < 0.35
            or (action_concepts and not action_concepts & best_concepts)
        ):
            return Plan(
                [_call("NoToolsAvailable", why_cannot_do_anything=self._no_skill_text(skills))],
                "no_skill",
                scores=scores,
            )

        if allow_combine:
            combo = self._implicit_combination(text, tokens, concepts, skills, grounder, mentions, ranked)
            if combo is not None:
                combo.scores = scores
                return combo

        # two skills fit about equally -> ask
        if len(ranked) > 1:
            second_name, (second_score, second_cov, _, _) = ranked[1]
            if best_score - second_score < self.margin and second_cov > 0:
                question = (
                    f"Do you want me to {_describe(skills[best_name])} or to "
                    f"{_describe(skills[second_name])}?"
                )
                return Plan(
                    [_call("TellUserAMessage", message=question)],
                    "clarification",
                    pending=Pending("skill", candidates=(best_name, second_name), text=text),
                    scores=scores,
                )
        plan = self._finish(best_name, best_assign, skills, grounder, text)
        plan.scores = scores
        return plan

    # -- pieces -----------------------------------------------------------------------------
    def _control(self, toks: list[str]) -> Plan | None:
        content = [t for t in toks if t not in STOPWORDS]
        if content and content[0] in lexicon.STOP_WORDS_CMD or toks[:2] == ["emergency", "stop"]:
            return Plan([_call("StopRobot")], "control")
        if content and content[0] in lexicon.START_WORDS_CMD and len(content) <= 3:
            return Plan([_call("StartRobot")], "control")
        return None

    def _conversation(
        self, toks: list[str], action_concepts: set[str], skills: dict[str, SkillSchema], grounder: Grounder
    ) -> Plan | None:
        first = toks[0]
        polite_request = first in ("can", "could", "would", "will") and len(toks) > 1 and toks[1] == "you"
        asks_info = (
            first in lexicon.QUESTION_WORDS
            or first in lexicon.INFO_VERBS
            or (
                first in ("are", "do", "does", "is")
                and len(toks) > 1
                and toks[1] in ("you", "it", "i", "we", "they", "this", "that", "there")
            )
            or (polite_request and len(toks) > 2 and toks[2] in lexicon.INFO_VERBS)
        )
        if first in lexicon.GREETINGS or toks[:2] in (
            ["good", "morning"],
            ["good", "evening"],
            ["good", "afternoon"],
        ):
            rest = [
                t
                for t in toks[1:]
                if t not in STOPWORDS
                and t not in ("there", "robot", "sara", "morning", "evening", "afternoon")
            ]
            if not rest or not action_concepts:
                return _say("Hello! I am the robot arm. " + self._capabilities(skills), "message")
        if first in ("thanks", "thank", "cheers") or toks[:2] == ["thank", "you"]:
            return _say("You are welcome.", "message")
        if not asks_info:
            return None
        joined = " ".join(toks)
        if any(
            w in toks for w in ("see", "detect", "detected", "visible", "table", "object", "objects")
        ) and not any(s.lower() in joined for s in skills):
            seen = ", ".join(grounder.names) or "nothing"
            return _say(f"I can see: {seen}.", "message")
        for name, schema in skills.items():
            if name.lower() in joined.replace(" ", "") or " ".join(split_camel(name)[1:]) in joined:
                return _say(
                    f"{name}: {schema.explanation} It needs: {', '.join(schema.field_names)}.", "message"
                )
        if "you" in toks or "yourself" in toks or not action_concepts:
            return _say(
                "I am a robot arm that learns skills from a few demonstrations. "
                + self._capabilities(skills),
                "message",
            )
        return _say(self._capabilities(skills) + " Tell me what to do, and with which objects.", "message")

    def _capabilities(self, skills: dict[str, SkillSchema]) -> str:
        if not skills:
            return "I have not learned any skills yet."
        return "I can " + "; ".join(_describe(s) for s in skills.values()) + "."

    def _no_skill_text(self, skills: dict[str, SkillSchema]) -> str:
        return (
            "None of my skills does that, and I am not sure what exactly you would like me to do. "
            + self._capabilities(skills)
            + " Which of these do you mean, and with which objects?"
        )

    def _score(
        self,
        sentence: str,
        toks: list[str],
        concepts: set[str],
        skills: dict[str, SkillSchema],
        grounder: Grounder,
        tokens: Sequence[Token],
        mentions: list[Mention],
    ) -> dict[str, tuple[float, float, float, Assignment]]:
        profiles = {n: self._profile(s) for n, s in skills.items()}
        n_skills = len(skills)
        df = {c: sum(c in p.concepts for p, _ in profiles.values()) for c in concepts}
        weight = {
            c: math.log((n_skills + 1) / (df[c] + 0.5)) * (0.5 if c in lexicon.RELATIONS else 1.0)
            for c in concepts
        }
        total_w = sum(weight.values())
        query = self.embedder.encode([sentence])[0]
        out = {}
        for name, (prof, vecs) in profiles.items():
            cov = sum(weight[c] for c in concepts if c in prof.concepts) / total_w if total_w > 0 else 0.0
            sim = float(np.max(vecs @ query)) if len(vecs) else 0.0
            assign = self._assign(skills[name], grounder, tokens, mentions)
            fit = -0.25 * len(assign.missing) - 0.2 * len(assign.unused)
            fit -= 0.5 * sum(
                1
                for f in field_roles(skills[name], grounder)
                if f.name in assign.missing and not f.fits and _typed(skills[name], f.name)
            )
            score = cov + self.semantic_weight * sim + fit
            out[name] = (score, cov, sim, assign)
        return out

    def _assign(
        self, schema: SkillSchema, grounder: Grounder, tokens: Sequence[Token], mentions: list[Mention]
    ) -> Assignment:
        """Fill the skill's fields from the mentions (moved part, target part) and the scene."""
        roles = field_roles(schema, grounder)
        moved, target, loose = _split_roles(tokens, mentions)
        values: dict[str, str] = {}
        ambiguous: list[tuple[str, Mention, tuple[str, ...]]] = []
        undetected = [m for m in mentions if m.undetected]
        usable = [m for m in mentions if not m.undetected]
        used: list[Mention] = []

        def take(role: FieldRole, pool: list[Mention]) -> bool:
            for m in pool:
                if m in used or m.undetected:
                    continue
                cands = tuple(c for c in m.candidates if c not in values.values())
                if role.fits and not set(cands) & set(role.fits):
                    continue
                if len(cands) > 1 and role.fits:
                    narrowed = tuple(c for c in cands if c in role.fits)
                    cands = narrowed or cands
                used.append(m)
                if len(cands) == 1:
                    values[role.name] = cands[0]
                elif cands:
                    ambiguous.append((role.name, m, cands))
                    values[role.name] = ""
                return True
            return False

        for role in roles:
            pools = {"moved": [moved, loose], "target": [target, loose]}[role.role]
            if not any(take(role, [m for m in p if m in usable]) for p in pools):
                rest = [
                    m
                    for m in usable
                    if m not in used and m not in (target if role.role == "moved" else moved)
                ]
                take(role, rest)
        missing = []
        for role in roles:
            if role.name in values:
                continue
            free = [
                c for c in role.fits if c not in values.values() and not any(c in m.candidates for m in used)
            ]
            if len(free) == 1 and _typed(schema, role.name):
                values[role.name] = free[0]
            else:
                missing.append(role.name)
        unused = [
            m
            for m in usable
            if m not in used and not any(m.candidates and set(m.candidates) <= {v} for v in values.values())
        ]
        values = {k: v for k, v in values.items() if v}
        return Assignment(schema.action_name, values, missing, ambiguous, unused, undetected)

    def _finish(
        self, name: str, assign: Assignment, skills: dict[str, SkillSchema], grounder: Grounder, text: str
    ) -> Plan:
        schema = skills[name]
        if assign.undetected:
            m = assign.undetected[0]
            what = m.text if not m.catalogue_names else m.catalogue_names[0].replace("_", " ")
            seen = ", ".join(grounder.names) or "no objects at all"
            return _say(
                f"I cannot see the {what} on the table, so I will not move. I can see: {seen}.", "message"
            )
        if assign.ambiguous:
            fname, m, cands = assign.ambiguous[0]
            options = " or ".join(cands)
            return Plan(
                [
                    _call(
                        "TellUserAMessage",
                        message=(
                            f"There is more than one {m.text} here. Which one do you mean for "
                            f"{fname.replace('_', ' ')}: {options}?"
                        ),
                    )
                ],
                "clarification",
                pending=Pending(
                    "object",
                    skill=name,
                    assignment=assign.values,
                    field_name=fname,
                    candidates=cands,
                    text=text,
                ),
            )
        unknown = _unknown_object_words(text, grounder)
        if assign.missing and unknown:
            seen = ", ".join(grounder.names) or "no objects at all"
            return _say(
                f"I cannot see any {unknown} on the table, so I will not move. I can see: {seen}.", "message"
            )
        if assign.missing:
            fname = assign.missing[0]
            desc = schema.field(fname).description
            return Plan(
                [
                    _call(
                        "TellUserAMessage",
                        message=(
                            f"For {_describe(schema)} I need to know the {fname.replace('_', ' ')} "
                            f"({desc.rstrip('.')}). "
                            f"Which object is it? I can see: {', '.join(grounder.names) or 'nothing'}."
                        ),
                    )
                ],
                "clarification",
                pending=Pending(
                    "object",
                    skill=name,
                    assignment=assign.values,
                    field_name=fname,
                    candidates=tuple(grounder.names),
                    text=text,
                ),
            )
        args = {f.name: assign.values[f.name] for f in schema.fields}
        return Plan([_call(name, **args)], "motion")

    def _resolve_pending(
        self,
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
                return Plan(
                    [_call(pending.skill, **{f.name: values[f.name] for f in schema.fields})], "motion"
                )
            return None
        if pending.kind == "skill":
            best = None
            for c in pending.candidates:
                if c not in skills:
                    continue
                prof, _ = self._profile(skills[c])
                if (
                    lexicon.concepts_of(toks) & prof.concepts - set(lexicon.RELATIONS)
                    or c.lower() in "".join(toks)
                    or " ".join(split_camel(c)[1:]) in " ".join(toks)
                ):
                    best = c if best is None else "two"
            if best and best != "two":
                sub = self.plan(pending.text, {best: skills[best]}, scene, allow_combine=False)
                return sub
        return None

    # -- combination ------------------------------------------------------------------------
    def _explicit_combination(
        self, text: str, toks: list[str], skills: dict[str, SkillSchema], grounder: Grounder
    ) -> Plan | None:
        if not any(t in lexicon.COMBINE_WORDS for t in toks):
            return None
        lowered = text.lower()
        named: list[tuple[int, str]] = []
        unknown: list[str] = []
        for m in re.finditer(r"\bskill[a-z0-9]+\b", text, flags=re.IGNORECASE):
            word = m.group(0)
            hit = next((s for s in skills if s.lower() == word.lower()), None)
            if hit:
                named.append((m.start(), hit))
            else:
                unknown.append(word)
        for s in skills:
            phrase = " ".join(split_camel(s)[1:])
            for m in re.finditer(re.escape(phrase), lowered):
                if not any(abs(p - m.start()) < len(s) + 8 and n == s for p, n in named):
                    named.append((m.start(), s))
        named.sort()
        order = list(dict.fromkeys(n for _, n in named))
        if unknown and len(order) < 2:
            return _say(
                f"I do not have a skill called {unknown[0]}. My skills are: {', '.join(skills)}. "
                "Which ones should I combine?",
                "clarification",
            )
        if len(order) < 2:
            return None  # "combine fitting ones": let the implicit path decide
        order = order[:2]
        # field phrases in the order they appear
        found: list[tuple[int, str, str]] = []
        norm = " ".join(words(text))
        for s in order:
            for f in skills[s].fields:
                phrase = " ".join(words(f.name))
                for m in re.finditer(r"\b" + re.escape(phrase) + r"\b", norm):
                    found.append((m.start(), s, f.name))
        found.sort()
        chosen: dict[str, str] = {}
        chosen_pos: dict[str, int] = {}
        for p in sorted({p for p, _, _ in found}):
            fnames = {f for q, _, f in found if q == p}
            for fname in fnames:
                owner = next((s for s in order if s not in chosen and fname in skills[s].field_names), None)
                if owner is not None:
                    chosen[owner] = fname
                    chosen_pos[owner] = p
                    break
        # the same field phrase may belong to both skills: give each skill one field
        if len(chosen) < 2:
            for s in order:
                if s not in chosen:
                    fields = skills[s].field_names
                    chosen[s] = fields[0] if s == order[0] else fields[-1]
        # entries in the order the fields were mentioned (frame order)
        pos = {s: chosen_pos.get(s, 10**6 + i) for i, s in enumerate(order)}
        combo = {s: f"self.{chosen[s]}" for s in sorted(chosen, key=lambda s: pos[s])}
        return Plan([_call("CombineSkills", combination_dict=combo)], "combination")

    def _implicit_combination(
        self,
        text: str,
        tokens: list[Token],
        concepts: set[str],
        skills: dict[str, SkillSchema],
        grounder: Grounder,
        mentions: list[Mention],
        ranked: list[tuple[str, tuple[float, float, float, Assignment]]],
    ) -> Plan | None:
        if len(skills) < 2:
            return None
        best_name, (_, best_cov, _, best_assign) = ranked[0]
        best_prof, _ = self._profile(skills[best_name])
        # (a) the best skill assumes the robot holds an object the person names but no field takes
        toks = [t.text for t in tokens]
        already_held = (
            any(w in toks for w in ("holding", "already", "gripper", "hand", "hands", "have"))
            or " ".join(toks).find("you have") >= 0
        )
        if best_prof.requires_held and best_assign.unused and not best_assign.missing and not already_held:
            grasp = self._grasp_provider(skills, concepts, exclude=best_name)
            if grasp is not None:
                target_field = next(iter(skills[best_name].field_names))
                return self._combination_plan([(grasp[0], grasp[1]), (best_name, target_field)])
        # (b) two clauses whose actions different skills cover and no single skill covers all
        action = concepts - set(lexicon.RELATIONS)
        if best_cov >= 0.999 or len(action) < 2:
            return None
        clauses = _clauses(tokens)
        if len(clauses) < 2:
            return None
        picks: list[tuple[str, str]] = []
        for clause in clauses:
            c_concepts = lexicon.concepts_of([t.text for t in clause]) - set(lexicon.RELATIONS)
            if not c_concepts:
                continue
            if c_concepts <= {"grasp", "side"}:
                provider = self._grasp_provider(skills, c_concepts, exclude=None)
                if provider:
                    picks.append(provider)
                continue
            best_c = None
            best_v = 0.0
            for name, schema in skills.items():
                prof, _ = self._profile(schema)
                v = len(c_concepts & prof.concepts) / len(c_concepts)
                if v > best_v:
                    best_c, best_v = name, v
            if best_c is None:
                return None
            roles = field_roles(skills[best_c], grounder)
            target = next((r.name for r in roles if r.role == "target"), roles[-1].name)
            picks.append((best_c, target))
        names = [p[0] for p in picks]
        if len(picks) < 2 or len(set(names)) < len(names):
            return None
        return self._combination_plan(picks[:2])

    def _grasp_provider(
        self, skills: dict[str, SkillSchema], concepts: set[str], exclude: str | None
    ) -> tuple[str, str] | None:
        """The skill (and its moved field) that best provides "grasp the object"; from the top by default."""
        best: tuple[float, str, str] | None = None
        for name, schema in skills.items():
            if name == exclude:
                continue
            prof, _ = self._profile(schema)
            if "grasp" not in prof.concepts:
                continue
            moved = [r.name for r in field_roles(schema, Grounder([])) if r.role == "moved"]
            if not moved:
                continue
            score = 1.0
            if "side" in prof.concepts:
                score += 0.5 if "side" in concepts else -0.5
            score -= 0.1 * len(prof.concepts - concepts - {"grasp"})
            if best is None or score > best[0]:
                best = (score, name, moved[0])
        return (best[1], best[2]) if best else None

    def _combination_plan(self, picks: list[tuple[str, str]]) -> Plan:
        combo = {s: f"self.{f}" for s, f in picks}
        return Plan(
            [_call("CombineSkills", combination_dict=combo)], "combination", replan_after_combine=True
        )


# -- helpers -------------------------------------------------------------------------------------


def _call(name: str, **arguments: Any) -> ToolCall:
    return ToolCall(name=name, arguments=arguments)


def _say(message: str, outcome: Outcome) -> Plan:
    return Plan([_call("TellUserAMessage", message=message)], outcome)


def _describe(schema: SkillSchema) -> str:
    words_ = [w for w in split_camel(schema.action_name) if w != "skill"]
    return " ".join(words_) + " (" + ", ".join(f.replace("_", " ") for f in schema.field_names) + ")"


def _typed(schema: SkillSchema, fname: str) -> bool:
    """A field whose description names a kind of object (not just "an object")."""
    desc = set(words(fname + " " + schema.field(fname).description)) - STOPWORDS
    return bool(
        desc
        & {
            "container",
            "unit",
            "measurement",
            "ring",
            "bowl",
            "box",
            "can",
            "mug",
            "cup",
            "station",
            "tray",
            "bin",
            "plate",
        }
    )


def _dedupe(mentions: list[Mention]) -> list[Mention]:
    out: list[Mention] = []
    for m in mentions:
        if any(m.start < o.end and o.start < m.end for o in out):
            continue
        out.append(m)
    return out


def _split_roles(
    tokens: Sequence[Token], mentions: list[Mention]
) -> tuple[list[Mention], list[Mention], list[Mention]]:
    """Mentions before the first relation word (moved), after it (target); ``fill Y with X`` reversed."""
    toks = [t.text for t in tokens]
    if not mentions:
        return [], [], []
    first = mentions[0].start
    rel = next(
        (
            i
            for i in range(first, len(toks))
            if toks[i] in lexicon.RELATION_TOKENS and not any(m.start <= i < m.end for m in mentions)
        ),
        None,
    )
    if rel is None:
        return [], [], list(mentions)
    before = [m for m in mentions if m.start < rel]
    after = [m for m in mentions if m.start > rel]
    if toks[rel] == "with":
        if any(t in ("fill", "fills", "filled", "filling") for t in toks[:first]):
            return after, before, []
        return before, after, []
    return before, after, []


def _clauses(tokens: Sequence[Token]) -> list[list[Token]]:
    out: list[list[Token]] = [[]]
    for t in tokens:
        if t.text in ("and", "then", "afterwards", "after", "next", "finally"):
            if out[-1]:
                out.append([])
            continue
        out[-1].append(t)
    return [c for c in out if c]


def _unknown_object_words(text: str, grounder: Grounder) -> str | None:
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
