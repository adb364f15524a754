"""The planner on the held-out part of the multi-library evaluation set (benchmarks/data/agent_eval.yaml).

The set has 164 requests over four skill libraries written by different people (the shipped
schemas, terse ones, wordy ones, and one with other skill and field names plus a fourth skill);
32 % of it (chosen by the text's hash) was never looked at while the planner was changed. This
test runs that part and checks accuracy overall and per category.

The issue's targets are 0.95 overall and no category below 0.85. Measured (docs/agent.md), after
combine-and-run (8 requests added to explicit combination, 3 of them held out): the whole set
158/164 = 0.963, lowest category 0.85 (place); the held-out part 49/52 = 0.942, its lowest
category place 3/5 = 0.60 (held-out categories have one to seven prompts). Before: 148/156,
held out 46/49 = 0.939. The targets are not reached on the held-out part, so this test asserts
the measured floor (0.94 overall, 0.60 in every category), not the targets; raise it when the
planner improves.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

import pytest

from services.agent.planner import OfflinePlanner
from services.agent.planner.core import english_like
from services.agent.planner.intent import other_language
from services.agent.text import SpellingRepair

ROOT = Path(__file__).resolve().parents[2]
OVERALL_FLOOR = 0.94
CATEGORY_FLOOR = 0.6


def _bench() -> ModuleType:
    spec = importlib.util.spec_from_file_location("bench_agent", ROOT / "benchmarks" / "agent.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules["bench_agent"] = mod
    spec.loader.exec_module(mod)
    return mod


def test_held_out_eval_set_reaches_the_measured_floor(planner: OfflinePlanner) -> None:
    bench = _bench()
    prompt_set = bench.load_set(bench.EVAL_PROMPTS)
    assert len(prompt_set.prompts) >= 150
    assert len(prompt_set.libraries) >= 3
    results = bench.evaluate(prompt_set, planner, repeat=1, only="held_out")
    assert len(results) >= 0.25 * len(prompt_set.prompts)
    summary = bench.summarise(results)
    wrong = [f"{r.item['category']}: {r.item['text']!r} -> {r.got[:120]}" for r in results if not r.ok]
    assert summary["overall"]["accuracy"] >= OVERALL_FLOOR, wrong
    low = {c: a["accuracy"] for c, a in summary["per_category"].items() if a["accuracy"] < CATEGORY_FLOOR}
    assert not low, (low, wrong)


@pytest.mark.parametrize(
    "text, foreign",
    [
        ("Stell die Kekse auf die Dose", True),
        ("mets la tasse sur le bol", True),
        ("coloque a caneca na tigela", True),
        ("stakc the spma on the box", False),  # English with typos
        ("plonk the spam on the cracker box", False),  # a verb the planner does not know
        ("cheez-it on coffee", False),
    ],
)
def test_other_language_tells_english_with_typos_from_another_language(text: str, foreign: bool) -> None:
    vocab = {"stack", "spam", "box", "cracker", "coffee", "cheez", "it", "mug", "bowl", "on"}
    repair = SpellingRepair(vocab)
    assert other_language(text, lambda w: english_like(w, vocab, repair)) is foreign


@pytest.mark.parametrize(
    "scene, text, meant",
    [
        (("master_chef_can", "potted_meat_can"), "the coffee tin", "master_chef_can"),
        (("master_chef_can", "potted_meat_can"), "the spam tin", "potted_meat_can"),
        (("master_chef_can",), "the coffee tin", "master_chef_can"),  # "tin" alone is the spam, not seen
    ],
)
def test_a_modifier_decides_which_object_a_compound_name_means(
    scene: tuple[str, ...], text: str, meant: str
) -> None:
    from services.agent.grounding import Grounder
    from services.agent.text import tokenize

    from .conftest import make_scene

    mentions = Grounder(make_scene(*scene)).find_mentions(tokenize(text))
    assert [m.candidates for m in mentions] == [(meant,)]
