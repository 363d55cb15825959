"""What differs between the supported Blender versions (4.2 LTS to 5.3), in one place.

Sockets of built-in nodes are picked by what they are: their type (``socket.type``: ``VALUE``,
``INT``, ``BOOLEAN``, ``VECTOR``, ``RGBA``, ``STRING``, ``GEOMETRY``, ``MATERIAL``, ...) and their
position among the node's *enabled* sockets of that type on that side, counted from the end
when negative. Identifiers, names and order are not stable: Compare's ``A_INT`` (4.2-5.0) is
``A`` in 5.3, Set Spline Cyclic's ``Geometry`` input (4.5) is named ``Curve`` in 5.0, Attribute's
``Fac`` output (4.5) is ``Factor`` in 5.0, Field at Index lists ``Index`` first in 4.2 and
``Value`` first in 4.5. A key is a ``(type, position)`` pair::

    ("GEOMETRY", 0)   the first enabled geometry socket
    ("VALUE", -1)     the last enabled float socket (Points to Volume's Radius in every version,
                      whether Voxel Size / Voxel Amount are both shown (5.x) or one is (4.x))

Also here: node options that became menu sockets (:func:`set_menu`), the values a Geometry
Nodes modifier holds for the group's inputs (ID properties before 5.3, ``modifier.properties``
from 5.3) and reading an object's evaluated geometry (``Object.evaluated_geometry()`` is 4.3+).

Example
-------
>>> node = tree.nodes.new("FunctionNodeCompare")                   # doctest: +SKIP
>>> node.data_type = "INT"                                         # doctest: +SKIP
>>> pick(node.inputs, "INT", 1).name                               # doctest: +SKIP
'B'
"""

from __future__ import annotations

from contextlib import contextmanager

import bpy

# the keys most nodes share: the main geometry socket and the Selection (the first boolean input)
GEOMETRY = ("GEOMETRY", 0)
SELECTION = ("BOOLEAN", 0)

# a node's data_type / input_type enum item -> the ``socket.type`` of the sockets it switches to
SOCKET_TYPE = {
    "FLOAT": "VALUE", "INT": "INT", "BOOLEAN": "BOOLEAN", "VECTOR": "VECTOR", "FLOAT_VECTOR": "VECTOR",
    "RGBA": "RGBA", "FLOAT_COLOR": "RGBA", "STRING": "STRING", "ROTATION": "ROTATION",
    "MATRIX": "MATRIX", "GEOMETRY": "GEOMETRY", "OBJECT": "OBJECT", "COLLECTION": "COLLECTION",
    "MATERIAL": "MATERIAL", "IMAGE": "IMAGE", "MENU": "MENU",
}


def socket_type(data_type):
    """``socket.type`` of the sockets a node shows for ``data_type`` (``FLOAT`` -> ``VALUE``)."""
    try:
        return SOCKET_TYPE[data_type]
    except KeyError:
        raise ValueError(f"no socket type known for data type '{data_type}'") from None


def enabled(sockets, kind=None):
    """The enabled sockets of ``sockets`` (of ``socket.type == kind`` if given), in order.

    The virtual "extend" socket of group, zone and join-like nodes is never one of them.
    """
    return [s for s in sockets if s.enabled and s.type != "CUSTOM" and s.identifier != "__extend__"
            and (kind is None or s.type == kind)]


def pick(sockets, kind, position=0):
    """The ``position``-th enabled socket of type ``kind`` (negative: from the end).

    Raises
    ------
    KeyError
        No such socket; the message lists the enabled sockets as ``name:type``.
    """
    same = enabled(sockets, kind)
    if -len(same) <= position < len(same):
        return same[position]
    shown = [f"{s.name}:{s.type}" for s in enabled(sockets)]
    raise KeyError(f"no enabled {kind} socket at position {position} among {shown}")


def set_menu(node, prop, value, item, position=0):
    """Choose a node option that is a menu socket in newer Blenders and an enum property before.

    ``item`` is the menu entry (the ``position``-th enabled MENU input, e.g. ``"Size"``);
    ``prop`` / ``value`` the older enum property (``resolution_mode = 'VOXEL_SIZE'``). Set it
    before the node's other inputs: in the property versions it decides which are enabled.
    """
    menus = enabled(node.inputs, "MENU")
    if len(menus) > position:
        menus[position].default_value = item
    else:
        setattr(node, prop, value)


