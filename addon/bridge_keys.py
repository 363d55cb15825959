"""Shape keys of a Blender mesh <-> :class:`~addon.geometry.mesh.arrays.ShapeKey` lists, by bulk
transfer of each key block's ``co`` (see :mod:`.bridge`, which reads and writes them with the mesh).
"""

from __future__ import annotations

import numpy as np

from .bridge_attributes import _get, _set
from .geometry.mesh.arrays import MeshArrays, ShapeKey

__all__ = ["read_shape_keys", "write_shape_keys"]

_KEY_BLOCK_SETTINGS = ("value", "slider_min", "slider_max", "vertex_group", "interpolation", "mute",
                       "lock_shape")
_KEY_SETTINGS = ("use_relative", "eval_time")


def read_shape_keys(mesh, n):
    """(list of ShapeKey, key settings) of ``mesh`` (empty without shape keys)."""
    key = mesh.shape_keys
    if key is None:
        return [], {}
    blocks = []
    for block in key.key_blocks:
        settings = {s: getattr(block, s) for s in _KEY_BLOCK_SETTINGS if hasattr(block, s)}
        settings["relative_key"] = block.relative_key.name
        co = _get(block.data, "co", np.float32, 3 * n).reshape(n, 3).astype(np.float64)
        blocks.append(ShapeKey(block.name, co, settings))
    return blocks, {s: getattr(key, s) for s in _KEY_SETTINGS}


def write_shape_keys(obj, arrays: MeshArrays, like=None):
    """Give ``obj``'s mesh (which has none) the key blocks of ``arrays``, in order, with their
    names, positions and settings; the key's animation (drivers on the values) is copied from
    ``like`` (the key the blocks came from) when given."""
    if not arrays.shape_keys:
        return
    if obj.data.shape_keys is not None:
        raise ValueError(f"mesh '{obj.data.name}' already has shape keys")
    blocks = [obj.shape_key_add(name=k.name, from_mix=False) for k in arrays.shape_keys]
    for block, k in zip(blocks, arrays.shape_keys):
        block.name = k.name  # shape_key_add makes names unique; the originals are
        _set(block.data, "co", k.positions, np.float32)
        for setting, value in k.settings.items():
            if setting == "relative_key":
                block.relative_key = obj.data.shape_keys.key_blocks.get(value) or blocks[0]
            elif hasattr(block, setting):
                setattr(block, setting, value)
    key = obj.data.shape_keys
    for setting, value in arrays.key_settings.items():
        setattr(key, setting, value)
    source = getattr(like, "animation_data", None)
    if source is not None:
        target = key.animation_data_create()
        target.action = source.action
        for fcurve in source.drivers:
            target.drivers.from_existing(src_driver=fcurve)
