# SPDX-License-Identifier: MIT
"""facecap_pcl.evaluation and `facecap evaluate`: metrics with known answers,
the protocols' rules, peers that are missing or fail, the result records'
JSON, the old module's names, and the command end to end."""

import json
import sys
import types

import numpy as np
import pytest

import facecap_pcl as fc
from facecap_pcl import _core
from facecap_pcl import evaluation as ev
from facecap_pcl.evaluation.protocols import _fragment_identity


@pytest.fixture(scope="module")
def short_take(data_dir):
    """The first 400 frames of the Eyebrows take (cm, as in the file)."""
    t = fc.read(data_dir / "animface" / "EyebrowsMoCap.csv")
    return fc.Take(np.array(t.positions[:400]), list(t.names), t.rate, t.units)


@pytest.fixture(scope="module")
def short_csv(short_take, tmp_path_factory):
    path = tmp_path_factory.mktemp("eval") / "eyebrows400.csv"
    fc.write(short_take, path)
    return path


def smooth_signal(n=600, channels=6, seed=3):
    rng = np.random.default_rng(seed)
    x = np.cumsum(rng.normal(size=(n, channels)), axis=0)
    k = np.hanning(15)
    k /= k.sum()
    return np.stack([np.convolve(x[:, c], k, mode="same") for c in range(channels)], axis=1)


# --------------------------------------------------------------------------- metrics


def test_error_stats_of_a_fill_off_by_one_mm():
    truth = np.random.default_rng(0).normal(size=(50, 2, 3)) * 100
    est = truth + np.array([0.0, 0.6, 0.8])  # |(0, 0.6, 0.8)| = 1 mm everywhere
    s = ev.error_stats(ev.sample_errors(est, truth))
    assert s["mean"] == pytest.approx(1.0, abs=1e-12)
    assert s["std"] == pytest.approx(0.0, abs=1e-12)
    assert s["median"] == pytest.approx(1.0) and s["p95"] == pytest.approx(1.0)
    assert s["n"] == 100 and s["unfilled"] == 0 and s["coverage"] == 1.0
    est[:10, 0] = np.nan  # a method that left samples missing
    s = ev.error_stats(ev.sample_errors(est, truth))
    assert s["n"] == 100 and s["filled"] == 90 and s["unfilled"] == 10 and s["coverage"] == pytest.approx(0.9)
    s = ev.error_stats(np.array([1.0, 3.0]))
    assert (s["mean"], s["std"], s["median"]) == (2.0, 1.0, 2.0)  # population sd, as Table 1


def test_fill_paper_scores_a_method_off_by_exactly_one_mm(short_take, monkeypatch):
    """A fake fill that puts every deleted sample 1 mm off along x: mean 1, sd 0, in mm from a cm take."""
    mm = short_take.to_units("mm")
    truth = np.array(mm.positions)
    real = _core.fill_gaps

    class Result:
        pass

    def fake(take, mesh, options):
        if options.method != "off_by_one":
            return real(take, mesh, options)
        assert take.units == "mm"
        out = take.copy()
        miss = ~np.isfinite(np.array(take.positions)).all(axis=2)
        p = out.positions
        p[miss] = truth[miss] + np.array([1.0, 0.0, 0.0])
        r = Result()
        r.take = out
        return r

    real_options = _core.GapFillOptions

    def options(method):  # GapFillOptions refuses a name the build lacks
        return types.SimpleNamespace(method=method) if method == "off_by_one" else real_options(method=method)

    monkeypatch.setattr(_core, "fill_gaps", fake)
    monkeypatch.setattr(_core, "GapFillOptions", options)
    monkeypatch.setattr(_core, "FILL_METHODS", _core.FILL_METHODS + ("off_by_one",))
    res = ev.fill_paper(short_take, ["off_by_one", "linear"], markers=["Chin_L2", "Chin_R2"], first=100, last=300)
    off = res["methods"][0]
    assert off["status"] == "ok"
    assert off["stats"]["mean"] == pytest.approx(1.0, abs=1e-9)
    assert off["stats"]["std"] == pytest.approx(0.0, abs=1e-9)
    assert off["stats"]["n"] == 2 * 201
    assert all(v == pytest.approx(1.0) for v in off["error_over_frames"])
    lin = res["methods"][1]
    assert lin["status"] == "ok" and lin["stats"]["mean"] > 0.01  # linear is not exact


