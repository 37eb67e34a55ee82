"""Where an experiment's batches run: in this process, in local worker processes, or on a Dask cluster.

Every batch is a pure function of its arguments (a group's episodes are fixed by the seed, and the
counter-based random numbers do not depend on which process draws them), so a batch gives the same
result wherever it runs and the CSV of a seed is the same. `completed` hands results back as they
finish, for the progress bar; callers key them by what they asked for, never by arrival order.

A cluster is `dask.distributed` (the `cluster` extra): `dask scheduler` on one machine, `dask worker
tcp://HOST:8786` on each of the others, every one with this package installed at the same version.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any

CONNECT_TIMEOUT_S = 10.0


class SchedulerError(RuntimeError):
    """The Dask scheduler cannot be used (not installed, unreachable): one line for the user."""


def completed(
    fn: Callable[..., Any], calls: Sequence[tuple[Any, ...]], *, jobs: int, scheduler: str | None = None,
    meanwhile: Callable[[], object] | None = None,
) -> Iterator[tuple[int, Any]]:  # fmt: skip
    """fn(*calls[i]) for every i, yielded as (i, result) in the order they finish: on the Dask cluster
    at `scheduler` if one is given, else over `jobs` local processes (1: in this process).
    `meanwhile()` runs here once every call is handed out, while the workers work (an experiment
    imports what its report needs then: ~2 s that would otherwise follow the last batch)."""
    if scheduler is not None:
        yield from _on_dask(fn, calls, scheduler, meanwhile)
    elif jobs <= 1:
        _quietly(meanwhile)
        for i, args in enumerate(calls):
            yield i, fn(*args)
    else:
        with ProcessPoolExecutor(max_workers=jobs) as pool:
            futs = {pool.submit(fn, *args): i for i, args in enumerate(calls)}
            # a fork-started pool (Linux's default) has forked its workers by now, at the submits, so
            # nothing imported here is forked mid-way. A failure here is the report's to tell (it
            # imports again), not a reason to lose the batches.
            _quietly(meanwhile)
            for fut in as_completed(futs):
                yield futs[fut], fut.result()


def _quietly(fn: Callable[[], object] | None) -> None:
    """fn() if there is one, whose failure would come up again later, where it can be told in context
    (the report imports again and says what is missing)."""
    if fn is None:
        return
    try:
        fn()
    except Exception:
        pass


def _on_dask(
    fn: Callable[..., Any], calls: Sequence[tuple[Any, ...]], scheduler: str, meanwhile: Callable[[], object] | None
) -> Iterator[tuple[int, Any]]:
    try:
        from dask import distributed
    except ImportError:
        raise SchedulerError("--scheduler needs dask.distributed: pip install 'swarmctl[cluster]'") from None
    try:
        client = distributed.Client(scheduler, timeout=CONNECT_TIMEOUT_S)
    except (OSError, TimeoutError, ValueError) as exc:
        raise SchedulerError(f"cannot reach the Dask scheduler at {scheduler}: {exc}") from None
    with client:
        # pure=False: two identical calls are two batches (Dask would otherwise run one and share it)
        futs = [client.submit(fn, *args, pure=False) for args in calls]
        index = {f.key: i for i, f in enumerate(futs)}
        _quietly(meanwhile)
        for fut in distributed.as_completed(futs):
            yield index[fut.key], fut.result()
