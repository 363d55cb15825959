"""A small compressed-sparse-row operator, numpy only (scipy optional as a fast path).

Refinement schemes build one :class:`CSR` per level, ``new_values = S @ old_values``, and the
same operator carries positions, colours, weights or any float attribute of shape ``(n,)`` or
``(n, k)``. Two operators compose with ``@`` (``S2 @ S1``), so several levels can be frozen into
one matrix; applying the levels one after the other is usually cheaper (the composed stencil
grows with every level), which is what :class:`OperatorChain` does.

Example
-------
>>> import numpy as np
>>> S = CSR.from_coo([0, 0, 1], [0, 1, 1], [0.5, 0.5, 1.0], (2, 2))
>>> S @ np.array([[0.0], [2.0]])
array([[1.],
       [2.]])
"""

from __future__ import annotations

import numpy as np

from ..mesh.arrays import ragged_arange

__all__ = ["CSR", "OperatorChain", "LazyChain", "use_scipy", "scipy_active"]

try:  # optional fast path: scipy's C kernel for the sparse-dense product
    import scipy.sparse as _sp
except ImportError:  # pragma: no cover - Blender ships without scipy
    _sp = None

_USE_SCIPY = _sp is not None


def use_scipy(flag):
    """Switch the scipy fast path on or off (no effect when scipy is missing); returns the old flag."""
    global _USE_SCIPY
    old = _USE_SCIPY
    _USE_SCIPY = bool(flag) and _sp is not None
    return old


def scipy_active():
    """Whether products currently go through scipy."""
    return _USE_SCIPY


