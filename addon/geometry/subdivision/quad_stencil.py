"""The structured fast path of one Catmull-Clark level on a quad mesh (:class:`_Stencil`).

Face, edge and vertex points from gathers and ``bincount`` over corner-major corners (numpy),
or one pass over the faces in C (:mod:`..native`); the special vertices and edges (creases,
boundaries, irregular faces) keep their exact CSR rows. Applying it gives exactly the level's
CSR product, to rounding.
"""

from __future__ import annotations

import numpy as np

from .. import native
from .refine import LevelStencil


class _Stencil(LevelStencil):
    """One Catmull-Clark level applied from its structure, numpy only (``apply_columns``).

    Per value column, with ``Q[c] = x[corner c] + (face point of c's face)`` for every corner:

    - face point: the face mean of ``x[corners]``;
    - smooth edge point: ``(Q_lo + Q_hi) / 4``, the ``Q`` of its two sides (the two ends and the
      two face points);
    - smooth vertex point: ``(n - 2)/n x + 1/n**2 S`` with ``S`` the sum, over the corners at the
      vertex, of the ``Q`` of the corner before it (each edge neighbour and each adjacent face
      point once).

    On all-quad levels the corners are laid out corner-major (corner ``k`` of every face, then
    corner ``k + 1``), so face sums and the face-point broadcast are contiguous, and edge and
    vertex sums are one ``bincount`` each over the corners (cheaper than gathering two sides
    per edge); other levels gather the two sides per edge. Rows on other rules (creases,
    corners, boundaries, blends, open or non-manifold fans) are recomputed from the exact CSR
    rows (``fix``). Everything runs in quarters (exact, a power of two), so that no pass over
    the edges rescales.
    """

    def __init__(self, n, E, F, corners, edges, fstart, sizes, a, b, c_lo, c_hi, fix_rows, fix,
                 corner_edge):
        self.n, self.E, self.F = n, E, F
        self.shape = (n + E + F, n)
        self.quads = bool(F) and bool(np.all(sizes == 4))
        self._fm = (np.append(fstart, corners.size).astype(np.int64), corners, corner_edge)
        self._planes = None
        if not self.quads:
            self.corners = corners
            self.lo = np.ascontiguousarray(edges[:, 0])
            self.hi = np.ascontiguousarray(edges[:, 1])
            self.c_lo, self.c_hi = c_lo, c_hi
        elif not native.available():        # the numpy path's corner-major layout only
            self.planes
        self.fstart, self.sizes, self.m = fstart, sizes, sizes.astype(np.float64)
        self.a, self.b4, self.b = a, 4.0 * b, b
        self.fix_rows, self.fix = fix_rows, fix

    @property
    def planes(self):
        """Quads, corner-major (corner ``k`` of every face, then ``k + 1``): the corners, the
        vertex after each corner and the edge each corner leaves by (numpy path)."""
        if self._planes is None:
            _, corners, corner_edge = self._fm
            q = corners.reshape(self.F, 4)
            self._planes = (np.ascontiguousarray(q.T).reshape(-1),
                            np.ascontiguousarray(np.roll(q, -1, axis=1).T).reshape(-1),
                            np.ascontiguousarray(corner_edge.reshape(self.F, 4).T).reshape(-1))
            if not native.available():
                self._fm = None
        return self._planes

    @property
    def face_major(self):
        """(offsets, corners, corner_edge) face by face (native path)."""
        if self._fm is None:
            corners, _, side_edge = self._planes
            F = self.F
            self._fm = (np.arange(0, 4 * F + 1, 4, dtype=np.int64),
                        np.ascontiguousarray(corners.reshape(4, F).T).reshape(-1),
                        np.ascontiguousarray(side_edge.reshape(4, F).T).reshape(-1))
        return self._fm

    @property
    def nbytes(self):
        arrays = [self.a, self.b4, self.b, self.fix_rows]
        arrays += list(self._fm or ()) + list(self._planes or ())
        if not self.quads:
            arrays += [self.lo, self.hi, self.c_lo, self.c_hi]
        return sum(a.nbytes for a in arrays) + self.fix.nbytes

    @property
    def work_size(self):
        """float64 scratch values :meth:`apply_columns` needs (``work``)."""
        return 4 * self.F + 2 * self.E + self.F + self.n if self.quads else \
            self.corners.size + 2 * self.E + self.F + self.n

    def apply_rows(self, X, out):
        """Row-major form through the native kernel: (n, k) C-contiguous float64 ->
        ``out`` (n + E + F, k) float64."""
        offsets, corners, corner_edge = self.face_major
        native.cc_level(offsets, corners, corner_edge, self.a, self.b, X, out, self.E)
        if self.fix_rows.size:
            native.csr_rows(self.fix, self.fix_rows, X, out)
        return out

    def apply_columns(self, XT, out=None, work=None):
        """(k, n) float64 -> (k, n + E + F) float64; ``out`` may be a strided view, ``work``
        a reusable float64 scratch buffer of at least :attr:`work_size` values."""
        k = XT.shape[0]
        n, E, F = self.n, self.E, self.F
        out, work = self._buffers(XT, out, work)
        if self.quads:
            corners, after, side_edge = self.planes
        else:
            corners = self.corners
        C = corners.size
        G, t_lo, t_hi, fq, xq = (work[:C], work[C:C + E], work[C + E:C + 2 * E],
                                 work[C + 2 * E:C + 2 * E + F],
                                 work[C + 2 * E + F:C + 2 * E + F + n])
        for j in range(k):
            x = XT[j]
            np.multiply(x, 0.25, out=xq)
            np.take(xq, corners, out=G, mode="clip")  # indices are valid: skip the checks
            if self.quads:
                # face points: sums of the four corner planes (numpy loops; a BLAS product
                # would wake OpenBLAS's spinning threads, which compete with Blender's own)
                G4 = G.reshape(4, F)
                np.add(G4[0], G4[1], out=fq)
                fq += G4[2]
                fq += G4[3]
                out[j, n + E:] = fq
                fq *= 0.25
                G4 += fq                                    # Q / 4
                out[j, n:n + E] = np.bincount(side_edge, weights=G, minlength=E)
                s = np.bincount(after, weights=G, minlength=n)
            else:
                if F:
                    np.multiply(np.add.reduceat(G, self.fstart), 4.0 / self.m, out=fq)
                    out[j, n + E:] = fq
                    fq *= 0.25
                    G += np.repeat(fq, self.sizes)
                np.take(G, self.c_lo, out=t_lo, mode="clip")
                np.take(G, self.c_hi, out=t_hi, mode="clip")
                np.add(t_lo, t_hi, out=out[j, n:n + E])     # edge points
                s = np.bincount(self.hi, weights=t_lo, minlength=n)
                s += np.bincount(self.lo, weights=t_hi, minlength=n)
            s *= self.b4
            self._vertex_points(out[j, :n], x, s)                    # vertex points
        return self._fixed_rows(XT, out)
