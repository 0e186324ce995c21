"""The occlusion learning check: on the full-workspace ``occlusion`` task, observed through
vision, LfD with the occlusion term reaches the task's threshold on at least 8 of 10 targets
within 150 actions, with no label ever on the wrong marker, and the camera loses fewer markers
than without the term.

One bench cell (``tissuerl.bench.run_cell``, in this process): three scripted demonstrations,
the paper's 3,000 pretraining steps, online updates, the paper's simulation MPC plus the
occlusion cost at its default weight (``DEFAULT_WEIGHT``, tuned on episodes from seed 5000), on the
episodes from seed 400 on (tests' seeds: the figures in ``docs/results.md`` come from the
held-out ones). Without the term, the same cell hid a marker in two of these ten episodes
(episodes 3 and 6: 18 and 6 marker-frames, 24 in all, the tracked position up to 12 px from
the truth) and reached all ten; most episodes never pass a shaft over a marker, so the bound
below is on the sum.
"""

from __future__ import annotations

import pytest

from tissuerl.bench import Cell, Method, run_cell
from tissuerl.planners.occlusion import DEFAULT_WEIGHT

pytestmark = pytest.mark.slow

#: Hidden marker-frames without the term on these ten episodes (measured, see above).
HIDDEN_WITHOUT_TERM = 24


def test_lfd_with_the_occlusion_term_reaches_8_of_10_targets_and_never_swaps_a_label():
    label = "LfD, occlusion term"
    cell = Cell(task="occlusion", label=label, method=Method(mode="lfd", occlusion=DEFAULT_WEIGHT),
                seed=0, targets=10, target_seed=400, actions=150,
                stop_on_success=True)  # fmt: skip
    out = run_cell(cell)
    assert out["status"] == "ok", out.get("traceback")
    episodes = out["evaluations"][label]
    solved = [a for a in episodes["success_action"] if a >= 0]
    tracking = episodes["tracking"]
    hidden = sum(t["hidden"] for t in tracking)
    print(f"{len(solved)} / 10 reached; actions {sorted(solved)}; hidden {hidden}")
    assert len(episodes["success_action"]) == 10 and len(tracking) == 10
    assert len(solved) >= 8, episodes["success_action"]
    assert all(t["swapped"] == 0 for t in tracking), tracking
    assert hidden <= HIDDEN_WITHOUT_TERM // 2, tracking
