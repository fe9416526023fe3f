# SPDX-License-Identifier: MIT
"""One take's work in a batch: its job (what to read, how to clean, where to
write), the hash that says whether an earlier run already did it, and the
clean itself, which runs on a Dask worker."""

from __future__ import annotations

import argparse
import functools
import hashlib
import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, Optional

from .. import __version__, _core
from ..io import prepare_outputs, read, write, write_text_atomic
from ..pipeline import clean
from ..report import clean_report, to_dict
from .discovery import TakeInput
from .manifest import Status, file_sha256

# The suffixes a cleaned take can be written as; a take read from another
# format (QTM's .tsv) is written as C3D.
WRITABLE_SUFFIXES = (".c3d", ".trc", ".csv")
DEFAULT_SUFFIX = ".c3d"
LIBRARY_VERSION = f"facecap_pcl {__version__} (core {_core.__version__})"


@dataclass
class Job:
    """Everything a worker needs to clean one take: paths, not data, so that
    the takes are read by the workers and never pass through the scheduler."""

    take: str  # its path in the output tree: the manifest's key
    input: str
    sha256: str
    options_hash: str
    settings: argparse.Namespace  # the clean and read options (see config.py)
    outputs: Dict[str, str] = field(default_factory=dict)  # "take", "report": absolute paths


def output_paths(take: TakeInput, out: Path, suffix: Optional[str], html: bool) -> Dict[str, str]:
    """The cleaned take keeps its name (its suffix is `suffix` when given,
    or C3D for a format that is only read); the report and, with `html`,
    the QA page are beside it."""
    rel = take.rel
    if suffix is None:
        suffix = rel.suffix.lower() if rel.suffix.lower() in WRITABLE_SUFFIXES else DEFAULT_SUFFIX
    outputs = {"take": str(out / rel.with_suffix(suffix)), "report": str(out / f"{rel}.report.json")}
    if html:
        outputs["qa"] = str(out / f"{rel}.qa.html")
    return outputs


def _without_threads(options: dict) -> dict:
    """Options minus their thread counts: the result is the same on every
    thread count, so moving a batch to other machines does not redo it."""
    return {k: _without_threads(v) if isinstance(v, dict) else v for k, v in options.items() if k != "threads"}


def clean_options_of(settings: argparse.Namespace) -> "_core.CleanOptions":
    from ..cli import _clean_options

    return _clean_options(settings)


def read_options_of(settings: argparse.Namespace) -> dict:
    from ..cli import _read_options

    return _read_options(settings)


@functools.lru_cache(maxsize=64)
def _sha256_of_version(path: str, size: int, mtime_ns: int) -> str:
    return file_sha256(path)


def shared_file_sha256(path: str) -> str:
    """The sha256 of a file that many takes share (a neutral take, a marker
    mesh), read once per version of the file rather than once per take."""
    st = os.stat(path)
    return _sha256_of_version(path, st.st_size, st.st_mtime_ns)


def _read_record(settings: argparse.Namespace) -> dict:
    """The report's record of how the input was read (a batch keeps every
    frame and marker)."""
    return dict(read_options_of(settings), frames=None, markers=None)


def options_hash(settings: argparse.Namespace, outputs: Dict[str, str]) -> str:
    """A stable hash of what decides a take's outputs besides the take
    itself: the clean options (sorted JSON of their dict), the read options,
    the neutral take's and marker mesh's sha256, and the output format."""
    what = {
        "clean": _without_threads(to_dict(clean_options_of(settings))),
        "read": read_options_of(settings),
        "neutral": shared_file_sha256(settings.neutral) if settings.neutral else None,
        "mesh": shared_file_sha256(settings.mesh) if settings.mesh else None,
        "output_suffix": Path(outputs["take"]).suffix,
    }
    return hashlib.sha256(json.dumps(what, sort_keys=True).encode("utf-8")).hexdigest()


def make_job(take: TakeInput, settings: argparse.Namespace, out: Path, suffix: Optional[str], html: bool) -> Job:
    if settings.mesh and settings.neutral:
        raise ValueError(
            f"{take.path}: both a mesh and a neutral take are set for it; a mesh file takes its reference pose "
            "from the take, so give one of them"
        )
    outputs = output_paths(take, out, suffix, html)
    return Job(
        take=take.rel.as_posix(),
        input=str(take.path),
        sha256=file_sha256(str(take.path)),
        options_hash=options_hash(settings, outputs),
        settings=settings,
        outputs=outputs,
    )


