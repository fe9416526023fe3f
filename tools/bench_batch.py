# SPDX-License-Identifier: MIT
"""The batch benchmark of docs/performance.md (tools/bench.py --batch-takes N):
N one-minute takes cleaned by a plain serial loop, then by `fc.batch` on a
local Dask cluster of 1 and of 2 worker processes.

The serial loop runs in one process what each batch worker runs per take
(read, clean on every core, write the take, its JSON report and its QA
page), so the difference is what Dask and the batch's bookkeeping cost:
starting the cluster, hashing the inputs, shipping the jobs, the manifest. Each worker's peak memory is its own
high-water mark (VmHWM), read from the workers before the cluster closes.
"""

from __future__ import annotations

import os
import resource
import tempfile
import time
from pathlib import Path

import facecap_pcl as fc
from facecap_pcl import longtake
from facecap_pcl.batch.config import BatchConfig
from facecap_pcl.batch.discovery import find_takes
from facecap_pcl.batch.jobs import check_outputs, make_job, run_job


def make_takes(folder: Path, count: int, minutes: float) -> list:
    paths = []
    for i in range(count):
        _, damaged = longtake.long_take(minutes, 41, seed=i)
        path = folder / f"take_{i:03d}.c3d"
        fc.write(damaged, path)
        paths.append(path)
    return paths


def serial_loop(folder: Path, out: Path) -> float:
    """The takes one after the other in this process, each doing what a
    batch worker does (read, clean on every core, write the take, its
    report and its QA page), without Dask, the manifest or the hashing."""
    out.mkdir()
    t0 = time.perf_counter()
    settings = BatchConfig()
    for take in find_takes([str(folder)], out):
        job = make_job(take, settings.for_take(take.rel, {}), out, None, html=True)
        check_outputs(job)
        record = run_job(job)
        assert record["status"] == "done", record.get("error")
    return time.perf_counter() - t0


def _peak_rss_mb() -> float:
    """This process's own peak resident memory: VmHWM, which a new program
    starts afresh (ru_maxrss carries the peak of the process that started
    it across fork and exec, so every Dask worker would report the
    client's)."""
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0  # kB
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # not Linux: KiB (Linux) or bytes (macOS)


def on_dask(folder: Path, out: Path, workers: int) -> dict:
    """fc.batch on a new local cluster of `workers` processes, as `facecap
    batch --workers N` makes it; the time includes the cluster's start."""
    from distributed import Client, LocalCluster

    t0 = time.perf_counter()
    with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        started = time.perf_counter() - t0
        result = fc.batch([str(folder)], str(out), scheduler=cluster.scheduler_address)
        seconds = time.perf_counter() - t0
        with Client(cluster) as client:
            peaks = sorted(client.run(_peak_rss_mb).values())
    assert not result.failed and len(result.done) == len(list(folder.glob("*.c3d")))
    return {"workers": workers, "seconds": seconds, "cluster_start_s": started, "peak_rss_mb_per_worker": peaks}


def run(count: int, minutes: float) -> dict:
    with tempfile.TemporaryDirectory(prefix="facecap-bench-batch-") as tmp:
        tmp = Path(tmp)
        takes = tmp / "takes"
        takes.mkdir()
        print(f"   making {count} takes of {minutes:g} min", flush=True)
        make_takes(takes, count, minutes)
        print("   serial loop", flush=True)
        serial = serial_loop(takes, tmp / "serial")
        runs = []
        for workers in (1, 2):
            print(f"   fc.batch, {workers} worker(s)", flush=True)
            runs.append(on_dask(takes, tmp / f"dask{workers}", workers))
    return {
        "kind": "batch",
        "takes": count,
        "minutes": minutes,
        "markers": 41,
        "cores": os.cpu_count(),
        "serial_seconds": serial,
        "dask": runs,
    }


def _threads(n: int) -> str:
    return f"{n} thread{'s' if n > 1 else ''}"


def section(r: dict) -> list:
    """The page's section of a `run` result."""
    serial = r["serial_seconds"]
    rows = [f"| plain serial loop (one process, {_threads(r['cores'])} per take) | {serial:.1f} | 1.00x | - | - |"]
    for d in r["dask"]:
        peaks = ", ".join(f"{p:.0f}" for p in d["peak_rss_mb_per_worker"])
        rows.append(
            f"| fc.batch, {d['workers']} worker process{'es' if d['workers'] > 1 else ''} "
            f"({_threads(max(1, r['cores'] // d['workers']))} per take) | {d['seconds']:.1f} | "
            f"{serial / d['seconds']:.2f}x | {d['cluster_start_s']:.1f} | {peaks} |"
        )
    one = r["dask"][0]
    overhead = 100.0 * (one["seconds"] - serial) / serial
    return [
        f"## Batch on Dask: {r['takes']} takes of {r['minutes']:g} min",
        "",
        f"{r['takes']} takes of {r['minutes']:g} min, {r['markers']} markers at 120 Hz (`facecap_pcl.longtake`, "
        "seeds 0 on), cleaned with the default options into a fresh output folder: by a plain serial loop (read, "
        "clean, write the take, its report and its QA page, in one process), and by `fc.batch` on a new local "
        "Dask cluster, timed from the cluster's start to the last manifest line. Each worker's peak memory is its own "
        "high-water mark (VmHWM).",
        "",
        "| run | wall seconds | speed vs the loop | of it, cluster start s | peak RSS per worker, MB |",
        "| --- | --- | --- | --- | --- |",
        *rows,
        "",
        f"Dask's overhead over the loop, 1 worker against the loop: {overhead:+.1f}% (target: below 10%).",
        "",
    ]
