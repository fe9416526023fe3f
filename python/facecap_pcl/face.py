# SPDX-License-Identifier: MIT
"""A detailed face mesh driven by cleaned markers (Park 2010 §5; Park &
Hodgins 2006 §3): mesh, region-map and correspondence files, the default
maps for the shipped AnimFace markers and ICT-FaceKit mesh, the automatic
region segmentation, and `FaceModel`."""

from __future__ import annotations

import importlib.resources
import json
import os
import warnings
from pathlib import Path
from typing import Dict, Mapping, Optional, Sequence, Tuple, Union

import numpy as np

from . import _core
from .io import PathLike, write_text_atomic

MeshLike = Union[PathLike, Tuple[np.ndarray, np.ndarray]]

_RESOURCES = Path(__file__).resolve().parent / "resources"


def package_data_dir() -> Path:
    """The sample data installed with the package (facecap_pcl/data/: the
    repository's data/, which the build copies in with its README and
    licences)."""
    # A package with a compiled module is never imported from a zip, so the
    # resource is a real folder.
    return Path(str(importlib.resources.files(__package__) / "data"))


def find_data_dir(data_dir: Optional[PathLike] = None) -> Path:
    """The sample data folder (animface/ and meshes/): `data_dir`, else
    $FACECAP_DATA, else the copy installed with the package."""
    for given, where in ((data_dir, "data_dir=..."), (os.environ.get("FACECAP_DATA"), "FACECAP_DATA")):
        if given:
            if not (Path(given) / "animface").is_dir():
                raise _core.IoError(
                    f"'{os.fspath(given)}' (from {where}) is not a sample data folder: it has no "
                    "animface/ (the repository's data/ is one)"
                )
            return Path(given)
    installed = package_data_dir()
    if not (installed / "animface").is_dir():
        raise _core.IoError(
            f"the sample data is not installed with the package ('{installed}' has no animface/): "
            "reinstall it with pip, or pass data_dir=... or set FACECAP_DATA"
        )
    return installed


def sample_mesh_path(data_dir: Optional[PathLike] = None) -> Path:
    """The shipped ICT-FaceKit neutral face area (MIT), in cm."""
    return find_data_dir(data_dir) / "meshes" / "ict_face_area_neutral.obj"


# --- files -------------------------------------------------------------------


def _line_of(text: str, needle: str) -> int:
    """The 1-based line where `needle` first appears (1 if nowhere)."""
    pos = text.find(needle)
    return text.count("\n", 0, pos) + 1 if pos >= 0 else 1


def _check_markers_known(path: str, what: str, markers, take_names) -> None:
    """A file's markers must be markers of the take: FormatError naming the
    file, the line and the first unknown marker otherwise."""
    known = set(take_names)
    unknown = [m for m in markers if m not in known]
    if unknown:
        with open(path, encoding="utf-8") as fh:
            line = _line_of(fh.read(), json.dumps(unknown[0]))
        raise _core.FormatError(
            f"{path}:{line}: the {what} names marker {unknown[0]!r}, which the take does not "
            f"have ({len(unknown)} unknown: {unknown[:5]}; the take's: {sorted(known)[:8]}...)"
        )


def _load_json(path: PathLike, what: str):
    path = os.fspath(path)
    try:
        with open(path, encoding="utf-8") as fh:
            text = fh.read()
    except OSError as e:
        raise _core.IoError(f"{path}: cannot read the {what}: {e.strerror or e}") from e
    try:
        return json.loads(text), text
    except json.JSONDecodeError as e:
        raise _core.FormatError(f"{path}:{e.lineno}:{e.colno}: malformed {what} (JSON): {e.msg}") from None


