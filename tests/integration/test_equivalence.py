"""One brain, two runtimes, statistically: the same scenarios (seeds) through `launch` (robot
processes, MAVLink, Zenoh) and through the batch engine are equivalent in mean steps and completion.

Equivalence, not a failure to find a difference:
* steps: two one-sided Welch t-tests (TOST, alpha = 0.05) with a margin of +-10 % of the batch
  engine's mean steps: the 90 % confidence interval of the difference between the launched mean (40
  seeds) and the batch engine's mean (1000 seeds) must lie inside it;
* completion: an exact one-sided binomial test that the launched completion rate is no more than 15
  percentage points below the batch engine's, alpha = 0.05.
Why two samples and not pairs by seed: a seed fixes only the release (the small scenario's target is
fixed), and an episode's length is decided by its search, which the two runtimes do not share step by
step. Measured on 8 seeds (issue 11), a launched episode and the batch episode of its seed correlate
by about 0.5 (launched SD ~11, batch SD 11.7): pairing leaves an SD of ~12 per pair, so 40 pairs
give a standard error of ~1.9, while the launched mean against a 1000-episode batch mean (6 s of
batch engine) gives ~1.8 with no pairing assumption. The 90 % interval is then about +-3 steps wide
against a margin of about 9.2; by that estimate (not measured) a true difference of +2 steps fails the test
with probability ~1 %.
40 seeds give completion its power too: 38/40 still rejects "15 points worse" (p = 0.049).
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
SEEDS = list(range(40))
BATCH_SEEDS = list(range(1000))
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

    # steps: launched mean against the batch engine's, over completed episodes; Welch TOST against +-margin
    a = np.array([r["steps"] for r in launched if r["completed"]], float)
    b = np.array([r.steps for r in batch if r.completed], float)
    delta = STEPS_MARGIN * float(b.mean())
    va, vb = a.var(ddof=1) / a.size, b.var(ddof=1) / b.size
    se = math.sqrt(va + vb)
    df = (va + vb) ** 2 / (va**2 / (a.size - 1) + vb**2 / (b.size - 1))  # Welch-Satterthwaite
    diff = float(a.mean() - b.mean())
    t_crit = stats.t.ppf(1 - ALPHA, df)
    lo, hi = diff - t_crit * se, diff + t_crit * se  # the 90 % CI of the difference of means
    p_tost = max(stats.t.sf((diff + delta) / se, df), stats.t.sf((delta - diff) / se, df))
    paired = [(r["steps"], by_seed[s].steps) for s, r in zip(SEEDS, launched, strict=True)
              if r["completed"] and by_seed[s].completed]  # fmt: skip
    rho = float(np.corrcoef(np.array(paired, float).T)[0, 1]) if len(paired) > 2 else math.nan
    report = (
        f"completion {k}/{len(launched)} launched vs {p_batch:.1%} batch (H0 <= {p0:.0%}: p = {p_completion:.3f}); "
        f"mean steps {a.mean():.1f} launched (n {a.size}, SD {a.std(ddof=1):.1f}) vs {b.mean():.1f} batch "
        f"(n {b.size}, SD {b.std(ddof=1):.1f}), difference {diff:+.2f} (90 % CI {lo:+.2f} .. {hi:+.2f}) "
        f"within +-{delta:.2f}: TOST p = {p_tost:.4f}; same-seed correlation {rho:.2f}"
    )
    touched = [(s, r["robot_contacts"], r["target_contacts"], r["first_contact_step"])
               for s, r in zip(SEEDS, launched, strict=True) if r["collisions"]]  # fmt: skip
    if touched:  # which launches, what touched and when: the inquiry starts from their truth files
        report += "; contacts (seed, robot-robot, robot-target, first at step): " + repr(touched)
    print(report)
    assert p_completion < ALPHA, report
    assert -delta < lo and hi < delta and p_tost < ALPHA, report
    assert all(r["false_captures"] == 0 for r in launched), report
    assert all(r["collisions"] == 0 for r in launched), report
    assert max(r["position_error_max_m"] for r in launched) < 2.0, report  # one swarm frame, whatever the homes
