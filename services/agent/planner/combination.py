"""Combining skills: an explicit "combine A and B using ..." request, or one whose actions no
single skill covers but frames of two skills do (CombineSkills)."""

from __future__ import annotations

import re
from collections.abc import Sequence

from shared.skill_schema import SkillSchema

from .. import lexicon
from ..grounding import Grounder
from ..text import Token, split_camel, words
from .plans import Plan, call, say
from .ranking import ProfileOf
from .roles import Assignment, field_roles


def explicit_combination(text: str, toks: list[str], skills: dict[str, SkillSchema]) -> Plan | None:
    if not any(lexicon.in_group(t, lexicon.COMBINE_WORDS) for t in toks):
        return None
    lowered = text.lower()
    named: list[tuple[int, str]] = []
    unknown: list[str] = []
    for m in re.finditer(r"\bskill[a-z0-9]+\b", text, flags=re.IGNORECASE):
        word = m.group(0)
        if word.lower() == "skills" and not any(s.lower() == "skills" for s in skills):
            continue  # "combine skills" names no skill: the common noun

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
    # "the pour skill", "the place skill": a word of one skill's name (any form) before "skill"
    for m in re.finditer(r"\b([a-z]+)\s+skill\b", lowered):
        owners = [s for s in skills if names_word(s, m.group(1))]
        if len(owners) == 1 and not any(n == owners[0] for _, n in named):
            named.append((m.start(), owners[0]))
    named.sort()
    order = list(dict.fromkeys(n for _, n in named))
    if unknown and len(order) < 2:
        return say(
            f"I do not have a skill called {unknown[0]}. My skills are: {', '.join(skills)}. "
            "Which ones should I combine?",
            "clarification",
        )
    if len(order) < 2:
        return None  # "combine fitting ones": let the implicit path decide
    order = order[:2]
    # field phrases in the order they appear
    found: list[tuple[int, str, str]] = []
    # a skill's own name is not a mention of its fields ("gauge" in SkillGaugeRing)
    unnamed = re.sub(r"\bSkill[A-Za-z0-9]*('s)?\b", " skillname ", text)
    norm = " ".join(words(unnamed))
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
    # "the grasping part of A", "A's grasp", "the insertion of B": what each skill lends
    for s_name, part in _parts(text, order):
        if s_name in chosen:
            continue
        roles = field_roles(skills[s_name], Grounder([]))
        moved = [r.name for r in roles if r.role == "moved"]
        target = [r.name for r in roles if r.role == "target"]
        if lexicon.concepts_of([part]) & {"grasp", "side"} and moved:
            chosen[s_name], chosen_pos[s_name] = moved[0], -1
        elif lexicon.concepts_of([part]) and target:
            chosen[s_name], chosen_pos[s_name] = target[-1], 10**5
    # the same field phrase may belong to both skills: give each skill one field
    if len(chosen) < 2:
        for s in order:
            if s not in chosen:
                fields = skills[s].field_names
                chosen[s] = fields[0] if s == order[0] else fields[-1]
    # entries in the order the fields were mentioned (frame order)
    pos = {s: chosen_pos.get(s, 10**6 + i) for i, s in enumerate(order)}
    combo = {s: f"self.{chosen[s]}" for s in sorted(chosen, key=lambda s: pos[s])}
    task = task_after_combination(text, skills, order)
    return Plan(
        [call("CombineSkills", combination_dict=combo)],
        "combination",
        replan_after_combine=task is not None,
        then=task,
    )


#: Verbs that ask for a skill to be run without saying what it does ("and run it on the ring").
USE_VERBS = frozenset("use run execute apply try do perform".split())
#: Words that may open the task part before its verb ("..., and then also put ...").
_TASK_LEAD = frozenset(
    "and then also afterwards after that next finally now please immediately right away".split()
)
#: Where a task part can start: after a sentence or clause mark, "and", "then", or "to" (purpose).
_TASK_START = re.compile(r"[,;.!?:]\s*|\s+(?:and|then|to|so)\s+")


