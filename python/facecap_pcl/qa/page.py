# SPDX-License-Identifier: MIT
"""The QA page: the figures and tables of `data` put into the Jinja2
template, with plotly.js embedded once so that the file opens offline."""

from __future__ import annotations

import datetime as _dt
import math
from dataclasses import dataclass
from typing import Any, Dict, List, Optional

import jinja2
import numpy as np
import plotly
import plotly.io
import plotly.offline

from . import data as qd
from . import figures

# A 10-minute take's page stays under 10 MB: plotly.js is about 4.6 MB, the
# playback gets this much and the timeline and gap plots are small.
PLAYBACK_BUDGET_BYTES = 2_500_000
MAX_PLAYBACK_FRAMES = 1200
TIMELINE_BINS = 500
GAP_PLOTS = 12
TABLE_ROWS = 200


@dataclass
class PageLimits:
    """How much of a long take the page shows."""

    playback_budget_bytes: int = PLAYBACK_BUDGET_BYTES
    max_playback_frames: int = MAX_PLAYBACK_FRAMES
    timeline_bins: int = TIMELINE_BINS
    gap_plots: int = GAP_PLOTS
    table_rows: int = TABLE_ROWS


def _environment() -> jinja2.Environment:
    env = jinja2.Environment(
        loader=jinja2.PackageLoader("facecap_pcl.qa", "templates"),
        autoescape=jinja2.select_autoescape(["html", "j2"]),
        undefined=jinja2.StrictUndefined,
        trim_blocks=True,
        lstrip_blocks=True,
    )
    env.filters["num"] = format_number
    return env


def format_number(value: Any, digits: int = 3) -> str:
    """A number for a table cell; None and NaN are "n/a"."""
    if value is None:
        return qd.NOT_AVAILABLE
    if isinstance(value, (int, np.integer)):
        return f"{int(value):,}"
    value = float(value)
    if math.isnan(value):
        return qd.NOT_AVAILABLE
    return f"{value:.{digits}g}"


def _figure_html(fig: dict, div_id: str, mode_bar: bool = False) -> str:
    """A figure's div and the call that draws it (plotly.js is on the page
    once). The mode bar (zoom, camera buttons) would cover the legends of the
    small plots; drag zooms and a double click resets without it."""
    config = {"displaylogo": False, "displayModeBar": mode_bar}
    return plotly.io.to_html(fig, full_html=False, include_plotlyjs=False, div_id=div_id, config=config, validate=False)


def _margin_text(assignment: Dict[str, Any]) -> str:
    """A join's margin: n/a when the report predates margins, "none" when
    no second candidate competed (NaN, None in JSON)."""
    if "margin" not in assignment:
        return qd.NOT_AVAILABLE
    if assignment["margin"] is None:
        return "no 2nd candidate"
    return format_number(assignment["margin"])


def _flatten_options(options: Optional[Dict[str, Any]], prefix: str = "") -> List[tuple]:
    if options is None:
        return []
    rows = []
    for key, value in options.items():
        if isinstance(value, dict):
            rows += _flatten_options(value, f"{prefix}{key}.")
        else:
            rows.append((f"{prefix}{key}", "default" if value is None else str(value)))
    return rows


def _thinned_playback(source: qd.QaSource, states: np.ndarray, limits: PageLimits) -> qd.Playback:
    """The playback with as many frames as fit in its share of the page."""
    one = qd.playback_frames(source, states, 1)
    per_frame = figures.playback_frame_bytes(one, np.asarray(source.edges))
    fit = max(2, limits.playback_budget_bytes // per_frame)
    return qd.playback_frames(source, states, min(fit, limits.max_playback_frames))


def page_context(source: qd.QaSource, limits: PageLimits) -> Dict[str, Any]:
    """Everything the template fills in."""
    after = source.after
    report = source.report
    units = after.units
    states = qd.sample_states(source)
    binned, edges = qd.binned_states(states, limits.timeline_bins)
    rows = qd.gap_rows(source, states)
    playback = _thinned_playback(source, states, limits)
    counts = qd.state_counts(states)
    total = int(states.size)
    filled = counts[qd.STATE_LABELS[qd.SampleState.FILLED]] + counts[qd.STATE_LABELS[qd.SampleState.SPIKE]]
    label = report.get("label") or {}
    fill = report.get("fill") or {}
    denoise = report.get("denoise") or {}
    gap_figs = [
        _figure_html(figures.gap_figure(source, row, units), f"gap-{k}")
        for k, row in enumerate(rows[: limits.gap_plots])
    ]
    return {
        "title": source.title,
        "units": units,
        "generated": _dt.datetime.now().astimezone().strftime("%Y-%m-%d %H:%M %Z"),
        "take": {
            "frames": after.num_frames,
            "markers": after.num_markers,
            "rate": after.rate,
            "duration_s": after.num_frames / after.rate if after.rate else float("nan"),
            "fragments_before": source.before.num_unlabeled,
            "fragments_after": after.num_unlabeled,
        },
        "counts": counts,
        "total_samples": total,
        "filled_share": 100.0 * filled / max(total, 1),
        "missing_before": report.get("missing_before"),
        "missing_after": report.get("missing_after"),
        "expected_error": qd.expected_error_summary(rows),
        "worst_markers": qd.worst_markers(source, states, rows),
        "left_out": report.get("left_out") or [],
        "warnings": report.get("warnings") or [],
        "label": label,
        "fill": fill,
        "denoise": denoise,
        "margin_text": _margin_text,
        "options": _flatten_options(source.options),
        "versions": dict(source.versions, plotly=plotly.__version__),
        "gaps": rows,
        "gap_figures": gap_figs,
        "limits": limits,
        "playback": playback,
        "plotly_js": plotly.offline.get_plotlyjs(),
        "timeline_binned": after.num_frames > limits.timeline_bins,
        "bin_min_share": qd.BIN_MIN_SHARE,
        "timeline_html": _figure_html(figures.timeline_figure(after.names, binned, edges, after.rate), "timeline-plot"),
        "playback_html": _figure_html(
            figures.playback_figure(playback, np.asarray(source.edges), after.names, units),
            "playback-plot",
            mode_bar=True,
        ),
    }


def render_page(source: qd.QaSource, limits: Optional[PageLimits] = None) -> str:
    """The page's HTML text."""
    context = page_context(source, limits or PageLimits())
    return _environment().get_template("qa_page.html.j2").render(**context)