def _check_obj(path: str) -> None:
    """Strict checks of an OBJ's vertex and face lines, so that a malformed
    file is reported with its line (trimesh skips what it cannot parse)."""
    nv = 0
    with open(path, encoding="utf-8", errors="replace") as fh:
        for lineno, line in enumerate(fh, 1):
            fields = line.split()
            if not fields:
                continue
            if fields[0] == "v":
                try:
                    xyz = [float(x) for x in fields[1:4]]
                except ValueError:
                    raise _core.FormatError(
                        f"{path}:{lineno}: vertex coordinates are not numbers: {line.strip()!r}"
                    ) from None
                if len(xyz) < 3 or not np.all(np.isfinite(xyz)):
                    raise _core.FormatError(f"{path}:{lineno}: a vertex needs 3 finite coordinates: {line.strip()!r}")
                nv += 1
            elif fields[0] == "f":
                if len(fields) < 4:
                    raise _core.FormatError(f"{path}:{lineno}: a face needs at least 3 vertices: {line.strip()!r}")
                for item in fields[1:]:
                    head = item.split("/")[0]
                    try:
                        index = int(head)
                    except ValueError:
                        raise _core.FormatError(f"{path}:{lineno}: face vertex {item!r} is not an index") from None
                    if index == 0 or index > nv or index < -nv:
                        raise _core.FormatError(
                            f"{path}:{lineno}: face vertex {index} is out of range (1..{nv} so far)"
                        )
    if nv == 0:
        raise _core.FormatError(f"{path}: the OBJ has no vertices")


def load_mesh(path: PathLike) -> Tuple[np.ndarray, np.ndarray]:
    """Read a triangle mesh (OBJ, PLY, OFF, STL, glTF ... through trimesh),
    keeping the file's vertex order (polygons are split into triangles).

    Returns (vertices (V, 3) float64, faces (F, 3) int32).

    Raises FormatError naming the file (and the line, for OBJ) for a
    malformed mesh, IoError when it cannot be read.
    """
    import trimesh

    path = os.fspath(path)
    if not os.path.isfile(path):
        raise _core.IoError(f"{path}: no such mesh file")
    if path.lower().endswith(".obj"):
        _check_obj(path)
    try:
        extra = {"skip_materials": True} if path.lower().endswith(".obj") else {}
        with warnings.catch_warnings():  # trimesh's texture code warns about UV seams
            warnings.simplefilter("ignore", RuntimeWarning)
            mesh = trimesh.load(path, process=False, maintain_order=True, force="mesh", **extra)
    except Exception as e:  # trimesh raises many kinds
        raise _core.FormatError(f"{path}: cannot read the mesh: {e}") from None
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    faces = np.asarray(mesh.faces, dtype=np.int32)
    if len(vertices) < 3 or len(faces) < 1:
        raise _core.FormatError(f"{path}: the mesh has {len(vertices)} vertices and {len(faces)} faces")
    return vertices, faces


def load_landmarks(path: PathLike) -> Dict[str, int]:
    """Mesh landmark names to vertex indices, from a JSON file with a
    "named" object (name -> index, or name -> {"vertex": index})."""
    data, text = _load_json(path, "landmark file")
    named = data.get("named") if isinstance(data, dict) else None
    if not isinstance(named, dict):
        raise _core.FormatError(f"{os.fspath(path)}:1: a landmark file needs a \"named\" object")
    out = {}
    for name, value in named.items():
        index = value.get("vertex") if isinstance(value, dict) else value
        if isinstance(index, bool) or not isinstance(index, int) or index < 0:
            raise _core.FormatError(
                f"{os.fspath(path)}:{_line_of(text, json.dumps(name))}: landmark {name!r} needs a vertex index >= 0"
            )
        out[name] = index
    return out


