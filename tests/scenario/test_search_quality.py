"""Search quality on fixed seeds: fails when a stack regresses (the experiment commands measure it in full).

Each check runs one paper point (or a Table 1 environment) with a few dozen repetitions, on the paper
experiment's own seeds, so a result here is a row of `swarmctl experiment bound` / `paper` at fewer reps.
"""

import numpy as np
from scipy import stats

from simulated_vehicles.batch.engine import StopRule, run_episodes
from simulated_vehicles.batch.experiment import TARGET_POSITIONS, Experiment, Group, run_group
from swarmctl.config import Roaming, Search, Stack, scenario

BASE = scenario(targets_count=1)
REPS = 24


def _point(group: Group, position: int):
    _, per = run_group(BASE, group, REPS, 1)
    return per[position]


def _steps(eps):
    assert all(e.completed for e in eps)
    return np.array([e.steps for e in eps], float)


def test_the_sweep_stack_stays_within_1_3_of_the_travel_bound():
    roam, search = Stack.SWEEP.parts
    for exp, n, rmax, pos in [(Experiment.EXP1, 12, 100.0, 2), (Experiment.EXP2, 12, 250.0, 4)]:
        eps = _point(Group(exp, 3 if exp == Experiment.EXP1 else 8, roam, search, n, rmax), pos)
        ratio = _steps(eps).mean() / np.mean([e.travel_bound_steps for e in eps])
        assert ratio <= 1.3, (exp, TARGET_POSITIONS[pos], ratio)
    sc = BASE.replace(area_width_m=2000.0, area_height_m=2000.0, robots=12, targets=(), targets_count=3,
                      roaming=roam, search=search)  # fmt: skip
    eps = run_episodes(sc, list(range(12)), stop=StopRule.ALL)
    ratio = _steps(eps).mean() / np.mean([e.travel_bound_steps for e in eps])
    assert ratio <= 1.3, ratio


def test_m1_beats_algorithm_1_and_m2_beats_algorithm_2():
    for base_group, prop_group, pos in [
        (Group(Experiment.EXP1, 3, Roaming.SPIRAL, Search.PSO, 12, 100.0),
         Group(Experiment.EXP1, 3, Roaming.APF_SPIRAL, Search.PSO, 12, 100.0), 2),
        (Group(Experiment.EXP2, 6, Roaming.SPIRAL, Search.PSO, 12, 150.0),
         Group(Experiment.EXP2, 6, Roaming.SPIRAL, Search.AO_PSO, 12, 150.0), 2),
    ]:  # fmt: skip
        a, b = _steps(_point(base_group, pos)), _steps(_point(prop_group, pos))
        assert b.mean() < a.mean()
        assert stats.ttest_rel(a, b).pvalue < 0.05