def test_errors_are_in_mm_whatever_the_units(short_take):
    a = ev.fill_paper(short_take, ["linear"], first=100, last=300)["methods"][0]["stats"]
    b = ev.fill_paper(short_take.to_units("mm"), ["linear"], first=100, last=300)["methods"][0]["stats"]
    assert short_take.units == "cm"
    assert a["mean"] == pytest.approx(b["mean"], rel=1e-9)
    assert a["mean"] > 0.1  # mm, not cm


@pytest.mark.parametrize("k", [5, -3, 0])
def test_lag_of_a_known_shift_is_found(k):
    ref = smooth_signal()
    est = np.empty_like(ref)
    if k > 0:
        est[k:], est[:k] = ref[:-k], ref[0]
    elif k < 0:
        est[:k], est[k:] = ref[-k:], ref[-1]
    else:
        est[:] = ref
    lag = ev.velocity_lag(ref, est, rate=60.0, max_lag_s=0.5)
    assert lag["lag_frames"] == k
    assert lag["lag_frames_fine"] == pytest.approx(k, abs=0.05)  # parabola through the peak
    assert lag["lag_ms"] == pytest.approx(1000.0 * k / 60.0, abs=1.0)
    assert lag["peak_corr"] == pytest.approx(1.0, abs=1e-9)


def test_causal_butterworth_lags_and_zero_phase_does_not():
    ref = smooth_signal(channels=3).reshape(600, 1, 3)
    causal = ev.causal_butterworth(ref, 60.0, 4.0, order=2)
    assert ev.velocity_lag(ref, causal, 60.0)["lag_frames"] >= 2
    mean = ev.global_mean_filter(ref, 3)
    assert ev.velocity_lag(ref, mean, 60.0)["lag_frames"] == 0


def test_rms_and_edge_distortion_known():
    rng = np.random.default_rng(1)
    ref = rng.normal(size=(20, 4, 3)) * 30
    edges = np.array([[0, 1], [1, 2], [2, 3], [0, 3]])
    moved = ref + np.array([3.0, 4.0, 0.0])  # a rigid shift: 5 mm error, no edge change
    assert ev.rms_error(moved, ref) == pytest.approx(5.0)
    assert ev.edge_distortion(moved, ref, edges) == pytest.approx(0.0, abs=1e-9)
    stretched = ref.copy()
    d = ref[:, 1] - ref[:, 0]
    stretched[:, 1] = ref[:, 0] + d * (1 + 2.0 / np.linalg.norm(d, axis=1, keepdims=True))  # edge 0-1 longer by 2 mm
    e = ev.edge_lengths(stretched, edges) - ev.edge_lengths(ref, edges)
    assert e[:, 0] == pytest.approx(np.full(20, 2.0))


def test_gap_runs_and_bins():
    assert ev.gap_runs(np.array([0, 1, 1, 0, 1, 0, 0, 1], bool)) == [(1, 2), (4, 4), (7, 7)]
    assert ev.gap_runs(np.zeros(5, bool)) == []
    assert ev.gap_bin(0.1) == 0 and ev.gap_bin(0.49) == 0 and ev.gap_bin(0.5) == 1
    assert ev.gap_bin(2.999) == 3 and ev.gap_bin(3.0) == 4 and ev.gap_bin(5.0) == 4
    assert ev.gap_bin(0.05) is None and ev.gap_bin(5.5) is None


# --------------------------------------------------------------------------- protocols


def test_random_gaps_follow_the_rules(short_take):
    mask, events = ev.random_gaps(short_take, np.random.default_rng(7), events=25)
    again, _ = ev.random_gaps(short_take, np.random.default_rng(7), events=25)
    assert np.array_equal(mask, again)  # seeded
    assert len(events) == 25
    assert not mask[0].any() and not mask[-1].any()
    sep = int(round(ev.RANDOM_SEPARATION_S * short_take.rate))
    for e in events:
        assert 1 <= len(e["markers"]) <= 4
        assert 0.1 - 1e-9 <= e["length_s"] <= 5.0 + 1e-9
        for name in e["markers"]:
            assert mask[e["first"] : e["last"] + 1, short_take.marker_index(name)].all()
    for m in range(short_take.num_markers):
        runs = ev.gap_runs(mask[:, m])
        for (a0, b0), (a1, b1) in zip(runs, runs[1:]):
            assert a1 - b0 > sep  # gaps of one marker never merge
    n_gap_samples = sum(len(e["markers"]) * (e["last"] - e["first"] + 1) for e in events)
    assert n_gap_samples == mask.sum()


