# SPDX-License-Identifier: MIT
"""The batch summary: one row per take, worst first, as Markdown
(OUT/summary.md), CSV (OUT/summary.csv) and, when the takes have QA pages,
an HTML index of them (OUT/index.html)."""

from __future__ import annotations

import csv
import html
import io
import os
from pathlib import Path
from typing import List, Optional

from ..io import write_text_atomic
from .manifest import Status

COLUMNS = [
    "take",
    "status",
    "duration_s",
    "markers",
    "filled_pct",
    "expected_error",
    "joins",
    "spikes",
    "warnings",
    "error",
]
HEADINGS = {
    "take": "take",
    "status": "status",
    "duration_s": "duration s",
    "markers": "markers",
    "filled_pct": "filled %",
    "expected_error": "expected error",
    "joins": "labeling joins",
    "spikes": "spikes",
    "warnings": "warnings",
    "error": "error",
}


def _row(record: dict) -> dict:
    stats = record.get("stats") or {}
    error = stats.get("expected_error")
    return {
        "take": record["take"],
        "status": record["status"],
        "duration_s": stats.get("duration_s"),
        "markers": stats.get("markers"),
        "filled_pct": 100.0 * stats["share_filled"] if "share_filled" in stats else None,
        "expected_error": None if error is None else (error, stats.get("units", "")),
        "joins": stats.get("joins"),
        "spikes": stats.get("spikes"),
        "warnings": stats.get("warnings"),
        "error": record.get("error", ""),
        "qa": (record.get("outputs") or {}).get("qa"),
    }


def _worst_first(row: dict) -> tuple:
    """Failed takes first; then the largest expected error (those without
    one after), then the largest share filled, then the most warnings."""
    error = row["expected_error"][0] if row["expected_error"] else None
    return (
        row["status"] != Status.FAILED.value,
        error is None,
        -(error or 0.0),
        -(row["filled_pct"] or 0.0),
        -(row["warnings"] or 0),
        row["take"],
    )


def rows_of(records: List[dict]) -> List[dict]:
    return sorted((_row(r) for r in records), key=_worst_first)


def _text(row: dict, key: str) -> str:
    value = row[key]
    if value is None:
        return "n/a" if key == "expected_error" and row["status"] == Status.DONE.value else ""
    if key == "duration_s":
        return f"{value:.1f}"
    if key == "filled_pct":
        return f"{value:.2f}"
    if key == "expected_error":
        return f"{value[0]:.3g} {value[1]}".strip()
    return str(value)


def markdown(rows: List[dict]) -> str:
    failed = sum(r["status"] == Status.FAILED.value for r in rows)
    lines = [
        "# Batch summary",
        "",
        f"{len(rows)} take{'' if len(rows) == 1 else 's'}, {failed} failed; worst first "
        "(failed, then the largest expected error, share filled and warnings). The expected error is the mean "
        "over a take's filled gaps, weighted by their length, in the take's units (n/a: not in the report).",
        "",
        "| " + " | ".join(HEADINGS[c] for c in COLUMNS) + " |",
        "| " + " | ".join("---" for _ in COLUMNS) + " |",
    ]
    for row in rows:
        cells = [_text(row, c).replace("|", "\\|").replace("\n", " ") for c in COLUMNS]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def csv_text(rows: List[dict]) -> str:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(COLUMNS[:5] + ["expected_error", "expected_error_units"] + COLUMNS[6:])
    for row in rows:
        error = row["expected_error"]
        writer.writerow(
            [_text(row, c) for c in COLUMNS[:5]]
            + (["", ""] if error is None else [f"{error[0]:.6g}", error[1]])
            + [_text(row, c) for c in COLUMNS[6:]]
        )
    return buf.getvalue()


def html_index(rows: List[dict], out: Path) -> Optional[str]:
    """An HTML table linking each take's QA page; None when no take has one."""
    if not any(r["qa"] for r in rows):
        return None
    head = "".join(f"<th>{html.escape(HEADINGS[c])}</th>" for c in COLUMNS)
    body = []
    for row in rows:
        cells = []
        for c in COLUMNS:
            text = html.escape(_text(row, c))
            if c == "take" and row["qa"] and os.path.exists(row["qa"]):
                text = f'<a href="{html.escape(os.path.relpath(row["qa"], out))}">{text}</a>'
            cells.append(f"<td>{text}</td>")
        body.append(f'<tr class="{row["status"]}">' + "".join(cells) + "</tr>")
    return (
        '<!doctype html>\n<html><head><meta charset="utf-8"><title>Batch summary</title>\n'
        "<style>body{font-family:sans-serif}td,th{padding:2px 8px;text-align:left}"
        "tr.failed{background:#fdd}</style></head><body>\n<h1>Batch summary</h1>\n"
        f"<table><tr>{head}</tr>\n" + "\n".join(body) + "\n</table></body></html>\n"
    )


def _write_if_changed(path: Path, text: str) -> None:
    """A rerun that changes nothing leaves the file (and its time) as it was."""
    if path.exists() and path.read_text(encoding="utf-8") == text:
        return
    write_text_atomic(path, text)


def write_summary(records: List[dict], out: Path) -> List[str]:
    """Write the summary files of `records` (a take's last record each) into
    `out`; returns their paths."""
    rows = rows_of(records)
    files = {"summary.md": markdown(rows), "summary.csv": csv_text(rows), "index.html": html_index(rows, out)}
    written = []
    for name, text in files.items():
        if text is not None:
            _write_if_changed(out / name, text)
            written.append(str(out / name))
    return written
