"""`swarmctl experiment` end to end on a tiny budget: the CSV contract, the comparison and the figures."""

import csv
import subprocess
import sys

from simulated_vehicles.batch.experiment import RESULT_COLUMNS, run_experiment
from swarmctl.config import scenario

CONTRACT = [
    "experiment",
    "roaming",
    "search",
    "robots",
    "detect_range_m",
    "target_x",
    "target_y",
    "reps",
    "success_rate",
    "steps_mean",
    "steps_ci95",
    "path_mean",
    "path_ci95",
    "pso_steps_mean",
]


def test_exp1_writes_one_row_per_point_a_paired_comparison_and_figures_2_to_5(tmp_path):
    rows, comps, wall_s, robot_steps = run_experiment(
        "exp1", reps=3, seed=7, jobs=1, out_dir=tmp_path, base=scenario(targets_count=1, max_steps=400), progress=False
    )
    assert set(CONTRACT) <= set(RESULT_COLUMNS)
    with open(tmp_path / "results.csv") as fh:
        table = list(csv.DictReader(fh))
    assert len(table) == 40 and set(CONTRACT) <= set(table[0])
    assert {(r["robots"], r["detect_range_m"]) for r in table} == {
        ("6", "100"),
        ("12", "100"),
        ("6", "150"),
        ("12", "150"),
    }
    assert {r["algorithm"] for r in table} == {"algorithm 1", "M1"}
    for r in table:
        assert r["reps"] == "3" and 0.0 <= float(r["success_rate"]) <= 1.0
    assert len(comps) == 20 and all(c.baseline == "algorithm 1" and c.proposal == "M1" for c in comps)
    # the robot-steps decided: the completed episodes' steps, and a failed one runs to max_steps
    want = sum(r["robots"] * (r["success_rate"] * 3 * (r["steps_mean"] if r["success_rate"] else 0.0)
                              + (1.0 - r["success_rate"]) * 3 * 400) for r in rows)  # fmt: skip
    assert robot_steps == round(want) and wall_s > 0.0
    assert any(0.0 < r["success_rate"] < 1.0 for r in rows)  # both kinds counted: completed and not
    for fig in (2, 3, 4, 5):
        (png,) = tmp_path.glob(f"fig{fig}_exp1_*.png")
        assert png.stat().st_size > 20_000


def test_the_experiment_command_prints_the_table_and_exits_zero(tmp_path):
    scen = tmp_path / "short.toml"
    scen.write_text("[world]\nmax_steps = 300\n")
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "swarmctl.cli",
            "experiment",
            "exp2",
            "--reps",
            "2",
            "--jobs",
            "2",
            "--scenario",
            str(scen),
            "--out",
            str(tmp_path / "out"),
            "--no-progress",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    assert "algorithm 2 → M2" in r.stdout and "40 points, 80 episodes" in r.stdout
    # every episode runs its 300 steps: 2 algorithms x 5 positions x 2 reps x 300 x (12 + 18 + 12 + 18)
    assert "80 episodes (360,000 robot-steps) in " in r.stdout and " robot-steps/s); wrote " in r.stdout
    assert "Warning" not in r.stderr  # nothing completes in 300 steps: the comparison says so, quietly
    assert len(list((tmp_path / "out").glob("fig*_exp2_*.png"))) == 4


def test_an_experiment_on_a_dask_cluster_writes_the_same_csv_as_a_local_run(tmp_path):
    """`--scheduler`: the batches go to a dask.distributed cluster (here a LocalCluster of two worker
    processes) and the results are those of the same seed run locally, byte for byte."""
    from dask.distributed import LocalCluster

    base = scenario(targets_count=1, max_steps=300)
    run_experiment("exp1", reps=2, seed=11, jobs=2, out_dir=tmp_path / "local", base=base, progress=False)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        run_experiment(
            "exp1", reps=2, seed=11, jobs=1, out_dir=tmp_path / "dask", base=base, progress=False,
            scheduler=cluster.scheduler_address,
        )  # fmt: skip
        (worker_pids,) = {tuple(sorted(w.pid for w in cluster.workers.values()))}  # two processes, not threads
        assert len(set(worker_pids)) == 2
    for name in ("results.csv", "comparison.csv"):
        assert (tmp_path / "dask" / name).read_bytes() == (tmp_path / "local" / name).read_bytes()


def test_an_unreachable_scheduler_is_one_line_and_exit_1(tmp_path):
    r = subprocess.run(
        [sys.executable, "-m", "swarmctl.cli", "experiment", "exp1", "--reps", "1", "--out", str(tmp_path),
         "--no-progress", "--scheduler", "tcp://127.0.0.1:9"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 1 and len(lines) == 1 and "cannot reach the Dask scheduler at tcp://127.0.0.1:9" in lines[0]


def test_the_bound_study_is_the_same_on_one_process_and_two(tmp_path):
    """The bound study runs its paper points and its environments in one pool, in the order they
    finish: its CSV is the same bytes as on one process."""
    from simulated_vehicles.batch.studies import run_bound

    base = scenario(targets_count=1, max_steps=120)
    for jobs in (1, 2):
        run_bound(reps=1, seed=5, jobs=jobs, out_dir=tmp_path / str(jobs), base=base, progress=False)
    one, two = ((tmp_path / j / "bound.csv").read_bytes() for j in ("1", "2"))
    assert one == two and one.count(b"\n") == 24 * 5 + 6 + 1  # every point and environment, and the header
    assert (tmp_path / "2" / "bound.png").stat().st_size > 20_000