def test_fill_random_reports_bins_and_boundary(short_take):
    res = ev.fill_random(short_take, ["local", "linear"], seed=2, events=12)
    assert res["deleted_samples"] > 0
    for r in res["methods"]:
        assert r["status"] == "ok"
        assert set(r["bins"]) == {ev.bin_label(b) for b in ev.GAP_BINS_S}
        n_binned = sum(b["n"] for b in r["bins"].values())
        assert n_binned == r["stats"]["n"] == res["deleted_samples"]
        assert r["boundary"]["n"] + r["interior"]["n"] == r["stats"]["n"]
        assert len(r["per_gap_mean"]) == len(res["gaps"])
    json.dumps(ev.to_jsonable(res))  # plain JSON


def test_naive_labeler_uses_the_last_known_position():
    n = 40
    t = np.arange(n, dtype=float)
    pos = np.zeros((n, 3, 3))
    pos[:, 0] = np.c_[t, np.zeros(n), np.zeros(n)]
    pos[:, 1] = np.c_[t, np.full(n, 30.0), np.zeros(n)]
    pos[:, 2] = np.c_[t, np.full(n, 60.0), np.zeros(n)]
    labeled = pos.copy()
    labeled[20:, 1] = np.nan  # marker B lost from frame 20 ...
    unl = np.full((n, 2, 3), np.nan)
    unl[22:, 0] = pos[22:, 1]  # ... and back as fragment *1 from frame 22
    unl[5:15, 1] = pos[5:15, 0] + np.array([0.0, 0.0, 40.0])  # a ghost far from everything
    take = fc.Take(labeled, ["A", "B", "C"], 60.0, "mm", unl, ["*1", "*2"], 0)
    assign, out = ev.naive_label(take, threshold=10.0)
    assert assign == {"*1": "B"}
    assert np.allclose(out[22:, 1], pos[22:, 1]) and np.isnan(out[20:22, 1]).all()
    ident = _fragment_identity(take, pos)
    sc = ev.score_labeling(assign, ident, ["A", "B", "C"], out, pos)
    assert sc["precision_samples"] == 1.0 and sc["recall_samples"] == 1.0
    assert sc["true_fragments"] == 1 and sc["ghosts"] == 1 and sc["wrong_merges"] == 0
    # a wrong assignment is a wrong merge, and a ghost assigned counts as one too
    bad = ev.score_labeling({"*1": "C", "*2": "A"}, ident, ["A", "B", "C"], out, pos)
    assert bad["wrong_merges"] == 2 and bad["ghosts_assigned"] == 1
    assert bad["precision_samples"] == 0.0 and bad["recall_fragments"] == 0.0


def test_label_eval_counts_the_swap(short_take):
    res = ev.label_eval(short_take, seed=4)
    sw = res["swap"]
    assert sw and sw["last"] - sw["first"] + 1 == int(round(ev.SWAP_S * short_take.rate))
    naive, ours = res["labelers"]["naive"], res["labelers"]["ours"]
    # the naive labeler cannot undo a swap: its swapped samples stay wrong in the output
    assert naive["swap_samples_right"] < naive["swap_samples_present"]
    assert naive["output_samples_wrong"] >= naive["swap_samples_present"] - naive["swap_samples_right"]
    for s in (naive, ours):
        assert 0.0 <= s["precision_samples"] <= 1.0 and 0.0 <= s["recall_samples"] <= 1.0


def test_denoise_eval_variants(short_take):
    res = ev.denoise_eval(short_take, seed=0)
    rows = {v["variant"]: v for v in res["variants"]}
    assert set(rows) >= {
        "noisy input",
        "ours",
        "paper-exact",
        "butterworth_global",
        "global mean (numpy)",
        "causal butterworth (scipy)",
    }
    assert all(v["status"] == "ok" for v in rows.values())
    assert rows["ours"]["rms_mm"] < rows["noisy input"]["rms_mm"]
    assert rows["causal butterworth (scipy)"]["lag_frames"] > rows["butterworth_global"]["lag_frames"]
    assert res["cutoff_hz"] > 0


