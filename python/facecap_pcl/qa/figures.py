# SPDX-License-Identifier: MIT
"""The Plotly figures of a QA page: the state timeline, a filled gap's
trajectory before and after, and the 3-D playback.

The figures are plain dicts in Plotly's figure schema, their arrays as
plotly.js typed arrays (base64 float32 or uint8): a graph_objects figure
validates every frame of a playback, which took seconds per page."""

from __future__ import annotations

import base64
import json
import math
from typing import Any, Dict, List, Optional

import numpy as np

from .data import GapRow, Playback, QaSource, SampleState, captured_trajectory

# Okabe-Ito colours (told apart with the common colour-vision deficiencies);
# plain captured samples stay pale so that what the clean did stands out.
STATE_COLOURS = {
    SampleState.CAPTURED: "#e3e3e3",
    SampleState.FILTERED: "#a6cee3",
    SampleState.LABELED: "#0072b2",
    SampleState.FILLED: "#e69f00",
    SampleState.SPIKE: "#cc79a7",
    SampleState.MISSING: "#1a1a1a",
}
STATE_SHORT = {
    SampleState.CAPTURED: "captured",
    SampleState.FILTERED: "filtered",
    SampleState.LABELED: "labeled",
    SampleState.FILLED: "filled",
    SampleState.SPIKE: "spike",
    SampleState.MISSING: "missing",
}
CAPTURED_COLOUR = "#0072b2"
FILLED_COLOUR = "#e69f00"
BEFORE_COLOUR = "#555555"
MESH_COLOUR = "#9a9a9a"

FONT = dict(family="system-ui, -apple-system, Segoe UI, Roboto, sans-serif", size=12, color="#222")
AXIS = dict(showgrid=True, gridcolor="#eee", zeroline=False, linecolor="#999", ticks="outside")

Figure = Dict[str, Any]


def typed_array(values: np.ndarray, dtype: str = "f4") -> Dict[str, str]:
    """A plotly.js typed array: the values' bytes in base64, with their
    type (and shape, for a 2-D array)."""
    a = np.ascontiguousarray(values, dtype={"f4": np.float32, "u1": np.uint8, "i4": np.int32}[dtype])
    spec = {"dtype": dtype, "bdata": base64.b64encode(a.tobytes()).decode("ascii")}
    if a.ndim == 2:
        spec["shape"] = f"{a.shape[0]}, {a.shape[1]}"
    return spec


def _layout(**extra) -> Dict[str, Any]:
    layout = dict(font=FONT, paper_bgcolor="white", plot_bgcolor="white", hoverlabel=dict(font_size=12))
    layout.update(extra)
    return layout


def _discrete_colourscale() -> list:
    n = len(SampleState)
    scale = []
    for s in SampleState:
        scale += [[s / n, STATE_COLOURS[s]], [(s + 1) / n, STATE_COLOURS[s]]]
    return scale


def timeline_figure(names: List[str], binned: np.ndarray, edges: np.ndarray, rate: float) -> Figure:
    """One row per marker, one column per bin of frames, coloured by the
    worst state in the bin; the colour bar is the legend."""
    short = np.array([STATE_SHORT[s] for s in SampleState], dtype=object)
    span = float(edges[-1] - edges[0]) / max(len(edges) - 1, 1)
    heat = dict(
        type="heatmap",
        z=typed_array(binned, "u1"),
        x=typed_array(edges[:-1], "i4"),
        y=list(names),
        text=short[binned].tolist(),
        zmin=-0.5,
        zmax=len(SampleState) - 0.5,
        colorscale=_discrete_colourscale(),
        ygap=1,
        hovertemplate="%{y}<br>frames from %{x}<br>%{text}<extra></extra>",
        colorbar=dict(
            title=dict(text="worst in bin", side="top"),
            tickvals=list(range(len(SampleState))),
            ticktext=[STATE_SHORT[s] for s in SampleState],
            len=min(1.0, 240 / max(16 * len(names), 240)),
            y=1.0,
            yanchor="top",
            thickness=14,
        ),
    )
    binning = "one frame per column" if span <= 1 else f"about {span:.3g} frames ({span / rate:.2g} s) per column"
    layout = _layout(
        height=max(280, 16 * len(names) + 110),
        margin=dict(l=10, r=10, t=30, b=50),
        title=dict(text=f"Per-marker timeline: {binning}", font=dict(size=13), x=0.01),
        xaxis=dict(AXIS, title=dict(text="frame"), showgrid=False, automargin=True),
        yaxis=dict(
            AXIS,
            autorange="reversed",
            showgrid=False,
            automargin=True,
            tickfont=dict(size=10 if len(names) > 60 else 11),
            dtick=1,
        ),
    )
    return dict(data=[heat], layout=layout)


def _window(row: GapRow, frames: int, rate: float) -> tuple:
    pad = max(row.length, int(round(0.5 * rate)), 10)
    return max(0, row.first - pad), min(frames, row.first + row.length + pad)


def _line(x, y, axis: int, **style) -> Dict[str, Any]:
    return dict(type="scatter", x=typed_array(x), y=typed_array(y), yaxis="y" if axis == 0 else f"y{axis + 1}", **style)


