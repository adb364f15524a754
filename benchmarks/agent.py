"""Offline planner benchmark: accuracy per category and latency per request.

    python benchmarks/agent.py [--eval | --prompts FILE] [--repeat 3] [--verbose] [--show-held-out]

Two prompt sets: ``benchmarks/data/agent_prompts.yaml`` (default; one library, its schemas in
the file's ``skills`` section) and ``benchmarks/data/agent_eval.yaml`` (``--eval``; 164 requests
over four libraries whose schemas different people wrote, each prompt naming its ``library``
and ``category``). Each prompt has a scene and an expected outcome (skill + objects,
clarification [asking about an object or a skill], no skill, message [containing a word],
combination [with ``runs``: and then the new skill with these objects, in the same request],
control). A prompt counts as correct only when the outcome kind and, where
given, the exact tool and arguments match. Prompts marked ``held_out`` were not looked at while
the planner was changed; their failures are printed only with ``--show-held-out`` (so tuning
on them needs a deliberate step). Latency is wall time of ``OfflinePlanner.plan`` per request
after the model is loaded (the load is reported separately), with the sentence cache cleared
before each run. The last line of output is one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from services.agent.planner import OfflinePlanner, Plan  # noqa: E402
from shared.messages import SceneObject  # noqa: E402
from shared.skill_schema import SkillSchema, validate_schema  # noqa: E402

DEFAULT_PROMPTS = Path(__file__).parent / "data" / "agent_prompts.yaml"
EVAL_PROMPTS = Path(__file__).parent / "data" / "agent_eval.yaml"


def _scene(names: list[str]) -> list[SceneObject]:
    out = []
    for i, n in enumerate(names):
        cls = n[:-2] if n[-2:-1] == "_" and n[-1].isdigit() else n
        out.append(
            SceneObject(
                name=n,
                object_class=cls,
                pose=np.array([0.4 + 0.05 * i, -0.2 + 0.1 * i, 0, 0, 0, 0, 1.0]),
                size=np.array([0.1, 0.1, 0.1]),
                confidence=0.9,
            )
        )
    return out


def continuation(
    planner: OfflinePlanner, plan: Plan, skills: dict[str, SkillSchema], scene: list[SceneObject], text: str
) -> Plan | None:
    """What the agent plans after ``plan``'s CombineSkills created the skill, in the same request
    (:class:`services.agent.agent.Agent`): the part of the request after the combination ("...
    and check the ring") or, for an implicit combination, the request again, with only the new
    skill offered; None when the plan does not go on (a combination only)."""
    from services.agent.schema_gen import combine_schemas

    if not plan.replan_after_combine or plan.outcome != "combination":
        return None
    combo = plan.calls[0].arguments["combination_dict"]
    new = combine_schemas([(skills[s], f) for s, f in combo.items()], taken=list(skills))
    return planner.plan(plan.then or text, {new.action_name: new}, scene, allow_combine=False, chosen=True)


def judge(item: dict[str, Any], plan: Plan, then: Plan | None = None) -> tuple[bool, str]:
    """Whether the plan is the outcome the prompt set asks for, and what it was instead.

    A combination that also asks for the task (``runs``: the new skill's objects) is right only
    when the plan goes on to call the new skill with them (``then``, :func:`continuation`); an
    explicit combination without ``runs`` only when it does not go on (nothing may move)."""
    kind = item["kind"]
    calls = [(c.name, c.arguments) for c in plan.calls]
    got = f"{plan.outcome} {calls}"
    if kind == "skill":
        return calls == [(item["skill"], item["objects"])], got
    if kind == "combination":
        then_calls = [(c.name, c.arguments) for c in then.calls] if then is not None else []
        if then is not None:
            got += f" then {then.outcome} {then_calls}"
        combined = (
            plan.outcome == "combination"
            and len(calls) == 1
            and calls[0][0] == "CombineSkills"
            and list(calls[0][1]["combination_dict"].items()) == list(item["combine"].items())
        )
        if "runs" in item:
            ran = len(then_calls) == 1 and then_calls[0][1] == item["runs"]
            return combined and ran and then_calls[0][0] not in item["combine"], got
        if item.get("category") == "explicit_combination" and plan.then is not None:
            return False, got + f" (went on with {plan.then!r})"
        return combined, got
    if kind == "control":
        return calls == [(item["call"], {})], got
    motion = any(n.startswith("Skill") or n == "CombineSkills" for n, _ in calls)
    if motion:
        return False, got
    if kind == "clarification":
        asks = item.get("asks")
        if asks is not None:
            got += f" asks={plan.pending.kind if plan.pending else None}"
            return (
                plan.outcome == "clarification" and plan.pending is not None and plan.pending.kind == asks,
                got,
            )
        return plan.outcome == "clarification", got
    if kind == "no_skill":
        return plan.outcome == "no_skill", got
    if kind == "message":
        says = item.get("says")
        text = " ".join(str(c.arguments.get("message", "")) for c in plan.calls).lower()
        return plan.outcome == "message" and (says is None or says.lower() in text), got
    raise ValueError(f"unknown kind {kind!r}")


@dataclass
class Result:
    """One prompt's outcome: whether it was right, what the planner did, how long it took."""

    item: dict[str, Any]
    ok: bool
    got: str
    latency_s: float


@dataclass
class PromptSet:
    """A prompt set read from its file: scenes, the libraries (name -> skills) and prompts."""

    path: Path
    libraries: dict[str, dict[str, SkillSchema]]
    scenes: dict[str, list[SceneObject]]
    prompts: list[dict[str, Any]] = field(default_factory=list)

    def skills_of(self, item: dict[str, Any]) -> dict[str, SkillSchema]:
        return self.libraries[item.get("library", "default")]


def load_set(path: Path, skills_override: Path | None = None) -> PromptSet:
    """Read a prompt set. A set has either one ``skills`` section (library "default") or a
    ``libraries`` section of folders (relative to the file); unknown libraries, scenes or
    categories in a prompt raise ``ValueError`` naming the prompt."""
    from services.agent.library import load_library

    data = yaml.safe_load(path.read_text(encoding="utf-8"))
    libraries: dict[str, dict[str, SkillSchema]] = {}
    if "skills" in data:
        libraries["default"] = {s.action_name: s for s in (validate_schema(d) for d in data["skills"])}
    for name, folder in (data.get("libraries") or {}).items():
        libraries[name] = load_library((path.parent / folder).resolve(), strict=True)
    if skills_override is not None:
        override = load_library(skills_override, strict=True)
        libraries = {k: {n: s for n, s in override.items() if n in v} for k, v in libraries.items()}
    scenes = {k: _scene(v) for k, v in data["scenes"].items()}
    prompts = list(data["prompts"])
    for p in prompts:
        if p.get("library", "default") not in libraries:
            raise ValueError(f"prompt {p['text']!r}: unknown library {p.get('library')!r}")
        if p["scene"] not in scenes:
            raise ValueError(f"prompt {p['text']!r}: unknown scene {p['scene']!r}")
    return PromptSet(path=path, libraries=libraries, scenes=scenes, prompts=prompts)


def evaluate(
    prompt_set: PromptSet, planner: OfflinePlanner, repeat: int = 1, only: str | None = None
) -> list[Result]:
    """Run every prompt (``only``: "held_out" or "tuned" for that part) through the planner."""
    out = []
    for item in prompt_set.prompts:
        held = bool(item.get("held_out"))
        if (only == "held_out" and not held) or (only == "tuned" and held):
            continue
        skills = prompt_set.skills_of(item)
        scene = prompt_set.scenes[item["scene"]]
        times = []
        plan = None
        for _ in range(max(1, repeat)):
            planner.embedder.clear()  # time the model on the request, not the sentence cache
            t = time.perf_counter()
            plan = planner.plan(item["text"], skills, scene)
            times.append(time.perf_counter() - t)
        assert plan is not None
        then = (
            continuation(planner, plan, skills, scene, item["text"])
            if item["kind"] == "combination"
            else None
        )
        ok, got = judge(item, plan, then)
        out.append(Result(item, ok, got, statistics.median(times)))
    return out


def summarise(results: list[Result]) -> dict[str, Any]:
    """Accuracy overall, per part (tuned / held out), per category and per library; latency."""

    def acc(rs: list[Result]) -> dict[str, Any]:
        n = len(rs)
        c = sum(r.ok for r in rs)
        lat = np.array([r.latency_s for r in rs]) * 1000.0 if rs else np.zeros(1)
        return {
            "correct": c,
            "total": n,
            "accuracy": round(c / n, 4) if n else None,
            "latency_ms_median": round(float(np.median(lat)), 2),
        }

    def group(key: str, default: str | None) -> dict[str, Any]:
        groups: dict[str, list[Result]] = {}
        for r in results:
            groups.setdefault(str(r.item.get(key, default or r.item["kind"])), []).append(r)
        return {k: acc(v) for k, v in groups.items()}

    lat_ms = np.array([r.latency_s for r in results]) * 1000.0
    return {
        "overall": acc(results),
        "tuned": acc([r for r in results if not r.item.get("held_out")]),
        "held_out": acc([r for r in results if r.item.get("held_out")]),
        "per_category": group("category", None),
        "per_library": group("library", "default"),
        "latency_ms": {
            "median": round(float(np.median(lat_ms)), 2),
            "p95": round(float(np.percentile(lat_ms, 95)), 2),
            "max": round(float(lat_ms.max()), 2),
        },
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--prompts", type=Path, default=None, help=f"prompt set (default {DEFAULT_PROMPTS.name})")
    ap.add_argument("--eval", action="store_true", help=f"use the multi-library set {EVAL_PROMPTS.name}")
    ap.add_argument("--repeat", type=int, default=3, help="timed runs per prompt (default 3)")
    ap.add_argument("--verbose", action="store_true", help="print every prompt's result")
    ap.add_argument(
        "--show-held-out",
        action="store_true",
        help="also print the held-out prompts' results (not while tuning)",
    )
    ap.add_argument(
        "--skills",
        type=Path,
        default=None,
        help="use the schemas of this skill library instead of the set's own (same skill and field "
        "names expected), to see how the planner copes with other wording",
    )
    args = ap.parse_args()
    path = args.prompts or (EVAL_PROMPTS if args.eval else DEFAULT_PROMPTS)
    try:
        prompt_set = load_set(path, args.skills)
    except (OSError, ValueError, KeyError, yaml.YAMLError) as e:
        print(f"error: cannot read the prompt set {path}: {e}", file=sys.stderr)
        return 2

    planner = OfflinePlanner()
    first = prompt_set.prompts[0]
    t0 = time.perf_counter()
    planner.plan("put the box on the can", prompt_set.skills_of(first), prompt_set.scenes[first["scene"]])
    for skills in prompt_set.libraries.values():  # embed every library's schemas before timing
        planner.plan("hello", skills, [])
    load_s = time.perf_counter() - t0

    results = evaluate(prompt_set, planner, args.repeat)
    hidden = 0
    for r in results:
        held = bool(r.item.get("held_out"))
        if held and not args.show_held_out:
            hidden += not r.ok
            continue
        if args.verbose or not r.ok:
            tag = r.item.get("category", r.item["kind"])
            lib = r.item.get("library", "default")
            print(f"{'ok  ' if r.ok else 'FAIL'} [{tag}/{lib}] {r.item['text']!r} -> {r.got}")
    s = summarise(results)
    o, t, h = s["overall"], s["tuned"], s["held_out"]
    print(
        f"\nprompt set: {path.name}  prompts: {o['total']}  correct: {o['correct']}  "
        f"accuracy: {o['accuracy']:.1%}"
    )
    print(
        f"  tuned part {t['correct']}/{t['total']} {t['accuracy'] or 0:.1%}; held out (never used to tune "
        f"the planner) {h['correct']}/{h['total']} {h['accuracy'] or 0:.1%}"
        + (f" ({hidden} held-out failures not shown)" if hidden else "")
    )
    print("  per category:")
    for cat, a in s["per_category"].items():
        print(
            f"    {cat:22s} {a['correct']:3d}/{a['total']:<3d} {a['accuracy']:.0%}  "
            f"median {a['latency_ms_median']:.1f} ms"
        )
    if len(s["per_library"]) > 1:
        print("  per library:")
        for lib, a in s["per_library"].items():
            print(f"    {lib:22s} {a['correct']:3d}/{a['total']:<3d} {a['accuracy']:.0%}")
    lat = s["latency_ms"]
    print(
        f"latency per request (median of {args.repeat} runs each): median {lat['median']:.1f} ms, "
        f"p95 {lat['p95']:.1f} ms, max {lat['max']:.1f} ms; first calls incl. model load {load_s:.2f} s"
    )
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores "
        "(shared with other work: figures are noisy)"
    )
    summary = {
        "benchmark": "agent_offline_planner",
        "prompt_set": path.name,
        "prompts": o["total"],
        "correct": o["correct"],
        "accuracy": o["accuracy"],
        "main_accuracy": t["accuracy"],
        "held_out_accuracy": h["accuracy"],
        "held_out": h["total"],
        "per_category": {
            k: {"correct": v["correct"], "total": v["total"]} for k, v in s["per_category"].items()
        },
        "per_library": {
            k: {"correct": v["correct"], "total": v["total"]} for k, v in s["per_library"].items()
        },
        "latency_ms": lat,
        "model_load_s": round(load_s, 2),
        "wrong": [
            r.item["text"] for r in results if not r.ok and (args.show_held_out or not r.item.get("held_out"))
        ],
    }
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