# --------------------------------------------------------------------------- methods and peers


def test_unknown_library_method_is_a_row_not_a_crash(short_take):
    res = ev.fill_paper(short_take, ["local", "no_such_method"], first=100, last=200)
    row = res["methods"][1]
    assert row["status"] == "unavailable"
    assert "not a fill method of this build" in row["message"] and "local_neutral" in row["message"]
    assert res["methods"][0]["status"] == "ok"


def test_the_fill_methods_are_listed_once_and_the_cli_offers_them_all(short_take):
    assert fc.FILL_METHODS[0] == "local" and len(set(fc.FILL_METHODS)) == len(fc.FILL_METHODS)
    damaged = short_take.copy()
    damaged.positions[40:50, 3] = np.nan
    for m in fc.FILL_METHODS:  # each name is one the library fills with
        assert fc.fill_gaps(damaged, None, fc.GapFillOptions(method=m)).report.method == m
    expected = ", ".join(fc.FILL_METHODS[:-1]) + " or " + fc.FILL_METHODS[-1]
    with pytest.raises(ValueError, match=f"expected {expected}"):
        fc.fill_gaps(damaged, None, fc.GapFillOptions(method="no_such_method"))
    from facecap_pcl import cli

    sub = next(a for a in cli.build_parser()._actions if a.choices and "clean" in a.choices)
    fill = next(a for a in sub.choices["clean"]._actions if a.dest == "fill_method")
    assert tuple(fill.choices) == fc.FILL_METHODS


def test_missing_peers_are_reported_unavailable(short_take, monkeypatch):
    monkeypatch.setitem(sys.modules, "gapfill", None)  # import gapfill -> ImportError
    monkeypatch.setitem(sys.modules, "kineticstoolkit", None)
    res = ev.fill_paper(short_take, ["local", "peers"], first=100, last=200)
    rows = {r["method"]: r for r in res["methods"]}
    assert set(ev.PEER_FILL_METHODS) <= set(rows)
    for m in ev.PEER_FILL_METHODS:
        assert rows[m]["status"] == "unavailable", rows[m]
        assert "not available" in rows[m]["message"]
    assert rows["local"]["status"] == "ok"
    md = ev.fill_table_md(res)
    assert "gapfill not available" in md and "kineticstoolkit not available" in md
    assert "not available" in ev.peer_versions()["gapfill"]


def test_a_peer_that_raises_is_an_error_row(short_take, monkeypatch):
    fake = types.ModuleType("gapfill")

    def broken(*a, **k):
        raise RuntimeError("boom inside the peer")

    fake.fill_marker_gap_interp = fake.fill_marker_gap_pattern = fake.fill_marker_gap_rbt = broken
    monkeypatch.setitem(sys.modules, "gapfill", fake)
    res = ev.fill_paper(short_take, ["gapfill.spline", "gapfill.rigid"], first=100, last=200)
    for r in res["methods"]:
        assert r["status"] == "error" and "boom inside the peer" in r["message"]
    assert "ERROR: RuntimeError: boom inside the peer" in ev.fill_table_md(res)


# --------------------------------------------------------------------------- result records

BASE_KEYS = ["method", "kind", "status", "message", "time_s"]


def _round_trip(record):
    """The record rebuilt from its to_dict() (arrays passed again) and that copy's to_dict()."""
    import dataclasses

    d = record.to_dict()
    init = {f.name for f in dataclasses.fields(record) if f.init}
    arrays = {f.name: getattr(record, f.name) for f in dataclasses.fields(record) if f.metadata.get("array")}
    nested = {"methods": ev.MethodScore, "variants": ev.DenoiseVariant}
    kwargs = {k: ([nested[k](**x) for x in v] if k in nested else v) for k, v in d.items() if k in init}
    return d, type(record)(**kwargs, **arrays).to_dict()


# The JSON keys of the paper and random protocols' records, in the order the dicts had them.
PAPER_KEYS = (
    "task protocol markers first last clipped asked_frames frames rate deleted_samples take_frames methods"
).split()
RANDOM_KEYS = (
    "task protocol seed events n_events rate take_frames gaps deleted_samples max_simultaneous "
    "mean_simultaneous bins boundary_markers rules methods"
).split()