def gap_figure(source: QaSource, row: GapRow, units: str) -> Figure:
    """x, y and z of the gap's marker around the gap: as captured before the
    clean, after it, the filled stretch in the fill colour and, when the
    report gives it, the 90% bound around the fill."""
    after = np.asarray(source.after.positions)[:, row.marker_index]
    lo, hi = _window(row, after.shape[0], source.after.rate)
    stride = max(1, math.ceil((hi - lo) / 600))
    frames = np.arange(lo, hi, stride)
    captured = captured_trajectory(source, row.marker)
    before = None if captured is None else captured[frames]
    in_gap = (frames >= row.first) & (frames < row.first + row.length)
    traces = []
    for axis in range(3):
        shown = axis == 0
        cleaned = after[frames, axis]
        if row.error_bound90 is not None:
            gap_x, gap_y = frames[in_gap], cleaned[in_gap]
            band = dict(mode="lines", line=dict(width=0), hoverinfo="skip", legendgroup="band")
            traces.append(_line(gap_x, gap_y - row.error_bound90, axis, showlegend=False, **band))
            traces.append(
                _line(
                    gap_x,
                    gap_y + row.error_bound90,
                    axis,
                    fill="tonexty",
                    fillcolor="rgba(230,159,0,0.25)",
                    name="90% error bound",
                    showlegend=shown,
                    **band,
                )
            )
        if before is not None:
            traces.append(
                _line(
                    frames,
                    before[:, axis],
                    axis,
                    mode="markers",
                    marker=dict(size=3, color=BEFORE_COLOUR),
                    name="as captured (joined fragments too)",
                    showlegend=shown,
                    legendgroup="before",
                )
            )
        traces.append(
            _line(
                frames,
                cleaned,
                axis,
                mode="lines",
                line=dict(color=CAPTURED_COLOUR, width=1.5),
                name="after (cleaned)",
                showlegend=shown,
                legendgroup="after",
            )
        )
        traces.append(
            _line(
                frames,
                np.where(in_gap, cleaned, np.nan),
                axis,
                mode="lines",
                line=dict(color=FILLED_COLOUR, width=3),
                name="filled",
                showlegend=shown,
                legendgroup="filled",
            )
        )
    domains = ([0.7, 1.0], [0.36, 0.66], [0.0, 0.32])
    axes = {
        ("yaxis" if k == 0 else f"yaxis{k + 1}"): dict(
            AXIS, domain=domains[k], automargin=True, title=dict(text=f"{'xyz'[k]} ({units})", standoff=4)
        )
        for k in range(3)
    }
    layout = _layout(
        height=380,
        margin=dict(l=10, r=10, t=40, b=40),
        title=dict(text=_gap_title(row, units), font=dict(size=12), x=0.01),
        legend=dict(orientation="h", yanchor="bottom", y=1.02, xanchor="right", x=1.0, font=dict(size=10)),
        xaxis=dict(AXIS, anchor="y3", title=dict(text="frame")),
        **axes,
    )
    return dict(data=traces, layout=layout)


def _gap_title(row: GapRow, units: str) -> str:
    error = "" if row.expected_error is None else f", expected error {row.expected_error:.3g} {units}"
    return f"{row.marker}, frames {row.first}-{row.first + row.length - 1}{error}"


