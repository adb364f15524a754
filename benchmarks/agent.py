"""Offline planner benchmark: accuracy on the prompt set and latency per request.

    python benchmarks/agent.py [--prompts benchmarks/data/agent_prompts.yaml] [--repeat 3] [--verbose]

Each prompt has a scene, the skills of the set's own ``skills`` section and an expected
outcome (skill + objects, clarification, no skill, message, combination, control). A prompt
counts as correct only when the outcome kind and, where given, the exact tool and arguments
match. Latency is wall time of ``OfflinePlanner.plan`` per request after the model is loaded
(the load is reported separately), with the sentence cache cleared before each run. The last
line of output is one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from services.agent.planner import OfflinePlanner, Plan  # noqa: E402
from shared.messages import SceneObject  # noqa: E402
from shared.skill_schema import validate_schema  # noqa: E402

DEFAULT_PROMPTS = Path(__file__).parent / "data" / "agent_prompts.yaml"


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


def judge(item: dict[str, Any], plan: Plan) -> tuple[bool, str]:
    """Whether the plan is the outcome the prompt set asks for, and what it was instead."""
    kind = item["kind"]
    calls = [(c.name, c.arguments) for c in plan.calls]
    got = f"{plan.outcome} {calls}"
    if kind == "skill":
        return calls == [(item["skill"], item["objects"])], got
    if kind == "combination":
        return (
            plan.outcome == "combination"
            and len(calls) == 1
            and calls[0][0] == "CombineSkills"
            and list(calls[0][1]["combination_dict"].items()) == list(item["combine"].items())
        ), got
    if kind == "control":
        return calls == [(item["call"], {})], got
    motion = any(n.startswith("Skill") or n == "CombineSkills" for n, _ in calls)
    if motion:
        return False, got
    if kind == "clarification":
        return plan.outcome == "clarification", got
    if kind == "no_skill":
        return plan.outcome == "no_skill", got
    if kind == "message":
        return plan.outcome == "message", got
    raise ValueError(f"unknown kind {kind!r}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--prompts", type=Path, default=DEFAULT_PROMPTS)
    ap.add_argument("--repeat", type=int, default=3, help="timed runs per prompt (default 3)")
    ap.add_argument("--verbose", action="store_true", help="print every prompt's result")
    ap.add_argument(
        "--skills",
        type=Path,
        default=None,
        help="use the schemas of this skill library instead of the set's own (same skill and field "
        "names expected), to see how the planner copes with other wording",
    )
    args = ap.parse_args()

    data = yaml.safe_load(args.prompts.read_text(encoding="utf-8"))
    skills = {s.action_name: s for s in (validate_schema(d) for d in data["skills"])}
    if args.skills is not None:
        from services.agent.library import load_library

        skills = {n: s for n, s in load_library(args.skills, strict=True).items() if n in skills}
    scenes = {k: _scene(v) for k, v in data["scenes"].items()}
    prompts = data["prompts"]

    planner = OfflinePlanner()
    t0 = time.perf_counter()
    planner.plan("put the box on the can", skills, scenes[next(iter(scenes))])  # loads MiniLM, embeds schemas
    load_s = time.perf_counter() - t0

    latencies: list[float] = []
    per_kind: dict[str, list[bool]] = {}
    wrong: list[dict[str, str]] = []
    held_out: list[bool] = []
    tuned: list[bool] = []
    for item in prompts:
        scene = scenes[item["scene"]]
        times = []
        plan = None
        for _ in range(max(1, args.repeat)):
            planner.embedder.clear()  # time the model on the request, not the sentence cache
            t = time.perf_counter()
            plan = planner.plan(item["text"], skills, scene)
            times.append(time.perf_counter() - t)
        assert plan is not None
        latencies.append(statistics.median(times))
        ok, got = judge(item, plan)
        per_kind.setdefault(item["kind"], []).append(ok)
        (held_out if item.get("held_out") else tuned).append(ok)
        if args.verbose or not ok:
            print(f"{'ok  ' if ok else 'FAIL'} [{item['kind']}] {item['text']!r} -> {got}")
        if not ok:
            wrong.append({"text": item["text"], "kind": item["kind"], "got": got[:300]})

    n = len(prompts)
    correct = sum(sum(v) for v in per_kind.values())
    lat_ms = np.array(latencies) * 1000.0
    print(f"\nprompts: {n}  correct: {correct}  accuracy: {correct / n:.1%}")
    print(
        f"  main set {sum(tuned)}/{len(tuned)} {sum(tuned) / max(1, len(tuned)):.1%}; "
        f"held out (never used to tune the planner) {sum(held_out)}/{len(held_out)} "
        f"{sum(held_out) / max(1, len(held_out)):.1%}"
    )
    for kind, oks in per_kind.items():
        print(f"  {kind:14s} {sum(oks):3d}/{len(oks):<3d} {sum(oks) / len(oks):.0%}")
    print(
        f"latency per request (median of {args.repeat} runs each): median {np.median(lat_ms):.1f} ms, "
        f"p95 {np.percentile(lat_ms, 95):.1f} ms, max {lat_ms.max():.1f} ms; first call incl. model load "
        f"{load_s:.2f} s"
    )
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores "
        "(shared with other work: figures are noisy)"
    )
    summary = {
        "benchmark": "agent_offline_planner",
        "prompts": n,
        "correct": correct,
        "accuracy": round(correct / n, 4),
        "main_accuracy": round(sum(tuned) / max(1, len(tuned)), 4),
        "held_out_accuracy": round(sum(held_out) / max(1, len(held_out)), 4),
        "held_out": len(held_out),
        "per_kind": {k: {"correct": sum(v), "total": len(v)} for k, v in per_kind.items()},
        "latency_ms": {
            "median": round(float(np.median(lat_ms)), 2),
            "p95": round(float(np.percentile(lat_ms, 95)), 2),
            "max": round(float(lat_ms.max()), 2),
        },
        "model_load_s": round(load_s, 2),
        "wrong": [w["text"] for w in wrong],
    }
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
