"""Blender metaballs and point sources -> plain arrays for :mod:`addon.geometry.implicit.metaballs`.

Like :mod:`addon.bridge`, every read is a ``foreach_get`` into a preallocated array. The element
placement reproduces Blender's own (``init_meta`` in ``mball_tessellate.cc``): all metaball
objects of the same family (same name before the ``.NNN`` suffix, e.g. ``Mball``, ``Mball.001``)
add to one field, expressed in the local space of the object being polygonized::

    element -> scene:  inverse(obj.matrix_world) @ other.matrix_world @ translate(co) @ rotate(quat)

so the output mesh, given the source object's transform, lands where Blender's metaball mesh is.
"""

from __future__ import annotations

import re

import bpy
import numpy as np

__all__ = ["read_metaball", "read_point_sources", "metaball_family", "BLENDER_KIND"]

# MetaElem::type codes (DNA_meta_types.h) -> the kernel's names
BLENDER_KIND = {0: "BALL", 4: "CAPSULE", 5: "PLANE", 6: "ELLIPSOID", 7: "CUBE"}


def _base_name(name):
    m = re.match(r"^(.*?)(\.\d+)?$", name)
    return m.group(1)


def metaball_family(obj, scene=None):
    """The metaball objects whose elements Blender adds to ``obj``'s field (``obj`` first)."""
    scene = scene or bpy.context.scene
    base = _base_name(obj.name)
    others = [o for o in scene.objects if o.type == "META" and o is not obj
              and _base_name(o.name) == base]
    return [obj] + sorted(others, key=lambda o: o.name)


def _quat_matrices(q):
    """(k, 4) unit quaternions (w, x, y, z) -> (k, 3, 3) rotation matrices."""
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], axis=1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], axis=1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=1),
    ], axis=1)


def _get(collection, prop, dtype, count):
    buf = np.empty(count, dtype=dtype)
    if count:
        collection.foreach_get(prop, buf)
    return buf


def _elements(mb):
    els = mb.elements
    k = len(els)
    return {
        "co": _get(els, "co", np.float32, 3 * k).reshape(k, 3).astype(np.float64),
        "quat": _get(els, "rotation", np.float32, 4 * k).reshape(k, 4).astype(np.float64),
        "radius": _get(els, "radius", np.float32, k).astype(np.float64),
        "stiffness": _get(els, "stiffness", np.float32, k).astype(np.float64),
        "sizes": np.stack([_get(els, f"size_{a}", np.float32, k) for a in "xyz"], axis=1
                          ).astype(np.float64) if k else np.zeros((0, 3)),
        "negative": _get(els, "use_negative", bool, k),
        "hide": _get(els, "hide", bool, k),
        "type": _get(els, "type", np.int32, k),
    }


def _matrix(obj):
    return np.array(obj.matrix_world, dtype=np.float64)


def read_metaball(obj, scene=None, family=True):
    """The elements of a metaball object (and its family) as arrays, in ``obj``'s local space.

    Parameters
    ----------
    obj : bpy.types.Object of type 'META'
    family : bool
        Include the other objects of its family, as Blender does (default).

    Returns
    -------
    dict
        ``matrices`` (k, 4, 4) float64 element -> ``obj`` space, ``kinds`` (k,) str,
        ``radius``, ``stiffness`` (k,) float64, ``sizes`` (k, 3) float64, ``negative`` (k,) bool,
        and the metaball's ``threshold``, ``resolution``, ``render_resolution``: the keyword
        arguments of :func:`~addon.geometry.implicit.metaballs.metaball_field` plus the last two.

    Raises
    ------
    ValueError
        Not a metaball, no visible elements, NaN or infinite transforms or values.
    """
    if obj.type != "META":
        raise ValueError(f"object '{obj.name}' is a {obj.type.lower()}, not a metaball")
    objects = metaball_family(obj, scene) if family else [obj]
    world = _matrix(obj)
    if not np.isfinite(world).all():
        raise ValueError(f"object '{obj.name}' has NaN or infinite values in its transform")
    inv = np.linalg.inv(world) if abs(np.linalg.det(world[:3, :3])) > 0 else None
    if inv is None:
        raise ValueError(f"object '{obj.name}' has a zero scale: nothing to polygonize")
    parts = []
    for o in objects:
        el = _elements(o.data)
        keep = ~el["hide"]
        k = int(keep.sum())
        if not k:
            continue
        m = _matrix(o)
        if not np.isfinite(m).all():
            raise ValueError(f"object '{o.name}' has NaN or infinite values in its transform")
        local = np.tile(np.eye(4), (k, 1, 1))
        local[:, :3, :3] = _quat_matrices(el["quat"][keep]) if k else local[:, :3, :3]
        local[:, :3, 3] = el["co"][keep]
        unknown = sorted(set(el["type"][keep].tolist()) - set(BLENDER_KIND))
        if unknown:
            raise ValueError(f"object '{o.name}': unsupported metaball element types {unknown}")
        parts.append({
            "matrices": inv @ m @ local,
            "kinds": [BLENDER_KIND[t] for t in el["type"][keep].tolist()],
            "radius": el["radius"][keep], "stiffness": el["stiffness"][keep],
            "sizes": el["sizes"][keep], "negative": el["negative"][keep],
        })
    if not parts:
        raise ValueError(f"metaball '{obj.name}' has no visible elements")
    out = {key: (np.concatenate([p[key] for p in parts]) if key != "kinds"
                 else sum((p[key] for p in parts), [])) for key in parts[0]}
    for key in ("matrices", "radius", "stiffness", "sizes"):
        if not np.isfinite(out[key]).all():
            raise ValueError(f"metaball '{obj.name}': element {key} has NaN or infinite values")
    mb = obj.data
    out.update(threshold=float(mb.threshold), resolution=float(mb.resolution),
               render_resolution=float(mb.render_resolution))
    return out


def read_point_sources(obj, radius_attribute="radius", radius=1.0):
    """Point sources from a mesh's vertices or a point cloud's points, in the object's space.

    Parameters
    ----------
    obj : bpy.types.Object of type 'MESH' or 'POINTCLOUD'
    radius_attribute : str
        A FLOAT point attribute giving each source's radius; ``radius`` where it is missing.

    Returns
    -------
    centers : (k, 3) float64
    radii : (k,) float64
    """
    if obj.type == "MESH":
        data, points = obj.data, obj.data.vertices
    elif obj.type == "POINTCLOUD":
        data, points = obj.data, obj.data.points
    else:
        raise ValueError(f"object '{obj.name}' is a {obj.type.lower()}: point sources come from a "
                         f"mesh or a point cloud")
    k = len(points)
    if not k:
        raise ValueError(f"object '{obj.name}' has no points")
    centers = _get(points, "co", np.float32, 3 * k).reshape(k, 3).astype(np.float64)
    attr = data.attributes.get(radius_attribute)
    if attr is not None and attr.domain == "POINT" and attr.data_type == "FLOAT":
        radii = _get(attr.data, "value", np.float32, k).astype(np.float64)
    else:
        radii = np.full(k, float(radius))
    if not (np.isfinite(centers).all() and np.isfinite(radii).all()):
        raise ValueError(f"object '{obj.name}' has NaN or infinite point positions or radii")
    return centers, radii