def _edge_segments(positions: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """(3 x edges, 3): each edge's two ends and a NaN that breaks the line."""
    seg = np.full((len(edges), 3, 3), np.nan, dtype=np.float32)
    if len(edges):
        seg[:, 0] = positions[edges[:, 0]]
        seg[:, 1] = positions[edges[:, 1]]
    return seg.reshape(-1, 3)


def _xyz(points: np.ndarray) -> Dict[str, Any]:
    return dict(x=typed_array(points[:, 0]), y=typed_array(points[:, 1]), z=typed_array(points[:, 2]))


def _playback_data(playback: Playback, k: int, edges: np.ndarray) -> list:
    """The three traces' coordinates at shown frame k: mesh edges, captured
    markers, filled markers (NaN where a marker is in the other set)."""
    pos = playback.positions[k]
    filled = playback.filled[k][:, None]
    return [
        _xyz(_edge_segments(pos, edges)),
        _xyz(np.where(filled, np.nan, pos)),
        _xyz(np.where(filled, pos, np.nan)),
    ]


def playback_frame_bytes(playback: Playback, edges: np.ndarray) -> int:
    """The page bytes of one playback frame, measured on the first."""
    return len(
        json.dumps(dict(name=str(int(playback.frames[-1])), traces=[0, 1, 2], data=_playback_data(playback, 0, edges)))
    )


def face_camera(positions: np.ndarray) -> Dict[str, Any]:
    """A camera that looks at the face: along the direction in which the
    markers' mean pose is thinnest (the face's normal), with the axis of the
    largest extent up (a face is taller than it is deep or, mostly, wide)."""
    mean = np.nanmean(positions, axis=0)
    mean = mean[np.isfinite(mean).all(axis=1)]
    if len(mean) < 3:
        return {}
    centred = mean - mean.mean(axis=0)
    normal = np.linalg.svd(centred, full_matrices=False)[2][-1]
    extent = np.ptp(mean, axis=0)
    up_axis = int(np.argmax(np.where(np.abs(normal) > 0.7, -1.0, extent)))
    up = np.eye(3)[up_axis]
    # Of the two sides, the one the markers bulge towards (the nose, the lips) faces the camera.
    side = 1.0 if np.mean((centred @ normal) ** 3) >= 0 else -1.0
    eye = side * normal * 2.0 + up * 0.3
    return dict(eye=_xyz_dict(eye), up=_xyz_dict(up), projection=dict(type="orthographic"))


def _xyz_dict(v: np.ndarray) -> Dict[str, float]:
    return dict(x=float(v[0]), y=float(v[1]), z=float(v[2]))


# The longest side of the playback's box at most, in Plotly's scene units.
# Its aspect "data" makes the box's volume 1, so an elongated box (a body
# take that rolls along the floor: 2.5) leaves the orthographic view, in
# which the box's size, not the eye's distance, sets the zoom; a face's box
# is about 1.4 and stays as "data" draws it.
PLAYBACK_BOX_MAX = 1.5


def _scene_box(positions: np.ndarray) -> dict:
    """The scene's aspect: the data's proportions at a volume of 1, the
    longest side no more than PLAYBACK_BOX_MAX."""
    sides = []
    for i in range(3):
        r = _axis_range(positions[..., i])
        sides.append(r[1] - r[0] if r else 1.0)
    sides = np.maximum(np.array(sides), 1e-3 * max(sides))
    sides = sides / np.cbrt(np.prod(sides))
    sides *= min(1.0, PLAYBACK_BOX_MAX / sides.max())
    return dict(aspectmode="manual", aspectratio=dict(x=float(sides[0]), y=float(sides[1]), z=float(sides[2])))


def _axis_range(values: np.ndarray) -> Optional[list]:
    finite = values[np.isfinite(values)]
    if finite.size == 0:
        return None
    lo, hi = float(finite.min()), float(finite.max())
    pad = 0.05 * max(hi - lo, 1e-6)
    return [lo - pad, hi + pad]


def _marker_trace(legend: str, state: str, size: int, colour: str, names: List[str], xyz: dict) -> dict:
    """The playback's markers of one state, named on hover."""
    return dict(
        type="scatter3d",
        mode="markers",
        marker=dict(size=size, color=colour),
        name=legend,
        text=list(names),
        hovertemplate=f"%{{text}}<extra>{state}</extra>",
        **xyz,
    )


def playback_figure(playback: Playback, edges: np.ndarray, names: List[str], units: str) -> Figure:
    """The marker mesh, scrubbable over the shown frames; captured markers
    in one colour, filled ones in another."""
    mesh, captured, filled = _playback_data(playback, 0, edges)
    data = [
        dict(
            type="scatter3d",
            mode="lines",
            line=dict(color=MESH_COLOUR, width=2),
            name="marker mesh",
            hoverinfo="skip",
            **mesh,
        ),
        _marker_trace("captured / labeled", "captured", 4, CAPTURED_COLOUR, names, captured),
        _marker_trace("filled", "filled", 5, FILLED_COLOUR, names, filled),
    ]
    names_of_frames = [str(int(f)) for f in playback.frames]
    frames = [
        dict(name=name, traces=[0, 1, 2], data=_playback_data(playback, k, edges))
        for k, name in enumerate(names_of_frames)
    ]
    jump = dict(mode="immediate", frame=dict(duration=0, redraw=True), transition=dict(duration=0))
    play = dict(mode="immediate", frame=dict(duration=60, redraw=True), transition=dict(duration=0), fromcurrent=True)
    scene_axes = {
        f"{a}axis": dict(
            range=_axis_range(playback.positions[..., i]), title=dict(text=f"{a} ({units})"), autorange=False
        )
        for i, a in enumerate("xyz")
    }
    layout = _layout(
        height=640,
        margin=dict(l=0, r=0, t=10, b=10),
        scene=dict(camera=face_camera(playback.positions), **_scene_box(playback.positions), **scene_axes),
        legend=dict(x=0.01, y=0.99, bgcolor="rgba(255,255,255,0.7)"),
        updatemenus=[
            dict(
                type="buttons",
                direction="left",
                x=0.0,
                y=0.0,
                xanchor="left",
                yanchor="top",
                pad=dict(t=40),
                buttons=[
                    dict(label="Play", method="animate", args=[None, play]),
                    dict(label="Pause", method="animate", args=[[None], jump]),
                ],
            )
        ],
        sliders=[
            dict(
                active=0,
                x=0.12,
                len=0.88,
                y=0.0,
                yanchor="top",
                pad=dict(t=30),
                currentvalue=dict(prefix="frame ", font=dict(size=12)),
                steps=[dict(method="animate", args=[[name], jump], label=name) for name in names_of_frames],
            )
        ],
    )
    return dict(data=data, layout=layout, frames=frames)
