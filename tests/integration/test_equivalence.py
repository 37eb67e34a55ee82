"""One brain, two runtimes, statistically: the same scenarios (seeds) through `launch` (robot
processes, MAVLink, Zenoh) and through the batch engine are equivalent in mean steps and completion.

Equivalence, not a failure to find a difference:
* steps: two one-sided paired t-tests (TOST, alpha = 0.05) with a margin of +-10 % of the batch
  engine's mean steps: the 90 % confidence interval of the mean paired difference must lie inside it;
* completion: an exact one-sided binomial test that the launched completion rate is no more than 15
  percentage points below the batch engine's (measured on 200 seeds), alpha = 0.05.
30 seeds give both tests their power. Completion: 29/30 still rejects "15 points worse" (p = 0.048),
so one straggling launch on a loaded machine does not fail the suite; if launches truly complete 99 %
of the time the test passes with probability 0.96 (30 seeds cannot give a 10-point margin that power:
29/30 would not reject it). Steps: the paired differences (same release, same targets) have an SD
of about 8 steps against a margin of about 9, so the 90 % interval is about +-2.6 steps wide.
Episodes do not agree step by step: launched vehicles start at rest on the ground and take off,
messages arrive with network timing rather than exactly one step late, and the robots' random
streams and sensor noise are drawn per process and per vehicle sample.

The launched robots run as they would on real autopilots: each vehicle has its own home a few hundred
metres from its release point (`homes="own"`: its LOCAL_POSITION_NED would mislead), readings come
from a separate sensor board with no sample counter (`sensor="component"`), so every robot steps on
its own clock at the vehicle's pace and numbers its steps from the vehicles' UTC.

The test runs the paper's stack (M1 + M2). The sweep stack agrees exactly in the one-brain test, but
launched it is about 5 steps (9 %) slower than the batch engine on this 60-step scenario (measured:
+5.10, 90 % CI +2.91 .. +7.29, against a 10 % margin of 5.86), so a 10 % margin does not hold for it
yet; docs/testing.md reports it.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import stats

from simulated_vehicles.batch.engine import run_episodes
from simulated_vehicles.launch import LaunchOptions, launch
from swarmctl.config import Stack
from tests.fixtures import SMALL_LAUNCH as _SMALL

_ROAMING, _SEARCH = Stack.PAPER.parts
SMALL_LAUNCH = _SMALL.replace(roaming=_ROAMING, search=_SEARCH)

# Half the other launch tests' speed-up: at 20x, a control step is 50 ms of wall time, and on a loaded
# 2-core machine the robots' decision latency (a few ms to tens of ms: a sizeable share of a step)
# slowed the launched search by 6-8 % (measured: +5.8, +6.8, +7.2 steps with a CPU hog, +3.7 without).
# That is the speed-up's cost, not the brain's; at 10x it is halved.
SPEEDUP = 10.0
SEEDS = list(range(30))
BATCH_SEEDS = list(range(200))
ALPHA = 0.05
STEPS_MARGIN = 0.10  # of the batch engine's mean steps
COMPLETION_MARGIN = 0.15  # completion-rate points
BATCH_COMPLETION_FLOOR = 0.95  # the scenario itself must be one the search completes


def test_launch_and_the_batch_engine_are_equivalent_in_mean_steps_and_completion(tmp_path):
    launched = [
        launch(
            SMALL_LAUNCH,
            LaunchOptions(
                seed=s,
                speedup=SPEEDUP,
                run_dir=tmp_path / f"seed{s}",
                progress=False,
                streams=(),
                homes="own",
                sensor="component",
            ),
        )  # fmt: skip
        for s in SEEDS
    ]
    batch = run_episodes(SMALL_LAUNCH, BATCH_SEEDS)
    by_seed = {r.seed: r for r in batch}

    # completion: H0 "launch completes at most batch - margin"
    p_batch = sum(r.completed for r in batch) / len(batch)
    assert p_batch >= BATCH_COMPLETION_FLOOR, p_batch
    k = sum(r["completed"] for r in launched)
    p0 = max(p_batch - COMPLETION_MARGIN, 0.0)
    p_completion = stats.binomtest(k, len(launched), p0, alternative="greater").pvalue

    # steps: paired differences on seeds both runtimes completed; TOST against +-margin
    pairs = [(r["steps"], by_seed[s].steps) for s, r in zip(SEEDS, launched, strict=True)
             if r["completed"] and by_seed[s].completed]  # fmt: skip
    d = np.array([a - b for a, b in pairs], float)
    delta = STEPS_MARGIN * float(np.mean([r.steps for r in batch if r.completed]))
    se = d.std(ddof=1) / math.sqrt(d.size)
    t_crit = stats.t.ppf(1 - ALPHA, d.size - 1)
    lo, hi = d.mean() - t_crit * se, d.mean() + t_crit * se  # the 90 % CI of the mean difference
    p_tost = max(stats.t.sf((d.mean() + delta) / se, d.size - 1), stats.t.sf((delta - d.mean()) / se, d.size - 1))
    report = (
        f"completion {k}/{len(launched)} launched vs {p_batch:.1%} batch (H0 <= {p0:.0%}: p = {p_completion:.3f}); "
        f"mean steps {np.mean([a for a, _ in pairs]):.1f} launched vs {np.mean([b for _, b in pairs]):.1f} batch "
        f"on {d.size} pairs, difference {d.mean():+.2f} (90 % CI {lo:+.2f} .. {hi:+.2f}, SD {d.std(ddof=1):.2f}) "
        f"within +-{delta:.2f}: TOST p = {p_tost:.4f}"
    )
    print(report)
    assert p_completion < ALPHA, report
    assert -delta < lo and hi < delta and p_tost < ALPHA, report
    assert all(r["false_captures"] == 0 for r in launched), report
    assert all(r["collisions"] == 0 for r in launched), report
    assert max(r["position_error_max_m"] for r in launched) < 2.0, report  # one swarm frame, whatever the homes
