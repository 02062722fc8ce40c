"""The `fast` render mode: no MSAA and simplified *visual* meshes.

LIBERO's render cost is vertex work over ~300k visual triangles, independent of resolution
(docs/libero.md). Collision meshes and the physics are untouched: only meshes used exclusively by
non-colliding geoms are simplified, in place inside the model's face arrays (the first k faces of each mesh's
block, with ``mesh_facenum`` lowered to k), before the GL context uploads them. The simplification of each mesh
is computed once with meshoptimizer and cached on disk, keyed by the mesh's exact data.

Images differ from `exact` mode by a few grey levels on edges: train and run a policy in the same mode.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from vvlaps.io import atomic_path

CACHE_VERSION = 2


@dataclass(frozen=True)
class FastRenderConfig:
    """Knobs of the fast mode; defaults measured on libero_object and kitchen scenes."""

    triangle_ratio: float = 0.1  # keep ~10% of each visual mesh's triangles
    target_error: float = 0.05  # meshoptimizer's relative error bound
    min_faces: int = 200  # leave small meshes alone: they cost nothing
    msaa_samples: int = 0  # LIBERO's default is 4 (`model.vis.quality.offsamples`)


def cache_dir() -> Path:
    root = os.environ.get("VVLAPS_CACHE") or os.path.join(os.path.expanduser("~"), ".cache", "vvlaps")
    return Path(root) / "fast_meshes"


def visual_only_meshes(model: mujoco.MjModel) -> list[int]:
    """Mesh ids referenced only by geoms that never collide (robosuite's visual geoms, group 1)."""
    collides = np.zeros(model.nmesh, dtype=bool)
    used = np.zeros(model.nmesh, dtype=bool)
    for g in range(model.ngeom):
        if model.geom_type[g] != mujoco.mjtGeom.mjGEOM_MESH:
            continue
        mesh = model.geom_dataid[g]
        used[mesh] = True
        if model.geom_contype[g] or model.geom_conaffinity[g] or model.geom_group[g] != 1:
            collides[mesh] = True
    return [int(m) for m in np.flatnonzero(used & ~collides)]


def _mesh_blocks(model: mujoco.MjModel, mesh: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    v0, nv = model.mesh_vertadr[mesh], model.mesh_vertnum[mesh]
    f0, nf = model.mesh_faceadr[mesh], model.mesh_facenum[mesh]
    verts = np.asarray(model.mesh_vert[v0 : v0 + nv], dtype=np.float32)
    faces = np.asarray(model.mesh_face[f0 : f0 + nf])
    normals = np.asarray(model.mesh_facenormal[f0 : f0 + nf])
    if model.mesh_texcoordadr[mesh] >= 0:
        texcoords = np.asarray(model.mesh_facetexcoord[f0 : f0 + nf])
    else:
        texcoords = np.zeros_like(faces)
    return verts, faces, normals, texcoords


def simplify_mesh(
    verts: np.ndarray, faces: np.ndarray, normals: np.ndarray, texcoords: np.ndarray, cfg: FastRenderConfig
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Simplified (faces, facenormals, facetexcoords); each kept corner reuses an original normal/UV index."""
    import meshoptimizer

    # MuJoCo keeps these meshes as triangle soups (3 private vertices per face): weld equal positions first,
    # or no edge can collapse.
    welded, weld = np.unique(verts, axis=0, return_inverse=True)
    weld = weld.reshape(-1)
    corners = faces.reshape(-1)
    indices = np.ascontiguousarray(weld[corners], dtype=np.uint32)
    dest = np.zeros_like(indices)
    target = max(3, int(len(indices) * cfg.triangle_ratio) // 3 * 3)
    n = meshoptimizer.simplify(
        dest,
        indices,
        np.ascontiguousarray(welded, dtype=np.float32),
        target_index_count=target,
        target_error=cfg.target_error,
    )
    kept = dest[:n].astype(np.int64)
    # Each welded vertex renders with the vertex index, normal and UV of its first original corner.
    first = np.zeros(len(welded), dtype=np.int64)
    first[indices[::-1]] = np.arange(len(indices))[::-1]
    corner = first[kept]
    shape = (-1, 3)
    return (
        corners[corner].reshape(shape).astype(np.int32),
        normals.reshape(-1)[corner].reshape(shape).astype(np.int32),
        texcoords.reshape(-1)[corner].reshape(shape).astype(np.int32),
    )


def _cached_simplify(model: mujoco.MjModel, mesh: int, cfg: FastRenderConfig) -> tuple[np.ndarray, ...]:
    verts, faces, normals, texcoords = _mesh_blocks(model, mesh)
    h = hashlib.blake2b(digest_size=16)
    for a in (verts, faces, normals, texcoords):
        h.update(np.ascontiguousarray(a).tobytes())
    h.update(repr((CACHE_VERSION, cfg.triangle_ratio, cfg.target_error)).encode())
    path = cache_dir() / f"{h.hexdigest()}.npz"
    if path.is_file():
        with np.load(path, allow_pickle=False) as z:
            return z["faces"], z["normals"], z["texcoords"]
    result = simplify_mesh(verts, faces, normals, texcoords, cfg)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:  # concurrent workers never read half a file
        np.savez(tmp, faces=result[0], normals=result[1], texcoords=result[2])
    return result


def apply_fast_render(model: mujoco.MjModel, cfg: FastRenderConfig | None = None) -> dict[str, int]:
    """Simplify the model's visual meshes in place and turn MSAA off. Call before creating a GL context.

    Returns triangle counts before and after, over the simplified meshes.
    """
    cfg = cfg or FastRenderConfig()
    model.vis.quality.offsamples = cfg.msaa_samples
    before = after = 0
    for mesh in visual_only_meshes(model):
        nf = int(model.mesh_facenum[mesh])
        if nf < cfg.min_faces:
            continue
        faces, normals, texcoords = _cached_simplify(model, mesh, cfg)
        f0, k = model.mesh_faceadr[mesh], len(faces)
        if k == 0 or k >= nf:
            continue
        model.mesh_face[f0 : f0 + k] = faces
        model.mesh_facenormal[f0 : f0 + k] = normals
        if model.mesh_texcoordadr[mesh] >= 0:
            model.mesh_facetexcoord[f0 : f0 + k] = texcoords
        model.mesh_facenum[mesh] = k
        before, after = before + nf, after + k
    return {"triangles_before": before, "triangles_after": after}