# -- the values a Geometry Nodes modifier holds for its group's inputs ----------------------------
def _modifier_slot(modifier, identifier):
    """5.3+: the ``modifier.properties.inputs`` entry of input ``identifier`` (else None)."""
    properties = getattr(modifier, "properties", None)
    inputs = getattr(properties, "inputs", None)
    if inputs is None:
        return None
    slot = getattr(inputs, identifier, None)
    if slot is None:
        raise KeyError(f"modifier '{modifier.name}' has no input '{identifier}'")
    return slot


def modifier_input(modifier, identifier):
    """The value ``modifier`` holds for the group input ``identifier`` (e.g. ``Socket_2``)."""
    slot = _modifier_slot(modifier, identifier)
    return modifier[identifier] if slot is None else slot.value


def set_modifier_input(modifier, identifier, value):
    """Set the value ``modifier`` holds for the group input ``identifier``."""
    slot = _modifier_slot(modifier, identifier)
    if slot is None:
        modifier[identifier] = value
    else:
        slot.value = value


# -- evaluated geometry ---------------------------------------------------------------------------
class _Components:
    """What 4.2 can reach of an evaluated object's geometry, shaped like ``bpy.types.GeometrySet``:
    ``mesh``, ``curves`` and ``pointcloud``, each None when that component is absent or empty."""

    def __init__(self):
        self.mesh = self.curves = self.pointcloud = None

    def add(self, data):
        if isinstance(data, bpy.types.Mesh) and len(data.vertices) and self.mesh is None:
            self.mesh = data
        elif isinstance(data, bpy.types.Curves) and len(data.points) and self.curves is None:
            self.curves = data
        elif isinstance(data, bpy.types.PointCloud) and len(data.points) and self.pointcloud is None:
            self.pointcloud = data


def _components(evaluated, depsgraph):
    """The components of ``evaluated``: its own data, and the other kinds, which the depsgraph
    lists as instances of the object itself."""
    parts = _Components()
    parts.add(evaluated.data)
    for instance in depsgraph.object_instances:
        if (instance.is_instance and instance.parent is not None
                and instance.parent.original == evaluated.original
                and instance.instance_object is not None
                and instance.instance_object.original == evaluated.original):
            parts.add(instance.object.data)
    return parts


@contextmanager
def _through_object_info(obj, depsgraph):
    """4.2 keeps a curve object's evaluated curves out of Python's reach: read them as the
    output of an Object Info node on a temporary Curves object (removed on exit)."""
    tree = bpy.data.node_groups.new(".advgfx evaluated reader", "GeometryNodeTree")
    tree.is_modifier = True
    tree.interface.new_socket("Geometry", in_out="OUTPUT", socket_type="NodeSocketGeometry")
    info = tree.nodes.new("GeometryNodeObjectInfo")
    info.transform_space = "ORIGINAL"  # the object's own space, as evaluated_geometry() gives
    pick(info.inputs, "OBJECT").default_value = obj.original
    tree.links.new(pick(info.outputs, "GEOMETRY"), pick(tree.nodes.new("NodeGroupOutput").inputs, "GEOMETRY"))
    data = bpy.data.hair_curves.new(".advgfx evaluated reader")
    reader = bpy.data.objects.new(".advgfx evaluated reader", data)
    depsgraph.scene.collection.objects.link(reader)
    try:
        reader.modifiers.new("reader", "NODES").node_group = tree
        depsgraph.update()
        yield _components(reader.evaluated_get(depsgraph), depsgraph)
    finally:
        bpy.data.objects.remove(reader)
        bpy.data.hair_curves.remove(data)
        bpy.data.node_groups.remove(tree)
        depsgraph.update()


@contextmanager
def evaluated_geometry(obj, depsgraph):
    """The evaluated geometry of ``obj``: an object with ``mesh``, ``curves`` and ``pointcloud``
    (each None if absent), valid inside the ``with`` block.

    ``Object.evaluated_geometry()`` from 4.3 on; on 4.2 the evaluated object's data and the
    depsgraph's instances of it, and for curve objects (whose evaluated curves 4.2 does not expose)
    an Object Info read on a temporary object.
    """
    evaluated = obj.evaluated_get(depsgraph)
    if hasattr(evaluated, "evaluated_geometry"):
        yield evaluated.evaluated_geometry()  # owns its components while referenced
    elif obj.type == "CURVE":
        with _through_object_info(obj, depsgraph) as parts:
            yield parts
    else:
        yield _components(evaluated, depsgraph)
