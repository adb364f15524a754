"""Physics: the coffee can pushed 3–8 cm while the box is carried; the box still lands on it.

Ground-truth tracking: the frames the closed loop follows are the simulator's true poses (no
perception in this test). Two episodes with the closed loop, one without for comparison (the
issue's 20 episodes, ≥ 90 %, with the open-loop figures beside them: ``benchmarks/closed_loop.py``;
20 × 2 episodes are ~10 min here, beyond what the suite may grow by)."""

from __future__ import annotations

import numpy as np
import pytest

from services.demo import inproc
from services.demo.closed_loop import PUSH_RANGE, run_pushed_episode
from services.skills.tpkmp import TPKMP
from shared.tasks import get_task

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def taught() -> tuple[inproc.SimBench, TPKMP]:
    spec = get_task("grasp_and_place")
    bench = inproc.SimBench(spec.world_objects, perception=False)
    runs = bench.teach("grasp_and_place", spec.demonstrations, seed=0)
    return bench, TPKMP().fit(inproc.demonstrations_from_runs("grasp_and_place", runs))


def test_box_lands_on_the_pushed_can_with_the_closed_loop(taught) -> None:
    bench, skill = taught
    episodes = [run_pushed_episode(bench, skill, i, 7, closed_loop=True) for i in range(2)]
    for ep in episodes:
        push = float(np.linalg.norm(ep.push))
        assert PUSH_RANGE[0] - 1e-9 <= push <= PUSH_RANGE[1] + 1e-9, ep.to_json()
        # the held box is excluded, the pushed can re-planned for, each switch checked and taken
        assert ep.stats.held == ["cracker_box"], ep.to_json()
        assert ep.stats.replans >= 1 and ep.stats.refused == [], ep.to_json()
        assert all(0.0 < ms < 2000.0 for ms in ep.stats.latencies_ms), ep.to_json()
    assert all(ep.success for ep in episodes), [ep.to_json() for ep in episodes]
    # the same scene and push (the larger of the two) without the closed loop: the box misses
    k = int(np.argmax([np.linalg.norm(ep.push) for ep in episodes]))
    open_loop = run_pushed_episode(bench, skill, k, 7, closed_loop=False)
    assert open_loop.push == episodes[k].push
    assert open_loop.stats.replans == 0
    assert not open_loop.success, open_loop.to_json()
