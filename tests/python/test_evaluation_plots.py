# SPDX-License-Identifier: MIT
"""The evaluation's plots and percentages as a reader meets them: plain tick
labels on log axes, one look per method in every panel, legends off the data,
and percentages that never round onto 0 % or 100 %."""

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

import facecap_pcl as fc
from facecap_pcl import evaluation as ev
from facecap_pcl.evaluation import report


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


# --------------------------------------------------------------------------- log axes


def test_log_ticks_are_1_2_5_per_decade_or_1_when_wide():
    assert report._log_ticks(0.15, 6.0) == [0.2, 0.5, 1.0, 2.0, 5.0]
    assert report._log_ticks(0.003, 12.0) == [0.01, 0.1, 1.0, 10.0]


def test_plain_log_axis_labels_read_as_numbers_with_units():
    fig = Figure()
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    ax.plot([0.1, 5.0], [0.004, 3.0])
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlim(0.09, 5.5)
    ax.set_ylim(0.003, 5.0)
    report._plain_log_axis(ax.xaxis, [0.1, 0.2, 0.5, 1, 2, 5], "s")
    report._plain_log_axis(ax.yaxis)
    assert tick_labels(ax.xaxis) == ["0.1 s", "0.2 s", "0.5 s", "1 s", "2 s", "5 s"]
    assert tick_labels(ax.yaxis) == ["0.01", "0.1", "1"]
    assert all(t.label1.get_text() == "" for t in ax.yaxis.get_minor_ticks())


def test_random_plot_gap_lengths_in_seconds(short_mm, tmp_path):
    res = ev.fill_random(short_mm, ["local", "linear", "spline"], seed=3, events=6)
    fig = ev.plot_fill_random([res], tmp_path / "r.png")
    (ax,) = fig.axes
    assert tick_labels(ax.xaxis) == ["0.1 s", "0.5 s", "1 s", "2 s", "3 s", "5 s"]
    assert all("10^" not in t and "$" not in t for t in tick_labels(ax.yaxis))
    assert ax.get_legend() is None and len(fig.legends) == 1  # the legend is beside the axes


# --------------------------------------------------------------------------- one look per method


def test_denoise_panels_give_a_variant_one_look_and_one_legend_entry(short_mm, tmp_path):
    res = ev.denoise_eval(short_mm, seed=0)
    fig = ev.plot_denoise(res, tmp_path / "d.png")
    lag_ax, trace_ax = fig.axes
    lag = {ln.get_label(): look(ln) for ln in lag_ax.get_lines() if not ln.get_label().startswith("_")}
    trace = {ln.get_label(): look(ln) for ln in trace_ax.get_lines() if not ln.get_label().startswith("_")}
    shared = set(lag) & set(trace)
    assert shared >= {"ours", "noisy input", "butterworth_global", "causal butterworth (scipy)"}
    for name in shared:
        assert lag[name] == trace[name], name
    assert lag_ax.get_legend() is None and trace_ax.get_legend() is None
    (legend,) = fig.legends
    labels = [t.get_text() for t in legend.get_texts()]
    assert len(labels) == len(set(labels)) and set(labels) == set(lag) | set(trace)


def test_denoise_trace_is_scaled_to_the_clean_and_filtered_traces_not_to_a_spike(short_mm, tmp_path):
    res = ev.denoise_eval(short_mm, seed=0)
    res.noisy = np.array(res.noisy)
    res.noisy[res.noisy.shape[0] // 2, 0, 1] += 1000.0  # a 1 m spike inside the 2 s shown
    trace_ax = ev.plot_denoise(res, tmp_path / "d.png").axes[1]
    (clean,) = [ln for ln in trace_ax.get_lines() if ln.get_label() == "clean"]
    (noisy,) = [ln for ln in trace_ax.get_lines() if ln.get_label() == "noisy input"]
    lo, hi = trace_ax.get_ylim()
    assert np.max(noisy.get_ydata()) > hi  # the spike runs off the panel
    assert lo <= np.min(clean.get_ydata()) and np.max(clean.get_ydata()) <= hi


def test_fill_paper_methods_have_distinct_looks_and_ours_is_on_top(short_mm, tmp_path):
    methods = ["local", "linear", "ktk.linear", "pattern", "gapfill.pattern", "rigid", "gapfill.rigid"]
    res = ev.fill_paper(short_mm, methods)
    fig = ev.plot_fill_paper(res, tmp_path / "p.png")
    (ax,) = fig.axes
    lines = {ln.get_label().split(" (")[0]: ln for ln in ax.get_lines()}
    ran = [r["method"] for r in res["methods"] if r["status"] == "ok"]
    assert set(lines) == set(ran) and len(ran) >= 4
    assert len({look(ln)[:3] for ln in lines.values()}) == len(lines)
    assert lines["local"].get_zorder() > max(ln.get_zorder() for m, ln in lines.items() if m != "local")


def test_a_method_looks_the_same_in_the_fill_figures(short_mm, tmp_path):
    methods = ["local", "linear", "spline"]
    paper = ev.plot_fill_paper(ev.fill_paper(short_mm, methods), tmp_path / "p.png")
    rnd = ev.plot_fill_random([ev.fill_random(short_mm, methods, seed=1, events=6)], tmp_path / "r.png")
    by_name = lambda fig: {ln.get_label().split(" (")[0].split(",")[0]: look(ln) for ln in fig.axes[0].get_lines()}  # noqa: E731
    a, b = by_name(paper), by_name(rnd)
    for m in methods:
        assert a[m] == b[m], m


def test_every_compared_method_and_variant_has_its_own_colour():
    fill = [report._style(m)["color"] for m in ev.ALL_FILL_METHODS]
    assert len(set(fill)) == len(fill)
    variants = [*ev.DENOISE_VARIANTS, "clean"]
    colours = [report._style(v)["color"] for v in variants]
    assert len(set(colours)) == len(colours)
