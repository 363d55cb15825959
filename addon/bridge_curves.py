"""Blender curve objects (splines) and Curves (hair / new curves) <-> plain arrays, by bulk
transfer (see :mod:`.bridge` for meshes, which re-exports these functions).
"""

from __future__ import annotations

import bpy
import numpy as np

from .bridge_attributes import _LAYOUT, _get, _read_attribute, _set, _store
from .geometry.mesh.arrays import Attribute

__all__ = ["read_splines", "write_splines", "read_curves", "write_curves", "point_attributes_left_out",
           "read_selection", "write_selection"]

_SPLINE_POINT_FLOATS = ("radius", "tilt", "weight_softbody")
# Edit Mode flags of a point: record key -> its property on poly/NURBS points, on Bezier points
_SPLINE_POINT_FLAGS = {"select": ("select", "select_control_point"), "hide": ("hide", "hide")}
# Edit Mode selection of a Curves' points (absent: everything selected); the handles' of Bezier curves
_CURVES_SELECTION = (".selection", ".selection_handle_left", ".selection_handle_right")
_SPLINE_SETTINGS = ("order_u", "resolution_u", "material_index", "use_smooth", "use_endpoint_u",
                    "use_bezier_u", "tilt_interpolation", "radius_interpolation")


def read_splines(curve):
    """The splines of a ``bpy.types.Curve`` as dicts of arrays.

    Each dict has ``type`` ('POLY', 'NURBS', 'BEZIER'), ``cyclic``, ``co`` ((k, 4) x, y, z, w
    for poly/NURBS; (k, 3) for Bezier), the point floats ``radius``, ``tilt``,
    ``weight_softbody`` ((k,) each), the Edit Mode flags ``select`` and ``hide`` ((k,) bool;
    a Bezier point's control point selection) and ``settings`` (order, resolution, ...).
    """
    out = []
    for spline in curve.splines:
        points = spline.bezier_points if spline.type == "BEZIER" else spline.points
        k = len(points)
        width = 3 if spline.type == "BEZIER" else 4
        record = {"type": spline.type, "cyclic": bool(spline.use_cyclic_u),
                  "co": _get(points, "co", np.float32, width * k).reshape(k, width).astype(np.float64),
                  "settings": {s: getattr(spline, s) for s in _SPLINE_SETTINGS if hasattr(spline, s)}}
        for name in _SPLINE_POINT_FLOATS:
            if hasattr(points[0] if k else None, name):
                record[name] = _get(points, name, np.float32, k).astype(np.float64)
        for key, props in _SPLINE_POINT_FLAGS.items():
            record[key] = _get(points, props[spline.type == "BEZIER"], bool, k)
        out.append(record)
    return out


def write_splines(curve, splines):
    """Replace the splines of ``curve`` with ``splines`` (records as :func:`read_splines` gives).

    Bezier handles are set to AUTO so Blender recomputes them from the new points.
    """
    curve.splines.clear()
    for record in splines:
        spline = curve.splines.new(record["type"])
        co = record["co"]
        if record["type"] == "BEZIER":
            points = spline.bezier_points
            points.add(len(co) - 1)
            for point in points:
                point.handle_left_type = point.handle_right_type = "AUTO"
        else:
            points = spline.points
            points.add(len(co) - 1)
        _set(points, "co", co, np.float32)
        for name in _SPLINE_POINT_FLOATS:
            if name in record:
                _set(points, name, record[name], np.float32)
        for key, props in _SPLINE_POINT_FLAGS.items():
            if key in record:
                # as int32: a curve point's 'hide' takes no bool buffer (it is a short inside)
                _set(points, props[record["type"] == "BEZIER"], record[key], np.int32)
        spline.use_cyclic_u = record["cyclic"]
        for setting, value in record["settings"].items():
            try:
                setattr(spline, setting, value)
            except (AttributeError, TypeError, ValueError):
                pass  # e.g. order above the new point count: Blender keeps its clamp
    curve.update_tag()


