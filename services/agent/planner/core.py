"""The planner: one request through intent, combination, ranking, roles and dialog."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from shared.messages import SceneObject
from shared.skill_schema import SkillSchema

from .. import lexicon
from ..embedding import Embedder, shared_embedder
from ..grounding import Grounder, vocabulary
from ..text import FILLERS, STOPWORDS, SpellingRepair, split_camel, tokenize, words
from .combination import explicit_combination, implicit_combination, names_word
from .dialog import finish, resolve_pending, unknown_object_words
from .intent import ENGLISH_ONLY, capabilities, control, conversation, no_skill_text, other_language
from .plans import Pending, Plan, call, describe, say
from .ranking import SkillProfile, score, skill_profile
from .roles import dedupe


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
        exclude: Mapping[tuple[str, str], frozenset[str]] | None = None,
        chosen: bool = False,
    ) -> Plan:
        """Tool calls for ``text``. ``exclude``: (skill, field) -> objects validation refused for
        that field in this turn's earlier attempts; they are left out of it (a retry then
        takes the next fitting object, or asks which one when none is left). ``chosen``: the
        person asked for the skill(s) in ``skills`` themselves (the rest of "combine A and B and
        run it on the ring"), so a request with no action words ("run it") is not refused as
        one no skill covers; one whose actions the skill does not cover still is."""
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
            return say("I did not catch that. What would you like me to do?", "clarification")

        if pending is not None:
            done = resolve_pending(self._profile, self._replan_one, pending, tokens, grounder, skills, scene)
            if done is not None:
                return done

        raw_first = next(iter(tokenize(text, repair, drop_fillers=False)), None)
        if raw_first is not None and raw_first.text in lexicon.GREETINGS:
            tokens_g = [raw_first, *tokens] if tokens and tokens[0].text != raw_first.text else tokens
            toks_g = [t.text for t in tokens_g]
            if not lexicon.concepts_of(toks_g) and not Grounder(scene).find_mentions(tokens_g):
                return say("Hello! I am the robot arm. " + capabilities(skills), "message")

        command = control(toks)
        if command is not None:
            return command

        if other_language(text, lambda w: english_like(w, vocab, repair)):
            return say(ENGLISH_ONLY, "message")

        combo = explicit_combination(text, toks, skills) if allow_combine else None
        if combo is not None:
            return combo

        concepts = lexicon.concepts_of(toks)
        action_concepts = concepts - set(lexicon.RELATIONS)
        chat = conversation(toks, action_concepts, skills, grounder)
        if chat is not None:
            return chat
        if not skills:
            return Plan(
                [
                    call(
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
        mentions = dedupe(mentions)
        sentence = " ".join(toks)
        scored = score(
            self._profile,
            self.embedder,
            self.semantic_weight,
            sentence,
            concepts,
            skills,
            grounder,
            tokens,
            mentions,
            exclude,
        )
        ranked = sorted(scored.items(), key=lambda kv: -kv[1][0])
        scores = {k: round(v[0], 3) for k, v in scored.items()}
        best_name, (best_score, best_cov, best_sim, best_assign) = ranked[0]

        # a named object the camera does not see: say so (whatever skill it was meant for)
        missing_obj = next((m for m in mentions if m.undetected and m.catalogue_names), None)
        covered = any(action_concepts & self._profile(s)[0].concepts for s in skills.values())
        if missing_obj is not None and covered:
            seen = ", ".join(grounder.names) or "no objects at all"
            return say(
                f"I cannot see any {missing_obj.text} on the table, so I will not move. I can see: {seen}.",
                "message",
            )

        # objects named but no action word that decides ("do something with the can and the mug",
        # "bring the coffee to the bowl"): ask which skill when two can take them all
        generic = action_concepts <= {"move", "grasp"} and not concepts & set(lexicon.RELATIONS)
        named = {c for m in mentions for c in m.candidates[:1]}
        if generic and len(named) >= 2:
            complete = [n for n, v in ranked if v[3].values and not v[3].missing and not v[3].unused]
            if len(complete) >= 2:
                a, b = complete[:2]
                return Plan(
                    [
                        call(
                            "TellUserAMessage",
                            message=f"Do you want me to {describe(skills[a])} or to {describe(skills[b])}?",
                        )
                    ],
                    "clarification",
                    pending=Pending("skill", candidates=(a, b), text=text),
                    scores=scores,
                )

        # nothing covers the request
        best_concepts = self._profile(skills[best_name])[0].concepts
        uncovered = (best_cov <= 0.0 and best_sim < self.min_semantic) or best_score < 0.35
        if (uncovered and not (chosen and not action_concepts)) or (
            action_concepts and not action_concepts & best_concepts
        ):
            # the best skill's own verb ("nudge" of SkillNudgeAside) with an object the camera
            # does not know at all ("the banana"): that is what is wrong, not the skill
            unknown = unknown_object_words(text, grounder)
            if unknown and any(names_word(best_name, t) for t in toks):
                seen = ", ".join(grounder.names) or "no objects at all"
                return say(
                    f"I cannot see any {unknown} on the table, so I will not move. I can see: {seen}.",
                    "message",
                )
            return Plan(
                [call("NoToolsAvailable", why_cannot_do_anything=no_skill_text(skills))],
                "no_skill",
                scores=scores,
            )

        if allow_combine:
            combo = implicit_combination(self._profile, tokens, concepts, skills, grounder, ranked)
            if combo is not None:
                combo.scores = scores
                return combo

        # two skills fit about equally -> ask
        if len(ranked) > 1:
            second_name, (second_score, second_cov, _, _) = ranked[1]
            if best_score - second_score < self.margin and second_cov > 0:
                question = (
                    f"Do you want me to {describe(skills[best_name])} or to {describe(skills[second_name])}?"
                )
                return Plan(
                    [call("TellUserAMessage", message=question)],
                    "clarification",
                    pending=Pending("skill", candidates=(best_name, second_name), text=text),
                    scores=scores,
                )
        refused = {f: objs for (skill, f), objs in (exclude or {}).items() if skill == best_name}
        plan = finish(best_name, best_assign, skills, grounder, text, refused)
        plan.scores = scores
        return plan

    def _replan_one(self, text: str, skills: dict[str, SkillSchema], scene: Sequence[SceneObject]) -> Plan:
        """Plan again with the skill a person chose (no combination: they picked one)."""
        return self.plan(text, skills, scene, allow_combine=False)


def english_like(word: str, vocab: set[str], repair: SpellingRepair) -> bool:
    """A word the planner knows, or a misspelling of a content word it knows ("stakc"). A short
    foreign word that merely resembles a function word ("stell" ~ "tell") does not count."""
    if word in vocab:
        return True
    if len(word) < 4:
        return False
    fixed = repair.repair(word)
    return fixed != word and fixed not in STOPWORDS and fixed not in FILLERS
