"""Lossless OBJ and PLY writers for :class:`~addon.geometry.mesh.arrays.MeshArrays` (bpy-free).

Blender's own exporters round coordinates (OBJ: 6 fixed decimals, so a 1e-9-scale mesh comes out
as zeros; ASCII PLY: 6 significant digits). These writers keep every bit of Blender's float32
data: OBJ coordinates as ``%.9g`` (nine significant digits always round-trip a float32) and PLY
as binary little-endian float32. Files are written to a temporary name beside the target and
renamed into place, so a failure never leaves a half-written file.
"""

from __future__ import annotations

import os
import tempfile
from contextlib import contextmanager

import numpy as np

__all__ = ["write_obj", "write_ply", "atomic_path"]


@contextmanager
def atomic_path(path):
    """Yield a temporary path beside ``path``; rename it to ``path`` only if the block succeeds."""
    path = os.fspath(path)
    directory = os.path.dirname(os.path.abspath(path))
    stem, ext = os.path.splitext(os.path.basename(path))
    fd, tmp = tempfile.mkstemp(prefix=f".{stem}.", suffix=f".tmp{ext}", dir=directory)
    os.close(fd)
    try:
        yield tmp
        if os.path.exists(tmp):
            # mkstemp makes the file private (0600); an output gets the mode open() would give it
            umask = os.umask(0)
            os.umask(umask)
            os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def _face_lines(prefix, offsets, strings):
    s = strings
    bounds = zip(offsets[:-1].tolist(), offsets[1:].tolist())
    return "".join(f"{prefix} {' '.join(s[a:b])}\n" for a, b in bounds)


def write_obj(path, meshes):
    """Write meshes to one OBJ file, one ``o`` block each.

    Parameters
    ----------
    path : str or PathLike
    meshes : sequence of (name, MeshArrays, (4, 4) matrix or None)
        The matrix (world transform) is applied in float64 when given.

    Notes
    -----
    The active UV map is written as ``vt`` (deduplicated); loose edges as ``l`` lines.
    """
    with atomic_path(path) as tmp, open(tmp, "w", encoding="utf-8") as fh:
        fh.write("# Advanced Graphics Toolkit OBJ (float32-exact coordinates)\n")
        v_base = vt_base = 1
        for name, arrays, matrix in meshes:
            P = _transformed(arrays.positions, matrix)
            fh.write(f"o {name}\n")
            np.savetxt(fh, P, fmt="v %.9g %.9g %.9g")
            uv = arrays.attributes.get(arrays.active_uv) if arrays.active_uv else None
            vid = (arrays.corners + v_base).tolist()
            if uv is not None:
                uniq, uv_index = np.unique(uv.values, axis=0, return_inverse=True)
                np.savetxt(fh, uniq, fmt="vt %.9g %.9g")
                strings = [f"{v}/{t}" for v, t in zip(vid, (uv_index.ravel() + vt_base).tolist())]
                vt_base += len(uniq)
            else:
                strings = [str(v) for v in vid]
            fh.write(_face_lines("f", arrays.offsets, strings))
            loose = _loose_edges(arrays)
            if len(loose):
                np.savetxt(fh, loose + v_base, fmt="l %d %d")
            v_base += arrays.n_verts


def write_ply(path, arrays, matrix=None):
    """Write one mesh as binary little-endian PLY with float32 positions, faces and loose edges."""
    P = _transformed(arrays.positions, matrix).astype("<f4")
    sizes = np.diff(arrays.offsets)
    count_type, count_np = ("uchar", "<u1") if not sizes.size or sizes.max() < 256 else ("int", "<i4")
    loose = _loose_edges(arrays).astype("<i4")
    header = ["ply", "format binary_little_endian 1.0",
              "comment Advanced Graphics Toolkit (float32-exact)",
              f"element vertex {len(P)}", "property float x", "property float y", "property float z",
              f"element face {len(sizes)}", f"property list {count_type} int vertex_indices"]
    if len(loose):
        header += [f"element edge {len(loose)}", "property int vertex1", "property int vertex2"]
    header.append("end_header")
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        fh.write(("\n".join(header) + "\n").encode("ascii"))
        fh.write(P.tobytes())
        # each face record: count then indices, interleaved; build it as one byte buffer
        face_bytes = np.dtype(count_np).itemsize + 4 * sizes
        buf = np.zeros(int(face_bytes.sum()), dtype=np.uint8)
        starts = np.concatenate([[0], np.cumsum(face_bytes)[:-1]]).astype(np.int64)
        buf_counts = sizes.astype(count_np).view(np.uint8).reshape(len(sizes), -1)
        w = buf_counts.shape[1] if len(sizes) else 0
        for j in range(w):
            buf[starts + j] = buf_counts[:, j]
        idx_bytes = arrays.corners.astype("<i4").view(np.uint8).reshape(-1, 4)
        corner_face = np.repeat(np.arange(len(sizes)), sizes)
        corner_pos = starts[corner_face] + w + 4 * (np.arange(len(arrays.corners)) - arrays.offsets[corner_face])
        for j in range(4):
            buf[corner_pos + j] = idx_bytes[:, j]
        fh.write(buf.tobytes())
        fh.write(loose.tobytes())


def _transformed(positions, matrix):
    if matrix is None:
        return positions
    M = np.asarray(matrix, dtype=np.float64)
    if np.array_equal(M, np.eye(4)):
        return positions
    return positions @ M[:3, :3].T + M[:3, 3]


def _loose_edges(arrays):
    topo = arrays.topology()
    face_edge = np.zeros(topo.n_edges, dtype=bool)
    face_edge[topo.corner_edge] = True
    mesh_sorted = topo.edge_index(arrays.edges[:, 0], arrays.edges[:, 1])
    return arrays.edges[~face_edge[mesh_sorted]]
