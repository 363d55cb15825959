"""Adaptive-octree marching cubes: implicit surface -> closed, oriented triangle mesh.

Cells: marching cubes with each ambiguous face decided by the field sampled at its centre
(:mod:`.cubes`; the older six-tetrahedra split, :mod:`.tetrahedra`, on request). One vertex per
sign-change cube edge, as Blender's polygonizer, and the topology of the field wherever the
face samples resolve it (see :mod:`.cubes` for why a tetrahedral split gets handles wrong).
The result is a closed 2-manifold wherever the grid surrounds the surface (it does: the grid
holds the field's bounds with a cell of margin), oriented outward (F decreases).

Error: the reported figure (``error``) is the distance of the faces from the surface, measured
between the vertices (:mod:`.distance`); the vertex residual is ``vertex_error``.

The lattice: planes ``origin + i h`` along each axis, except that the field's critical points
with a neck or gap under 1.5 cells across (:mod:`.critical`: where a thin neck, gap or ring
could be joined or split by where the planes fall) that a mesh marched there would put on the
wrong side of ``T`` are made lattice points, the nearest plane of each axis moved onto them or
a plane added (``_lattice_axes``; see ``_run`` for how a point is found wrong): still one
rectilinear grid, crack-free, and each such point is sampled with the field's own sign.

Why no cracks: the octree (the lecture's adaptive scheme) subdivides only cells whose
conservative field interval contains the threshold (``field.interval``, an interval or
Lipschitz bound, so a thin feature is never skipped for lack of a sample) and discards the
rest; a discarded cell has all its corners on one side of the threshold, so the output is
exactly that of marching cubes on the full fine grid (``adaptive=False`` computes it that
way), only without evaluating the empty space. Testing stops at the level where a test costs
more than the lattice points it could save (blocks of 4 cells for metaballs, 2 for SDF bounds);
the blocks that survive are evaluated on their lattice, and when they cover half the grid or
more the plain grid is evaluated instead (same output, cheaper), so adaptive is never much
slower than uniform.

Creases: where the surface turns sharply inside a cube, the table's diagonal of a quad can
cut across the crease; such edges are flipped to the quad's other diagonal where the field
says the new edge and triangles are nearer the surface (:mod:`.flips`): the same vertices and
topology, the largest distance a third lower on the benchmarks.

Vertices: the lecture's linear interpolation ``t = (T - F(P1)) / (F(P2) - F(P1))`` on each
sign-change edge (``newton_steps=0``), else the root of ``F - T`` on that edge by safeguarded
Newton (Newton steps along the edge, bisection of the bracket where a step would leave it or
shrink too slowly): the ends straddle ``T``, so it converges whatever the gradient, to the
rounding level of ``F`` (about ``1e-15``), also at pinch points where ``|grad F| -> 0`` and
Newton along the gradient stalls or overshoots; each vertex stays on its edge, so the mesh is
the same. Newton steps along the gradient ``v -= (F(v) - T) grad F / |grad F|^2`` then move
only vertices still above rounding (non-smooth fields), and only where they lower
``|F - T| / |grad F|`` within half a cell. Normals are the normalised analytic gradient.
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass, field as dc_field

import numpy as np

from .. import native
from ..mesh.bounds import row_norms
from ..occlusion.raycast import ray_triangle
from .critical import critical_points
from .closed_mesh import closed_topology
from .cubes import extract_cubes, whole_table
from .tetrahedra import extract_tetrahedra
from .distance import mesh_distance
from .error import surface_error
from .flips import flip_creased_edges
from .refine import refine_to_error

__all__ = ["polygonize", "Polygonization"]

_CORNER = np.array([[c & 1, (c >> 1) & 1, (c >> 2) & 1] for c in range(8)], dtype=np.int64)
_MAX_AXIS = 1 << 19  # lattice ids * 8 must fit in int64
_GRID_FRACTION = 0.5  # adaptive: above this share of the lattice, evaluate the whole grid
_EDGE_STEPS = 60  # a cap: the edge root finder stops each vertex at F's rounding level
_NATIVE_BLOCK = 4  # native marcher: interval test per block of 4^3 cells (measured: 4 < 8 < 2)
_ALIGN_ROUNDS = 3  # re-marchings on planes through the critical points the mesh got wrong


@dataclass
class Polygonization:
    """A polygonized implicit surface.

    Attributes
    ----------
    positions : (n, 3) float64
    offsets : (F + 1,) int64
    corners : (3F,) int64
        Triangles, counter-clockwise seen from outside.
    normals : (n, 3) float64
        Unit outward normals from the analytic gradient.
    cell_size : float
    cells : int
        Finest-level cells evaluated (the leaves of the octree, or the whole grid).
    octree_cells : int
        Cells tested at all levels.
    error : dict
        :func:`~.distance.mesh_distance` of the output: the distance of its faces from the
        surface, relative to its bounding-box diagonal (``max``, ``mean``) and in scene units
        (``max_abs``, ``mean_abs``); empty when not measured.
    vertex_error : dict
        :func:`~.error.surface_error` at the vertices (first-order residual, ~1e-16 with edge
        roots), the same keys.
    measure_time_s : float
        Time the distance measurement took (not in ``time_s``).
    flips : int
        Creased edges flipped to the other diagonal of their quad (:mod:`.flips`).
    critical_points : int
        Critical points of the field with a neck or gap under 1.5 cells across that the
        uniform lattice got wrong, through which the lattice was laid (:mod:`.critical`,
        ``_lattice_axes``; marching cubes only).
    topology : ClosedTopology or None
        With ``topology=True``: :func:`~.closed_mesh.closed_topology` of the output (its edges
        and components, verified closed, manifold and oriented; None where it is not), as
        verified on the array ``topology_of``; read it through :meth:`closed_topology`.
    refine : dict
        With ``target_error`` (adaptive refinement, :mod:`.refine`): ``rounds``, ``splits``
        (edges split: new vertices), ``refined_faces`` (faces cut), ``blocked``, ``flips``,
        ``capped`` (why it stopped above the target, else None), ``base_vertices``,
        ``base_faces``, ``base_time_s``; empty otherwise.
    """

    positions: np.ndarray
    offsets: np.ndarray
    corners: np.ndarray
    normals: np.ndarray
    cell_size: float
    cells: int
    octree_cells: int
    error: dict = dc_field(default_factory=dict)
    field_evaluations: int = 0
    time_s: float = 0.0
    vertex_error: dict = dc_field(default_factory=dict)
    measure_time_s: float = 0.0
    method: str = "cubes"
    flips: int = 0
    critical_points: int = 0
    refine: dict = dc_field(default_factory=dict)
    topology: object = None
    topology_of: object = None

    def closed_topology(self):
        """:func:`~.closed_mesh.closed_topology` of the triangles ``corners`` as they are: the
        one verified with ``topology=True`` while ``corners`` is still the array it checked,
        else computed now (a mesh replaced after polygonizing is checked itself)."""
        if self.topology_of is not None and self.topology_of is self.corners:
            return self.topology
        return closed_topology(len(self.positions), self.corners.reshape(-1, 3))


def polygonize(field, cell_size=None, *, target_error=None, adaptive=True, newton_steps=1,
               edge_steps=None, max_cells=20_000_000, method="cubes", measure=True, flip=True,
               refine=True, max_vertices=4_000_000, topology=False):
    """Polygonize ``field.values(x) = field.threshold`` into a closed, oriented triangle mesh.

    Parameters
    ----------
    field : MetaballField or SDFField
        Anything with ``threshold``, ``values``, ``values_and_gradients``, ``interval(C, half)``,
        ``bounds()`` and ``feature_size()``.
    cell_size : float, optional
        Edge of the finest cells, in the field's units. Default: a function of the smallest
        feature (1/8 of the smallest element radius), at most 256 cells along the bounds.
    target_error : float, optional
        The largest measured distance of the mesh from the surface, relative to the
        bounding-box diagonal. With ``refine`` (default): a base mesh at ``cell_size`` (default:
        1/10 of the smallest element radius, within 1/256 and 1/16 of the bounds), where the
        topology is right, then error-driven adaptive refinement of its triangles
        (:mod:`.refine`: longest-edge bisection of the faces whose measured distance is above
        the target, new vertices on the surface) until the measured maximum is at most this, or
        a cap (``refine['capped']`` says which). ``refine=False``: the largest uniform cell
        (found within ~15 % by the error's h^2 model, up to 8 runs) that meets it.
    adaptive : bool
        Octree with interval culling (default) or every cell of the uniform grid.
    newton_steps : int
        0: the lecture's linear interpolation only. Otherwise each vertex is the root of
        ``F - T`` on its edge, then up to this many Newton steps along the gradient where the
        root is still above rounding and a step lowers ``|F - T| / |grad F|``.
    edge_steps : int, optional
        Cap on the safeguarded Newton iterations along each edge (0: off, linear interpolation
        and gradient Newton steps only, as before); default 60 when ``newton_steps > 0``, else
        0. Each vertex stops at the rounding level of ``F``, typically after 4 iterations.
    max_cells : int
        Refuse (ValueError) a level with more cells than this.
    method : {'cubes', 'tetrahedra'}
        Marching cubes with ambiguous faces decided by the field at their centres
        (:mod:`.cubes`, default) or the six Kuhn tetrahedra per cube.
    measure : bool
        Measure the distance of the faces from the surface (``error``; always with
        ``target_error``).
    flip : bool
        Flip the edges that cut across a crease of the surface to the other diagonal of their
        quad where that brings the mesh nearer the surface (:mod:`.flips`; same vertices and
        topology).
    refine : bool
        With ``target_error``: adaptive refinement (default) or the uniform cell search.
    max_vertices : int
        With ``target_error`` and ``refine``: the refinement stops before it would exceed this.
    topology : bool
        Also verify the output's closed topology (``topology``; what the operator builds its
        mesh from): with the native marcher on two threads (:func:`~..native.threads`) beside
        the distance measurement, which then times both.

    Returns
    -------
    Polygonization

    Raises
    ------
    ValueError
        Empty result (the field never crosses the threshold), a cell size that is not a
        positive number or would need more than ``max_cells`` cells.

    Examples
    --------
    >>> from addon.geometry.implicit.sdf import Sphere, sdf_field
    >>> p = polygonize(sdf_field(Sphere(radius=1.0)), 0.25)
    >>> len(p.positions) - 3 * (len(p.offsets) - 1) // 2 + (len(p.offsets) - 1)  # V - E + F
    2
    """
    start = time.perf_counter()
    bounds = field.bounds()
    if bounds is None:
        raise ValueError("the field never reaches the threshold: nothing to polygonize "
                         "(every element is negative or has zero stiffness)")
    lo, hi = (np.asarray(b, dtype=np.float64) for b in bounds)
    extent = float((hi - lo).max())
    if newton_steps < 0:
        raise ValueError("newton_steps must be >= 0")
    if edge_steps is None:
        edge_steps = _EDGE_STEPS if newton_steps else 0
    if edge_steps < 0:
        raise ValueError("edge_steps must be >= 0")
    if method not in ("cubes", "tetrahedra"):
        raise ValueError(f"method must be 'cubes' or 'tetrahedra' (got {method!r})")
    opts = (adaptive, newton_steps, edge_steps, max_cells, method, measure or target_error, flip)
    if cell_size is None:
        cell_size = min(field.feature_size() / 8.0, extent / 256.0) if field.feature_size() > 0 \
            else extent / 256.0
        cell_size = max(cell_size, extent / 256.0)
        if target_error is None:
            return _run(field, lo, hi, cell_size, *opts, start, topology)
        if refine:  # the base: 1/10 of the smallest radius, where the topology is right
            feature = field.feature_size()
            cell_size = min(max(feature / 10.0 if feature > 0 else 0.0, extent / 256.0),
                            extent / 16.0)
    else:
        cell_size = float(cell_size)
        if not (math.isfinite(cell_size) and cell_size > 0):
            raise ValueError(f"cell size must be a finite number > 0 (got {cell_size})")
        if target_error is None:
            return _run(field, lo, hi, cell_size, *opts, start, topology)
    target_error = float(target_error)
    if not (math.isfinite(target_error) and target_error > 0):
        raise ValueError(f"target error must be a finite number > 0 (got {target_error})")
    if refine:
        result = _refined(field, lo, hi, cell_size, target_error, opts, max_vertices, start)
    else:
        result = _search(field, lo, hi, cell_size, target_error, opts, start)
    if topology:
        result.topology = closed_topology(len(result.positions), result.corners.reshape(-1, 3))
        result.topology_of = result.corners
    return result


def _refined(field, lo, hi, h, target, opts, max_vertices, start):
    """The base mesh at cell ``h`` refined until its measured maximum distance is at most
    ``target`` (relative to the base's diagonal) or a cap (:mod:`.refine`), then measured as
    every result is. Should the final measurement still exceed the target, the refinement goes
    on with the target lowered by the excess. Where splits are blocked (fold-overs across a
    crease or slot narrower than a cell, which edge splits cannot follow) with samples still
    above the target, the base cell shrinks by 0.85 and the whole runs again (up to 4 times),
    from a base with the first base's topology only (components and Euler characteristic: a
    marching-cubes mesh's topology is not monotone in the cell, and the first base's is the
    one asked for); when none meets the target, the nearest such result (``refine['capped']``
    says why it stopped, ``refine['bases']`` how many bases were tried)."""
    spent, topology, best = 0.0, None, None
    for attempt in range(_BASES):
        got = _refine_once(field, lo, hi, h, target, opts, max_vertices, start, topology)
        h *= _BASE_SHRINK
        if got is None:  # another topology at this cell
            continue
        result, base_time, spent_here, topology = got
        spent += spent_here
        result.refine.update(bases=attempt + 1, base_time_s=base_time)
        if best is None or result.error["max"] < best.error["max"]:
            best = result
        if result.error["max"] <= target or result.refine["capped"] != "blocked":
            break
    best.time_s = time.perf_counter() - start - spent
    return best


_BASES = 5  # base cells tried where splits are blocked: h, 0.85 h, ... 0.52 h
_BASE_SHRINK = 0.85


def _refine_once(field, lo, hi, h, target, opts, max_vertices, start, topology=None):
    """One base at cell ``h`` and its refinement: ``(result, base time, measurement time,
    base topology)``, or None when ``topology`` is given and the base's differs."""
    adaptive, newton_steps, edge_steps, max_cells, method, _, flip = opts
    base = _run(field, lo, hi, h, adaptive, newton_steps, edge_steps, max_cells, method, False,
                flip, start)
    base_time = time.perf_counter() - start
    faces = base.corners.reshape(-1, 3)
    topo = closed_topology(len(base.positions), faces)
    mine = None if topo is None else (topo.n_components,
                                      len(base.positions) - topo.n_edges + len(faces))
    if topology is not None and mine != topology:
        return None
    V, faces, normals = base.positions, base.corners.reshape(-1, 3), base.normals
    diagonal = float(np.linalg.norm(V.max(axis=0) - V.min(axis=0)))
    goal, total, spent = target * diagonal, None, 0.0
    for _ in range(3):
        V, faces, normals, stats = refine_to_error(field, V, faces, normals, h, goal, flip=flip,
                                                   max_vertices=max_vertices)
        if total is None:
            total = stats
        else:
            for key in ("rounds", "splits", "refined_faces", "blocked", "flips", "evaluations"):
                total[key] += stats[key]
            total["capped"], total["sample_max"] = stats["capped"], stats["sample_max"]
        F, G = field.values_and_gradients(V)
        result = _result(field, V, faces, F, G, h, True, start, closed=True, flip=False,
                         cells=base.cells, octree_cells=base.octree_cells,
                         field_evaluations=base.field_evaluations + total["evaluations"] + len(V),
                         method=base.method)
        spent += result.measure_time_s
        if result.error["max"] <= target or total["capped"]:
            break
        goal *= 0.95 * target / result.error["max"]
    result.flips = base.flips + total["flips"]
    total.update(base_vertices=len(base.positions), base_faces=len(base.corners) // 3)
    result.refine = total
    return result, base_time, spent, mine


def _search(field, lo, hi, h, target, opts, start):
    """The largest uniform cell (within ~15 %) whose measured maximum distance is <= ``target``.

    The distance of a flat facet from a smooth surface goes as the square of the cell, so each
    run predicts the next cell as ``h sqrt(target / max)`` (x 0.95, clamped to [h/2, 2h]):
    smaller while the maximum is above the target, larger while it is well below. Returns the
    passing run with the largest cell (its ``time_s`` counts every run and every measurement
    but its own); the last run when none passes within 8 runs or before the cell limit."""
    best = last = None
    for _ in range(8):
        try:
            last = _run(field, lo, hi, h, *opts, start)
        except ValueError:
            if last is None:
                raise
            break  # finer would be too many cells: keep the best one found
        mx = last.error["max"]
        ok = mx <= target
        if ok and (best is None or last.cell_size > best.cell_size):
            best = last
        f = min(2.0, max(0.5, 0.95 * math.sqrt(target / mx))) if mx > 0 else 2.0
        if ok and f < 1.15:
            break
        if not ok:
            f = min(f, 0.9)
            if best is not None and h * f <= best.cell_size:
                break  # a larger passing cell is known
        h *= f
    result = best or last
    result.time_s = time.perf_counter() - start - result.measure_time_s
    return result


def _run(field, lo, hi, h, adaptive, newton_steps, edge_steps, max_cells, method, measure, flip,
         start, topology=False):
    T = field.threshold
    n = np.ceil((hi - lo) / h).astype(np.int64) + 2  # cells per axis, one of margin each side
    if n.max() > _MAX_AXIS:
        raise ValueError(f"cell size {h:g} needs {int(n.max())} cells along an axis (max "
                         f"{_MAX_AXIS}): use a larger resolution")
    origin = lo - h
    # marching cubes on the uniform lattice, except through the narrow critical points of the
    # field whose side of T a mesh marched there would get wrong: known before marching where
    # the point's cell has every corner on one side (so has the mesh there), likely where the
    # trilinear interpolation of the corners is on the other side; the rest checked on the
    # mesh, which is marched once more where it is wrong
    axes, aligned, spent = None, 0, 0
    candidates, inside = np.zeros((0, 3)), np.zeros(0, bool)
    if method == "cubes":
        candidates, inside, spent = _narrow_points(field, h)
    if len(candidates):
        F, C = _cell_corners(field, candidates, _planes(origin, n, h, None))
        spent += F.size
        t = (candidates - C[:, 0]) / (C[:, 7] - C[:, 0])
        w = np.prod(np.where(_CORNER[None] == 1, t[:, None, :], 1.0 - t[:, None, :]), axis=2)
        wrong = ((w * F).sum(axis=1) > T) != inside  # the trilinear value's side
        if wrong.any():
            axes = _lattice_axes(origin, n, h, None, candidates[wrong])
            aligned = int(wrong.sum())
    for attempt in range(_ALIGN_ROUNDS + 1):
        V, faces, F, G, counts = _march(field, n, origin, h, T, adaptive, newton_steps,
                                        edge_steps, max_cells, method, axes)
        if not len(candidates) or attempt == _ALIGN_ROUNDS:
            break
        mesh_in, checked = _mesh_side(field, V, faces, candidates, _planes(origin, n, h, axes))
        spent += checked
        wrong = mesh_in != inside
        if not wrong.any():
            break
        axes = _lattice_axes(origin, n, h, axes, candidates[wrong])
        aligned += int(wrong.sum())
    counts["field_evaluations"] += spent
    return _result(field, V, faces, F, G, h, measure, start, flip=flip, method=method,
                   critical_points=aligned, topology=topology, **counts)


def _march(field, n, origin, h, T, adaptive, newton_steps, edge_steps, max_cells, method, axes):
    """Marching cubes (or tetrahedra) of ``field`` on the lattice ``origin + i h`` (``n`` cells
    per axis) or on the planes ``axes``: ``(V, faces, F, G, counts)``."""
    if axes is not None:
        n = np.array([len(a) - 1 for a in axes], dtype=np.int64)
    dims = n + 1  # lattice points per axis
    evaluations = 0
    packed = field.native_arrays() if method == "cubes" and hasattr(field, "native_arrays") else None
    if packed is not None:
        return _march_native(packed, n, origin, h, T, adaptive, edge_steps, max_cells, axes)

    def pid(ijk):
        return ijk[..., 0] + dims[0] * (ijk[..., 1] + dims[1] * ijk[..., 2])

    blocks = None
    tested = 0
    if adaptive:
        blocks, B, tested = _octree(field, n, origin, h, T, max_cells, axes)
        if len(blocks) * B ** 3 > _GRID_FRACTION * np.prod(dims):
            blocks = None  # the surface fills the box: the plain grid is cheaper, same output
    if blocks is not None:
        # the lattice of the surviving blocks, shared between neighbours, evaluated once
        offsets = _block_offsets(B)
        lattice_ids = pid(np.minimum(B * blocks[:, None, :] + offsets[None], n))  # clamp to grid
        uniq, inv = _dedup(lattice_ids, int(np.prod(dims)))
        P = _lattice_points(np.stack([uniq % dims[0], (uniq // dims[0]) % dims[1],
                                      uniq // (dims[0] * dims[1])], axis=1), origin, h, axes)
        block_vals = field.values(P)
        evaluations += len(P)
        k = B + 1
        vb = block_vals[inv].reshape(-1, k, k, k)  # [block, z, y, x]
        inside = vb > T
        any_in = np.zeros((len(blocks), B, B, B), bool)
        all_in = np.ones((len(blocks), B, B, B), bool)
        for c in _CORNER:
            sl = inside[:, c[2]:c[2] + B, c[1]:c[1] + B, c[0]:c[0] + B]
            any_in |= sl
            all_in &= sl
        bi, z, y, x = np.nonzero(any_in & ~all_in)
        cells = B * blocks[bi] + np.stack([x, y, z], axis=1)
        keep = (cells < n).all(axis=1)
        bi, z, y, x, cells = bi[keep], z[keep], y[keep], x[keep], cells[keep]
        flat = (bi * k + z) * k * k + y * k + x  # block entry of each cell's corner 0
        corner_pos = inv.ravel()[flat[:, None] + (_CORNER @ [1, k, k * k])[None]]
        vals = block_vals[corner_pos]
        corner_ids = uniq[corner_pos]
        n_leaf = int(np.minimum(B, n[None] - B * blocks).prod(axis=1).sum())
    else:
        total = int(np.prod(dims))
        if int(np.prod(n)) > max_cells:
            raise ValueError(f"a uniform grid of {int(np.prod(n))} cells is above the limit "
                             f"{max_cells}; use a larger resolution or adaptive=True")
        grid = np.stack(np.meshgrid(*(np.arange(d) for d in dims), indexing="ij"), axis=-1)
        lattice = field.values(_lattice_points(grid.reshape(-1, 3), origin, h, axes)).reshape(
            tuple(dims))
        evaluations += total
        inside = lattice > T
        any_in = np.zeros(tuple(n), bool)
        all_in = np.ones(tuple(n), bool)
        for c in _CORNER:
            sl = inside[c[0]:c[0] + n[0], c[1]:c[1] + n[1], c[2]:c[2] + n[2]]
            any_in |= sl
            all_in &= sl
        cells = np.argwhere(any_in & ~all_in).astype(np.int64)
        idx = cells[:, None, :] + _CORNER[None]
        vals = lattice[idx[..., 0], idx[..., 1], idx[..., 2]]
        corner_ids = pid(idx)
        n_leaf = int(np.prod(n))
        tested += n_leaf

    if method == "cubes":
        V, faces, edge, spent = extract_cubes(cells, vals, corner_ids, origin, h, T,
                                              lambda P: field.values(P) > T, axes)
        evaluations += spent
    else:
        V, faces, edge = extract_tetrahedra(cells, vals, corner_ids, origin, h, T)
    if not len(faces):
        raise ValueError(_EMPTY)
    if edge_steps:
        # the root of F - T on each vertex's own edge (its ends straddle T): safeguarded Newton
        V, spent = _edge_roots(field, T, *edge, edge_steps)
        evaluations += spent
    F, G = field.values_and_gradients(V)
    evaluations += len(V)
    if not edge_steps:
        flat = (np.einsum("ij,ij->i", G, G) == 0) & (F != T)
        if flat.any():
            # linear interpolation landed where the field is flat (outside every support, e.g.
            # a threshold near 0): bisect those edges for the crossing first, as Blender's
            # converge()
            V[flat], spent = _bisect(field, T, *(e[flat] for e in edge[:3]))
            F[flat], G[flat] = field.values_and_gradients(V[flat])
            evaluations += spent + int(flat.sum())
    if newton_steps:
        V, F, G, spent = _newton(field, T, V, F, G, newton_steps, h, on_edges=bool(edge_steps))
        evaluations += spent
    return V, faces, F, G, dict(cells=int(n_leaf), octree_cells=int(tested),
                                field_evaluations=int(evaluations), closed=False)


def _result(field, V, faces, F, G, h, measure, start, closed=False, flip=True, topology=False,
            **counts):
    """The Polygonization of vertices ``V`` with ``F``, ``G`` there: normals, the creased edges
    flipped (``flip``, :mod:`.flips`), vertex residual, the time so far, then the distance
    measurement (timed apart; ``closed``: the native marcher's mesh, closed by construction,
    its edges taken without a sort) and, with ``topology``, the closed topology beside it."""
    gn = row_norms(G)[:, None]
    normals = -G / np.where(gn > 0, gn, 1.0)
    faces, flips, spent = flip_creased_edges(field, V, faces, normals) if flip else (faces, 0, 0)
    counts["field_evaluations"] = counts.get("field_evaluations", 0) + spent
    vertex_err = surface_error(_Known(field.threshold, F, G), V)
    nf = len(faces)
    elapsed = time.perf_counter() - start
    err, topo, measured = {}, None, time.perf_counter()

    def distance():
        # vertices at the edge roots (residual at rounding) bound their faces' samples too
        on_surface = vertex_err["max_abs"] <= 1e-12 * max(vertex_err["diagonal"], 1e-300)
        return mesh_distance(field, V, faces, h, diagonal=vertex_err["diagonal"], closed=closed,
                             on_surface=on_surface, normals=normals)

    if measure and topology:  # two independent passes over the final mesh
        err, topo = native.beside(distance, lambda: closed_topology(len(V), faces))
    elif measure:
        err = distance()
    measure_time = time.perf_counter() - measured
    if topology and not measure:
        topo = closed_topology(len(V), faces)
    corners = faces.ravel()
    return Polygonization(
        positions=V, offsets=np.arange(0, 3 * nf + 1, 3, dtype=np.int64), corners=corners,
        normals=normals, cell_size=float(h), error=err, time_s=elapsed, vertex_error=vertex_err,
        measure_time_s=measure_time, flips=flips, topology=topo,
        topology_of=corners if topology else None, **counts)


_EMPTY = ("the surface is empty at this resolution: the field never crosses the threshold on the "
          "grid (elements cancel out, the threshold is at or above the field's maximum, or "
          "features are smaller than a cell)")


def _march_native(packed, n, origin, h, T, adaptive, edge_steps, max_cells, axes=None):
    """:func:`_march` for metaball fields in C (``native.mb_polygonize``): the same marching cubes,
    face samples and edge roots, slab by slab, the field evaluated only in blocks of 4^3 cells
    whose interval bound holds ``T`` (the octree's last level; ``adaptive=False``: one block).
    The gradient Newton steps after the edge roots are left out: they move only vertices whose
    residual is above rounding, which a metaball field's edge roots never leave."""
    if not adaptive and int(np.prod(n)) > max_cells:
        raise ValueError(f"a uniform grid of {int(np.prod(n))} cells is above the limit "
                         f"{max_cells}; use a larger resolution or adaptive=True")
    block = _NATIVE_BLOCK if adaptive else int(n.max())
    amb, table, count = whole_table()
    V, F, G, faces, stats = native.mb_polygonize(packed, origin, h, T, n, block, edge_steps,
                                                 amb, table, count, axes)
    if not len(faces):
        raise ValueError(_EMPTY)
    return V, faces, F, G, dict(cells=int(min(stats[6] * block ** 3, np.prod(n))),
                                octree_cells=int(stats[5]),
                                field_evaluations=int(stats[2] + stats[3] + stats[4]), closed=True)


def _narrow_points(field, h):
    """The field's critical points with a neck or gap under 1.5 cells across (:mod:`.critical`)
    and whether each is inside (``F > T``); the evaluations spent. None found without
    ``critical_seeds``."""
    seeds = getattr(field, "critical_seeds", None)
    S, scale = seeds() if seeds is not None else (np.zeros((0, 3)), 1.0)
    if not len(S):
        return np.zeros((0, 3)), np.zeros(0, bool), 0
    P, _, spent = critical_points(field, h, S, scale)
    if not len(P):
        return P, np.zeros(0, bool), spent
    return P, field.values(P) > field.threshold, spent + len(P)


def _mesh_side(field, V, faces, P, X):
    """Is each point ``P`` inside the mesh marched on the lattice of planes ``X``? Its
    lattice cell's corners are each on their own side of the mesh (its vertices lie strictly
    between corners of both sides), so a point is on the side of the nearest corner of its
    cell, crossed once more for each face between them (a cell with every corner on one side
    has none). Also the field evaluations spent (the corners)."""
    F, C = _cell_corners(field, P, X)
    up = F > field.threshold
    near = np.argmin(np.linalg.norm(C - P[:, None, :], axis=2), axis=1)
    side = up[np.arange(len(P)), near]
    mixed = np.flatnonzero(up.any(axis=1) & ~up.all(axis=1))
    if len(mixed):
        Q = C[mixed, near[mixed]]
        side[mixed] ^= _crossings(V, faces, P[mixed], Q) % 2 == 1
    return side, 8 * len(P)


def _planes(origin, n, h, axes):
    """The lattice's plane coordinates along each axis: ``axes``, or the uniform ``origin + i h``."""
    return axes if axes is not None else [origin[a] + np.arange(n[a] + 1) * h for a in range(3)]


def _cell_corners(field, P, X):
    """The field (m, 8) at the corners (m, 8, 3) of each point's cell of the planes ``X``."""
    i = [np.clip(np.searchsorted(X[a], P[:, a], side="right") - 1, 0, len(X[a]) - 2)
         for a in range(3)]
    C = np.stack([X[a][i[a][:, None] + _CORNER[None, :, a]] for a in range(3)], axis=-1)
    return field.values(C.reshape(-1, 3)).reshape(-1, 8), C


def _crossings(V, faces, P, Q):
    """How many triangles each segment ``P``-``Q`` (m, 3) crosses (Moller-Trumbore, among the
    triangles whose box meets the segment's; in C with the library, ``native.mb_crossings``)."""
    if native.available():
        return native.mb_crossings(V, faces, P, Q)
    # the triangles' boxes a coordinate at a time (numpy reduces short rows slowly)
    col = [V[:, a].copy() for a in range(3)]
    lo, hi = [], []
    for x in col:
        x0, x1, x2 = x[faces[:, 0]], x[faces[:, 1]], x[faces[:, 2]]
        lo.append(np.minimum(np.minimum(x0, x1), x2))
        hi.append(np.maximum(np.maximum(x0, x1), x2))
    out = np.zeros(len(P), np.int64)
    for k, (p, q) in enumerate(zip(P, Q)):
        a, b = np.minimum(p, q), np.maximum(p, q)
        hit = (lo[0] <= b[0]) & (hi[0] >= a[0])
        for ax in (1, 2):
            hit &= (lo[ax] <= b[ax]) & (hi[ax] >= a[ax])
        c = np.flatnonzero(hit)
        if not len(c):
            continue
        T0 = V[faces[c, 0]]
        u, v, t, det = ray_triangle(p, q - p, T0, V[faces[c, 1]] - T0, V[faces[c, 2]] - T0)
        out[k] = int(((det != 0) & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0) & (t < 1)).sum())
    return out


def _lattice_axes(origin, n, h, axes, P):
    """The planes ``axes`` (None: the uniform ``origin + i h``) laid through the points ``P``.

    Each point becomes a lattice point: along each axis the nearest plane moves onto it where
    that is at most a quarter cell, has not moved yet and keeps the planes in order (the cells
    stay within 0.75-1.25 of the cell, so the facets stay as near the surface as they were),
    else a plane is added there. The margin planes stay; planes closer than 1e-3 of a cell are
    one. Returns three increasing arrays of plane coordinates."""
    uniform = _planes(origin, n, h, None)
    X = [x.copy() for x in _planes(origin, n, h, axes)]
    for a in range(3):
        add = []
        for c in P[:, a]:
            if np.abs(X[a] - c).min() <= 1e-3 * h or not X[a][0] < c < X[a][-1]:
                continue  # on a plane already
            k = int(np.argmin(np.abs(X[a] - c)))
            home = np.abs(uniform[a] - X[a][k]).min() == 0.0  # not moved yet
            if (0 < k < len(X[a]) - 1 and home and abs(c - X[a][k]) <= 0.25 * h
                    and X[a][k - 1] + 1e-3 * h < c < X[a][k + 1] - 1e-3 * h):
                X[a][k] = c
            else:
                add.append(c)
        x = np.sort(np.r_[X[a], add])
        X[a] = x[np.r_[True, np.diff(x) > 1e-3 * h]]
    return X


def _lattice_points(ijk, origin, h, axes):
    """Coordinates of lattice points ``ijk`` (..., 3) int64: ``origin + ijk h`` or on ``axes``."""
    if axes is None:
        return origin + ijk * h
    return np.stack([axes[a][ijk[..., a]] for a in range(3)], axis=-1)


def _octree(field, n, origin, h, T, max_cells, axes=None):
    """Interval culling from one root cell down to blocks of ``B`` fine cells a side.

    A level is tested only while a test pays for itself: it costs ``field.interval_cost`` point
    evaluations (default 2) and saves the ``B^3`` lattice points of a rejected block, about 40 %
    of the blocks near a surface, so testing stops at the first ``B`` with
    ``0.4 B^3 < interval_cost`` (metaballs: blocks of 4 cells; cheap SDF bounds: 2). The
    untested blocks are evaluated: a cell the bound would reject has all corners on one side and
    is dropped unmixed anyway, so the output does not depend on where testing stops.

    Returns
    -------
    blocks : (m, 3) int64
        Block indices (in units of ``B`` cells) the surface may cross.
    B : int
        Block edge in fine cells (a power of two).
    tested : int
        Interval tests spent.
    """
    cost = float(getattr(field, "interval_cost", 2.0))
    L = max(1, int(math.ceil(math.log2(max(int(n.max()), 1)))))
    # start with every block of a 4^3 (at most) split of the root: the levels above would only
    # confirm that the surface crosses the whole box
    start = min(2, L - 1)
    side = 2 ** (L - start)
    r = [np.arange(-(-int(m) // side)) for m in n]
    cells = np.stack(np.meshgrid(*r, indexing="ij"), -1).reshape(-1, 3).astype(np.int64)
    tested = 0
    for level in range(start, L):
        B = 2 ** (L - level)
        if level > start and 0.4 * B ** 3 < cost:
            break
        if axes is None:
            centers, half = origin + (cells + 0.5) * (B * h), B * h / 2
        else:  # the cubes around the blocks' boxes
            k0 = np.minimum(cells * B, n)
            k1 = np.minimum(cells * B + B, n)
            c0 = _lattice_points(k0, origin, h, axes)
            c1 = _lattice_points(k1, origin, h, axes)
            centers, half = 0.5 * (c0 + c1), 0.5 * float((c1 - c0).max()) * (1.0 + 1e-12)
        flo, fhi = field.interval(centers, half)
        tested += len(cells)
        cells = cells[(flo <= T) & (fhi >= T)]
        cells = (cells[:, None, :] * 2 + _CORNER[None]).reshape(-1, 3)
        limit = -(-n // (B // 2))  # ceil: blocks of the next level that hold the grid
        cells = cells[(cells < limit).all(axis=1)]
        if len(cells) > max_cells:
            raise ValueError(f"{len(cells)} cells at octree level {level + 1}: above the limit "
                             f"{max_cells}; use a larger resolution")
    else:
        B = 1
    if len(cells) * B ** 3 > max_cells:
        raise ValueError(f"{len(cells) * B ** 3} cells at the finest octree level: above the "
                         f"limit {max_cells}; use a larger resolution")
    return cells, B, tested


@functools.lru_cache(maxsize=8)
def _block_offsets(B):
    """Lattice offsets ((B+1)^3, 3) of a block of ``B^3`` cells, x fastest."""
    r = np.arange(B + 1)
    return np.stack(np.meshgrid(r, r, r, indexing="ij"), -1).reshape(-1, 3)[:, ::-1].copy()


def _dedup(ids, total):
    """``np.unique(ids, return_inverse=True)`` for ids in ``[0, total)``; a dense map (linear
    time) when ``total`` is small enough."""
    if total <= max(1 << 22, 4 * ids.size):
        mark = np.zeros(total, bool)
        mark[ids.ravel()] = True
        uniq = np.flatnonzero(mark)
        index = np.empty(total, np.int64)
        index[uniq] = np.arange(len(uniq))
        return uniq, index[ids]
    uniq, inv = np.unique(ids, return_inverse=True)
    return uniq, inv.reshape(ids.shape)


class _Known:
    """The already computed values at the output vertices, in the shape surface_error reads."""

    def __init__(self, threshold, F, G):
        self.threshold, self._F, self._G = threshold, F, G

    def values_and_gradients(self, P):
        return self._F, self._G


def _bisect(field, T, pa, pb, a_inside, steps=30):
    """Bisection for ``F = T`` on segments ``pa``-``pb`` (one end inside), then interpolation."""
    inside = np.where(a_inside[:, None], pa, pb)
    outside = np.where(a_inside[:, None], pb, pa)
    for _ in range(steps):
        mid = 0.5 * (inside + outside)
        f_mid = field.values(mid)
        up = f_mid > T
        inside[up], outside[~up] = mid[up], mid[~up]
    fi, fo = field.values(inside), field.values(outside)
    t = np.clip((T - fi) / np.where(fo != fi, fo - fi, 1.0), 0.0, 1.0)
    return inside + t[:, None] * (outside - inside), (steps + 2) * len(pa)


def _edge_roots(field, T, pa, pb, a_inside, fa, fb, t, steps):
    """The root of ``F - T`` on each segment ``pa``-``pb`` (one end inside, one not).

    Safeguarded Newton on the segment ("rtsafe", Numerical Recipes 9.4) from the linear
    interpolation ``t``: a Newton step ``t -= (F - T) / (dF/dt)`` where it stays inside the
    bracket and shrinks fast enough, a bisection of the bracket otherwise, so it converges for
    any gradient (quadratically where the crossing is simple, at least linearly where
    ``|grad F|`` vanishes). A segment stops at ``|F - T| <= 4 eps (|T| + sum |s f|)``, its
    rounding level, or when the bracket or the step is below ``4 eps``; ``steps`` is only a cap.
    Uses ``field.segments(pa, pb)`` when the field has it (only the sources that reach each
    segment, found once), else ``values_and_gradients`` at the points.

    Returns
    -------
    V : (n, 3) float64
        The roots.
    evaluations : int
        Point evaluations spent.
    """
    n = len(pa)
    e = pb - pa
    ev = field.segments(pa, pb) if hasattr(field, "segments") else _PointSegments(field, pa, pb)
    sign = np.where(a_inside, 1.0, -1.0)  # u = sign (F - T) is >= 0 at lo and <= 0 at hi
    t = t.copy()
    lo, hi, dx_old = np.zeros(n), np.ones(n), np.ones(n)
    act = np.arange(n)
    ev_ids = act  # segments ``ev`` currently holds
    spent = 0
    eps = np.finfo(np.float64).eps
    for _ in range(steps):
        if not len(act):
            break
        if len(act) < 0.7 * len(ev_ids):
            ev = ev.subset(np.searchsorted(ev_ids, act))
            ev_ids = act
        local = np.searchsorted(ev_ids, act) if len(act) != len(ev_ids) else slice(None)
        tt = np.zeros(len(ev_ids))
        tt[local] = t[act]
        F, dF, S = ev.evaluate(tt)
        F, dF, S = F[local], dF[local], S[local]
        spent += len(act)
        s = sign[act]
        u, du = s * (F - T), s * dF
        ta, la, ha = t[act], lo[act], hi[act]
        la = np.where(u > 0, ta, la)
        ha = np.where(u < 0, ta, ha)
        with np.errstate(divide="ignore", invalid="ignore"):
            tn = ta - u / du
            bad = ~((tn > la) & (tn < ha)) | (np.abs(2.0 * u) > np.abs(dx_old[act] * du))
        tn = np.where(bad, 0.5 * (la + ha), tn)
        hit = np.abs(u) <= 4.0 * eps * (abs(T) + S)
        step = np.abs(tn - ta)
        t[act] = np.where(hit, ta, tn)
        lo[act], hi[act], dx_old[act] = la, ha, step
        done = hit | (ha - la <= 4.0 * eps) | (step <= 4.0 * eps)
        act = act[~done]
    return pa + np.clip(t, lo, hi)[:, None] * e, spent


class _PointSegments:
    """Segment evaluator for fields without ``segments``: ``values_and_gradients`` at points."""

    def __init__(self, field, pa, pb):
        self.field, self.pa, self.e = field, pa, pb - pa

    def subset(self, keep):
        return _PointSegments(self.field, self.pa[keep], self.pa[keep] + self.e[keep])

    def evaluate(self, t):
        P = self.pa + t[:, None] * self.e
        F, G = self.field.values_and_gradients(P)
        # rounding of F: its size plus the gradient times the coordinates' size
        scale = np.abs(F) + np.linalg.norm(G, axis=1) * np.abs(P).max(axis=1)
        return F, np.einsum("ij,ij->i", G, self.e), scale


def _newton(field, T, V, F, G, steps, h, on_edges=False):
    """Newton steps along the gradient: ``v -= (F(v) - T) grad F / |grad F|^2``.

    Each step is clamped to one cell and halved (up to three times) until it is accepted, else
    given up. From linear interpolation (``on_edges=False``) a step is accepted where it lowers
    ``|F - T|``. After the edge roots (``on_edges=True``) only the vertices whose ``|F - T|`` is
    still above the rounding level of ``F`` move, and a step is accepted only where it lowers
    the first-order error ``|F - T| / |grad F|`` and the vertex stays within half a cell (max
    norm) of its root, so it cannot wander off where ``|grad F|`` vanishes. Returns the new
    ``V, F, G`` and the number of field evaluations spent.
    """
    V, F, G = V.copy(), F.copy(), G.copy()
    V0 = V.copy()
    spent = 0
    eps = np.finfo(np.float64).eps

    def measure(F, G):
        if not on_edges:
            return np.abs(F - T)
        g = np.sqrt(np.einsum("ij,ij->i", G, G))
        r = np.abs(F - T)
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(r == 0, 0.0, r / g)

    for _ in range(steps):
        g2 = np.einsum("ij,ij->i", G, G)
        step = ((F - T) / np.where(g2 > 0, g2, np.inf))[:, None] * G
        length = np.linalg.norm(step, axis=1)
        step *= np.minimum(1.0, h / np.where(length > 0, length, 1.0))[:, None]
        todo = length > 0
        if on_edges:
            todo &= np.abs(F - T) > 16.0 * eps * (abs(T) + np.abs(F))
        todo = np.flatnonzero(todo)
        if not len(todo):
            break
        err = measure(F[todo], G[todo])
        for _ in range(4):
            if not len(todo):
                break
            Vn = V[todo] - step[todo]
            Fn, Gn = field.values_and_gradients(Vn)
            spent += len(todo)
            ok = measure(Fn, Gn) < err
            if on_edges:
                ok &= np.abs(Vn - V0[todo]).max(axis=1) <= 0.5 * h
            done = todo[ok]
            V[done], F[done], G[done] = Vn[ok], Fn[ok], Gn[ok]
            todo, err = todo[~ok], err[~ok]
            step[todo] *= 0.5
    return V, F, G, spent
