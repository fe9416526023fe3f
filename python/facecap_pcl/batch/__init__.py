# SPDX-License-Identifier: MIT
"""Cleaning a shoot day of takes on Dask, resumable: `fc.batch` and
`facecap batch` (docs/batch.md).

- discovery: which takes, and their place in the mirrored output tree
- config: the options, from the command line or a TOML file with overrides
- jobs: one take's job, its options hash, the clean on a worker
- manifest: OUT/manifest.jsonl, what each take became
- runner: the Dask cluster and the loop over the futures
- summary: the table of every take, worst first
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, List, Mapping, Optional, Sequence

from .. import _core
from .config import BatchConfig, check_settings, load_config
from .discovery import find_takes
from .jobs import check_outputs, is_current, make_job
from .manifest import MANIFEST_NAME, ManifestWriter, Status, latest_by_take, read_records
from .runner import (
    DEFAULT_ALLOWED_FAILURES,
    LOCK_NAME,
    Progress,
    dask_client,
    output_lock,
    remove_stale_temporaries,
    run_jobs,
)
from .runner import dashboard_text, _threads_per_take
from .summary import write_summary

__all__ = ["batch", "BatchResult", "Status"]


@dataclass
class BatchResult:
    """What a batch did: the takes cleaned now, those that failed now, and
    those an earlier run had already done (skipped)."""

    out: Path
    done: List[str] = field(default_factory=list)
    failed: List[str] = field(default_factory=list)
    skipped: List[str] = field(default_factory=list)
    records: List[dict] = field(default_factory=list)  # the manifest records written by this run
    summary: List[str] = field(default_factory=list)  # the summary files written


def _check_output_folder(out: Path) -> None:
    """`out` is new, empty, or an earlier batch's (it has a manifest, or the
    lock of a batch stopped before its first take)."""
    if out.exists() and not out.is_dir():
        raise _core.IoError(f"batch output '{out}' is a file; give a folder")
    ours = (out / MANIFEST_NAME).exists() or (out / LOCK_NAME).exists()
    if out.is_dir() and any(out.iterdir()) and not ours:
        raise _core.IoError(
            f"batch output '{out}' holds files but no {MANIFEST_NAME}: it was not made by facecap batch; "
            "give a new or empty folder"
        )


def batch(
    inputs: Sequence[str],
    out: str,
    options: Optional[Mapping[str, Any]] = None,
    *,
    config: Optional[str] = None,
    scheduler: Optional[str] = None,
    workers: Optional[int] = None,
    force: bool = False,
    retry_failed: bool = False,
    output_format: Optional[str] = None,
    html: bool = True,
    allowed_failures: int = DEFAULT_ALLOWED_FAILURES,
    progress: bool = False,
    log: Callable[[str], None] = lambda text: None,
) -> BatchResult:
    """Clean many takes on Dask into `out`, a tree that mirrors the inputs.

    Parameters
    ----------
    inputs : files, folders (searched recursively) or globs
    out : the output folder; it holds ``manifest.jsonl`` and the summary
    options : the options of ``facecap clean`` by flag name ({"fast": True,
        "max-gap": 0.5, "neutral": "anna/neutral.c3d"}); over `config`'s
        [options], under its matching [[override]] tables
    config : a TOML file (see facecap_pcl.batch.config)
    scheduler : the address of an existing Dask scheduler (tcp://HOST:8786);
        default: a local cluster of `workers` processes (default one per core)
    force : redo every take, even those an earlier run did with the same
        input, options and library version
    retry_failed : redo the takes that failed before (by default a take that
        failed is, like one done, redone only when it or its options change)
    output_format : "c3d", "trc" or "csv" (default: the input's when writable, else c3d)
    html : write each take's QA page (NAME.qa.html, facecap_pcl.qa) beside
        its report, and OUT/index.html linking them
    allowed_failures : how often a take may be on a worker that dies before
        it is recorded as failed (a local cluster; an existing cluster's
        scheduler has its own setting)
    progress : draw a progress bar on stderr
    log : called with each line to show (the dashboard link, counts)

    Returns
    -------
    BatchResult
    """
    out = Path(out)
    _check_output_folder(out)
    given = check_settings(options or {}, "options")
    takes = find_takes(list(inputs), out)
    if not takes:
        raise ValueError(f"batch: every input is inside the output folder '{out}'; nothing to clean")
    cfg: BatchConfig = load_config(config)
    suffix = f".{output_format}" if output_format else None
    out.mkdir(parents=True, exist_ok=True)
    result = BatchResult(out)
    with output_lock(out):
        remove_stale_temporaries(out)
        manifest = out / MANIFEST_NAME
        records, torn = read_records(str(manifest))
        if torn:
            log(f"{manifest}: skipped {torn} torn line(s) left by an interrupted run")
        latest = latest_by_take(records)
        jobs = [make_job(t, cfg.for_take(t.rel, given), out, suffix, html) for t in takes]
        _check_distinct_outputs(jobs)
        todo = [j for j in jobs if force or not is_current(latest.get(j.take), j, retry_failed)]
        for job in todo:
            check_outputs(job)
        todo_ids = {id(j) for j in todo}
        result.skipped = [j.take for j in jobs if id(j) not in todo_ids]
        if todo:
            with ManifestWriter(str(manifest)) as writer:
                result.records = _run_on_dask(todo, writer, given, scheduler, workers, allowed_failures, progress, log)
            result.done = [r["take"] for r in result.records if r["status"] == Status.DONE.value]
            result.failed = [r["take"] for r in result.records if r["status"] == Status.FAILED.value]
        latest.update(latest_by_take(result.records))
        # Every take the folder holds, not only this run's: a run on some of the takes keeps the others' rows.
        result.summary = write_summary(list(latest.values()), out)
    return result


def _run_on_dask(todo, writer, given, scheduler, workers, allowed_failures, progress, log) -> List[dict]:
    """Clean the `todo` jobs on the cluster; the manifest records written."""
    with dask_client(scheduler, workers, allowed_failures) as client:
        log(dashboard_text(client))
        threads = _threads_per_take(client)
        for job in todo:
            if "threads" not in given and not job.settings.threads:
                job.settings.threads = threads
        bar = Progress(len(todo), progress)
        try:
            return run_jobs(client, todo, writer.append, bar).records
        finally:
            bar.close()


def _check_distinct_outputs(jobs) -> None:
    seen = {}
    for job in jobs:
        for path in job.outputs.values():
            if path in seen:
                raise ValueError(
                    f"batch inputs '{seen[path]}' and '{job.input}' would both write '{path}'; "
                    "clean them in separate batches or without --to"
                )
            seen[path] = job.input