def test_paper_record_writes_the_keys_it_wrote_as_a_dict(short_take):
    res = ev.fill_paper(short_take, ["linear", "no_such_method"], first=100, last=300)
    assert isinstance(res, ev.PaperFillEvaluation) and isinstance(res.methods[0], ev.MethodScore)
    d, again = _round_trip(res)
    assert d == again
    assert list(d) == PAPER_KEYS
    assert list(d["methods"][0]) == BASE_KEYS + ["stats", "per_marker", "error_over_frames"]
    assert list(d["methods"][1]) == BASE_KEYS  # unavailable: no scores
    # the raw errors are an attribute, never JSON
    assert res.methods[0].errors.shape == (res.deleted_samples,)
    assert "errors" not in d["methods"][0] and "errors" not in res.methods[0]
    # read as the dict it was
    assert res["methods"][0]["stats"] is res.methods[0].stats and res.get("nope", 7) == 7
    with pytest.raises(KeyError):
        res.methods[1]["stats"]


def test_random_record_keeps_its_arrays_out_of_the_json(short_take):
    res = ev.fill_random(short_take, ["linear"], seed=2, events=6)
    d, again = _round_trip(res)
    assert d == again
    assert list(d) == RANDOM_KEYS
    assert list(d["methods"][0]) == BASE_KEYS + ["stats", "bins", "boundary", "interior", "per_gap_mean"]
    assert res.sample_bin.shape == res.sample_boundary.shape == res.methods[0].errors.shape
    assert json.loads(json.dumps(ev.to_jsonable(res))) == ev.to_jsonable(d)


def test_denoise_and_label_records_round_trip(short_take):
    den = ev.denoise_eval(short_take, seed=1)
    d, again = _round_trip(den)
    assert d == again and "clean" not in d and "noisy" not in d
    assert list(d["variants"][1]) == [
        "variant",
        "description",
        "status",
        "message",
        "rms_mm",
        "edge_distortion_mm",
        "time_s",
        "lag_frames",
        "lag_frames_fine",
        "lag_ms",
        "peak_corr",
    ]
    failed = ev.DenoiseVariant(variant="x", description="y", status="error", message="boom", time_s=0.5)
    assert list(failed.to_dict()) == ["variant", "description", "status", "message", "time_s"]
    lab = ev.label_eval(short_take, seed=1)
    d, again = _round_trip(lab)
    assert d == again
    assert list(d) == ["task", "seed", "swap", "threshold_mm", "rate", "take_frames", "labelers", "fragments"]


def test_run_fill_is_a_record_with_the_positions_as_an_attribute(short_take):
    damaged = fc.simulate.cut_gaps(short_take.to_units("mm"), ["Chin_L2"], 100, 120)
    rec = ev.run_fill("linear", damaged, fc.MarkerMesh.from_take(damaged))
    assert isinstance(rec, ev.FillRun) and rec.status == "ok"
    assert list(rec.to_dict()) == BASE_KEYS and rec.positions.shape == np.asarray(damaged.positions).shape


def test_the_old_module_keeps_every_name():
    from facecap_pcl import evaluate as old

    assert all(getattr(old, n) is getattr(ev, n) for n in ev.__all__)
    for name in ("md_table", "fill_paper", "to_jsonable", "OURS_FILL", "random_gaps", "run", "summary_lines"):
        assert name in ev.__all__
    assert old._core is _core and old._fragment_identity is _fragment_identity


def test_md_table_escapes_cells_unless_told_not_to():
    assert ev.md_table(["a", "b"], [["x|y", "1\n2"]]) == "| a | b |\n| --- | --- |\n| x\\|y | 1 2 |"
    assert ev.md_table(["a"], [["x|y"]], escape=False) == "| a |\n| --- |\n| x|y |"
    assert ev.fmt(float("nan")) == "n/a" and ev.fmt(None, missing="—") == "—" and ev.fmt(1.234, 1) == "1.2"


# --------------------------------------------------------------------------- the command


def has_matplotlib():
    try:
        import matplotlib  # noqa: F401

        return True
    except ImportError:
        return False