def is_current(record: Optional[dict], job: Job, retry_failed: bool) -> bool:
    """Whether an earlier run's `record` already did `job`: same input,
    options and library version, and (when done) its outputs still there."""
    if record is None:
        return False
    same = (
        record.get("sha256") == job.sha256
        and record.get("options_hash") == job.options_hash
        and record.get("version") == LIBRARY_VERSION
    )
    if not same:
        return False
    if record["status"] == Status.FAILED.value:
        return not retry_failed
    return all(os.path.exists(p) for p in job.outputs.values())


def _expected_error(fill: dict) -> Optional[float]:
    """The mean expected error of the filled gaps, weighted by their length,
    when the report has one per gap."""
    gaps = [g for g in fill.get("gaps", []) if g.get("expected_error") is not None]
    total = sum(g["length"] for g in gaps)
    return sum(g["expected_error"] * g["length"] for g in gaps) / total if total else None


def key_stats(take: "_core.Take", report: dict) -> dict:
    """What the batch summary shows of a cleaned take."""
    samples = report["frames"] * report["markers"]
    fill = report.get("fill", {})
    return {
        "duration_s": take.num_frames / take.rate,
        "frames": report["frames"],
        "markers": report["markers"],
        "units": take.units,
        "missing_before": report["missing_before"],
        "missing_after": report["missing_after"],
        "filled": fill.get("filled", 0) if report["filled"] else 0,
        "share_filled": (fill.get("filled", 0) / samples if samples else 0.0) if report["filled"] else 0.0,
        "expected_error": _expected_error(fill) if report["filled"] else None,
        "joins": len(report["label"]["assignments"]) if report["labeled"] else 0,
        "spikes": report["denoise"]["spikes_removed"] if report["denoised"] else 0,
        "warnings": len(report["warnings"]) + len(take.warnings),
    }


def _clean_and_write(job: Job) -> dict:
    settings = job.settings
    take = read(job.input, **read_options_of(settings))
    options = clean_options_of(settings)
    mesh = _core.MarkerMesh.load(settings.mesh, take, settings.reference_frame) if settings.mesh else None
    neutral = read(settings.neutral) if settings.neutral else None
    result = clean(take, mesh, options, neutral=neutral)
    write(result.take, job.outputs["take"])
    report = clean_report(result, options, job.input, job.outputs["take"], _read_record(settings))
    write_text_atomic(job.outputs["report"], json.dumps(report, indent=2) + "\n")
    if "qa" in job.outputs:
        from ..qa import write_qa_page

        # The batch replaces its own earlier outputs; check_outputs refused any that is an input.
        write_qa_page(result, job.outputs["qa"], before=take, options=options, title=Path(job.input).name, force=True)
    return key_stats(take, report)


def record_head(job: Job) -> dict:
    """What every manifest record of `job` says, whatever became of it."""
    return {
        "take": job.take,
        "input": job.input,
        "sha256": job.sha256,
        "options_hash": job.options_hash,
        "version": LIBRARY_VERSION,
        "outputs": job.outputs,
    }


def check_outputs(job: Job) -> None:
    """Before any work: no output of `job` is one of its inputs (a link to
    one either), and their folders are made."""
    inputs = {"input": job.input, "--neutral": job.settings.neutral, "--mesh": job.settings.mesh}
    prepare_outputs(job.outputs, inputs, force=True)


def run_job(job: Job) -> dict:
    """Clean one take and write its outputs (each atomically); runs on a
    worker. An error of the take (a corrupt file) is returned in the record,
    not raised, so the batch goes on."""
    started = time.time()
    record = {**record_head(job), "host": os.uname().nodename, "pid": os.getpid(), "started": started}
    cpu = time.process_time()
    try:
        record["stats"] = _clean_and_write(job)
        record["status"] = Status.DONE.value
    except Exception as e:  # any error of this take is its record's, not the batch's
        record["status"] = Status.FAILED.value
        text = str(e)
        record["error"] = text if job.input in text else f"{job.input}: {type(e).__name__}: {text}"
    record["seconds"] = time.time() - started
    record["cpu_seconds"] = time.process_time() - cpu
    return record
