"""A scene of polygon meshes with materials -> the bake's triangles, reflectance and output points.

The operator reads each object into a :class:`Surface` (world-space polygons, material per
face, optional UV map) and :func:`scene_steps` turns them into one :func:`.bake.radiosity_steps`
call, then splits its output back per receiver: per vertex (``target='VERTEX'``) or per
texel of the receiver's UV map (``target='IMAGE'``, :mod:`addon.geometry.occlusion.texels`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..occlusion.smoothing import surface_patches
from ..occlusion.surface import corner_normals, normals_and_spacing
from ..occlusion.texels import corner_triangles, rasterize_uv
from .bake import radiosity_steps
from .smoothing import smooth_texel_radiance, smooth_vertices
from .solve import channel_sums

__all__ = ["Surface", "SurfaceMaterial", "scene_steps", "sample_texture"]
ROLES = ("RECEIVER", "REFLECTOR", "OCCLUDER")
INSIDE = 1e-4  # how far a vertex's gather point moves towards its faces' centroids (of the way)


@dataclass
class SurfaceMaterial:
    """rho, emission : (3,) float64; texture : (h, w, 3) float64 linear reflectance or None."""

    rho: np.ndarray
    emission: np.ndarray
    texture: np.ndarray = None


@dataclass
class Surface:
    """One object: ``V`` (n, 3) world positions, ``offsets`` (F + 1,), ``corners`` (C,),
    ``material_index`` (F,), ``materials`` (list of :class:`SurfaceMaterial`), ``uv`` (C, 2)
    or None (the map the textures are read through), ``role`` in ``ROLES``."""

    V: np.ndarray
    offsets: np.ndarray
    corners: np.ndarray
    material_index: np.ndarray
    materials: list
    uv: np.ndarray = None
    role: str = "RECEIVER"
    name: str = ""
    sharp_faces: np.ndarray = None
    CT: np.ndarray = field(default=None, repr=False)

    @property
    def textured(self):
        """Whether some material reads its reflectance from a texture through ``uv``."""
        return self.uv is not None and any(m.texture is not None for m in self.materials)

    def triangles(self):
        if self.CT is None:
            self.CT = corner_triangles(self.offsets)
        return self.CT


def sample_texture(pixels, uv):
    """(k, 3) bilinear samples of ``pixels`` (h, w, 3), row 0 at v = 0, at ``uv`` (k, 2), repeating."""
    h, w = pixels.shape[:2]
    x = np.mod(uv[:, 0], 1.0) * w - 0.5
    y = np.mod(uv[:, 1], 1.0) * h - 0.5
    x0, y0 = np.floor(x).astype(np.int64), np.floor(y).astype(np.int64)
    fx, fy = (x - x0)[:, None], (y - y0)[:, None]
    X0, X1, Y0, Y1 = x0 % w, (x0 + 1) % w, y0 % h, (y0 + 1) % h
    return ((1 - fy) * ((1 - fx) * pixels[Y0, X0] + fx * pixels[Y0, X1])
            + fy * ((1 - fx) * pixels[Y1, X0] + fx * pixels[Y1, X1]))


def _corner_values(s, uv_at, face, what):
    """(k, 3) reflectance or emission of face ``face`` at corner-space UVs ``uv_at`` (k, 2)."""
    mi = np.clip(s.material_index[face], 0, len(s.materials) - 1)
    out = np.array([np.broadcast_to(np.asarray(getattr(mat, what), dtype=np.float64), (3,)) for mat in s.materials])[mi]
    if what == "rho" and s.uv is not None and uv_at is not None:
        for k, mat in enumerate(s.materials):
            if mat.texture is not None:
                rows = np.flatnonzero(mi == k)
                out[rows] = sample_texture(mat.texture, uv_at[rows])
    return np.clip(out, 0.0, 0.999) if what == "rho" else out


def scene_steps(surfaces, settings, lights=(), target="VERTEX", image_size=512):
    """Generator: yields the fraction done, returns ``(result, outputs)``.

    ``outputs`` has one entry per RECEIVER surface: ``(radiance (k, 3), stderr (k, 3), texels,
    smoothed)`` with ``k`` its vertices (``texels`` None) or its covered texels (``texels`` a
    :class:`~addon.geometry.occlusion.texels.Texels`), ``smoothed`` (k, 3) bool where a channel
    took its local fit (``settings.smoothing``: :mod:`.smoothing`), else None.
    """
    Vs, Ts, rhos, emits, refl, owners, uvs = [], [], [], [], [], [], []
    base = 0
    points, slices = [], []
    for i, s in enumerate(surfaces):
        if s.role not in ROLES:
            raise ValueError(f"unknown role '{s.role}' (use one of {', '.join(ROLES)})")
        CT = s.triangles()
        face = np.repeat(np.arange(len(s.offsets) - 1), np.maximum(np.diff(s.offsets) - 2, 0))
        Vs.append(s.V)
        Ts.append(s.corners[CT] + base)
        base += len(s.V)
        centre_uv = s.uv[CT].mean(axis=1) if s.textured else None  # the UVs are read for textures only
        rhos.append(_corner_values(s, centre_uv, face, "rho"))
        emits.append(_corner_values(s, None, face, "emission"))
        refl.append(np.full(len(CT), s.role != "OCCLUDER"))
        uvs.append(s.uv[CT] if s.textured else np.zeros((len(CT), 3, 2)))
        owners.append((i, face, s))
        if s.role == "RECEIVER":
            points.append(_points(s, CT, face, target, image_size))
            slices.append(len(points[-1][0]))
    V, T = np.vstack(Vs), np.vstack(Ts)
    tri_uv = np.concatenate(uvs)
    tri_owner = np.concatenate([np.full(len(o[1]), o[0]) for o in owners])
    tri_face = np.concatenate([o[1] for o in owners])

    def reflectance(tri, bary):  # per patch, through the textures
        out = np.concatenate(rhos)[tri]
        for i, face, s in owners:
            if not s.textured:
                continue
            rows = np.flatnonzero(tri_owner[tri] == i)
            uv_at = (tri_uv[tri[rows]] * bary[rows, :, None]).sum(axis=1)
            out[rows] = _corner_values(s, uv_at, tri_face[tri[rows]], "rho")
        return out

    pts = None
    if points:
        pts = tuple(np.concatenate([p[k] for p in points]) for k in range(4))
    result = yield from radiosity_steps(V, T, np.concatenate(rhos), np.concatenate(emits), settings,
                                        reflects=np.concatenate(refl), lights=lights, points=pts,
                                        reflectance=reflectance if any(s.textured for s in surfaces) else None)
    t0 = time.perf_counter()
    receivers = [s for s in surfaces if s.role == "RECEIVER"]
    ends = np.cumsum([0] + slices)
    smoothed = [None] * len(receivers)
    if settings.smoothing:  # written back into the result, so that its summary says the same
        smoothed = _smooth(receivers, points, ends, result)
        result.phases["smoothing"] = time.perf_counter() - t0
        result.time_s += result.phases["smoothing"]
    outputs = [(result.radiance[a:b], result.stderr[a:b], p[4], sm)
               for a, b, p, sm in zip(ends[:-1], ends[1:], points, smoothed)]
    return result, outputs


def _smooth(receivers, points, ends, result):
    """Every receiver's output through its neighbours' fit (:mod:`.smoothing`), in place in
    ``result``; per receiver the (k, 3) bool of the channels that took it. The vertex targets
    go in one call (their vertices never meet: every corner stays in its own mesh)."""
    out = [None] * len(receivers)
    vertex = [r for r, p in enumerate(points) if p[4] is None]
    if vertex:
        mine = [receivers[r] for r in vertex]
        base = np.cumsum([0] + [len(m.V) for m in mine])  # each mesh's first vertex and corner
        first = np.cumsum([0] + [len(m.corners) for m in mine])
        cat = lambda xs: np.concatenate(list(xs))  # noqa: E731
        offsets = cat([[0]] + [m.offsets[1:] - m.offsets[0] + c for m, c in zip(mine, first)])
        corners = cat(m.corners + b for m, b in zip(mine, base))
        rows = cat(np.arange(ends[r], ends[r + 1]) for r in vertex)
        L, err, sm = smooth_vertices(cat(m.V for m in mine), offsets, corners,
                                     cat(points[r][1] for r in vertex), result.radiance[rows], result.stderr[rows],
                                     cat(points[r][2] for r in vertex), cat(points[r][3] for r in vertex))
        result.radiance[rows], result.stderr[rows] = L, err
        for k, r in enumerate(vertex):
            out[r] = sm[base[k]:base[k + 1]]
    for r, (s, p) in enumerate(zip(receivers, points)):
        texels = p[4]
        if texels is None:
            continue
        part = slice(ends[r], ends[r + 1])
        patch = surface_patches(s.offsets, s.corners, s.uv, s.triangles(), s.sharp_faces)[texels.triangle]
        result.radiance[part], result.stderr[part], out[r] = smooth_texel_radiance(
            texels, patch, result.radiance[part], result.stderr[part], p[2], p[3])
    return out


def _points(s, CT, face, target, image_size):
    """(P, N, rho, emission, texels) at the receiver's vertices or covered texels."""
    if target == "VERTEX":
        N = normals_and_spacing(s.V, s.offsets, s.corners)[0]  # the native pass when there is one
        sizes = np.diff(s.offsets)
        faces = np.arange(len(sizes))
        corner_face = np.repeat(faces, sizes)
        # the materials' values per face (per corner only through a texture), then every
        # per-vertex mean in one bincount over (corner, column) slots: reflectance, emission,
        # the corner's face centroid, and a column of ones (the vertex's corner count)
        rho_c = _corner_values(s, s.uv, corner_face, "rho") if s.textured else \
            _corner_values(s, None, faces, "rho")[corner_face]
        emit_c = _corner_values(s, None, faces, "emission")[corner_face]
        centroid = channel_sums(corner_face, s.V[s.corners], len(sizes)) / np.maximum(sizes, 1)[:, None]
        sums = channel_sums(s.corners, np.hstack([rho_c, emit_c, centroid[corner_face], np.ones((len(s.corners), 1))]),
                            len(s.V))
        count = sums[:, 9:]
        mean = sums[:, :9] / np.maximum(count, 1)
        # gather from a point a hair inside the vertex's faces: at a vertex on a crease (a floor
        # meeting a wall) the point itself lies in the other surface's plane, and half of its
        # rays would slip behind it (Cycles avoids that by skipping its own primitive)
        P = s.V + INSIDE * np.where(count > 0, mean[:, 6:9] - s.V, 0.0)
        return P, N, mean[:, :3], mean[:, 3:6], None
    if target != "IMAGE":
        raise ValueError(f"unknown target '{target}' (use VERTEX or IMAGE)")
    if s.uv is None:
        raise ValueError(f"mesh '{s.name}' has no UV map: unwrap it or bake to vertices (target VERTEX)")
    texels = rasterize_uv(s.uv, CT, image_size)
    if not len(texels.index):
        raise ValueError(f"no texel of the {image_size}x{image_size} image is covered by the UV map of '{s.name}'")
    Nc = corner_normals(s.V, s.offsets, s.corners, s.sharp_faces)
    b = texels.bary[:, :, None]
    ct = CT[texels.triangle]
    P = (s.V[s.corners[ct]] * b).sum(axis=1)
    N = (Nc[ct] * b).sum(axis=1)
    uv_at = (s.uv[ct] * b).sum(axis=1)
    f = face[texels.triangle]
    return P, N, _corner_values(s, uv_at, f, "rho"), _corner_values(s, None, f, "emission"), texels
