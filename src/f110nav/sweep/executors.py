"""Where a sweep's tasks run: this machine's cores, or a Dask distributed cluster.

Both run the same `run_task` on the same tasks, and rows are put back in scenario order, so
`local` and `dask` give identical CSVs. A LocalCluster started here listens on 127.0.0.1 only
(scheduler, workers and its dashboard, on a free port). A task whose worker fails (it died,
or its result could not come back) gives each of its scenarios a row with that error; the
other tasks go on.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed

from f110nav.errors import ConfigError
from f110nav.sweep.engine import Row, describe, failed_row, run_task
from f110nav.sweep.spec import Scenario

Task = tuple[str, list[Scenario]]
Progress = Callable[[int], None]  # called with the number of scenarios just finished

EXECUTORS = ("local", "dask")


def run_local(tasks: Sequence[Task], *, workers: int = 2, progress: Progress | None = None) -> list[Row]:
    """Run tasks in a process pool (in this process when there is one task or one worker)."""
    rows: list[Row] = []
    if workers <= 1 or len(tasks) <= 1:
        for task in tasks:
            rows += run_task(task)
            if progress:
                progress(len(task[1]))
        return _ordered(rows)
    with ProcessPoolExecutor(max_workers=workers) as pool:
        futures = {pool.submit(run_task, task): task for task in tasks}
        for future in as_completed(futures):
            task = futures[future]
            rows += _rows_of(task, future.result)
            if progress:
                progress(len(task[1]))
    return _ordered(rows)


def _rows_of(task: Task, result: Callable[[], list[Row]]) -> list[Row]:
    """The task's rows, or for each of its scenarios a row with the error that lost them."""
    try:
        return result()
    except Exception as error:
        why = f"worker failed: {describe(error)}"
        return [failed_row(s, why, task[0]) for s in task[1]]


def run_dask(
    tasks: Sequence[Task], *, scheduler: str | None = None, workers: int = 2, progress: Progress | None = None
) -> list[Row]:
    """Run tasks on the Dask cluster at `scheduler`, or on a LocalCluster bound to 127.0.0.1."""
    try:
        from dask.distributed import Client, LocalCluster
        from dask.distributed import as_completed as dask_completed
    except ImportError:
        raise ConfigError(
            "--executor", "local, or dask with the dask extra: pip install 'f110nav[dask]'", "dask"
        ) from None
    logging.getLogger("distributed").setLevel(logging.WARNING)  # its INFO chatter is not ours
    cluster = None
    if scheduler is None:
        cluster = LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            host="127.0.0.1",
            dashboard_address="127.0.0.1:0",
            processes=True,
            silence_logs=logging.WARNING,
        )
    try:
        with Client(cluster if cluster is not None else scheduler) as client:
            futures = client.map(run_task, list(tasks), pure=False)
            by_key = {f.key: t for f, t in zip(futures, tasks, strict=True)}
            rows: list[Row] = []
            for future in dask_completed(futures):
                task = by_key[future.key]
                rows += _rows_of(task, future.result)
                if progress:
                    progress(len(task[1]))
    finally:
        if cluster is not None:
            cluster.close()
    return _ordered(rows)


def _ordered(rows: list[Row]) -> list[Row]:
    return sorted(rows, key=lambda row: int(row["index"]))  # type: ignore[call-overload]
