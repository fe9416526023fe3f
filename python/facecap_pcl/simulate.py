# SPDX-License-Identifier: MIT
"""Simulators that damage a clean take the way a far-away body setup does.

They cut occlusions into it (each reappearance becomes an unlabeled
fragment), add ghost points, swaps, noise and spikes, and return the ground
truth needed to score a cleaner. All take a numpy Generator, so runs are
reproducible from a seed.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from . import _core


@dataclass
class Fragmented:
    """A fragmented take and its ground truth."""

    take: "_core.Take"
    truth: Dict[str, Optional[str]]  # fragment name -> true marker (None for a ghost)
    samples: Dict[str, int] = field(default_factory=dict)  # fragment name -> samples


def fragment(
    take: "_core.Take",
    rng: np.random.Generator,
    gaps_per_minute: float = 4.0,
    gap_s: Tuple[float, float] = (0.1, 3.0),
    ghosts_per_minute: float = 6.0,
    ghost_s: Tuple[float, float] = (0.1, 1.0),
    ghost_distance: Tuple[float, float] = (0.7, 1.5),
    mesh: Optional["_core.MarkerMesh"] = None,
) -> Fragmented:
    """Occlusion model: random gaps (lengths uniform in ``gap_s`` seconds) fall
    on random markers; after each gap the marker comes back as a new unlabeled
    fragment (Vicon-style ``*N``). The first frame stays complete, as the
    method assumes. Ghost points (reflections) are short fragments that move
    with a random marker at ``ghost_distance`` x the mesh's mean edge length
    from the nearest true marker, so that they match nothing.
    """
    pos = take.positions.copy()
    frames, markers, _ = pos.shape
    rate = take.rate
    minutes = frames / rate / 60.0
    mesh = mesh or _core.MarkerMesh.from_take(take)
    edge = mesh.mean_edge_length
    labeled = pos.copy()
    columns: List[Tuple[int, np.ndarray]] = []  # (first frame, samples)
    names: List[str] = []
    truth: Dict[str, Optional[str]] = {}
    samples: Dict[str, int] = {}
    for m in range(markers):
        n_gaps = rng.poisson(gaps_per_minute * minutes)
        starts = np.sort(rng.integers(1, max(frames - 1, 2), size=n_gaps))
        cuts = []
        for s in starts:
            length = int(round(rng.uniform(*gap_s) * rate))
            if cuts and s <= cuts[-1][1]:
                continue  # overlaps the previous gap
            cuts.append((int(s), min(frames, int(s) + max(length, 1))))
        # segments after each gap become fragments
        if cuts:
            labeled[cuts[0][0] :, m] = np.nan
        for k, (a, b) in enumerate(cuts):
            seg_end = cuts[k + 1][0] if k + 1 < len(cuts) else frames
            if b >= seg_end:
                continue
            name = f"*{len(names) + 1}"
            names.append(name)
            columns.append((b, pos[b:seg_end, m].copy()))
            truth[name] = take.names[m]
            samples[name] = seg_end - b
    n_ghosts = rng.poisson(ghosts_per_minute * minutes)
    for _ in range(n_ghosts):
        length = max(2, int(round(rng.uniform(*ghost_s) * rate)))
        a = int(rng.integers(0, max(frames - length, 1)))
        b = min(frames, a + length)
        for _try in range(50):
            owner = int(rng.integers(markers))
            direction = rng.normal(size=3)
            direction /= np.linalg.norm(direction)
            offset = direction * rng.uniform(*ghost_distance) * edge
            track = pos[a:b, owner] + offset
            nearest = np.linalg.norm(pos[a:b, :, :] - track[:, None, :], axis=2).min()
            if nearest >= ghost_distance[0] * edge:
                break
        name = f"*{len(names) + 1}"
        names.append(name)
        columns.append((a, track))
        truth[name] = None
        samples[name] = b - a
    # Each fragment is stored as its own span (a long take has thousands).
    out = _core.Take(labeled, take.names, take.rate, take.units, first_frame=take.first_frame)
    for name, (first, track) in zip(names, columns):
        out.add_fragment(name, first, track)
    return Fragmented(out, truth, samples)


def swap(take: "_core.Take", a: int, b: int, first: int, last: int) -> "_core.Take":
    """A copy with markers a and b exchanged over frames first..last (inclusive)."""
    out = take.copy()
    p = out.positions
    tmp = p[first : last + 1, a].copy()
    p[first : last + 1, a] = p[first : last + 1, b]
    p[first : last + 1, b] = tmp
    return out


def add_noise(
    take: "_core.Take",
    rng: np.random.Generator,
    sigma_mm: float = 1.0,
    spike_fraction: float = 0.005,
    spike_mm: float = 10.0,
) -> Tuple["_core.Take", np.ndarray]:
    """Gaussian noise (sigma per coordinate) plus spikes of a fixed size in
    random directions on a fraction of the samples, labeled and unlabeled
    alike (noise belongs to the capture, not to the labels). Sizes are in mm
    whatever the take's units. Returns the noisy copy and the (frames,
    markers) spike mask of the labeled samples.
    """
    scale = 1.0 / _core_mm_per_unit(take.units)
    p = take.positions.copy()

    def damage(a: np.ndarray) -> np.ndarray:
        a += rng.normal(0.0, sigma_mm * scale, a.shape)
        spikes = rng.random(a.shape[:2]) < spike_fraction
        d = rng.normal(size=a.shape)
        d /= np.linalg.norm(d, axis=2, keepdims=True)
        a[spikes] += spike_mm * scale * d[spikes]
        return spikes

    spikes = damage(p)
    out = _core.Take(p, take.names, take.rate, take.units, first_frame=take.first_frame)
    # Fragment by fragment: a long take's fragments are never made dense.
    for k, name in enumerate(take.unlabeled_names):
        first, xyz = take.fragment(k)
        xyz = xyz[:, None, :].copy()
        damage(xyz)
        out.add_fragment(name, first, xyz[:, 0])
    return out, spikes & np.isfinite(take.positions).all(axis=2)


def damage_like_demo(
    take: "_core.Take", rng: np.random.Generator, mesh: Optional["_core.MarkerMesh"] = None
) -> Tuple[Fragmented, "_core.Take"]:
    """What ``facecap demo`` does to its sample, as a far-away body setup
    would: ``fragment`` (occlusions that come back as unlabeled fragments,
    ghosts), then ``add_noise`` (1 mm, 0.5 % spikes of 10 mm). Returns the
    fragmentation (with its truth) and the damaged take."""
    frag = fragment(take, rng, mesh=mesh)
    damaged, _ = add_noise(frag.take, rng, sigma_mm=1.0)
    return frag, damaged


def _core_mm_per_unit(units: str) -> float:
    return {"mm": 1.0, "cm": 10.0, "m": 1000.0}[units]


def cut_gaps(take: "_core.Take", markers: Sequence[str], first: int, last: int) -> "_core.Take":
    """A copy with the named markers deleted over frames first..last (inclusive)."""
    out = take.copy()
    for name in markers:
        out.positions[first : last + 1, take.marker_index(name)] = np.nan
    return out
