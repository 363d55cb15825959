"""Attribute buffers shared by the bridge modules (:mod:`.bridge`, :mod:`.bridge_curves`,
:mod:`.bridge_keys`): each property's exact C type, bulk ``foreach_get``/``foreach_set`` into
preallocated arrays, and reading or storing one attribute. Not a public API.
"""

from __future__ import annotations

import ctypes

import numpy as np

# data_type -> (property name, numpy dtype of the foreach buffer, components per element)
_LAYOUT = {
    "FLOAT": ("value", np.float32, 1),
    "INT": ("value", np.int32, 1),
    "INT8": ("value", np.int32, 1),
    "BOOLEAN": ("value", bool, 1),
    "FLOAT_VECTOR": ("vector", np.float32, 3),
    "FLOAT2": ("vector", np.float32, 2),
    "FLOAT_COLOR": ("color", np.float32, 4),
    # byte colours are stored as sRGB bytes: read them as such so the round trip is exact
    "BYTE_COLOR": ("color_srgb", np.float32, 4),
    "INT32_2D": ("value", np.int32, 2),
    "INT16_2D": ("value", np.int32, 2),
    "QUATERNION": ("value", np.float32, 4),
    "FLOAT4X4": ("value", np.float32, 16),
}
_NUMPY_TYPE = {"INT8": np.int8, "INT16_2D": np.int16}
# types whose layer holds the foreach buffer's own items (no byte or short storage, no sRGB
# conversion), which :func:`_set_elements` may copy into directly (its checks are the proof)
_PACKED = {"FLOAT", "INT", "FLOAT_VECTOR", "FLOAT2", "FLOAT_COLOR", "INT32_2D", "QUATERNION"}


def _get(collection, prop, dtype, count):
    buf = np.empty(count, dtype=dtype)
    if count:
        collection.foreach_get(prop, buf)
    return buf


def _read_attribute(attr, size):
    prop, dtype, k = _LAYOUT[attr.data_type]
    values = _get(attr.data, prop, dtype, size * k)
    values = values.reshape(size, k) if k > 1 else values
    if attr.data_type == "FLOAT4X4":
        values = values.reshape(size, 4, 4)
    values = values.astype(_NUMPY_TYPE.get(attr.data_type, values.dtype), copy=False)
    if values.dtype == np.float32:
        values = values.astype(np.float64)
    return values


def _set(collection, prop, values, dtype):
    # through a memoryview: where Blender has no raw array for the property it reads the buffer
    # item by item, and a numpy array's items are numpy scalars. ``polygons.loop_start`` of
    # 68.8k triangles: 3.1-3.9 ms from the array, 1.3-1.8 ms from its memoryview (best of 21,
    # Blender 4.2, 4.5, 5.0 and 5.3; a list is 2.3-3.3 ms with its conversion); attribute
    # buffers and ``vertices.co`` / ``select`` take the same time either way
    if len(values):
        collection.foreach_set(prop, memoryview(np.ascontiguousarray(values, dtype=dtype).ravel()))


def _element_buffer(collection, prop, dtype, count, write=True, k=1):
    """(count * k,) numpy view of the one packed array Blender keeps ``collection``'s ``prop``
    (``k`` components an element) in, or None where that can't be shown to hold.

    For a property Blender has no raw array for (``polygons.loop_start``: each element's getter
    and setter), ``foreach_set`` / ``foreach_get`` call the setter or getter once per element
    (26-33 ns a face), where a copy of the array itself is one pass; for one it has, a copy
    straight from float64 / int64 into it spares the float32 / int32 copy ``foreach_set``
    takes. The view is handed out only when the elements' addresses (``as_pointer``) step by
    the item size from the first to the last and, for ``write``, values written through RNA at
    both ends are read back through the view (else the values RNA reads at both ends and in
    the middle are the view's; ``k`` = 1); else None, and the caller goes through
    ``foreach_set`` / ``foreach_get``. Writing: only for a mesh just built here (its arrays
    are its own, not shared with another mesh's). The view is never kept past the call.
    """
    dtype = np.dtype(dtype)
    if count < 2 or dtype.kind not in "if" or not 1 <= k <= 4 or (k > 1 and not write):
        return None
    first, last = collection[0], collection[count - 1]
    base = first.as_pointer()
    itemsize = dtype.itemsize * k
    if not base or last.as_pointer() - base != itemsize * (count - 1):
        return None
    view = np.ctypeslib.as_array((ctypes.c_uint8 * (itemsize * count)).from_address(base)).view(dtype)
    if not write:
        middle = count // 2
        same = (getattr(first, prop) == view[0] and getattr(last, prop) == view[-1]
                and getattr(collection[middle], prop) == view[middle])
        return view if same else None
    probe = (1234567, 7654321) if dtype.kind == "i" else (0.25, 0.75)
    try:
        setattr(first, prop, probe[0] if k == 1 else (probe[0],) * k)
        setattr(last, prop, probe[1] if k == 1 else (probe[1],) * k)
    except (TypeError, ValueError, AttributeError):   # not a plain number or vector property
        return None
    if view[0] != probe[0] or view[-1] != probe[1]:
        return None
    return view


def _get_elements(collection, prop, dtype, count, out):
    """:func:`_get` of a per-element property into ``out`` ((count,), any numeric type) by one
    copy of its array when Blender keeps one (:func:`_element_buffer`), else ``foreach_get``."""
    view = _element_buffer(collection, prop, dtype, count, write=False) if count else None
    out[:] = _get(collection, prop, dtype, count) if view is None else view
    return out


def _set_elements(collection, prop, values, dtype, k=1):
    """:func:`_set` of a property (``k`` components an element) by one copy into its array when
    Blender keeps one (:func:`_element_buffer`), else through ``foreach_set``: the same values
    either way. Only for a mesh just built here."""
    values = np.asarray(values).ravel()
    view = _element_buffer(collection, prop, dtype, len(values) // k, k=k) if len(values) else None
    if view is None:
        _set(collection, prop, values, dtype)
    else:
        np.copyto(view, values, casting="unsafe")   # (what astype(dtype) gives)


def _store(mesh, name, attr, kind=None, fresh=False):
    """Create (or retype) attribute ``name`` on ``mesh`` and fill it with ``attr.values``
    (``fresh``: a mesh just built here, written by :func:`_set_elements`)."""
    if attr.data_type not in _LAYOUT:
        raise ValueError(f"attribute '{name}' has unsupported type {attr.data_type}")
    existing = mesh.attributes.get(name)
    if existing is not None and (existing.data_type != attr.data_type or existing.domain != attr.domain):
        mesh.attributes.remove(existing)
        existing = None
    if existing is not None:
        target = existing
    elif kind == "UV":
        target = mesh.attributes[mesh.uv_layers.new(name=name, do_init=False).name]
    elif kind == "COLOR":
        target = mesh.color_attributes.new(name, attr.data_type, attr.domain)
    else:
        target = mesh.attributes.new(name, attr.data_type, attr.domain)
    prop, dtype, k = _LAYOUT[attr.data_type]
    if fresh and attr.data_type in _PACKED:
        _set_elements(target.data, prop, attr.values, dtype, k)
    else:
        _set(target.data, prop, attr.values, dtype)
