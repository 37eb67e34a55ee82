"""One brain, two runtimes, statistically: the same 20 scenarios (seeds) through `launch` (robot
processes, MAVLink, Zenoh) and through the batch engine agree in completion and mean steps.

Stated tests: completion by Fisher's exact test, mean steps by Welch's t-test, both at alpha = 0.01
(no significant difference may be found). The runtimes are not expected to agree episode by episode:
launched vehicles start at rest on the ground and take off, messages arrive with network timing
rather than exactly one step late, and the sensor noise is drawn per vehicle sample.
"""

from __future__ import annotations

import numpy as np
from scipy import stats

from swarmctl.batch.engine import run_episodes
from swarmctl.runtime.launch import launch
from tests.integration.test_runtime import SMALL

SEEDS = list(range(20))
ALPHA = 0.01


def test_launch_and_the_batch_engine_agree_on_completion_and_mean_steps_over_20_seeds(tmp_path):
    launched = [launch(SMALL, s, 20.0, tmp_path / f"seed{s}", progress=False) for s in SEEDS]
    batch = run_episodes(SMALL, SEEDS)
    ok_l = [r["completed"] for r in launched]
    ok_b = [r.completed for r in batch]
    table = [[sum(ok_l), len(ok_l) - sum(ok_l)], [sum(ok_b), len(ok_b) - sum(ok_b)]]
    p_completion = stats.fisher_exact(table).pvalue
    steps_l = np.array([r["steps"] for r in launched if r["completed"]], float)
    steps_b = np.array([r.steps for r in batch if r.completed], float)
    p_steps = stats.ttest_ind(steps_l, steps_b, equal_var=False).pvalue
    report = (
        f"completion {sum(ok_l)}/20 vs {sum(ok_b)}/20 (Fisher p={p_completion:.3f}); mean steps "
        f"{steps_l.mean():.1f} vs {steps_b.mean():.1f} (Welch p={p_steps:.3f})"
    )
    print(report)
    assert sum(ok_l) >= 18 and sum(ok_b) >= 18, report
    assert p_completion > ALPHA, report
    assert p_steps > ALPHA, report
    assert all(r["false_captures"] == 0 for r in launched)