class CSR:
    """Sparse matrix in compressed-sparse-row form.

    Parameters
    ----------
    indptr : (m + 1,) int64
        Row ``i`` owns entries ``indptr[i]:indptr[i + 1]``.
    indices : (nnz,) int64
        Column of every entry (sorted within rows by :meth:`from_coo`; operators assembled row
        by row may list a row's columns in another order, or repeat one, which products sum).
    data : (nnz,) float64
        Value of every entry.
    shape : (int, int)
    """

    __slots__ = ("indptr", "indices", "data", "shape", "_scipy", "_rows")

    def __init__(self, indptr, indices, data, shape):
        self.indptr = np.asarray(indptr, dtype=np.int64)
        self.indices = np.asarray(indices, dtype=np.int64)
        self.data = np.asarray(data, dtype=np.float64)
        self.shape = (int(shape[0]), int(shape[1]))
        if self.indptr.shape != (self.shape[0] + 1,) or self.indptr[-1] != self.indices.size:
            raise ValueError("indptr does not match the number of rows or entries")
        if self.indices.size != self.data.size:
            raise ValueError("indices and data differ in length")
        self._scipy = None
        self._rows = None

    # -- construction ---------------------------------------------------------------------
    @classmethod
    def from_coo(cls, rows, cols, vals, shape, sum_duplicates=True, drop_zeros=True):
        """Build from triplets; duplicate ``(row, col)`` pairs are summed.

        Parameters
        ----------
        rows, cols : (nnz,) int
        vals : (nnz,) float
        shape : (int, int)
        """
        rows = np.asarray(rows, dtype=np.int64)
        cols = np.asarray(cols, dtype=np.int64)
        vals = np.asarray(vals, dtype=np.float64)
        m, n = int(shape[0]), int(shape[1])
        if drop_zeros:
            keep = vals != 0.0
            if not keep.all():
                rows, cols, vals = rows[keep], cols[keep], vals[keep]
        if sum_duplicates and rows.size:
            keys = rows * n + cols
            order = np.argsort(keys, kind="stable")
            keys = keys[order]
            first = np.ones(keys.size, dtype=bool)
            first[1:] = keys[1:] != keys[:-1]
            starts = np.flatnonzero(first)
            vals = np.add.reduceat(vals[order], starts)
            keys = keys[starts]
            rows, cols = keys // n, keys % n
        else:
            order = np.argsort(rows, kind="stable")
            rows, cols, vals = rows[order], cols[order], vals[order]
        indptr = np.zeros(m + 1, dtype=np.int64)
        np.cumsum(np.bincount(rows, minlength=m), out=indptr[1:])
        return cls(indptr, cols, vals, (m, n))

    @classmethod
    def identity(cls, n):
        ar = np.arange(n, dtype=np.int64)
        return cls(np.arange(n + 1, dtype=np.int64), ar, np.ones(n), (n, n))

    @classmethod
    def vstack(cls, blocks):
        """Stack operators with equal column counts on top of each other."""
        n = blocks[0].shape[1]
        if any(b.shape[1] != n for b in blocks):
            raise ValueError("vstack needs equal column counts")
        ptr = [np.zeros(1, np.int64)]
        base = 0
        for b in blocks:
            ptr.append(b.indptr[1:] + base)
            base += b.indptr[-1]
        return cls(np.concatenate(ptr), np.concatenate([b.indices for b in blocks]),
                   np.concatenate([b.data for b in blocks]), (sum(b.shape[0] for b in blocks), n))

    # -- queries --------------------------------------------------------------------------
    @property
    def nnz(self):
        return int(self.indices.size)

    @property
    def nbytes(self):
        return int(self.indptr.nbytes + self.indices.nbytes + self.data.nbytes)

    @property
    def row_of_entry(self):
        """(nnz,) int64 row of every entry."""
        if self._rows is None:
            self._rows = np.repeat(np.arange(self.shape[0], dtype=np.int64), np.diff(self.indptr))
        return self._rows

    def row_sums(self):
        return np.bincount(self.row_of_entry, weights=self.data, minlength=self.shape[0])

    def toarray(self):
        out = np.zeros(self.shape)
        np.add.at(out, (self.row_of_entry, self.indices), self.data)
        return out

    def head(self, m):
        """The first ``m`` rows."""
        m = int(m)
        ptr = self.indptr[: m + 1]
        return CSR(ptr, self.indices[: ptr[-1]], self.data[: ptr[-1]], (m, self.shape[1]))

    def take_rows(self, rows):
        """The operator restricted to ``rows`` (in that order): (len(rows), n) CSR."""
        rows = np.asarray(rows, dtype=np.int64)
        lengths = np.diff(self.indptr)[rows]
        pos = ragged_arange(self.indptr[rows], lengths)
        ptr = np.zeros(rows.size + 1, dtype=np.int64)
        np.cumsum(lengths, out=ptr[1:])
        return CSR(ptr, self.indices[pos], self.data[pos], (rows.size, self.shape[1]))

    def sum_duplicates(self):
        """Canonical form: columns sorted within rows, repeated ``(row, col)`` entries summed.

        Operators built row by row may repeat a column within a row on degenerate meshes
        (two faces sharing more than an edge); products are unaffected.
        """
        return CSR.from_coo(self.row_of_entry, self.indices, self.data, self.shape)

    def to_scipy(self):
        if _sp is None:
            raise ImportError("scipy is not available")
        return _sp.csr_matrix((self.data, self.indices, self.indptr), shape=self.shape)

    def __repr__(self):
        return f"CSR(shape={self.shape}, nnz={self.nnz})"

    # -- products -------------------------------------------------------------------------
    def __matmul__(self, other):
        if isinstance(other, CSR):
            return self._matmul_csr(other)
        X = np.asarray(other)
        if X.shape[0] != self.shape[1]:
            raise ValueError(f"operator has {self.shape[1]} columns, values have {X.shape[0]} rows")
        if X.dtype.kind not in "fc":
            X = X.astype(np.float64)
        if _USE_SCIPY:
            if self._scipy is None:
                self._scipy = self.to_scipy()
            return np.asarray(self._scipy @ X)
        return self._matmul_dense(X)

    def _matmul_dense(self, X):
        out_shape = (self.shape[0],) + X.shape[1:]
        dtype = np.result_type(X.dtype, np.float64)
        if self.nnz == 0:
            return np.zeros(out_shape, dtype=dtype)
        flat = X.reshape(X.shape[0], -1)
        if dtype.kind == "c":
            prod = flat[self.indices]
            prod *= self.data[:, None]
            out = np.zeros((self.shape[0], flat.shape[1]), dtype=dtype)
            np.add.at(out, self.row_of_entry, prod)
            return out.reshape(out_shape)
        # one contiguous column at a time: 1-D gathers and bincount are several times faster
        # than gathering (nnz, k) rows
        cols = np.ascontiguousarray(flat.T, dtype=np.float64)
        return np.ascontiguousarray(self.matmul_columns(cols).T).reshape(out_shape)

    def matmul_columns(self, XT, out=None):
        """Product on column-major values: ``XT`` (k, n) float64 -> (k, m) float64 (numpy only).

        The layout the fast refinement stencils use (every value column contiguous).
        """
        XT = np.asarray(XT, dtype=np.float64)
        if XT.ndim != 2 or XT.shape[1] != self.shape[1]:
            raise ValueError(f"expected values of shape (k, {self.shape[1]}), got {XT.shape}")
        k, m = XT.shape[0], self.shape[0]
        if out is None:
            out = np.empty((k, m))
        if self.nnz == 0:
            out[...] = 0.0
            return out
        starts = self.indptr[:-1]
        nonempty = starts < self.indptr[1:]
        every = bool(nonempty.all())
        if not every:
            starts = starts[nonempty]
        vals = np.empty(self.nnz)
        for j in range(k):
            np.take(XT[j], self.indices, out=vals, mode="clip")   # valid indices: no checks
            vals *= self.data
            if every:
                out[j] = np.add.reduceat(vals, starts)
            else:
                out[j] = 0.0
                out[j, nonempty] = np.add.reduceat(vals, starts)
        return out

    def _matmul_csr(self, B):
        if self.shape[1] != B.shape[0]:
            raise ValueError(f"cannot compose {self.shape} with {B.shape}")
        # every entry (i, j, a) of self expands to row j of B, scaled by a
        lengths = np.diff(B.indptr)[self.indices]
        starts = B.indptr[self.indices]
        pos = ragged_arange(starts, lengths)
        rows = np.repeat(self.row_of_entry, lengths)
        vals = np.repeat(self.data, lengths) * B.data[pos]
        return CSR.from_coo(rows, B.indices[pos], vals, (self.shape[0], B.shape[1]))


