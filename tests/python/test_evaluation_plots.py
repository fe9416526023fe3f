# SPDX-License-Identifier: MIT
"""The evaluation's plots and percentages as a reader meets them: plain tick
labels on log axes, one look per method in every panel, legends off the data,
and percentages that never round onto 0 % or 100 %."""

import numpy as np
import pytest

import facecap_pcl as fc
from facecap_pcl import evaluation as ev


@pytest.fixture(scope="module")
def short_mm(data_dir):
    """The first 400 frames of the Eyebrows take, in mm."""
    t = fc.read(data_dir / "animface" / "EyebrowsMoCap.csv").to_units("mm")
    return fc.Take(np.array(t.positions[:400]), list(t.names), t.rate, t.units)


def tick_labels(axis):
    """The labels of an axis' major ticks inside its limits, as drawn."""
    axis.figure.canvas.draw()
    lo, hi = sorted(axis.get_view_interval())
    return [t.label1.get_text() for t in axis.get_major_ticks() if lo <= t.get_loc() <= hi]


def look(line):
    return (line.get_color(), line.get_marker(), line.get_linestyle(), line.get_linewidth())


# --------------------------------------------------------------------------- percentages


@pytest.mark.parametrize(
    "fraction, digits, shown",
    [
        (0.9997, 1, "99.97%"),  # not "100.0%"
        (0.99996, 2, "99.996%"),
        (0.0003, 1, "0.03%"),  # not "0.0%"
        (0.00004, 2, "0.004%"),
        (1 - 1e-9, 1, "> 99.9999%"),  # past three more decimals: a bound
        (1e-9, 1, "< 0.0001%"),
        (1.0, 1, "100.0%"),
        (0.0, 2, "0.00%"),
        (0.12345, 1, "12.3%"),
        (0.5, 0, "50%"),
        (0.997, 0, "99.7%"),
    ],
)
def test_fpct_never_rounds_onto_none_or_all(fraction, digits, shown):
    assert ev.fpct(fraction, digits) == shown


def test_fpct_missing_values():
    assert [ev.fpct(x) for x in (None, float("nan"), float("inf"), "x")] == ["n/a"] * 4


def test_label_table_shows_an_almost_perfect_precision_as_less_than_100():
    s = dict(
        precision_samples=9997 / 10000,
        recall_samples=1.0,
        precision_fragments=0.9996,
        recall_fragments=0.0004,
        assigned=1,
        true_fragments=1,
        wrong_merges=1,
        ghosts_assigned=0,
        output_samples_wrong=3,
        time_s=0.1,
    )
    md = ev.label_table_md(dict(labelers={"ours": s}))
    assert "| 99.97% | 100.00% | 99.96% | 0.04% |" in md