def _mesh_landmarks(mesh_path: Optional[str]) -> Dict[str, int]:
    """The landmarks of a mesh file: any *landmarks*.json beside it whose
    "mesh" entry names it."""
    if not mesh_path:
        return {}
    folder, base = os.path.split(os.path.abspath(mesh_path))
    for name in sorted(os.listdir(folder)):
        if "landmarks" in name and name.endswith(".json"):
            data, _ = _load_json(os.path.join(folder, name), "landmark file")
            meshes = data.get("mesh", []) if isinstance(data, dict) else []
            if base in (meshes if isinstance(meshes, list) else [meshes]):
                return load_landmarks(os.path.join(folder, name))
    return {}


def load_correspondences(path: PathLike) -> Tuple[Dict[str, Union[int, str]], Optional[Dict[str, int]]]:
    """A correspondence file: {"correspondences": {marker: vertex index or
    landmark name}, "landmarks": "file.json" (optional, relative to it)}.

    Returns the correspondences and the landmarks it names (or None).
    """
    path = os.fspath(path)
    data, text = _load_json(path, "correspondence file")
    corr = data.get("correspondences") if isinstance(data, dict) else None
    if not isinstance(corr, dict) or not corr:
        raise _core.FormatError(f"{path}:1: a correspondence file needs a non-empty \"correspondences\" object")
    for marker, value in corr.items():
        ok = isinstance(value, str) or (isinstance(value, int) and not isinstance(value, bool) and value >= 0)
        if not ok:
            raise _core.FormatError(
                f"{path}:{_line_of(text, json.dumps(marker))}: correspondence {marker!r} "
                f"must be a vertex index >= 0 or a landmark name, got {value!r}"
            )
    landmarks = None
    if isinstance(data.get("landmarks"), str):
        landmarks = load_landmarks(os.path.join(os.path.dirname(os.path.abspath(path)), data["landmarks"]))
    return dict(corr), landmarks


_REGIONS_KEY, _HEAD_KEY = '"regions"', '"head"'


def load_regions(path: PathLike) -> "_core.RegionMap":
    """A region map file:

    ``{"regions": [names, in order] (optional),
       "markers": {marker: region, or {region: weight, ...} on a border},
       "head": [markers of the rigid head fit] (optional)}``

    Raises FormatError naming the file and line of what is wrong.
    """
    path = os.fspath(path)
    data, text = _load_json(path, "region map")
    markers = data.get("markers") if isinstance(data, dict) else None
    if not isinstance(markers, dict) or not markers:
        raise _core.FormatError(f"{path}:1: a region map needs a non-empty \"markers\" object")
    rmap = _core.RegionMap()
    order = data.get("regions", [])
    if not isinstance(order, list) or not all(isinstance(r, str) for r in order):
        raise _core.FormatError(f"{path}:{_line_of(text, _REGIONS_KEY)}: \"regions\" must be a list of names")
    weights = {}
    for marker, value in markers.items():
        line = _line_of(text, json.dumps(marker))
        if isinstance(value, str):
            value = {value: 1.0}
        if not isinstance(value, dict) or not value:
            raise _core.FormatError(f"{path}:{line}: marker {marker!r} needs a region name or {{region: weight}}")
        for region, w in value.items():
            if isinstance(w, bool) or not isinstance(w, (int, float)) or not np.isfinite(w) or w < 0:
                raise _core.FormatError(
                    f"{path}:{line}: marker {marker!r}: weight {w!r} for region {region!r} must be a finite number >= 0"
                )
            if order and region not in order:
                raise _core.FormatError(
                    f"{path}:{line}: marker {marker!r} names region {region!r}, which is not in \"regions\" {order}"
                )
        if not sum(value.values()) > 0:
            raise _core.FormatError(f"{path}:{line}: marker {marker!r} has no positive region weight")
        weights[marker] = {r: float(w) for r, w in value.items()}
    regions = list(order)
    for value in weights.values():
        regions += [r for r in value if r not in regions]
    rmap.regions = regions
    rmap.weights = weights
    head = data.get("head", [])
    if not isinstance(head, list) or any(h not in markers for h in head):
        bad = [h for h in head if h not in markers] if isinstance(head, list) else head
        raise _core.FormatError(
            f"{path}:{_line_of(text, _HEAD_KEY)}: \"head\" must list markers of the map; unknown: {bad}"
        )
    rmap.head_markers = list(head)
    for region in regions:
        members = rmap.members(region)
        if len(members) < 3:
            raise _core.FormatError(
                f"{path}:{_line_of(text, json.dumps(region))}: region {region!r} has "
                f"{len(members)} marker(s) {members}; a region needs at least 3"
            )
    return rmap