class Masks:
    """Sparse rows kept as unsorted triplets and applied by ``bincount``: ``L @ X`` without
    assembling a CSR (no sort of the entries), for an operator applied once, e.g. the limit
    masks behind a reported limit error. ``Masks(...).csr()`` gives the assembled operator."""

    def __init__(self, rows, cols, vals, shape):
        self.rows = np.asarray(rows, dtype=np.int64)
        self.cols = np.asarray(cols, dtype=np.int64)
        self.vals = np.asarray(vals, dtype=np.float64)
        self.shape = (int(shape[0]), int(shape[1]))

    def csr(self):
        return CSR.from_coo(self.rows, self.cols, self.vals, self.shape)

    def __matmul__(self, X):
        X = np.asarray(X, dtype=np.float64)
        if X.shape[0] != self.shape[1]:
            raise ValueError(f"expected {self.shape[1]} rows, got {X.shape[0]}")
        X2 = X.reshape(X.shape[0], -1)
        out = np.empty((self.shape[0], X2.shape[1]))
        for k in range(X2.shape[1]):
            out[:, k] = np.bincount(self.rows, weights=self.vals * X2[self.cols, k], minlength=self.shape[0])
        return out.reshape((self.shape[0],) + X.shape[1:])


class OperatorChain:
    """Levels of refinement applied one after the other: ``chain @ X = S_k @ ... @ S_1 @ X``.

    Parameters
    ----------
    ops : sequence of CSR, first level first.
    """

    def __init__(self, ops):
        self.ops = list(ops)
        for a, b in zip(self.ops, self.ops[1:]):
            if b.shape[1] != a.shape[0]:
                raise ValueError("consecutive levels do not fit together")

    @property
    def shape(self):
        if not self.ops:
            raise ValueError("empty chain")
        return (self.ops[-1].shape[0], self.ops[0].shape[1])

    @property
    def nbytes(self):
        return sum(op.nbytes for op in self.ops)

    @property
    def built(self):
        return True

    def __len__(self):
        return len(self.ops)

    def __matmul__(self, X):
        for op in self.ops:
            X = op @ X
        return X

    def composed(self):
        """The single matrix ``S_k @ ... @ S_1`` (its stencils grow with every level)."""
        out = self.ops[0]
        for op in self.ops[1:]:
            out = op @ out
        return out

    def __repr__(self):
        return f"OperatorChain(levels={len(self.ops)}, shape={self.shape})"


class LazyChain(OperatorChain):
    """An :class:`OperatorChain` whose CSR levels are assembled on first use.

    For refinements whose structured stencils do the everyday work: the CSR matrices are the
    reference (tests, composition, explicit export) and cost as much as the rest of a topology
    step to assemble, so a fresh refinement skips them until asked. ``len``, ``shape`` and
    :attr:`built` never build; :attr:`nbytes` counts only what is built.

    Parameters
    ----------
    build : callable
        ``build() -> list of CSR``, first level first.
    shapes : sequence of (int, int)
        The levels' shapes.
    """

    def __init__(self, build, shapes):
        self._build = build
        self._shapes = [tuple(int(v) for v in sh) for sh in shapes]
        self._ops = None

    @property
    def ops(self):
        if self._ops is None:
            ops = list(self._build())
            if [op.shape for op in ops] != self._shapes:
                raise RuntimeError("internal: the rebuilt levels do not have the expected shapes")
            self._ops = ops
            self._build = None
        return self._ops

    @property
    def built(self):
        return self._ops is not None

    def __len__(self):
        return len(self._shapes)

    @property
    def shape(self):
        if not self._shapes:
            raise ValueError("empty chain")
        return (self._shapes[-1][0], self._shapes[0][1])

    @property
    def nbytes(self):
        return sum(op.nbytes for op in self._ops) if self._ops is not None else 0

    def __repr__(self):
        return f"LazyChain(levels={len(self)}, built={self.built})"
