# SPDX-License-Identifier: MIT
"""`facecap evaluate`'s job: evaluate one take file and write results.md, results.json and the plots."""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, Iterator, List, Optional, Sequence, Tuple

from .. import _core
from ..io import check_output_folder, new_output_folder, read
from .protocols import (
    PAPER_MARKERS,
    PROTOCOLS,
    RANDOM_EVENTS,
    TASKS,
    ProtocolResult,
    _mm,
    denoise_eval,
    fill_paper,
    fill_random,
    label_eval,
)
from .records import OPTIONAL, Record, to_jsonable
from .report import environment, make_plots, plots_unavailable, results_md


@dataclass
class EvaluationRun(Record):
    """One ``facecap evaluate`` run: the protocol's result and what the run adds to it
    (its JSON is the result's fields followed by these)."""

    result: ProtocolResult
    run_time_s: float
    take: Dict[str, Any]
    command: Optional[str] = field(default=None, metadata=OPTIONAL)
    environment: Dict[str, Any] = field(default_factory=dict)
    plots_skipped: Optional[str] = field(default=None, metadata=OPTIONAL)
    plots: List[str] = field(default_factory=list)

    def items(self) -> Iterator[Tuple[str, Any]]:
        yield from self.result.items()
        for k, v in super().items():
            if k != "result":
                yield k, v

    def __getattr__(self, name: str) -> Any:
        # the protocol's fields read as the run's own (run.methods, run.task)
        if name == "result":
            raise AttributeError(name)
        return getattr(self.result, name)


def _check_arguments(task: str, protocol: str, methods, markers) -> None:
    if task not in TASKS:
        raise ValueError(f"unknown task '{task}' (expected {', '.join(TASKS)})")
    if protocol not in PROTOCOLS:
        raise ValueError(f"unknown protocol '{protocol}' (expected {', '.join(PROTOCOLS)})")
    if task != "fill" and methods:
        raise ValueError('methods=... applies to task="fill" only')
    if markers and not (task == "fill" and protocol == "paper"):
        raise ValueError('markers=... applies to task="fill" with protocol="paper" only')


def _evaluate(mm, mesh, task: str, protocol: str, methods, seed: int, markers, events: int) -> ProtocolResult:
    if task == "fill" and protocol == "paper":
        return fill_paper(mm, methods, markers=markers or PAPER_MARKERS, mesh=mesh)
    if task == "fill":
        return fill_random(mm, methods, seed=seed, events=events, mesh=mesh)
    if task == "label":
        return label_eval(mm, seed=seed, mesh=mesh)
    return denoise_eval(mm, seed=seed, mesh=mesh)


def run(
    take_path,
    task: str = "fill",
    protocol: str = "paper",
    methods: Optional[Sequence[str]] = None,
    seed: int = 0,
    out_dir="facecap-eval-out",
    *,
    markers: Optional[Sequence[str]] = None,
    events: int = RANDOM_EVENTS,
    force: bool = False,
    read_options: Optional[Dict[str, Any]] = None,
    command: Optional[str] = None,
) -> EvaluationRun:
    """Evaluate one take and write ``results.md``, ``results.json`` and the
    plots into a new folder ``out_dir`` (made in a temporary folder beside it
    and renamed; an existing folder is replaced only with ``force`` and only
    if an earlier run made it). Returns the :class:`EvaluationRun`."""
    _check_arguments(task, protocol, methods, markers)
    out = Path(out_dir)
    check_output_folder(out, force, "evaluate", inputs=[take_path])  # before the work, not after it
    take = read(take_path, **(read_options or {}))
    mm = _mm(take)
    mesh = _core.MarkerMesh.from_take(mm)
    t0 = time.perf_counter()
    result = _evaluate(mm, mesh, task, protocol, methods, seed, markers, events)
    run_time_s = time.perf_counter() - t0
    ev = EvaluationRun(
        result=result,
        run_time_s=run_time_s,
        command=command or None,
        take=dict(
            path=str(take_path),
            frames=int(mm.num_frames),
            markers=int(mm.num_markers),
            rate=float(mm.rate),
            units_read=take.units,
            mean_edge_mm=float(mesh.mean_edge_length),
        ),
        environment=environment(),
        plots_skipped=plots_unavailable(),
    )
    name = Path(str(take_path)).name
    with new_output_folder(out, force, "evaluate", inputs=[take_path]) as tmp:
        ev.plots = make_plots(
            result, tmp, list(mm.names), title=f"{name}: {task}" + (f" ({protocol})" if task == "fill" else "")
        )
        (tmp / "results.json").write_text(json.dumps(to_jsonable(ev), indent=2) + "\n")
        (tmp / "results.md").write_text(results_md(ev, name, ev.plots))
    return ev
