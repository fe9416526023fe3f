# SPDX-License-Identifier: MIT
"""Running a batch on Dask: a local cluster (one worker process per core)
or an existing one, the takes as futures, the manifest written as each one
finishes."""

from __future__ import annotations

import contextlib
import fcntl
import logging
import os
import sys
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterator, List, Optional

from .. import _core
from .jobs import Job, record_head, run_job
from .manifest import Status

# How often a take may be on a worker that dies (killed, out of memory)
# before it is given up as failed; Dask's scheduler counts it.
DEFAULT_ALLOWED_FAILURES = 2
LOCK_NAME = ".facecap-batch.lock"


@dataclass
class Counts:
    done: int = 0
    failed: int = 0
    records: List[dict] = field(default_factory=list)


@contextlib.contextmanager
def output_lock(out: Path) -> Iterator[None]:
    """One batch at a time writes into `out`."""
    fd = os.open(out / LOCK_NAME, os.O_WRONLY | os.O_CREAT, 0o666)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise _core.IoError(f"another facecap batch is writing into '{out}'; wait for it to finish") from None
        yield
    finally:
        os.close(fd)


# A temporary file this old has no live writer: a take's writes go on
# without pause, while a task of an earlier client that is still finishing on
# a shared cluster may be writing one right now, and must not lose it.
STALE_TEMPORARY_AGE_S = 600.0


def remove_stale_temporaries(out: Path) -> int:
    """Delete the temporary files (.NAME.tmp-*) of writes that a killed
    worker or client left unfinished; their complete outputs never appeared."""
    removed = 0
    now = time.time()
    for path in out.rglob(".*.tmp-*"):
        if path.is_file() and now - path.stat().st_mtime > STALE_TEMPORARY_AGE_S:
            path.unlink()
            removed += 1
    return removed


def _threads_per_take(client) -> int:
    """OpenMP threads for each take: a host's cores shared among the tasks
    its workers run at once, the smallest share over the hosts."""
    info = client.scheduler_info(n_workers=-1)["workers"]
    cores = client.run(os.cpu_count)
    tasks_on_host: Counter = Counter()
    for addr, w in info.items():
        tasks_on_host[w["host"]] += w["nthreads"]
    shares = [max(1, (cores.get(addr) or 1) // tasks_on_host[w["host"]]) for addr, w in info.items()]
    return min(shares) if shares else 1


def dashboard_text(client) -> str:
    services = client.scheduler_info().get("services", {})
    if "dashboard" not in services:
        return "Dask dashboard: not served (install bokeh on the scheduler's machine to have one)"
    return f"Dask dashboard: {client.dashboard_link}"


@contextlib.contextmanager
def dask_client(scheduler: Optional[str], workers: Optional[int], allowed_failures: int) -> Iterator[object]:
    """A client of the cluster at `scheduler`, or of a new local cluster of
    `workers` processes (default: one per core) with one task each."""
    import dask
    from distributed import Client, LocalCluster

    if scheduler:
        with Client(scheduler) as client:
            yield client
        return
    with dask.config.set({"distributed.scheduler.allowed-failures": allowed_failures}):
        cluster = LocalCluster(
            n_workers=workers or os.cpu_count() or 1,
            threads_per_worker=1,
            processes=True,
            # The workers' log lines of their own shutdown are noise; what
            # becomes of each take is in the manifest.
            silence_logs=logging.CRITICAL,
        )
        with cluster, Client(cluster) as client:
            yield client


class Progress:
    """Takes done, failed and running, with the time left, on a terminal."""

    def __init__(self, total: int, enabled: bool):
        self.bar = None
        if enabled:
            from tqdm import tqdm

            self.bar = tqdm(total=total, unit="take", file=sys.stderr, dynamic_ncols=True)

    def update(self, counts: Counts, running: int) -> None:
        if self.bar is not None:
            self.bar.set_postfix_str(f"done {counts.done}, failed {counts.failed}, running {running}", refresh=False)
            self.bar.update(counts.done + counts.failed - self.bar.n)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _lost_record(job: Job, error: BaseException) -> dict:
    """The record of a take whose worker died every time it ran it."""
    from distributed import KilledWorker

    if isinstance(error, KilledWorker):
        message = (
            f"{job.input}: the worker process died each time it cleaned this take (killed, or out of memory); "
            "given up after the scheduler's allowed-failures"
        )
    else:
        message = f"{job.input}: {type(error).__name__}: {error}"
    return {**record_head(job), "status": Status.FAILED.value, "error": message, "started": None, "seconds": None}


def _remove_outputs(record: dict) -> None:
    """A take that failed keeps no outputs of an earlier version of it."""
    for path in record.get("outputs", {}).values():
        with contextlib.suppress(FileNotFoundError):
            os.unlink(path)


def run_jobs(client, jobs: List[Job], append: Callable[[dict], None], progress: Progress) -> Counts:
    """Submit every job, and record each as it finishes (in the order they
    finish). The client alone writes the manifest."""
    from distributed import as_completed

    slots = sum(w["nthreads"] for w in client.scheduler_info(n_workers=-1)["workers"].values()) or 1
    futures = {
        client.submit(
            run_job, job, key=f"facecap-clean-{job.sha256[:16]}-{job.options_hash[:16]}-{job.take}", pure=False
        ): job
        for job in jobs
    }
    counts = Counts()
    progress.update(counts, min(slots, len(futures)))
    for future in as_completed(futures):
        job = futures[future]
        if future.status == "error":
            record = _lost_record(job, future.exception())
        else:
            record = future.result()
        if record["status"] == Status.DONE.value:
            counts.done += 1
        else:
            counts.failed += 1
            _remove_outputs(record)
        record["finished"] = time.time()
        append(record)
        counts.records.append(record)
        future.release()
        progress.update(counts, min(slots, len(jobs) - counts.done - counts.failed))
    return counts
