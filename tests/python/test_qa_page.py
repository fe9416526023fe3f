# SPDX-License-Identifier: MIT
"""The QA page (facecap_pcl.qa, facecap report, facecap clean --html): what
it counts, that it stands alone, and that headless Chromium opens it without
a console error and draws its timeline, gap table and playback."""

import json
import os
import re

import numpy as np
import pytest

import facecap_pcl as fc
from facecap_pcl import longtake, qa
from facecap_pcl.qa import browser
from facecap_pcl.qa import data as qd
from facecap_pcl.qa.page import render_page

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def jaw_clean(data_dir):
    """The real AnimFace Jaw take, damaged as facecap demo damages it, and its clean."""
    take = fc.read(data_dir / "animface" / "JawMoCap.c3d").to_units("mm")
    mesh = fc.MarkerMesh.from_take(take)
    _, damaged = fc.simulate.damage_like_demo(take, np.random.default_rng(2010), mesh=mesh)
    options = fc.CleanOptions()
    return damaged, fc.clean(damaged, mesh, options), options


@pytest.fixture(scope="module")
def jaw_source(jaw_clean):
    damaged, result, options = jaw_clean
    return qa.source_from_result(result, damaged, options, title="JawMoCap")


@pytest.fixture(scope="module")
def chromium():
    """Headless Chromium from Debian's packages (tools/setup.sh installs them)."""
    if not browser.browser_available():
        if os.environ.get("CI"):
            pytest.fail(f"CI run without {browser.CHROMIUM} and {browser.CHROMEDRIVER} (tools/setup.sh installs them)")
        pytest.skip("Debian's chromium and chromium-driver are not installed (tools/setup.sh installs them)")
    with browser.chromium() as driver:
        yield driver


def test_states_count_what_the_clean_did(jaw_clean, jaw_source):
    _, result, _ = jaw_clean
    rep = result.report
    states = qd.sample_states(jaw_source)
    counts = np.bincount(states.ravel(), minlength=len(qd.SampleState))
    refilled = sum(1 for s in rep.denoise.spikes if s.refilled)
    assert counts[qd.SampleState.MISSING] == rep.missing_after
    assert counts[qd.SampleState.SPIKE] == refilled
    assert counts[qd.SampleState.FILLED] + counts[qd.SampleState.SPIKE] == rep.fill.filled + refilled
    assert counts[qd.SampleState.LABELED] > 0 and counts[qd.SampleState.FILTERED] > 0


def test_a_bin_shows_its_worst_state():
    states = np.zeros((10, 2), dtype=np.uint8)
    states[3, 0] = qd.SampleState.FILLED
    states[4, 0] = qd.SampleState.MISSING
    states[7, 1] = qd.SampleState.LABELED
    binned, edges = qd.binned_states(states, 2)
    assert edges.tolist() == [0, 5, 10]
    assert binned.tolist() == [[qd.SampleState.MISSING, qd.SampleState.CAPTURED], [0, qd.SampleState.LABELED]]


def test_a_bin_shows_a_state_only_if_it_holds_its_share_but_any_missing_sample():
    states = np.full((1000, 3), qd.SampleState.FILTERED, dtype=np.uint8)
    states[500, 0] = qd.SampleState.SPIKE  # 1 of the bin's 1000 frames: under 1%
    states[100:120, 1] = qd.SampleState.FILLED  # 2%
    states[900, 2] = qd.SampleState.MISSING
    binned, _ = qd.binned_states(states, 1, min_share=0.01)
    assert binned[:, 0].tolist() == [qd.SampleState.FILTERED, qd.SampleState.FILLED, qd.SampleState.MISSING]


def test_gaps_without_error_estimates_come_from_the_flags_longest_first(jaw_clean, jaw_source):
    _, result, _ = jaw_clean
    report = dict(jaw_source.report, fill={k: v for k, v in jaw_source.report["fill"].items() if k != "gaps"})
    source = qd.QaSource(jaw_source.before, jaw_source.after, jaw_source.edges, report)
    rows = qd.gap_rows(source, qd.sample_states(source))
    assert sum(r.length for r in rows) == result.report.fill.filled
    assert [r.length for r in rows] == sorted((r.length for r in rows), reverse=True)
    assert all(r.expected_error is None for r in rows) and qd.expected_error_summary(rows) is None
    page = render_page(source)
    assert "expected error is n/a" in page


def test_gaps_with_error_estimates_are_sorted_by_them(jaw_source):
    # The form of report.fill.gaps (FilledGap): marker, first, length, expected_error, error_bound90, ...
    gaps = [
        dict(marker="Chin", first=10, length=20, expected_error=0.5, error_bound90=0.9, estimators=["a"], weights=[1]),
        dict(marker=1, first=40, length=5, expected_error=2.0, error_bound90=3.5, estimators=[], weights=[]),
    ]
    names = jaw_source.after.names
    gaps[0]["marker"] = names[0]
    report = dict(jaw_source.report, fill=dict(jaw_source.report["fill"], gaps=gaps))
    source = qd.QaSource(jaw_source.before, jaw_source.after, jaw_source.edges, report)
    rows = qd.gap_rows(source, qd.sample_states(source))
    assert [(r.marker, r.expected_error) for r in rows] == [(names[1], 2.0), (names[0], 0.5)]
    summary = qd.expected_error_summary(rows)
    assert summary["rms"] == pytest.approx(np.sqrt((20 * 0.25 + 5 * 4.0) / 25))
    assert summary["worst_bound90"] == 3.5
    page = render_page(source)
    assert "90% error bound" in page  # the band of the gap plots