def check_plots(out, result, name):
    if has_matplotlib():
        assert result["plots"] == [name]
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    else:
        assert "matplotlib" in result["plots_skipped"]


def test_cli_fill_paper_end_to_end(short_csv, tmp_path, run_cli):
    r = run_cli(
        "evaluate",
        short_csv,
        "--task",
        "fill",
        "--protocol",
        "paper",
        "--methods",
        "local",
        "linear",
        "gapfill.spline",
        "--out",
        "ev1",
        cwd=tmp_path,
    )
    assert r.returncode == 0, r.stderr
    out = tmp_path / "ev1"
    md = (out / "results.md").read_text()
    assert (
        "| method | kind | mean, unfilled = 50 mm (mm) | mean of filled (mm) | std (mm) | median (mm) | p95 (mm) |"
        in md
    )
    assert "`local`" in md and "`linear`" in md and "`gapfill.spline`" in md
    assert "clipped" in md  # 400 frames: the protocol's 200..700 is cut to the take
    res = json.loads((out / "results.json").read_text())
    assert [m["method"] for m in res["methods"]] == ["local", "linear", "gapfill.spline"]
    local = res["methods"][0]
    assert local["status"] == "ok" and local["stats"]["n"] == 2 * (398 - 200 + 1)
    assert 0 < local["stats"]["mean"] < 10 and local["stats"]["p95"] >= local["stats"]["median"]
    check_plots(out, res, "fill_paper_error_over_frames.png")
    assert "local" in r.stdout
    # an existing folder is not replaced without --force
    again = run_cli("evaluate", short_csv, "--methods", "linear", "--out", "ev1", cwd=tmp_path)
    assert again.returncode == 2 and "--force" in again.stderr
    again = run_cli("evaluate", short_csv, "--methods", "linear", "--out", "ev1", "--force", cwd=tmp_path)
    assert again.returncode == 0, again.stderr
    assert [m["method"] for m in json.loads((out / "results.json").read_text())["methods"]] == ["linear"]
    # ... and a folder it did not make is never replaced
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "keep.txt").write_text("x")
    r = run_cli("evaluate", short_csv, "--methods", "linear", "--out", "mine", "--force", cwd=tmp_path)
    assert r.returncode == 2 and (tmp_path / "mine" / "keep.txt").exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".ev1-") or p.name.startswith(".mine-")]


