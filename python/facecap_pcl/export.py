# SPDX-License-Identifier: MIT
"""Exports of a deformed face mesh for DCC tools: a folder of OBJs, a PC2
point cache, a glTF 2.0 binary (.glb, through pygltflib), and PNG previews
(matplotlib)."""

from __future__ import annotations

import os
import struct
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from .io import PathLike, atomic_folder, atomic_output


def _frames(result, frames: Optional[Sequence[int]]) -> np.ndarray:
    n = result.num_frames
    if frames is None:
        return np.arange(n)
    idx = np.asarray(list(frames), dtype=np.int64)
    bad = idx[(idx < 0) | (idx >= n)]
    if bad.size:
        raise ValueError(f"frame {int(bad[0])} is outside the result's {n} frames")
    return idx


def _refuse_existing(path: str, overwrite: bool) -> None:
    if os.path.exists(path) and not overwrite:
        raise FileExistsError(f"{path} exists; pass overwrite=True to replace it")


def obj_text(vertices: np.ndarray, faces: np.ndarray, header: str) -> str:
    """A triangle mesh as OBJ text (1-based faces) after a '#' header line."""
    lines = [f"# {header}"] + [f"v {x:.6g} {y:.6g} {z:.6g}" for x, y, z in np.asarray(vertices).tolist()]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in np.asarray(faces).tolist()]
    return "\n".join(lines) + "\n"


def write_obj_sequence(
    result, folder: PathLike, frames: Optional[Sequence[int]] = None, overwrite: bool = False
) -> Path:
    """One OBJ per frame (``frame_000000.obj`` ...; the number is the take's
    frame number) in `folder`. The folder is written beside its final place
    and renamed into it, so it appears complete or not at all."""
    folder = os.path.abspath(os.fspath(folder))
    _refuse_existing(folder, overwrite)
    with atomic_folder(folder) as tmp:
        for f in _frames(result, frames):
            n = result.first_frame + int(f)
            (tmp / f"frame_{n:06d}.obj").write_text(
                obj_text(
                    result.vertices[f], result.faces, f"facecap_pcl deformed mesh, frame {n}, units {result.units}"
                )
            )
    return Path(folder)