def regions_to_json(rmap: "_core.RegionMap") -> str:
    markers = {}
    for marker, w in sorted(rmap.weights.items()):
        markers[marker] = next(iter(w)) if len(w) == 1 and abs(next(iter(w.values())) - 1.0) < 1e-12 else w
    data = {"regions": list(rmap.regions), "markers": markers}
    if rmap.head_markers:
        data["head"] = list(rmap.head_markers)
    return json.dumps(data, indent=1) + "\n"


def save_regions(rmap: "_core.RegionMap", path: PathLike) -> None:
    """Write a region map file (atomically) that `load_regions` reads back."""
    rmap.validate()
    write_text_atomic(path, regions_to_json(rmap))


def default_regions() -> "_core.RegionMap":
    """The 7-region map of Park 2010 §5 for the AnimFace marker set."""
    return load_regions(_RESOURCES / "animface_regions.json")


def default_correspondences() -> Dict[str, int]:
    """AnimFace markers to vertices of the shipped ICT-FaceKit mesh."""
    corr, _ = load_correspondences(_RESOURCES / "animface_ict_correspondences.json")
    return corr


# --- automatic segmentation ---------------------------------------------------------


def _stabilized(take: "_core.Take", markers: Sequence[int], ref: np.ndarray) -> np.ndarray:
    """Positions with the head's rigid motion (Horn on every present marker)
    removed: frames x markers x 3, NaN where missing."""
    pos = take.positions[:, markers, :]
    out = np.full_like(pos, np.nan)
    for f in range(pos.shape[0]):
        ok = np.all(np.isfinite(pos[f]), axis=1)
        if ok.sum() < 3:
            continue
        t = _core.horn_fit(pos[f][ok], ref[ok])
        out[f, ok] = t.apply(pos[f][ok])
    return out


