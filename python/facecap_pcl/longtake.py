# SPDX-License-Identifier: MIT
"""Long benchmark takes built from the real AnimFace captures
(``tools/make_long_take.py``, ``facecap bench``).

- The four takes are resampled from 60 to 120 Hz (cubic spline, scipy) and
  chained, alternating forward and reversed playback, each join blended over
  0.25 s, until the duration is reached.
- Marker sets: the 41 AnimFace markers; 56 (the paper's count: 15 more at the
  midpoints of the marker mesh's longest interior edges); 200 (a dense layout:
  every edge midpoint, then triangle centroids). A new marker is the mean of
  the markers it comes from in every frame, so it moves with the face.
- Damage, as in the evaluation's simulators: random occlusions (4 per marker
  per minute, 0.1-3 s), 1 mm noise and 0.5% spikes. With --fragments each
  occlusion's reappearance becomes an unlabeled fragment (each stored as
  its own span).

"""

from __future__ import annotations

import numpy as np

from . import _core, simulate
from .face import find_data_dir
from .io import read

TAKES = ["Jaw", "Cheeks", "Eyebrows", "Nose"]
RATE = 120.0
BLEND_S = 0.25


def resampled(name: str) -> np.ndarray:
    from scipy.interpolate import CubicSpline

    take = read(find_data_dir() / "animface" / f"{name}MoCap.csv").to_units("mm")
    t = np.arange(take.num_frames) / take.rate
    t_new = np.arange(0.0, t[-1], 1.0 / RATE)
    return CubicSpline(t, take.positions, axis=0)(t_new), list(take.names)


def chain(frames: int) -> tuple:
    pieces = []
    names = None
    for name in TAKES:
        p, names = resampled(name)
        pieces.append(p)
    blend = int(BLEND_S * RATE)
    out = np.empty((frames, pieces[0].shape[1], 3))
    filled, k = 0, 0
    while filled < frames:
        piece = pieces[k % len(pieces)]
        if (k // len(pieces)) % 2 == 1:
            piece = piece[::-1]
        if filled:
            # Blend from where the chain ends to the new piece's start, then go on.
            w = (0.5 - 0.5 * np.cos(np.linspace(0, np.pi, blend)))[:, None, None]
            last = out[filled - 1]
            n = min(blend, frames - filled)
            out[filled : filled + n] = (1 - w[:n]) * last + w[:n] * piece[:n]
            filled += n
            piece = piece[blend:]
        n = min(len(piece), frames - filled)
        out[filled : filled + n] = piece[:n]
        filled += n
        k += 1
    return out, names


def densify(pos: np.ndarray, names: list, markers: int) -> tuple:
    """Add markers at marker-mesh edge midpoints (longest first), then at
    triangle centroids, up to `markers`."""
    if markers <= len(names):
        return pos[:, :markers], names[:markers]
    mesh = _core.MarkerMesh.from_take(_core.Take(pos[:1], names, RATE, "mm"))
    ref = mesh.reference
    edges = sorted(mesh.edges, key=lambda e: -np.linalg.norm(ref[e[0]] - ref[e[1]]))
    sources = [list(e) for e in edges] + [list(t) for t in np.asarray(mesh.triangles)]
    if markers - len(names) > len(sources):
        raise ValueError(f"at most {len(names) + len(sources)} markers from this mesh")
    order = [names.index(n) for n in mesh.names]
    extra = [pos[:, [order[i] for i in src]].mean(axis=1) for src in sources[: markers - len(names)]]
    new_names = names + [f"X{i:03d}" for i in range(len(extra))]
    return np.concatenate([pos, np.stack(extra, axis=1)], axis=1), new_names


def damage(pos: np.ndarray, names: list, rng: np.random.Generator, fragments: bool) -> "_core.Take":
    take = _core.Take(pos, names, RATE, "mm")
    if fragments:
        take = simulate.fragment(take, rng).take
    else:
        p = take.positions
        frames = p.shape[0]
        for m in range(p.shape[1]):
            n = rng.poisson(4.0 * frames / RATE / 60.0)
            starts = rng.integers(1, frames - 1, size=n)
            lengths = (rng.uniform(0.1, 3.0, size=n) * RATE).astype(int)
            for s, length in zip(starts, lengths):
                p[s : s + length, m] = np.nan
    noisy, _ = simulate.add_noise(take, rng, sigma_mm=1.0)
    return noisy


def long_take(minutes: float, markers: int = 41, seed: int = 0, fragments: bool = False):
    """(clean take, damaged take) of `minutes` at 120 Hz with `markers` markers."""
    frames = int(round(minutes * 60 * RATE))
    pos, names = chain(frames)
    pos, names = densify(pos, names, markers)
    clean = _core.Take(pos, names, RATE, "mm")
    return clean, damage(pos.copy(), names, np.random.default_rng(seed), fragments)