def preview_frames(result) -> list:
    """Frames worth a preview: the first, the most deformed (largest mean
    vertex displacement from the first) and two between."""
    disp = np.linalg.norm(result.vertices - result.vertices[0][None], axis=2).mean(axis=1)
    n = result.num_frames
    return sorted({0, int(np.argmax(disp)), n // 3, (2 * n) // 3})


def write_pc2(result, path: PathLike, frames: Optional[Sequence[int]] = None, overwrite: bool = False) -> Path:
    """A PC2 point cache (Blender, Maya, 3ds Max): the 12-byte signature
    ``POINTCACHE2\\0``, version 1, point count, start frame, sample rate (1 =
    every frame) and sample count, then float32 x y z per point per frame,
    little-endian. The format is this small header plus an array, so it is
    written here (no maintained Python library writes it)."""
    path = os.fspath(path)
    _refuse_existing(path, overwrite)
    idx = _frames(result, frames)
    with atomic_output(path, "wb") as fh:
        fh.write(
            struct.pack(
                "<12siiffi",
                b"POINTCACHE2\0",
                1,
                result.num_vertices,
                float(result.first_frame + (idx[0] if len(idx) else 0)),
                1.0,
                len(idx),
            )
        )
        for f in idx:
            fh.write(np.ascontiguousarray(result.vertices[f], dtype="<f4").tobytes())
    return Path(path)


def read_pc2(path: PathLike) -> np.ndarray:
    """A PC2 file's samples, frames x points x 3 (float32)."""
    with open(path, "rb") as fh:
        head = fh.read(32)
        if len(head) != 32 or head[:12] != b"POINTCACHE2\0":
            raise ValueError(f"{os.fspath(path)}: not a PC2 file")
        _, _, points, _, _, samples = struct.unpack("<12siiffi", head)
        data = np.frombuffer(fh.read(), dtype="<f4")
    if data.size != samples * points * 3:
        raise ValueError(f"{os.fspath(path)}: truncated PC2 ({data.size} floats for {samples} x {points} x 3)")
    return data.reshape(samples, points, 3)


def motion_basis(result, tolerance: float, max_components: int = 64, frames=None):
    """A low-rank model of the animation: the first frame's shape plus K
    displacement components (PCA) with per-frame weights, the smallest K
    (binary search) whose worst vertex error is within `tolerance` (take
    units), at most `max_components`. Returns (base (V, 3), components
    (K, V, 3), weights (F, K), max_error).

    The components come from the eigenvectors of the frames' Gram matrix
    (F x F), far cheaper than an SVD of the F x 3V displacements."""
    idx = _frames(result, frames)
    x = result.vertices[idx].reshape(len(idx), -1).astype(np.float64)
    base = x[0].copy()
    d = x - base
    v = result.num_vertices
    evals, evecs = np.linalg.eigh(d @ d.T)
    order = np.argsort(evals)[::-1]
    evals, evecs = np.clip(evals[order], 0.0, None), evecs[:, order]
    rank = int(np.sum(evals > evals[0] * 1e-14)) if len(evals) and evals[0] > 0 else 0
    k_max = min(max_components, rank)
    weights_all = evecs[:, :k_max] * np.sqrt(evals[:k_max])  # F x K (U S)
    comps_all = (evecs[:, :k_max].T @ d) / np.sqrt(evals[:k_max])[:, None]  # K x 3V (V^T)

    def error(k: int) -> float:
        rest = d - weights_all[:, :k] @ comps_all[:k] if k else d
        return float(np.sqrt(np.max(np.sum(rest.reshape(len(idx), -1, 3) ** 2, axis=2)))) if len(idx) else 0.0

    lo, hi = 0, k_max
    err_hi = error(hi)
    if err_hi <= tolerance:
        while lo < hi:  # smallest k within tolerance
            mid = (lo + hi) // 2
            e = error(mid)
            if e <= tolerance:
                hi, err_hi = mid, e
            else:
                lo = mid + 1
    k = hi
    return base.reshape(v, 3), comps_all[:k].reshape(k, v, 3), weights_all[:, :k], err_hi


def write_glb(
    result,
    path: PathLike,
    frames: Optional[Sequence[int]] = None,
    tolerance: Optional[float] = None,
    max_components: int = 64,
    overwrite: bool = False,
) -> dict:
    """glTF 2.0 binary with the mesh and its animation, through pygltflib.

    The animation is stored as morph targets: the principal displacement
    components of the take (`motion_basis`), with their weights animated per
    frame (LINEAR), which every glTF viewer and Blender's importer play. The
    number of targets is the smallest whose worst vertex error is within
    `tolerance` (take units; default 0.05 mm). Positions are in metres, as
    glTF requires. Returns what was stored: {"targets", "max_error" (take
    units), "frames"}.
    """
    import pygltflib as g

    path = os.fspath(path)
    _refuse_existing(path, overwrite)
    idx = _frames(result, frames)
    if tolerance is None:
        tolerance = 0.05 / {"mm": 1.0, "cm": 10.0, "m": 1000.0}.get(result.units, 1.0)
    base, comps, weights, err = motion_basis(result, tolerance, max_components, idx)
    # Targets scaled to unit max weight, for viewers that clamp weights.
    scale = np.maximum(np.abs(weights).max(axis=0), 1e-12) if weights.size else np.zeros(0)
    # glTF is in metres.
    metres = {"mm": 1e-3, "cm": 1e-2, "m": 1.0}.get(result.units, 1e-3)
    comps = comps * scale[:, None, None] * metres
    base = base * metres
    weights = weights / scale
    faces = np.asarray(result.faces, dtype=np.uint32)
    blobs, views, accessors = [], [], []

    def add(array: np.ndarray, target: Optional[int], acc_type: str, comp_type: int, minmax: bool = False) -> int:
        data = np.ascontiguousarray(array).tobytes()
        offset = sum(len(b) for b in blobs)
        blobs.append(data + b"\0" * (-len(data) % 4))
        views.append(g.BufferView(buffer=0, byteOffset=offset, byteLength=len(data), target=target))
        acc = g.Accessor(bufferView=len(views) - 1, componentType=comp_type, count=int(array.shape[0]), type=acc_type)
        if minmax:
            acc.min = np.atleast_1d(array.min(axis=0)).tolist()
            acc.max = np.atleast_1d(array.max(axis=0)).tolist()
        accessors.append(acc)
        return len(accessors) - 1

    pos = add(base.astype(np.float32), g.ARRAY_BUFFER, g.VEC3, g.FLOAT, True)
    ind = add(faces.reshape(-1), g.ELEMENT_ARRAY_BUFFER, g.SCALAR, g.UNSIGNED_INT)
    targets = [{"POSITION": add(c.astype(np.float32), g.ARRAY_BUFFER, g.VEC3, g.FLOAT, True)} for c in comps]
    prim = g.Primitive(attributes=g.Attributes(POSITION=pos), indices=ind, targets=targets or None)
    mesh = g.Mesh(
        primitives=[prim],
        weights=[0.0] * len(targets) if targets else None,
        extras={"targetNames": [f"motion_{i:02d}" for i in range(len(targets))]},
    )
    gltf = g.GLTF2(
        scene=0,
        scenes=[g.Scene(nodes=[0])],
        nodes=[g.Node(mesh=0, name="face")],
        meshes=[mesh],
        asset=g.Asset(generator="facecap_pcl", version="2.0"),
    )
    if targets and len(idx) > 1:
        times = ((idx - idx[0]) / result.rate).astype(np.float32)
        t_acc = add(times, None, g.SCALAR, g.FLOAT, True)
        w_acc = add(weights.astype(np.float32).reshape(-1), None, g.SCALAR, g.FLOAT)
        gltf.animations = [
            g.Animation(
                name="facecap",
                samplers=[g.AnimationSampler(input=t_acc, output=w_acc, interpolation="LINEAR")],
                channels=[g.AnimationChannel(sampler=0, target=g.AnimationChannelTarget(node=0, path="weights"))],
            )
        ]
    blob = b"".join(blobs)
    gltf.buffers = [g.Buffer(byteLength=len(blob))]
    gltf.bufferViews = views
    gltf.accessors = accessors
    gltf.set_binary_blob(blob)
    with atomic_output(path, "wb") as fh:
        fh.write(b"".join(gltf.save_to_bytes()))
    return {"targets": len(targets), "max_error": err, "frames": int(len(idx))}


def write_mesh_animation(
    result, path: PathLike, frames: Optional[Sequence[int]] = None, overwrite: bool = False, **kwargs
):
    """Write a deformed mesh animation, the format taken from `path`: a
    ``.pc2`` point cache, a ``.glb`` glTF binary, or else a folder of OBJs.
    Nothing existing is replaced unless `overwrite`."""
    suffix = Path(os.fspath(path)).suffix.lower()
    if suffix == ".pc2":
        return write_pc2(result, path, frames, overwrite)
    if suffix == ".glb":
        return write_glb(result, path, frames, overwrite=overwrite, **kwargs)
    if suffix in (".obj", ".gltf", ".abc", ".fbx", ".mdd"):
        raise ValueError(f"{os.fspath(path)}: write_mesh_animation writes .pc2, .glb or a folder of OBJs, not {suffix}")
    return write_obj_sequence(result, path, frames, overwrite)


def render_previews(
    result,
    path: PathLike,
    frames: Sequence[int],
    markers: Optional[np.ndarray] = None,
    title: str = "",
    overwrite: bool = False,
) -> Path:
    """One PNG with the deformed mesh at each of `frames` (front view,
    Lambert-shaded triangles drawn back to front), the markers' captured
    positions (`markers`, frames x markers x 3) over it as dots."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import PolyCollection

    path = os.fspath(path)
    _refuse_existing(path, overwrite)
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    idx = _frames(result, frames)
    faces = np.asarray(result.faces)
    fig, axes = plt.subplots(1, len(idx), figsize=(3.2 * len(idx), 4.0), squeeze=False)
    light = np.array([0.3, 0.4, 1.0]) / np.linalg.norm([0.3, 0.4, 1.0])
    for ax, f in zip(axes[0], idx):
        v = result.vertices[f].astype(np.float64)
        tri = v[faces]
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
        order = np.argsort(tri[:, :, 2].mean(axis=1))
        shade = np.clip(np.abs(n @ light), 0.15, 1.0)[order]
        colors = np.stack([0.85 * shade, 0.72 * shade, 0.62 * shade, np.ones_like(shade)], axis=1)
        ax.add_collection(PolyCollection(tri[order][:, :, :2], facecolors=colors, edgecolors="none"))
        if markers is not None:
            m = markers[f]
            ok = np.all(np.isfinite(m), axis=1)
            ax.scatter(m[ok, 0], m[ok, 1], s=6, c="tab:blue", zorder=3)
        ax.set_xlim(v[:, 0].min(), v[:, 0].max())
        ax.set_ylim(v[:, 1].min(), v[:, 1].max())
        ax.set_aspect("equal")
        ax.set_axis_off()
        ax.set_title(f"frame {result.first_frame + int(f)}", fontsize=9)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    with atomic_output(path, "wb") as fh:
        fig.savefig(fh, format="png", dpi=110)
    plt.close(fig)
    return Path(path)


__all__ = [
    "write_mesh_animation",
    "write_obj_sequence",
    "obj_text",
    "preview_frames",
    "write_pc2",
    "read_pc2",
    "write_glb",
    "motion_basis",
    "render_previews",
]