def segment_regions(
    take: "_core.Take", n_regions: int = 7, min_markers: int = 3, reference_frame: Optional[int] = None
) -> Tuple["_core.RegionMap", dict]:
    """Regions for a new marker set: markers that move alike, together.

    With the head's rigid motion removed, the dissimilarity of two markers is
    how much the distance between them varies over the take (0 for two
    markers on one rigid piece), plus a small term for how far apart they
    are, so that regions stay compact. Average-linkage clustering (scipy)
    cuts it into `n_regions`; clusters smaller than `min_markers` join the
    nearest cluster. The head fit uses the most rigid region.

    Returns the map and a report (members, and each region's rigidity: the
    RMS residual of its best rigid fit over the take, take units) for the
    user to check before saving it with `save_regions`.
    """
    from scipy.cluster.hierarchy import fcluster, linkage
    from scipy.spatial.distance import squareform

    names = list(take.names)
    pos = take.positions
    present = np.all(np.isfinite(pos), axis=2)
    usable = [k for k in range(len(names)) if present[:, k].mean() > 0.5]
    if len(usable) < max(3, min_markers):
        raise ValueError(f"segment_regions: only {len(usable)} markers are present in most frames")
    if reference_frame is None:
        full = np.all(present[:, usable], axis=1)
        if not full.any():
            raise ValueError("segment_regions: no frame has every usable marker")
        reference_frame = int(np.argmax(full))
    ref = pos[reference_frame, usable]
    st = _stabilized(take, usable, ref)
    diff = st[:, :, None, :] - st[:, None, :, :]
    dist = np.linalg.norm(diff, axis=3)
    variation = np.nanstd(dist, axis=0)
    spread = np.linalg.norm(ref[:, None] - ref[None, :], axis=2)
    scale = np.median(np.sort(spread, axis=1)[:, 1])
    dis = variation / max(np.nanmedian(variation[variation > 0]), 1e-12) + 0.25 * spread / scale
    np.fill_diagonal(dis, 0.0)
    dis = np.nan_to_num((dis + dis.T) / 2, nan=np.nanmax(dis))
    labels = fcluster(linkage(squareform(dis, checks=False), "average"), n_regions, "maxclust")
    # Small clusters join the nearest cluster (mean dissimilarity).
    while True:
        sizes = {c: int((labels == c).sum()) for c in np.unique(labels)}
        small = [c for c, n in sizes.items() if n < min_markers]
        if not small or len(sizes) == 1:
            break
        c = min(small, key=lambda c: sizes[c])
        others = [o for o in sizes if o != c]
        best = min(others, key=lambda o: dis[np.ix_(labels == c, labels == o)].mean())
        labels[labels == c] = best
    rmap = _core.RegionMap()
    report = {"reference_frame": reference_frame, "regions": []}
    rigidity = {}
    for i, c in enumerate(sorted(np.unique(labels), key=lambda c: -ref[labels == c, 1].mean())):
        region = f"region_{i + 1}"
        members = [usable[j] for j in np.flatnonzero(labels == c)]
        for k in members:
            rmap.assign(names[k], region)
        sub = st[:, labels == c]
        ok = np.all(np.isfinite(sub), axis=(1, 2))
        sref = ref[labels == c]
        res = [np.sqrt(np.mean(np.sum((_core.horn_fit(sref, s).apply(sref) - s) ** 2, axis=1))) for s in sub[ok]]
        rigidity[region] = float(np.mean(res)) if res else float("nan")
        report["regions"].append(
            {"name": region, "markers": [names[k] for k in members], "rigid_fit_rms": rigidity[region]}
        )
    head = min(rigidity, key=lambda r: rigidity[r])
    rmap.head_markers = rmap.members(head)
    report["head_region"] = head
    report["unassigned"] = [names[k] for k in range(len(names)) if k not in usable]
    return rmap, report


# --- the model ------------------------------------------------------------------------


def _resolve_mesh(mesh: MeshLike) -> Tuple[np.ndarray, np.ndarray, Optional[str]]:
    if isinstance(mesh, (tuple, list)) and len(mesh) == 2:
        vertices = np.ascontiguousarray(mesh[0], dtype=np.float64)
        faces = np.ascontiguousarray(mesh[1], dtype=np.int32)
        if vertices.ndim != 2 or vertices.shape[1] != 3:
            raise ValueError(f"mesh vertices must be (V, 3), got shape {vertices.shape}")
        if faces.ndim != 2 or faces.shape[1] != 3:
            raise ValueError(f"mesh faces must be (F, 3) triangles, got shape {faces.shape}")
        return vertices, faces, None
    path = os.fspath(mesh)
    vertices, faces = load_mesh(path)
    return vertices, faces, path


