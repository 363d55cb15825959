"""The two bake targets: AO per vertex of a polygon mesh, and per texel of its UV map (an image).
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np

from .texels import corner_triangles

from .ao import AOSettings, IMAGE_SIZES, _warm_engine, ambient_occlusion, ambient_occlusion_steps, drive
from .surface import corner_normals, fan_triangles, normals_and_spacing


def vertex_ambient_occlusion(V, offsets, corners, occluders=(), settings=None, progress=None, steps=False,
                             matrix=None, only=None):
    """Per-vertex ambient occlusion of a polygon mesh, occluded by itself and ``occluders``.

    Parameters
    ----------
    V : (n, 3) float64
    offsets : (F + 1,) int64
    corners : (C,) int64
    occluders : iterable of ((k, 3) float64, (m, 3) int64)
        Other triangle sets in the same space (e.g. the other objects, in world space).
    settings : AOSettings, optional
    progress : callable, optional
        As in :func:`ambient_occlusion`.
    steps : bool
        Return the generator of :func:`ambient_occlusion_steps` instead of the result.
    matrix : (4, 4) float64, optional
        Object-to-world transform of the mesh (``occluders`` are then in world space); normals
        go through its inverse transpose, so mirrored objects keep outward normals.
    only : (n,) bool, optional
        Bake these vertices only (the whole mesh still occludes them); the result then has one
        entry per such vertex, in vertex order.

    Returns
    -------
    Occlusion
    """
    V = np.asarray(V, dtype=np.float64).reshape(-1, 3)
    settings = (settings or AOSettings()).validate()
    local = V
    if matrix is not None:
        M = np.asarray(matrix, dtype=np.float64).reshape(4, 4)
        if not np.isfinite(M).all() or abs(np.linalg.det(M[:3, :3])) < 1e-300:
            raise ValueError("the object's transform is degenerate (zero scale on some axis)")
        V = V @ M[:3, :3].T + M[:3, 3]
    tri = fan_triangles(offsets, corners)
    Vs, Ts, base = [V], [tri], len(V)
    for OV, OT in occluders:
        OV = np.asarray(OV, dtype=np.float64).reshape(-1, 3)
        Vs.append(OV)
        Ts.append(np.asarray(OT, dtype=np.int64).reshape(-1, 3) + base)
        base += len(OV)
    allV, allT = np.vstack(Vs), np.vstack(Ts)
    # the normals (object space) and spacing (world space) while the engine is built: both are
    # C calls that let the GIL go (the native kernels, Embree's commit)
    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="advgfx-ao-normals") as side:
        shading = side.submit(normals_and_spacing, local, offsets, corners, None if matrix is None else V)
        prepared = _warm_engine(V, allV, allT, settings)
        N, spacing = shading.result()
    if matrix is not None:
        N = N @ np.linalg.inv(M[:3, :3])  # rows times the inverse transpose
    P = V
    if only is not None:
        only = np.asarray(only, dtype=bool)
        if only.shape != (len(V),):
            raise ValueError(f"'only' must hold one flag per vertex ({len(V)}), got shape {only.shape}")
        P, N = V[only], N[only]
        spacing = None if spacing is None else np.broadcast_to(spacing, (len(V),))[only]
    args = (P, N, allV, allT, settings, spacing)
    if steps:
        return ambient_occlusion_steps(*args, prepared=prepared)
    return ambient_occlusion(*args, progress=progress, prepared=prepared)


def _check_size(size):
    lo, hi = IMAGE_SIZES
    if isinstance(size, bool) or not float(size).is_integer() or not lo <= int(size) <= hi:
        raise ValueError(f"image size must be a whole number of texels from {lo} to {hi} (got {size})")
    return int(size)


def texel_ambient_occlusion(V, offsets, corners, uv, size, occluders=(), settings=None, sharp_faces=None,
                            matrix=None, progress=None, steps=False, footprint=True, smoothing=True):
    """Per-texel ambient occlusion through a UV map: the texels covered by the mesh's UV layout.

    Every texel whose centre lies in a UV triangle gets the world position and the interpolated
    shading normal of the surface point it maps to, and the same estimator as the vertices
    (stratified, adaptive, with its standard error). See :func:`ao_image` for the picture.

    With ``footprint`` (the default) a texel's value is its *mean* AO over the part of its
    square that lies in its triangle, as Cycles bakes it: every ray starts at its own point of
    the texel (position and smooth normal interpolated there). Without, the AO at its centre
    (docs/occlusion.md, "Texel convention": the two differ by up to 0.05 where the AO bends
    sharply across a texel, e.g. at contact creases).

    Parameters
    ----------
    V : (n, 3) float64
    offsets : (F + 1,) int64
    corners : (C,) int64
    uv : (C, 2) float64
        The UV map, per corner.
    size : int
        Image width and height in texels.
    occluders, settings, matrix, progress
        As in :func:`vertex_ambient_occlusion`.
    sharp_faces : (F,) bool, optional
        Flat-shaded faces (their texels use the face normal).
    footprint : bool
        Texel means (Cycles' convention) instead of values at the texel centres.
    smoothing : bool
        Each texel's value from a local quadratic fit over the 7 x 7 texels of the same surface
        where that fit has less noise and its residuals are what the noise explains
        (:mod:`.smoothing`); ``result.smoothed`` (k,) bool says where.
    steps : bool
        Return ``(texels, generator)`` instead of ``(texels, Occlusion)``.

    Returns
    -------
    texels : _texels.Texels
        Which texels were baked (``texels.index``) and from where.
    result : Occlusion
        One entry per covered texel, in the order of ``texels.index``.

    Raises
    ------
    ValueError
        Bad size, UVs with NaN, no texel centre covered (all UVs outside [0, 1] or degenerate).
    """
    from .texels import rasterize_uv

    size = _check_size(size)
    V = np.asarray(V, dtype=np.float64).reshape(-1, 3)
    offsets = np.asarray(offsets, dtype=np.int64)
    corners = np.asarray(corners, dtype=np.int64)
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    if len(uv) != len(corners):
        raise ValueError(f"the UV map has {len(uv)} values for {len(corners)} face corners")
    CT = corner_triangles(offsets)
    W = V
    if matrix is not None:
        M = np.asarray(matrix, dtype=np.float64).reshape(4, 4)
        if not np.isfinite(M).all() or abs(np.linalg.det(M[:3, :3])) < 1e-300:
            raise ValueError("the object's transform is degenerate (zero scale on some axis)")
        W = V @ M[:3, :3].T + M[:3, 3]
    Vs, Ts, base = [W], [corners[CT]], len(W)
    for OV, OT in occluders:
        OV = np.asarray(OV, dtype=np.float64).reshape(-1, 3)
        Vs.append(OV)
        Ts.append(np.asarray(OT, dtype=np.int64).reshape(-1, 3) + base)
        base += len(OV)
    allV, allT = np.vstack(Vs), np.vstack(Ts)
    settings = (settings or AOSettings()).validate()
    # the engine is built (Embree's commit lets the GIL go) while the UV map is rasterized; the
    # texel points lie on the mesh, so the occluders' box is the unit box
    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="advgfx-ao-build") as side:
        build = side.submit(_warm_engine, allV, allV, allT, settings)
        texels = rasterize_uv(uv, CT, size)
        if not len(texels.index):
            raise ValueError(f"no texel of the {size}x{size} image is covered by the UV map "
                             f"(UVs outside [0, 1] or zero area): unwrap the mesh first")
        N = corner_normals(V, offsets, corners, sharp_faces)
        if matrix is not None:
            N = N @ np.linalg.inv(M[:3, :3])
        length = np.linalg.norm(N, axis=1, keepdims=True)
        N = np.divide(N, length, out=np.zeros_like(N), where=length > 0)
        # per triangle (gathered per texel): corners, edges, the origin offset's scale (the mean
        # edge, as a vertex's offset scales with its edges) and the footprint
        X = W[corners[CT]]  # (T, 3, 3)
        NT = N[CT]
        tri, b = texels.triangle, texels.bary
        P = _interpolate(X, tri, b)
        Nt = _interpolate(NT, tri, b)
        edge = np.linalg.norm(X - np.roll(X, -1, axis=1), axis=2).mean(axis=1)
        spacing = edge[tri]
        prepared = build.result()
    D, dB = _footprints(uv[CT] * size, X, NT)
    foot = (D, dB, tri, b) if footprint else None
    gen = ambient_occlusion_steps(P, Nt, allV, allT, settings, spacing, prepared=prepared, footprint=foot)
    if smoothing:
        from .smoothing import surface_patches

        gen = _smoothed(gen, texels, surface_patches(offsets, corners, uv, CT, sharp_faces)[tri])
    if steps:
        return texels, gen
    return texels, drive(gen, progress)


def _smoothed(gen, texels, patch):
    """The bake generator ``gen`` whose result is smoothed through :func:`.smoothing.smooth_texels`
    (``patch`` the surface patch of every texel)."""
    from .smoothing import smooth_texels

    result = yield from gen
    ao, var, smoothed = smooth_texels(texels.index, texels.size, result.ao, result.stderr ** 2, patch,
                                      samples=result.samples)
    result.ao, result.stderr, result.smoothed = ao, np.sqrt(var), smoothed
    return result


def _interpolate(X, tri, b):
    """(k, 3) ``sum_c b[:, c] X[tri, c]``: per-corner values ``X`` (T, 3, 3) at barycentrics ``b``."""
    out = X[tri, 0] * b[:, 0, None]
    out += X[tri, 1] * b[:, 1, None]
    out += X[tri, 2] * b[:, 2, None]
    return out


def _footprints(Q, X, N):
    """Per-triangle texel footprints for :func:`.ao.ambient_occlusion`: ``(D, dB)``.

    ``Q`` (T, 3, 2) the triangles in texel units, ``X`` (T, 3, 3) their world corners, ``N``
    (T, 3, 3) their corners' normals. A step ``(dx, dy)`` in the image moves the barycentric
    coordinates by ``J^-1 (dx, dy)`` (``J`` the 2 x 2 matrix of the UV edges ``Q1 - Q0``,
    ``Q2 - Q0``), hence the point and the interpolated normal by the same weights of the
    corners. Returns ``D`` (T, 4, 3): dP/dx, dP/dy, dN/dx, dN/dy; ``dB`` (T, 2, 3): db/dx,
    db/dy (zero for triangles of no UV area, which hold no texel).
    """
    e1, e2 = Q[:, 1] - Q[:, 0], Q[:, 2] - Q[:, 0]  # the columns of J
    det = e1[:, 0] * e2[:, 1] - e2[:, 0] * e1[:, 1]
    inv_det = np.divide(1.0, det, out=np.zeros_like(det), where=det != 0)
    dB = np.empty((len(Q), 2, 3))
    # J^-1 = [[e2y, -e2x], [-e1y, e1x]] / det: rows d(b1, b2)/d(x, y)
    dB[:, 0, 1], dB[:, 1, 1] = e2[:, 1] * inv_det, -e2[:, 0] * inv_det
    dB[:, 0, 2], dB[:, 1, 2] = -e1[:, 1] * inv_det, e1[:, 0] * inv_det
    dB[:, :, 0] = -dB[:, :, 1] - dB[:, :, 2]
    D = np.empty((len(Q), 4, 3))
    for a in range(2):
        for r, Y in ((a, X), (2 + a, N)):
            D[:, r] = Y[:, 0] * dB[:, a, 0, None] + Y[:, 1] * dB[:, a, 1, None] + Y[:, 2] * dB[:, a, 2, None]
    return D, dB


def ao_image(texels, result, margin=8):
    """The baked picture: ``ao`` and ``stderr`` images with the islands extended by ``margin``.

    Returns
    -------
    ao, stderr : (size, size) float64
        Row 0 at ``v = 0`` (Blender's pixel order). Texels neither covered nor within the
        margin are 1 (open) and 0.
    covered : (size, size) bool
        Texels baked directly; ``filled`` (size, size) bool adds the margin.
    """
    from .texels import dilate

    covered = texels.mask()
    stacked = texels.image(np.stack([result.ao, result.stderr], axis=1))
    values, filled = dilate(stacked, covered, margin)
    ao = np.where(filled, values[..., 0], 1.0)
    stderr = np.where(filled, values[..., 1], 0.0)
    return ao, stderr, covered, filled
