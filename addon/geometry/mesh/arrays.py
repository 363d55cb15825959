"""A bpy-free container for a mesh and its attributes, as plain arrays.

:class:`MeshArrays` is what :mod:`addon.bridge` reads from and writes to Blender and what the
file writers consume. Attributes keep Blender's own vocabulary (domain ``POINT``/``EDGE``/
``FACE``/``CORNER`` and data types such as ``FLOAT``, ``FLOAT2``, ``BYTE_COLOR``), so a round
trip through Blender is lossless. Edge attributes follow the order of :attr:`MeshArrays.edges`
(Blender's edge order), not :attr:`Topology.edges` (sorted); :meth:`MeshArrays.topology`
builds the latter with the mesh's loose edges included.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .topology import Topology
from .validate import finite_positions

__all__ = ["Attribute", "MeshArrays", "ShapeKey", "DOMAINS", "FLAGS"]

DOMAINS = ("POINT", "EDGE", "FACE", "CORNER")
# Edit Mode state kept with the mesh: name -> domain (one bool per element)
FLAGS = {"select_vert": "POINT", "hide_vert": "POINT", "select_edge": "EDGE", "hide_edge": "EDGE",
         "select_face": "FACE", "hide_face": "FACE"}


@dataclass
class Attribute:
    """One attribute: ``values`` has one row per element of ``domain``.

    Parameters
    ----------
    domain : {'POINT', 'EDGE', 'FACE', 'CORNER'}
    data_type : str
        Blender's attribute type (``FLOAT``, ``INT``, ``FLOAT_VECTOR``, ``FLOAT_COLOR``,
        ``BYTE_COLOR``, ``BOOLEAN``, ``FLOAT2``, ``INT8``, ``INT32_2D``, ``QUATERNION``,
        ``FLOAT4X4``).
    values : (m, ...) ndarray
        BYTE_COLOR is held as float sRGB in [0, 1] (the stored bytes / 255).
    """

    domain: str
    data_type: str
    values: np.ndarray


@dataclass
class ShapeKey:
    """One shape key block: its positions and its settings, carried as they are.

    Parameters
    ----------
    name : str
    positions : (n, 3) float64
        Absolute positions of the key (as Blender stores them, not offsets).
    settings : dict
        Blender's block settings (``value``, ``slider_min``, ``slider_max``, ``vertex_group``,
        ``relative_key`` by name, ``interpolation``, ``mute``, ...).
    """

    name: str
    positions: np.ndarray
    settings: dict = field(default_factory=dict)

    def __post_init__(self):
        self.positions = np.asarray(self.positions, dtype=np.float64).reshape(-1, 3)


@dataclass
class MeshArrays:
    """A polygon mesh as arrays.

    Attributes
    ----------
    positions : (n, 3) float64
    offsets : (F + 1,) int64
    corners : (C,) int64
    edges : (E, 2) int64
        Every edge, in the mesh's own order (face edges and loose edges).
    attributes : dict of str -> Attribute
        Generic attributes, including UV maps (FLOAT2 on CORNER), colour attributes, creases
        (``crease_edge``, ``crease_vert``), ``sharp_edge``, ``sharp_face``, ``material_index``.
    uv_maps : list of str
        Names of the attributes that are UV maps; ``active_uv`` the active one.
    color_attributes : list of str
        Names of the colour attributes; ``active_color`` the active one.
    shape_keys : list of ShapeKey
        The key blocks in order, the first one the reference (Basis); ``key_settings`` holds
        the settings of the key itself (``use_relative``, ``eval_time``).
    flags : dict of str -> (m,) bool
        Edit Mode selection and hidden state (names and domains in :data:`FLAGS`).
    corner_edge : (C,) int64, optional
        Index into :attr:`edges` of the edge from each corner to the next, when whoever built
        the arrays already knows it (a refinement's own topology): trusted as given by
        :meth:`corner_edge_in_mesh_order`, which otherwise derives it (a sort of all corners).
    """

    positions: np.ndarray
    offsets: np.ndarray
    corners: np.ndarray
    edges: np.ndarray = None
    attributes: dict = field(default_factory=dict)
    uv_maps: list = field(default_factory=list)
    active_uv: str | None = None
    color_attributes: list = field(default_factory=list)
    active_color: str | None = None
    name: str = "mesh"
    shape_keys: list = field(default_factory=list)
    key_settings: dict = field(default_factory=dict)
    flags: dict = field(default_factory=dict)
    corner_edge: np.ndarray | None = None

    def __post_init__(self):
        self.positions = np.asarray(self.positions, dtype=np.float64).reshape(-1, 3)
        self.offsets = np.asarray(self.offsets, dtype=np.int64)
        self.corners = np.asarray(self.corners, dtype=np.int64)
        if self.edges is None:
            self.edges = Topology(len(self.positions), self.offsets, self.corners).edges
        self.edges = np.asarray(self.edges, dtype=np.int64).reshape(-1, 2)
        if self.corner_edge is not None:
            self.corner_edge = np.asarray(self.corner_edge, dtype=np.int64)
            if self.corner_edge.shape != self.corners.shape:
                raise ValueError(f"corner_edge has {self.corner_edge.size} values for {self.corners.size} corners")

    @property
    def n_verts(self):
        return len(self.positions)

    @property
    def n_faces(self):
        return len(self.offsets) - 1

    def domain_size(self, domain):
        return {"POINT": self.n_verts, "EDGE": len(self.edges), "FACE": self.n_faces,
                "CORNER": len(self.corners)}[domain]

    def topology(self):
        """The :class:`Topology` of this mesh, loose edges included."""
        return Topology(self.n_verts, self.offsets, self.corners, extra_edges=self.edges)

    def validate(self):
        """Raise ValueError with a message a user can act on if the mesh can't be processed."""
        if self.n_verts == 0:
            raise ValueError(f"mesh '{self.name}' is empty (no vertices)")
        try:
            finite_positions(self.positions)
        except ValueError as err:
            raise ValueError(f"mesh '{self.name}': {err}") from None
        for name, attr in self.attributes.items():
            if len(attr.values) != self.domain_size(attr.domain):
                raise ValueError(f"attribute '{name}' has {len(attr.values)} values for "
                                 f"{self.domain_size(attr.domain)} {attr.domain.lower()} elements")
        for key in self.shape_keys:
            if key.positions.shape != self.positions.shape:
                raise ValueError(f"shape key '{key.name}' has {len(key.positions)} points for "
                                 f"{self.n_verts} vertices")
            if not np.isfinite(key.positions).all():
                raise ValueError(f"mesh '{self.name}': shape key '{key.name}' has NaN or infinite coordinates")
        for flag, values in self.flags.items():
            if len(values) != self.domain_size(FLAGS[flag]):
                raise ValueError(f"{flag} has {len(values)} values for {self.domain_size(FLAGS[flag])} elements")
        return self

    def corner_edge_in_mesh_order(self):
        """(C,) int64 index into :attr:`edges` of the edge from each corner to the next one.

        Raises
        ------
        ValueError
            If a face side has no edge in :attr:`edges`, or :attr:`edges` has duplicates.
        """
        if self.corner_edge is not None:
            return self.corner_edge
        topo = self.topology()
        sorted_of_given = topo.edge_index(self.edges[:, 0], self.edges[:, 1])
        if len(np.unique(sorted_of_given)) != len(self.edges):
            raise ValueError("the edge list has duplicate edges")
        if topo.n_edges != len(self.edges):
            raise ValueError(f"{topo.n_edges - len(self.edges)} face sides have no edge in the edge list")
        given_of_sorted = np.empty(len(self.edges), dtype=np.int64)
        given_of_sorted[sorted_of_given] = np.arange(len(self.edges))
        return given_of_sorted[topo.corner_edge]


def ragged_arange(starts, lengths):
    """Concatenation of ``arange(s, s + l)`` for every pair (vectorized)."""
    lengths = np.asarray(lengths, dtype=np.int64)
    total = int(lengths.sum())
    if total == 0:
        return np.zeros(0, dtype=np.int64)
    ends = np.cumsum(lengths)
    out = np.ones(total, dtype=np.int64)
    nz = lengths > 0
    s = np.asarray(starts, dtype=np.int64)[nz]
    e = ends[nz]
    l = lengths[nz]
    out[0] = s[0]
    # at the start of each run, jump from the previous run's last value to this run's start
    out[e[:-1]] = s[1:] - (s[:-1] + l[:-1] - 1)
    return np.cumsum(out)