class FaceModel(_core._FaceModel):
    """A detailed face mesh registered to the reference pose of a take and
    driven region by region: rigid (Horn), quadratic (Ceres), RBF residual.

    Parameters
    ----------
    mesh : path or (vertices, faces)
        The neutral face (any units: registration fits a similarity).
    reference_take : Take
        Its reference pose (the first frame with every marker, unless
        ``options.reference_frame``) is the neutral face of the markers.
    regions : RegionMap, path, or None
        None: the default 7-region map when the take's markers are the
        AnimFace set, else `segment_regions` (see ``self.segmentation``).
    correspondences : dict, path, or None
        Marker name -> mesh vertex index or landmark name (at least 3). None:
        the shipped AnimFace-to-ICT correspondences, when they apply.
    landmarks : dict or path, optional
        Landmark names -> vertex indices; default: a *landmarks*.json beside
        the mesh file that names it.
    options : FaceModelOptions, optional
    """

    def __init__(
        self,
        mesh: MeshLike,
        reference_take: "_core.Take",
        regions=None,
        correspondences=None,
        landmarks=None,
        options: Optional["_core.FaceModelOptions"] = None,
    ):
        vertices, faces, mesh_path = _resolve_mesh(mesh)
        names = list(reference_take.names)
        self.segmentation = None
        if regions is None:
            default = default_regions()
            if set(default.weights) == set(names):
                regions = default
            else:
                regions, self.segmentation = segment_regions(reference_take)
        elif not isinstance(regions, _core.RegionMap):
            regions_path = os.fspath(regions)
            regions = load_regions(regions_path)
            _check_markers_known(regions_path, "region map", regions.weights, names)
        file_landmarks = None
        if correspondences is None:
            corr = default_correspondences()
            if not set(corr) <= set(names) or len(vertices) != 9409:
                raise ValueError(
                    "correspondences are needed: the default ones map the AnimFace markers onto the "
                    "shipped ICT-FaceKit mesh; give a marker -> vertex/landmark mapping (at least 3)"
                )
            correspondences = corr
        elif not isinstance(correspondences, Mapping):
            corr_path = os.fspath(correspondences)
            correspondences, file_landmarks = load_correspondences(corr_path)
            _check_markers_known(corr_path, "correspondence file", correspondences, names)
        if landmarks is None:
            landmarks = file_landmarks or _mesh_landmarks(mesh_path)
        elif not isinstance(landmarks, Mapping):
            landmarks = load_landmarks(landmarks)
        corr = {}
        for marker, target in correspondences.items():
            if isinstance(target, str):
                if target not in landmarks:
                    raise ValueError(
                        f"correspondence {marker!r} -> landmark {target!r}: the mesh has no such "
                        f"landmark (known: {sorted(landmarks)[:20]})"
                    )
                target = landmarks[target]
            corr[str(marker)] = int(target)
        super().__init__(vertices, faces, reference_take, regions, corr, options or _core.FaceModelOptions())
        self.mesh_path = mesh_path

    def deform(
        self, take: "_core.Take", options: Optional["_core.DeformOptions"] = None, progress=None
    ) -> "_core.DeformResult":
        """Drive the mesh with `take` (same marker names). `progress` is a
        callable(stage, fraction), or True for a tqdm bar."""
        bar = None
        if progress is False:
            progress = None
        if progress is True:
            from tqdm import tqdm

            bar = tqdm(total=100, desc="deform", unit="%")

            def progress(stage, fraction):
                bar.update(int(round(fraction * 100)) - bar.n)

        try:
            return self._deform(take, options or _core.DeformOptions(), progress)
        finally:
            if bar is not None:
                bar.close()


def flipped_triangles(vertices: np.ndarray, faces: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Per frame, the triangles whose normal turned against the reference's."""
    v = np.asarray(vertices, dtype=np.float64)
    if v.ndim == 2:
        v = v[None]
    f = np.asarray(faces)
    n_ref = np.cross(reference[f[:, 1]] - reference[f[:, 0]], reference[f[:, 2]] - reference[f[:, 0]])
    n = np.cross(v[:, f[:, 1]] - v[:, f[:, 0]], v[:, f[:, 2]] - v[:, f[:, 0]])
    return np.sum(np.einsum("ftc,tc->ft", n, n_ref) < 0, axis=1)


__all__ = [
    "FaceModel",
    "load_mesh",
    "load_regions",
    "save_regions",
    "load_correspondences",
    "load_landmarks",
    "default_regions",
    "default_correspondences",
    "segment_regions",
    "sample_mesh_path",
    "find_data_dir",
    "flipped_triangles",
    "regions_to_json",
]