def test_cli_label_end_to_end(short_csv, tmp_path, run_cli):
    r = run_cli("evaluate", short_csv, "--task", "label", "--seed", "1", "--out", "lab", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    out = tmp_path / "lab"
    md = (out / "results.md").read_text()
    assert "| labeler | precision (samples) | recall (samples) |" in md and "| naive |" in md
    res = json.loads((out / "results.json").read_text())
    assert set(res["labelers"]) == {"ours", "naive"}
    assert res["swap"] is not None and len(res["fragments"]) > 0
    check_plots(out, res, "label_timeline.png")


def test_cli_random_and_denoise_end_to_end(short_csv, tmp_path, run_cli):
    r = run_cli(
        "evaluate",
        short_csv,
        "--protocol",
        "random",
        "--events",
        "6",
        "--seed",
        "3",
        "--methods",
        "local",
        "spline",
        "--out",
        "rnd",
        cwd=tmp_path,
    )
    assert r.returncode == 0, r.stderr
    res = json.loads((tmp_path / "rnd" / "results.json").read_text())
    assert res["protocol"] == "random" and res["n_events"] == 6 and res["seed"] == 3
    assert "0.1-0.5 s (mm)" in (tmp_path / "rnd" / "results.md").read_text()
    check_plots(tmp_path / "rnd", res, "fill_random_error_vs_gap_length.png")
    r = run_cli("evaluate", short_csv, "--task", "denoise", "--out", "den", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    res = json.loads((tmp_path / "den" / "results.json").read_text())
    assert {v["variant"] for v in res["variants"]} >= {"ours", "causal butterworth (scipy)"}
    check_plots(tmp_path / "den", res, "denoise_lag.png")


def test_cli_rejects_bad_combinations(short_csv, tmp_path, run_cli):
    r = run_cli("evaluate", short_csv, "--task", "label", "--methods", "local", "--out", "x", cwd=tmp_path)
    assert r.returncode == 2 and "--methods" in r.stderr
    r = run_cli("evaluate", short_csv, "--markers", "Chin_L2", "NoSuchMarker", "--out", "y", cwd=tmp_path)
    assert r.returncode == 2
    assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()


def _paper_result(first, means):
    """A fill_paper-shaped result: the paper's cut at `first`, one mean error per method."""
    return dict(
        first=first,
        frames=501,
        markers=["Chin_L2", "Chin_R2"],
        methods=[dict(method=m, status="ok", stats=dict(mean=v)) for m, v in means.items()],
    )


def _tool(name):
    """tools/<name>.py as a module (the tools import their neighbours, such as _docgen)."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "tools" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    sys.path.insert(0, str(path.parent))
    try:
        spec.loader.exec_module(mod)
    finally:
        sys.path.remove(str(path.parent))
    return mod


def test_the_moved_paper_windows_are_averaged_per_take_and_counted_per_window():
    peers = _tool("eval_peers")
    windows = {
        "Jaw": [_paper_result(100, {"local": 1.0, "rigid": 2.0}), _paper_result(150, {"local": 3.0, "rigid": 2.0})],
        "Nose": [_paper_result(100, {"local": 0.5, "rigid": 1.5})],
    }
    text, s = peers.section_paper_windows(windows, ["local", "rigid"])
    assert s["summary"]["local"] == pytest.approx((2.0 + 0.5) / 2)
    assert s["summary"]["rigid"] == pytest.approx((2.0 + 1.5) / 2)
    assert s["lowest"] == {"local": 2, "rigid": 1}
    assert s["windows"] == 3 and s["best_other"] == "rigid"
    assert "started at frames 100, 150" in text and "lowest in 2 of 3 windows" in text


def test_output_digest_tells_outputs_apart_by_bytes_dtype_and_shape():
    od = _tool("output_digest")
    a = np.arange(6.0).reshape(2, 3)
    assert od.digest(a) == od.digest(a.copy())
    b = a.copy()
    b[1, 2] = np.nextafter(b[1, 2], np.inf)  # one bit
    assert od.digest(b) != od.digest(a)
    assert od.digest(a.reshape(3, 2)) != od.digest(a)
    assert od.digest(a.astype(np.float32)) != od.digest(a)
    assert od.differences({"x": "1", "y": "2"}, {"x": "1", "y": "3", "z": "4"}) == ["y", "z"]
    assert od.differences({"x": "1"}, {"x": "1"}) == []


# --------------------------------------------------------------------------- fill confidence


def test_fill_confidence_matches_every_cut_gap_and_scores_it(data_dir):
    """On the Jaw take: each cut gap is matched to its FilledGap, its actual
    RMS error is the fill's, and the rank correlation and coverage are those
    of the per-gap numbers and in a sane range (the bound is calibrated on
    other seeds to cover about 90%)."""
    from scipy.stats import spearmanr

    take = fc.read(data_dir / "animface" / "JawMoCap.csv")
    res = ev.fill_confidence(take, seeds=(7,), events=30)
    assert res.unmatched == 0 and res.gaps == res.expected.size == res.actual.size == res.bound.size > 30
    assert np.all(res.expected > 0) and np.all(res.bound > res.expected) and np.all(res.actual > 0)
    assert res.spearman == pytest.approx(spearmanr(res.expected, res.actual).statistic)
    assert res.coverage == pytest.approx(np.mean(res.actual <= res.bound))
    assert 0.4 < res.spearman <= 1.0
    assert 0.7 <= res.coverage <= 1.0
    assert 0.3 < res.median_ratio < 1.5
    # One gap's actual error, computed here from the fill and the take.
    mm = take.to_units("mm")
    mask, _ = ev.protocols._random_mask(mm, 7, 30, {})
    damaged = mm.copy()
    damaged.positions[mask] = np.nan
    filled = np.array(fc.fill_gaps(damaged, fc.MarkerMesh.from_take(mm)).take.positions)
    m = int(np.flatnonzero(mask.any(axis=0))[0])
    a, b = ev.gap_runs(mask[:, m])[0]
    first = np.linalg.norm(filled[a : b + 1, m] - np.array(mm.positions)[a : b + 1, m], axis=1)
    assert np.sqrt(np.mean(first**2)) in set(res.actual.tolist())
    json.dumps(ev.to_jsonable(res))
