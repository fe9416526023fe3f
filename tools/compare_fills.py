# SPDX-License-Identifier: MIT
"""Whole-clean accuracy of two gap-fill methods on the AnimFace captures.

Each of the four AnimFace takes (real data, 41 markers, 60 Hz) is damaged the
way ``facecap demo`` damages its sample (``simulate.damage_like_demo``) with
several seeds, then cleaned with the default options except for the fill
method. Prints the RMS error against the capture as recorded, per take, seed
and method, and the mean per method. It answers whether a cheaper fill keeps
the clean's accuracy once the denoiser has smoothed its output.

    .venv/bin/python tools/compare_fills.py --methods local local_neutral
"""
import argparse

import numpy as np

import facecap_pcl as fc
from facecap_pcl import _core, simulate
from facecap_pcl.face import find_data_dir


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--methods", nargs="+", default=["local", "local_neutral"])
    ap.add_argument("--seeds", nargs="+", type=int, default=[2010, 2011, 2012])
    ap.add_argument("--threads", type=int, default=0)
    args = ap.parse_args()
    totals = {m: [] for m in args.methods}
    print("| take | seed | " + " | ".join(f"{m}, mm" for m in args.methods) + " |")
    print("| --- | --- | " + " | ".join("---" for _ in args.methods) + " |")
    for name in ("Jaw", "Cheeks", "Eyebrows", "Nose"):
        take = fc.read(find_data_dir(None) / "animface" / f"{name}MoCap.csv").to_units("mm")
        mesh = _core.MarkerMesh.from_take(take)
        for seed in args.seeds:
            _, damaged = simulate.damage_like_demo(take, np.random.default_rng(seed), mesh=mesh)
            row = []
            for method in args.methods:
                options = fc.CleanOptions()
                options.fill_options.method = method
                options.threads = args.threads
                result = fc.clean(damaged, mesh, options)
                err = np.linalg.norm(result.take.positions - take.positions, axis=2)
                rms = float(np.sqrt(np.nanmean(err ** 2)))
                totals[method].append(rms)
                row.append(f"{rms:.3f}")
            print(f"| {name} | {seed} | " + " | ".join(row) + " |")
    print("| mean | | " + " | ".join(f"{np.mean(totals[m]):.3f}" for m in args.methods) + " |")


if __name__ == "__main__":
    main()
