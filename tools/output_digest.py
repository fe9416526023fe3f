#!/usr/bin/env python3
"""sha256 digests of what the library computes, to show that a change
(a refactor, a speed-up) leaves every output byte as it was:

- the default clean (positions and flags) of the four AnimFace takes, each
  damaged as ``facecap demo`` damages its sample (``simulate.damage_like_demo``);
- the default clean of a 10-minute take whose occluded samples come back as
  unlabeled fragments (``longtake.long_take``, as ``tools/bench.py`` makes it);
- the Jaw take's deformation of the shipped face mesh (all stages);
- each neighbour-based fill method on random gaps (two seeds) in every real
  take of ``../shared/data/real`` that ``tools/real_data.py`` lists.

Run it with the build before the change, then with the build after::

    .venv/bin/python tools/output_digest.py --out /tmp/before.json
    # change, rebuild, reinstall
    .venv/bin/python tools/output_digest.py --compare /tmp/before.json

With ``--compare`` it prints each output that differs and exits 1 if any does.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path
from typing import Callable, Dict, Iterator, List, Tuple

import numpy as np

import facecap_pcl as fc
from facecap_pcl import _core
from facecap_pcl import evaluation as ev
from facecap_pcl import longtake, simulate
from facecap_pcl.face import FaceModel, sample_mesh_path

REPO = Path(__file__).resolve().parents[1]
ANIMFACE = ("Jaw", "Cheeks", "Eyebrows", "Nose")
NEIGHBOUR_FILLS = ("local", "local_neutral", "pca_global", "pca_ph2006", "park2010")
FILL_SEEDS = (0, 1)


def digest(*arrays: np.ndarray) -> str:
    h = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(str((a.dtype.str, a.shape)).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def take_digest(take: "_core.Take") -> str:
    return digest(np.asarray(take.positions, dtype=float), np.asarray(take.flags))


def animface(name: str) -> "_core.Take":
    return fc.read(REPO / "data" / "animface" / f"{name}MoCap.csv").to_units("mm")


def demo_cleans() -> Iterator[Tuple[str, Callable[[], str]]]:
    for name in ANIMFACE:

        def run(name=name):
            take = animface(name)
            _, damaged = simulate.damage_like_demo(
                take, np.random.default_rng(2010), mesh=fc.MarkerMesh.from_take(take)
            )
            return take_digest(fc.clean(damaged).take)

        yield f"clean {name}, damaged as the demo damages it", run


def long_clean() -> Iterator[Tuple[str, Callable[[], str]]]:
    def run():
        clean_take, damaged = longtake.long_take(10.0, 56, 0, fragments=True)
        return take_digest(fc.clean(damaged, _core.MarkerMesh.from_take(clean_take)).take)

    yield "clean of a 10-minute fragmented take (56 markers)", run


def jaw_deformation() -> Iterator[Tuple[str, Callable[[], str]]]:
    def run():
        take = animface("Jaw")
        result = FaceModel(sample_mesh_path(), take).deform(take, _core.DeformOptions(), progress=False)
        return digest(np.asarray(result.vertices, dtype=float))

    yield "Jaw take's deformation of the shipped face mesh", run


def real_take_fills() -> Iterator[Tuple[str, Callable[[], str]]]:
    sys.path.insert(0, str(REPO / "tools"))
    import real_data  # noqa: E402 - a tool beside this one

    for t in real_data.lab_takes():

        def run(t=t) -> Dict[str, str]:
            take = fc.read(t["path"], **t["kwargs"])
            mm = take.to_units("mm") if take.units != "mm" else take
            mesh = fc.MarkerMesh.from_take(mm)
            out = {}
            for seed in FILL_SEEDS:
                mask, _ = ev.random_gaps(mm, np.random.default_rng(seed), events=ev.RANDOM_EVENTS)
                damaged = mm.copy()
                damaged.positions[mask & np.isfinite(np.asarray(mm.positions)).all(axis=2)] = np.nan
                for method in NEIGHBOUR_FILLS:
                    res = _core.fill_gaps(damaged, mesh, _core.GapFillOptions(method=method))
                    out[f"{method}, seed {seed}"] = take_digest(res.take)
            return out

        yield f"fills of random gaps in {t['name']}", run


def differences(before: Dict[str, str], now: Dict[str, str]) -> List[str]:
    """The outputs whose digests differ, or that only one of the two runs has."""
    return sorted(k for k in set(before) | set(now) if before.get(k) != now.get(k))


def compute() -> Dict[str, str]:
    digests: Dict[str, str] = {}
    for source in (demo_cleans, long_clean, jaw_deformation, real_take_fills):
        for label, run in source():
            value = run()
            if isinstance(value, dict):
                digests.update({f"{label}: {k}": v for k, v in value.items()})
            else:
                digests[label] = value
            print(f"  {label}", file=sys.stderr, flush=True)
    return digests


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", help="write the digests here (JSON)")
    ap.add_argument("--compare", help="compare against digests written before with --out")
    args = ap.parse_args(argv)
    digests = compute()
    total = digest(np.frombuffer(json.dumps(digests, sort_keys=True).encode(), dtype=np.uint8))
    print(f"{len(digests)} outputs, combined sha256 {total}")
    if args.out:
        tmp = Path(args.out).with_suffix(".tmp")
        tmp.write_text(json.dumps(digests, indent=1, sort_keys=True) + "\n")
        tmp.replace(args.out)
    if args.compare:
        before = json.loads(Path(args.compare).read_text())
        differ = differences(before, digests)
        for k in differ:
            print(f"DIFFERS: {k}")
        print(f"{len(digests) - len(differ)} of {len(set(before) | set(digests))} outputs identical to {args.compare}")
        return 1 if differ else 0
    return 0


if __name__ == "__main__":
    sys.exit(main())