def task_after_combination(text: str, skills: dict[str, SkillSchema], order: Sequence[str]) -> str | None:
    """The part of an explicit combination request that asks for the task too ("combine A's grasp
    with B's insertion *and check the ring*", "merge A and B using ..., *then put the ring into
    the unit*", "combine A and B *to measure the ring*"), or None when it only asks to combine.

    A task part is a clause that starts with a verb (an action of the lexicon, or "use", "run"
    ...) and names no skill: the combination's own words ("and SkillInsertRing", "the object to
    grasp and the measurement unit", "B's insertion") never start one, since skill names and the
    sources' field phrases are masked before the clause starts are looked for."""
    masked = text
    for s in skills:  # "SkillInsertRing's" and "insert ring" (the name in words) included
        spelled = split_camel(s)[1:]  # one word ("transfer") may be the task's verb: not masked
        for name in [re.escape(s)] + ([r"\s+".join(map(re.escape, spelled))] if len(spelled) > 1 else []):
            masked = re.sub(rf"\b{name}(?:'s)?\b", lambda m: "\x00" * len(m.group(0)), masked, flags=re.I)
    for s in order:
        for f in skills[s].fields:
            for phrase in {f.name, f.name.replace("_", " ")}:
                # a one-word field ("gauge") is the field only where nothing follows it ("using the
                # item and gauge"); "to gauge the ring" is the task
                end = r"\b" if " " in phrase or "_" in phrase else r"\b(?!\s+\w)"
                masked = re.sub(
                    rf"\b{re.escape(phrase)}{end}", lambda m: "\x01" * len(m.group(0)), masked, flags=re.I
                )
    for m in _TASK_START.finditer(masked):
        rest = masked[m.end() :]
        if "\x00" in rest or any(lexicon.in_group(w, lexicon.COMBINE_WORDS) for w in words(rest)):
            continue  # still the combination: a skill is named after it, or "combine" again
        tail = words(rest.replace("\x01", " x "))
        lead = 0
        while lead < len(tail) and tail[lead] in _TASK_LEAD:
            lead += 1
        if lead >= len(tail) or not (
            _is_verb(tail[lead]) or any(names_word(s, tail[lead]) for s in skills)
        ):  # a verb, or a skill's own name word ("and transfer the ring ...", "and decant ...")
            continue
        start = m.end()
        original = text[start:]
        # the original words from the verb on ("then put the ring ..." -> "put the ring ...")
        for _ in range(lead):
            original = re.sub(r"^\W*\w+", "", original, count=1)
        task = original.strip(" \t\n,;.!?:")
        return task or None
    return None


def _is_verb(word: str) -> bool:
    """Whether a clause's first word asks for an action: a lexicon action or a use verb, not a
    noun made from one ("insertion", "measurement")."""
    if word.endswith(("ion", "ment", "ness")):
        return False
    if lexicon.in_group(word, USE_VERBS):
        return True
    return any(lexicon.in_group(word, ws) for ws in lexicon.ACTIONS.values())


def implicit_combination(
    profile: ProfileOf,
    tokens: list[Token],
    concepts: set[str],
    skills: dict[str, SkillSchema],
    grounder: Grounder,
    ranked: list[tuple[str, tuple[float, float, float, Assignment]]],
) -> Plan | None:
    if len(skills) < 2:
        return None
    best_name, (_, best_cov, _, best_assign) = ranked[0]
    best_prof, _ = profile(skills[best_name])
    # (a) the best skill assumes the robot holds an object the person names but no field takes
    toks = [t.text for t in tokens]
    already_held = (
        any(w in toks for w in ("holding", "held", "already", "gripper", "hand", "hands", "have"))
        or " ".join(toks).find("you have") >= 0
    )
    if best_prof.requires_held and best_assign.unused and not best_assign.missing and not already_held:
        grasp = grasp_provider(profile, skills, concepts, exclude=best_name)
        if grasp is not None:
            target_field = next(iter(skills[best_name].field_names))
            return combination_plan([(grasp[0], grasp[1]), (best_name, target_field)])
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
            provider = grasp_provider(profile, skills, c_concepts, exclude=None)
            if provider:
                picks.append(provider)
            continue
        best_c = None
        best_v = 0.0
        for name, schema in skills.items():
            prof, _ = profile(schema)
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
    return combination_plan(picks[:2])


def grasp_provider(
    profile: ProfileOf, skills: dict[str, SkillSchema], concepts: set[str], exclude: str | None
) -> tuple[str, str] | None:
    """The skill (and its moved field) that best provides "grasp the object"; from the top by default."""
    best: tuple[float, str, str] | None = None
    for name, schema in skills.items():
        if name == exclude:
            continue
        prof, _ = profile(schema)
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


def combination_plan(picks: list[tuple[str, str]]) -> Plan:
    combo = {s: f"self.{f}" for s, f in picks}
    return Plan([call("CombineSkills", combination_dict=combo)], "combination", replan_after_combine=True)


def _clauses(tokens: Sequence[Token]) -> list[list[Token]]:
    out: list[list[Token]] = [[]]
    for t in tokens:
        if t.text in ("and", "then", "afterwards", "after", "next", "finally"):
            if out[-1]:
                out.append([])
            continue
        out[-1].append(t)
    return [c for c in out if c]


def names_word(skill: str, word: str) -> bool:
    """Whether ``word`` is (a form of) one of the words of a skill's name ("pour" in
    SkillGraspAndPour, "placing" in SkillGraspAndPlace); "and" and "skill" never are."""
    name_words = [w for w in split_camel(skill) if w not in ("skill", "and")]
    return lexicon.stem(word) in {lexicon.stem(w) for w in name_words}


def _parts(text: str, order: list[str]) -> list[tuple[str, str]]:
    """(skill, part word) for "the <part> (part) of <skill>" and "<skill>'s <part>"."""
    out = []
    for s in order:
        name = re.escape(s)
        for m in re.finditer(
            r"\b([a-z]+)\s+(?:part|portion|phase|motion)?\s*of\s+(?:the\s+)?" + name, text, re.I
        ):
            out.append((s, m.group(1).lower()))
        for m in re.finditer(name + r"'s\s+(?:side\s+)?([a-z]+)", text, re.I):
            out.append((s, m.group(1).lower()))
    return out
