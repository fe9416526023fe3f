# SPDX-License-Identifier: MIT
"""The named options: each enum and its names' tuple come from one C++ table,
and every option that names one takes the member or its documented name."""

import numpy as np
import pytest

import facecap_pcl as fc

NAMED = [  # (enum, names, options type, field)
    (fc.FillMethod, fc.FILL_METHODS, fc.GapFillOptions, "method"),
    (fc.DenoiseKernel, fc.DENOISE_KERNELS, fc.DenoiseOptions, "kernel"),
    (fc.FrameMethod, fc.FRAME_METHODS, fc.DenoiseOptions, "frame_method"),
    (fc.NeighborWeighting, fc.WEIGHTINGS, fc.DenoiseOptions, "weighting"),
    (fc.FrameMethod, fc.FRAME_METHODS, fc.LabelOptions, "frame_method"),
    (fc.NeighborWeighting, fc.WEIGHTINGS, fc.LabelOptions, "weighting"),
    (fc.FrameMethod, fc.FRAME_METHODS, fc.GapFillOptions, "frame_method"),
    (fc.NeighborWeighting, fc.WEIGHTINGS, fc.GapFillOptions, "weighting"),
]


@pytest.mark.parametrize("enum, names, options, field", NAMED)
def test_an_option_takes_the_member_or_its_name(enum, names, options, field):
    assert [m.upper() for m in names] == list(enum.__members__)
    for name in names:
        member = enum.__members__[name.upper()]
        assert getattr(options(**{field: member}), field) == name
        assert getattr(options(**{field: name}), field) == name
        o = options()
        setattr(o, field, member)
        assert getattr(o, field) == name


@pytest.mark.parametrize("enum, names, options, field", NAMED)
def test_a_wrong_name_fails_where_it_is_set_and_lists_the_right_ones(enum, names, options, field):
    expected = ", ".join(names[:-1]) + " or " + names[-1]
    with pytest.raises(ValueError, match=f"'no_such_name' \\(expected {expected}\\)"):
        options(**{field: "no_such_name"})
    o = options()
    before = getattr(o, field)
    with pytest.raises(ValueError):
        setattr(o, field, "no_such_name")
    assert getattr(o, field) == before  # a refused name leaves the option as it was
    with pytest.raises(TypeError):
        setattr(o, field, 3)


def test_the_fill_keeps_its_own_frames_where_none_is_named():
    o = fc.GapFillOptions(frame_method="lipman")
    o.frame_method = ""
    assert o.frame_method == ""
    with pytest.raises(ValueError):
        fc.DenoiseOptions(frame_method="")  # denoise has no method of its own to fall back on


def test_a_member_and_its_name_give_the_same_result(nose):
    take = nose.copy()
    take.positions[40:60, 3] = np.nan
    by_name = fc.fill_gaps(take, None, fc.GapFillOptions(method="pca_global")).take
    by_member = fc.fill_gaps(take, None, fc.GapFillOptions(method=fc.FillMethod.PCA_GLOBAL)).take
    np.testing.assert_array_equal(by_name.positions, by_member.positions)
    x = [1.0, np.nan, 3.0, 4.0, 8.0]
    np.testing.assert_array_equal(fc.smooth_series(x, fc.DenoiseKernel.SAVGOL, 2), fc.smooth_series(x, "savgol", 2))
    with pytest.raises(ValueError, match="not with 'butterworth'"):
        fc.smooth_series(x, fc.DenoiseKernel.BUTTERWORTH, 2)


def test_the_cli_offers_the_kernels_the_library_has():
    from facecap_pcl import cli

    sub = next(a for a in cli.build_parser()._actions if a.choices and "clean" in a.choices)
    kernel = next(a for a in sub.choices["clean"]._actions if a.dest == "kernel")
    assert tuple(kernel.choices) == fc.DENOISE_KERNELS


def test_the_deformation_stages_take_members_or_names():
    assert fc.DEFORM_STAGES == ("rigid", "quadratic", "rbf")
    o = fc.DeformOptions(stages=[fc.DeformStage.RIGID, "rbf"])
    assert o.stages == ["rigid", "rbf"]
    o.stages = (fc.DeformStage.QUADRATIC,)
    assert o.stages == ["quadratic"]
    with pytest.raises(ValueError, match="'warp' \\(expected rigid, quadratic or rbf\\)"):
        fc.DeformOptions(stages=["rigid", "warp"])
    with pytest.raises(TypeError):
        o.stages = [1]
    assert o.stages == ["quadratic"]
    from facecap_pcl import cli

    sub = next(a for a in cli.build_parser()._actions if a.choices and "animate" in a.choices)
    stages = next(a for a in sub.choices["animate"]._actions if a.dest == "stages")
    assert tuple(stages.choices) == fc.DEFORM_STAGES and tuple(stages.default) == fc.DEFORM_STAGES


def test_every_report_serializes_the_same_way(nose):
    import json

    take = nose.copy()
    take.positions[40:60, 3] = np.nan
    r = fc.clean(take)
    reports = [r.report, r.report.label, r.report.fill, r.report.denoise]
    for rep in reports:
        d = rep.to_dict()
        assert isinstance(d, dict) and d == json.loads(rep.to_json())
    assert r.report.fill.to_dict()["filled"] == r.report.fill.filled == 20
    assert json.loads(r.report.to_json(indent=None))["fill"]["method"] == "local"
    deform = fc.FaceModel(fc.sample_mesh_path(), nose).deform(nose[:5]).report
    d = json.loads(deform.to_json())
    assert d["frames"] == 5 and d["stages"] == list(fc.DEFORM_STAGES)
    assert [g["name"] for g in d["regions"]] == [g.name for g in deform.regions] and len(d["regions"]) > 1
