# SPDX-License-Identifier: MIT
"""Measuring the face deformation: ground truth from the ICT-FaceKit
expression shapes (markers placed on the neutral mesh at the AnimFace
layout, animated by blending real expressions), vertex errors, and
leave-one-marker-out on captured takes."""

from __future__ import annotations

from typing import Dict, Optional, Sequence, Tuple

import numpy as np

from . import _core
from .face import FaceModel, default_regions, find_data_dir, load_mesh

#: mouthClose is a corrective shape, not an expression of its own (it pushes
#: the lower lip through the upper one); it is left out of the blends.
EXCLUDED_SHAPES = ("mouthClose",)


def load_expressions(path=None) -> Tuple[np.ndarray, Dict[str, np.ndarray]]:
    """The ICT neutral face area and its expression shapes (cm)."""
    path = path or find_data_dir() / "meshes" / "ict_face_area_expressions.npz"
    with np.load(path) as z:
        neutral = z["neutral"].astype(np.float64)
        shapes = {str(n): z[str(n)].astype(np.float64) for n in z["names"] if str(n) not in EXCLUDED_SHAPES}
    return neutral, shapes


def virtual_marker_vertices(reference_take: "_core.Take", mesh) -> Dict[str, int]:
    """The AnimFace layout on a mesh: the reference pose registered to it
    (the default correspondences, no warp) and each marker moved to the mesh
    vertex nearest its surface point. Returns marker name -> vertex index."""
    model = FaceModel(mesh, reference_take, options=_core.FaceModelOptions(warp_to_markers=False))
    verts = model.reference_vertices
    faces = np.asarray(model.faces)
    out = {}
    for name, s in zip(model.marker_names, model.surface_points):
        corners = faces[s.triangle]
        out[name] = int(corners[np.argmin(np.linalg.norm(verts[corners] - np.asarray(s.position), axis=1))])
    if len(set(out.values())) != len(out):
        raise RuntimeError("two virtual markers landed on one vertex")
    return out


def expression_weights(
    frames: int, names: Sequence[str], rate: float = 60.0, seed: int = 0, mean_events: float = 2.0
) -> np.ndarray:
    """Smooth random blend weights (frames x shapes) in [0, 1]: each shape
    rises and falls (raised-cosine bumps of 0.4-1.5 s, peaks 0.3-1.0) a few
    times; frame 0 is neutral."""
    rng = np.random.default_rng(seed)
    t = np.arange(frames) / rate
    w = np.zeros((frames, len(names)))
    for j in range(len(names)):
        for _ in range(rng.poisson(mean_events * frames / rate / 10.0) + 1):
            centre = rng.uniform(0.5, max(frames / rate - 0.5, 0.6))
            width = rng.uniform(0.4, 1.5)
            x = np.clip((t - centre) / width, -1.0, 1.0)
            w[:, j] = np.maximum(w[:, j], rng.uniform(0.3, 1.0) * 0.5 * (1.0 + np.cos(np.pi * x)))
    w[0] = 0.0
    return w


def head_motion(
    frames: int, rate: float = 60.0, seed: int = 0, degrees: float = 10.0, translation: float = 2.0
) -> Tuple[np.ndarray, np.ndarray]:
    """A smooth rigid head motion: rotations (frames x 3 x 3) up to
    `degrees` about each axis and translations (frames x 3, mesh units)."""
    rng = np.random.default_rng(seed + 1000)
    t = np.arange(frames) / rate
    ang = np.zeros((frames, 3))
    trans = np.zeros((frames, 3))
    for a in range(3):
        f1, f2 = rng.uniform(0.05, 0.4, 2)
        p1, p2 = rng.uniform(0, 2 * np.pi, 2)
        ang[:, a] = np.radians(degrees) * 0.5 * (np.sin(2 * np.pi * f1 * t + p1) + np.sin(2 * np.pi * f2 * t + p2))
        trans[:, a] = translation * 0.5 * (np.sin(2 * np.pi * f2 * t + p1) + np.sin(2 * np.pi * f1 * t + p2))
    ang -= ang[0]
    trans -= trans[0]
    rot = np.empty((frames, 3, 3))
    for f in range(frames):
        cx, cy, cz = np.cos(ang[f])
        sx, sy, sz = np.sin(ang[f])
        rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
        ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
        rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
        rot[f] = rz @ ry @ rx
    return rot, trans


def ground_truth_take(
    marker_vertices: Dict[str, int],
    frames: int = 600,
    rate: float = 60.0,
    seed: int = 0,
    with_head_motion: bool = True,
    expressions=None,
) -> Tuple["_core.Take", np.ndarray, np.ndarray]:
    """Markers on the blended ICT expressions: returns the take (cm), the
    true mesh per frame (frames x V x 3, float32) and the blend weights."""
    neutral, shapes = expressions or load_expressions()
    names = list(shapes)
    w = expression_weights(frames, names, rate, seed)
    deltas = np.stack([shapes[n] - neutral for n in names])  # E x V x 3
    truth = (neutral[None] + np.einsum("fe,evc->fvc", w, deltas)).astype(np.float64)
    if with_head_motion:
        rot, trans = head_motion(frames, rate, seed)
        centre = neutral.mean(axis=0)
        truth = np.einsum("fij,fvj->fvi", rot, truth - centre) + centre + trans[:, None, :]
    markers = list(marker_vertices)
    idx = [marker_vertices[m] for m in markers]
    take = _core.Take(truth[:, idx, :], markers, rate, "cm")
    return take, truth.astype(np.float32), w


def vertex_error_stats(
    vertices: np.ndarray, truth: np.ndarray, mask: Optional[np.ndarray] = None, scale_mm: float = 10.0
) -> dict:
    """Mean, p95 and max of the vertex error (mm) of `vertices` (frames x V
    x 3, e.g. a DeformResult's) over frames and vertices (those of `mask`,
    when given)."""
    err = np.linalg.norm(np.asarray(vertices, dtype=np.float64) - truth, axis=2) * scale_mm
    if mask is not None:
        err = err[:, mask]
    return {"mean": float(err.mean()), "p95": float(np.percentile(err, 95)), "max": float(err.max())}


def leave_one_out(
    model: FaceModel, take: "_core.Take", stages: Sequence[str], markers: Optional[Sequence[str]] = None
) -> Dict[str, np.ndarray]:
    """For each marker m: drive the mesh without m and measure, per frame,
    the distance between m's captured position and the surface point bound
    to m (take units; NaN where m is missing)."""
    out = {}
    names = list(model.marker_names)
    captured = take.positions
    for m in markers or names:
        r = model.deform(take, _core.DeformOptions(stages=tuple(stages), exclude_markers=[m], count_flipped=False))
        k = names.index(m)
        out[m] = np.linalg.norm(
            r.marker_surface[:, k, :].astype(np.float64) - captured[:, take.marker_index(m), :], axis=1
        )
    return out


def ict_setup(reference_take: "_core.Take", mesh_path=None):
    """The ICT neutral mesh and the virtual AnimFace markers on it."""
    mesh = load_mesh(mesh_path or find_data_dir() / "meshes" / "ict_face_area_neutral.obj")
    return mesh, virtual_marker_vertices(reference_take, mesh)


__all__ = [
    "load_expressions",
    "virtual_marker_vertices",
    "expression_weights",
    "head_motion",
    "ground_truth_take",
    "vertex_error_stats",
    "leave_one_out",
    "ict_setup",
    "default_regions",
]
