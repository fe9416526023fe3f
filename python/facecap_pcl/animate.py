# SPDX-License-Identifier: MIT
"""Drive a face mesh with a take and write the animation, its previews and its report into a folder."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Dict, Sequence

from . import _core
from .export import obj_text, preview_frames, render_previews, write_glb, write_obj_sequence, write_pc2
from .face import FaceModel, regions_to_json
from .io import write_text_atomic


def _regions_report(rep) -> list:
    return [
        {
            "name": r.name,
            "markers": list(r.markers),
            "not_converged": r.not_converged,
            "fallback_frames": r.fallback_frames,
            "max_iterations": r.max_iterations,
            "max_final_cost": r.max_final_cost,
            "mean_rms_residual": r.mean_rms_residual,
            "max_rms_residual": r.max_rms_residual,
            "worst_frame": r.worst_frame,
        }
        for r in rep.regions
    ]


def _deform_report(model: FaceModel, result, glb: Dict[str, Any], frames) -> Dict[str, Any]:
    """deform_report.json: the stages, flips, registration, glb check, previews, segmentation and regions."""
    rep = result.report
    return {
        "stages": list(rep.stages),
        "frames": rep.frames,
        "seconds": rep.seconds,
        "frames_with_flipped_triangles": rep.frames_with_flips,
        "max_flipped_triangles": int(max(rep.flipped_triangles, default=0)),
        "registration": {
            "scale": model.alignment.scale,
            "reference_frame": model.reference_frame,
            "max_marker_to_surface": float(max(s.distance for s in model.surface_points)),
        },
        "glb": glb,
        "preview_frames": frames,
        "segmentation": model.segmentation,
        "regions": _regions_report(rep),
    }


def animate_into(
    folder: Path,
    take,
    mesh,
    regions=None,
    correspondences=None,
    stages: Sequence[str] = _core.DEFORM_STAGES,
    obj: bool = False,
    progress: bool = True,
    quiet: bool = False,
) -> Dict[str, Any]:
    """Drive `mesh` with `take` and write into `folder`: animation.glb,
    animation.pc2, previews.png (mesh beside the markers), the registered
    reference mesh (reference.obj), the region map used (regions.json), the
    deformation report (deform_report.json) and, with `obj`, an OBJ per
    frame (obj/). Returns the report as a dict."""
    folder = Path(folder)
    model = FaceModel(mesh, take, regions=regions, correspondences=correspondences)
    result = model.deform(take, _core.DeformOptions(stages=tuple(stages)), progress=progress)
    glb = write_glb(result, folder / "animation.glb")
    write_pc2(result, folder / "animation.pc2")
    if obj:
        write_obj_sequence(result, folder / "obj")
    frames = preview_frames(result)
    render_previews(
        result,
        folder / "previews.png",
        frames,
        markers=take.positions,
        title="deformed mesh (shaded) and captured markers (dots)",
    )
    write_text_atomic(folder / "regions.json", regions_to_json(model.regions))
    reference = obj_text(
        model.reference_vertices, model.faces, "facecap_pcl: the mesh registered to the markers' reference pose"
    )
    write_text_atomic(folder / "reference.obj", reference)
    out = _deform_report(model, result, glb, frames)
    write_text_atomic(folder / "deform_report.json", json.dumps(out, indent=2) + "\n")
    if not quiet:
        print(result.report.summary(), end="")
        print(f"  glb: {glb['targets']} morph targets, worst vertex error {glb['max_error']:.4g} {take.units}")
    return out
