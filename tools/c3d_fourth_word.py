#!/usr/bin/env python3
"""Which byte of a C3D point's fourth word is the residual and which the camera
mask, measured on real files: per file, the low byte and the high byte (bits 8
to 14) of the valid samples' words, read with the ``c3d`` package (which splits
the word as the C3D format does: residual low, cameras high).

A residual changes nearly every frame by amounts unrelated to bits, and times
|POINT:SCALE| is a fraction of a mm to a few mm; a camera mask changes seldom,
mostly one bit at a time (a camera gaining or losing the marker). Printed per
file: how many distinct values, the share of zeros, the mean (the low byte
also times |POINT:SCALE|, in the file's units), the share of frame steps where
the byte changes, the share of those changes that flip one bit, and for the
high byte the mean number of bits set.

    .venv/bin/python tools/c3d_fourth_word.py ../shared/data/c3d-org-samples ../shared/data/real
"""

from __future__ import annotations

import argparse
import warnings
from pathlib import Path

import c3d
import numpy as np

MAX_FRAMES = 3000  # enough for the statistics


def popcount(a: np.ndarray) -> np.ndarray:
    return np.unpackbits(a.astype(np.uint8)[..., None], axis=-1).sum(-1)


def words(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """(low byte, high byte, valid), frames by points, and POINT:SCALE."""
    with open(path, "rb") as f:
        reader = c3d.Reader(f)
        scale = reader.point_scale
        frames = []
        for _, points, _ in reader.read_frames(check_nan=False):
            frames.append(points[:, 3:5].copy())
            if len(frames) >= MAX_FRAMES:
                break
    w = np.stack(frames)
    valid = w[..., 0] >= 0
    low = np.where(valid, np.rint(w[..., 0] / abs(scale)), 0).astype(int)
    high = np.where(valid, w[..., 1], 0).astype(int)
    return low, high, valid, scale


def byte_stats(b: np.ndarray, valid: np.ndarray) -> dict:
    both = valid[1:] & valid[:-1]
    changes = (b[1:] ^ b[:-1])[both]
    changed = changes[changes != 0]
    v = b[valid]
    return {
        "distinct": len(np.unique(v)),
        "zero": float(np.mean(v == 0)),
        "mean": float(v.mean()),
        "changed": float(np.mean(changes != 0)) if changes.size else 0.0,
        "one_bit": float(np.mean(popcount(changed) == 1)) if changed.size else float("nan"),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folders", nargs="+", type=Path)
    args = ap.parse_args()
    warnings.filterwarnings("ignore")
    files = sorted(p for d in args.folders for p in d.rglob("*") if p.suffix.lower() == ".c3d")
    for path in files:
        try:
            low, high, valid, scale = words(path)
        except Exception as e:  # the c3d package refuses some vendor files
            print(f"{path}: not read by the c3d package ({e})")
            continue
        if not valid.any():
            print(f"{path}: no valid sample")
            continue
        lo, hi = byte_stats(low, valid), byte_stats(high, valid)
        kind = "float" if scale < 0 else "int"
        print(
            f"{path} [{kind}, POINT:SCALE {scale:g}]"
            f" low: {lo['distinct']} values, zero {lo['zero']:.2f}, mean {lo['mean']:.1f}"
            f" (x |scale| = {lo['mean'] * abs(scale):.2f}), changes {lo['changed']:.2f}, one bit {lo['one_bit']:.2f}"
            f" | high: {hi['distinct']} values, zero {hi['zero']:.2f}, bits set {popcount(high[valid]).mean():.1f},"
            f" changes {hi['changed']:.2f}, one bit {hi['one_bit']:.2f}"
        )


if __name__ == "__main__":
    main()