def test_a_join_margin_is_na_in_an_older_report_and_none_without_a_second_candidate():
    from facecap_pcl.qa.page import _margin_text

    assert _margin_text({"mean_distance": 1.0}) == "n/a"
    assert _margin_text({"margin": None}) == "no 2nd candidate"
    assert _margin_text({"margin": 2.5}) == "2.5"


def test_the_page_stands_alone_and_says_what_it_thinned(jaw_source, tmp_path):
    path = tmp_path / "jaw.html"
    limits = qa.PageLimits(max_playback_frames=50)
    fc.write_qa_page(jaw_source, path, limits=limits)
    text = path.read_text(encoding="utf-8")
    assert not re.search(r"<script[^>]+src=", text) and "cdn" not in text.lower().split("</head>")[0][-2000:]
    assert text.count("plotly.js v") <= 2  # one bundle (its banner names the version once or twice)
    step = -(-jaw_source.after.num_frames // 50)
    assert f"every {step}th frame" in text
    assert 'id="gap-table"' in text and 'id="timeline-plot"' in text and 'id="playback-plot"' in text
    with pytest.raises(OSError, match="exists"):
        fc.write_qa_page(jaw_source, path)


@pytest.fixture(scope="module")
def long_page(tmp_path_factory):
    """The page of a 1-minute take of 100 markers (tools/make_long_take.py's,
    fragments included), cleaned with the fast preset. The 1-hour take's
    page is timed by tools/bench_qa_page.py; this one is thinned and binned
    the same way (a page's size does not grow with the take)."""
    _, damaged = longtake.long_take(1.0, 100, 1, True)
    result = fc.clean(damaged, options=fc.CleanOptions.fast())
    path = tmp_path_factory.mktemp("long") / "long.html"
    fc.write_qa_page(result, path, before=damaged, limits=qa.PageLimits(gap_plots=4))
    return path


def test_a_long_take_page_keeps_its_size(long_page):
    assert long_page.stat().st_size < 10_000_000
    text = long_page.read_text(encoding="utf-8")
    assert "Thinned:" in text and "per column" in text and "ForeHead_M" in text


def test_cli_clean_html_and_report_write_the_page(jaw_clean, tmp_path, run_cli):
    damaged, _, _ = jaw_clean
    src = tmp_path / "jaw_damaged.c3d"
    fc.write(damaged, src)
    out, rep, page = tmp_path / "jaw_clean.c3d", tmp_path / "r.json", tmp_path / "clean.html"
    r = run_cli("clean", src, "-o", out, "--report", rep, "--html", page, "-q")
    assert r.returncode == 0, r.stderr
    report = json.loads(rep.read_text())
    assert report["options"]["fill_options"]["method"] and report["versions"]["facecap_pcl"] == fc.__version__
    assert page.stat().st_size > 1_000_000
    r = run_cli("report", rep, "-o", tmp_path / "again.html")
    assert r.returncode == 0, r.stderr
    again = (tmp_path / "again.html").read_text(encoding="utf-8")
    assert "jaw_damaged.c3d" in again and "Options of the clean</summary>" in again
    r = run_cli("report", rep, "-o", tmp_path / "again.html")
    assert r.returncode == 2 and "exists" in r.stderr and "--force" in r.stderr
    r = run_cli("report", out, "-o", tmp_path / "x.html")
    assert r.returncode == 2 and str(out) in r.stderr and "not a JSON report" in r.stderr
    r = run_cli("report", rep, "-o", src)
    assert r.returncode == 2 and "refusing to write" in r.stderr
    out.unlink()
    r = run_cli("report", rep, "-o", tmp_path / "y.html")
    assert r.returncode == 2 and "jaw_clean.c3d" in r.stderr and "does not exist" in r.stderr


def test_chromium_opens_the_page_of_a_real_take(jaw_source, chromium, tmp_path):
    page = tmp_path / "jaw.html"
    fc.write_qa_page(jaw_source, page)
    shot = tmp_path / "jaw.png"
    check = browser.check_page(page, shot, chromium)
    assert check.console_errors == []
    assert check.missing_elements == []
    assert shot.read_bytes()[:8] == PNG_SIGNATURE and shot.stat().st_size > 50_000


def test_chromium_check_fails_on_a_page_with_a_script_error(chromium, tmp_path):
    page = tmp_path / "broken.html"
    page.write_text('<html><body><table id="gap-table"></table><script>noSuchFunction()</script></body></html>')
    check = browser.check_page(page, driver=chromium, draw_timeout_s=3)
    assert not check.ok
    assert any("noSuchFunction" in e for e in check.console_errors)
    assert set(check.missing_elements) == {"timeline", "playback"}


def test_chromium_opens_the_page_of_a_long_take(long_page, chromium, tmp_path):
    check = browser.check_page(long_page, tmp_path / "long.png", chromium)
    assert check.ok, (check.console_errors, check.missing_elements)


def test_a_page_from_an_output_without_flags_says_so(jaw_source):
    from facecap_pcl.qa import _with_provenance_warning

    report = dict(jaw_source.report, output="take.trc")
    warned = _with_provenance_warning(report, jaw_source.before)  # the input: no sample carries FILLED
    assert "take.trc' keeps no per-sample flags" in warned["warnings"][-1]
    assert _with_provenance_warning(report, jaw_source.after) is report