def read_curves(curves):
    """A ``bpy.types.Curves`` (hair / new curves) as ``(positions (P, 3), offsets (m + 1,),
    cyclic (m,) bool, point_attributes {name: Attribute})`` (float point attributes only,
    without ``position``)."""
    m, P = len(curves.curves), len(curves.points)
    positions = _get(curves.position_data, "vector", np.float32, 3 * P).reshape(P, 3).astype(np.float64)
    offsets = _get(curves.curve_offset_data, "value", np.int32, m + 1).astype(np.int64)
    cyclic_attr = curves.attributes.get("cyclic")
    cyclic = (_read_attribute(cyclic_attr, m).astype(bool) if cyclic_attr is not None
              else np.zeros(m, dtype=bool))
    attributes = {}
    for attr in curves.attributes:
        if attr.name.startswith(".") or attr.name == "position" or attr.domain != "POINT":
            continue
        if attr.data_type in _LAYOUT:
            attributes[attr.name] = Attribute("POINT", attr.data_type, _read_attribute(attr, P))
    return positions, offsets, cyclic, attributes


def point_attributes_left_out(curves, attributes):
    """Names of the point attributes of ``curves`` (a user's, not Blender's internal ones) that
    are not in ``attributes``: what :func:`write_curves` with ``attributes`` removes."""
    return [a.name for a in curves.attributes if not a.name.startswith(".") and a.name != "position"
            and a.domain == "POINT" and a.name not in attributes]


def read_selection(curves):
    """Edit Mode's selection of a ``bpy.types.Curves``: ``{name: Attribute}`` for each selection
    attribute (``.selection`` and the Bezier handles'; POINT or CURVE domain as the selection
    mode has it; BOOLEAN, or FLOAT for a soft selection). Absent ones (everything selected) are
    left out."""
    sizes = {"POINT": len(curves.points), "CURVE": len(curves.curves)}
    out = {}
    for name in _CURVES_SELECTION:
        attr = curves.attributes.get(name)
        if attr is not None and attr.domain in sizes and attr.data_type in ("BOOLEAN", "FLOAT"):
            values = _read_attribute(attr, sizes[attr.domain])
            out[name] = Attribute(attr.domain, attr.data_type,
                                  values.astype(bool if attr.data_type == "BOOLEAN" else np.float64))
    return out


def write_selection(curves, selection):
    """Write :func:`read_selection`'s dict (values for the current points and curves) back."""
    for name, attr in selection.items():
        _store(curves, name, attr)


def write_curves(curves, positions, offsets, attributes, owner=None):
    """Resize every curve of ``curves`` to ``offsets`` and write positions and point attributes.

    Point attributes not in ``attributes`` are removed (their old values would be misplaced);
    returns their names. Blender 4.2 cannot resize curves (``Curves.resize_curves`` is 4.3+):
    there the object ``owner`` gets a new Curves datablock with the same curve-domain
    attributes, materials and surface (the old one is removed when nothing else uses it).
    """
    sizes = np.diff(np.asarray(offsets, dtype=np.int64))
    # named before resizing: Blender 4.2's replacement data holds none of them already
    dropped = point_attributes_left_out(curves, attributes)
    if hasattr(curves, "resize_curves"):
        curves.resize_curves(sizes.astype(np.int32).tolist())
    else:
        curves = _replace_curves(curves, sizes, owner)
    _set(curves.position_data, "vector", positions, np.float32)
    for name in dropped:
        if name in curves.attributes:
            curves.attributes.remove(curves.attributes[name])
    for name, attr in attributes.items():
        _store(curves, name, attr)
    curves.update_tag()
    return dropped


def _replace_curves(curves, sizes, owner):
    """Blender 4.2: a copy of ``curves`` with curves of ``sizes`` points, put on ``owner`` and
    every other object using ``curves``."""
    if owner is None or owner.data != curves:
        raise ValueError("this Blender cannot resize Curves data in place (4.3+ can); "
                         "the Curves object is needed to replace its data")
    m = len(curves.curves)
    if len(sizes) != m:
        raise ValueError(f"expected {m} curves, got {len(sizes)}")
    new = bpy.data.hair_curves.new(curves.name)
    new.add_curves(sizes.astype(np.int32).tolist())
    for attr in curves.attributes:
        if attr.domain != "CURVE" or attr.name.startswith(".") or attr.data_type not in _LAYOUT:
            continue
        _store(new, attr.name, Attribute("CURVE", attr.data_type, _read_attribute(attr, m)))
    for material in curves.materials:
        new.materials.append(material)
    for prop in ("surface", "surface_uv_map"):
        setattr(new, prop, getattr(curves, prop))
    old = owner.data
    old.user_remap(new)  # every user: linked duplicates stay linked
    if old.users == 0:
        bpy.data.hair_curves.remove(old)
    return new
