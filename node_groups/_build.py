"""What every group builder shares: versioned, idempotent creation and a small node-wiring helper.

A builder calls :func:`ensure_group` with the group's name, its version and a ``populate(tree)``
function that adds the interface and the nodes. The group is created if absent, reused as it is
if it carries this version (or a newer one, from a newer toolkit: never downgraded), and rebuilt
*in place* if it is older, so modifiers and .blend files that reference it keep the same
datablock; interface sockets whose name, side and type are unchanged keep their identifiers, so
the values modifiers hold for them survive a rebuild. Calling a builder any number of times
never makes ``AG Chaikin Curve.001``.

Example
-------
>>> def populate(t):                                            # doctest: +SKIP
...     t.input("Geometry", "NodeSocketGeometry")
...     t.output("Geometry", "NodeSocketGeometry")
...     t.link(t.out(t.group_input, "Geometry"), t.group_output.inputs["Geometry"])
>>> group = ensure_group("AG Example", 1, populate)           # doctest: +SKIP

Sockets of built-in nodes are addressed by type and position (``("GEOMETRY", 0)``, see
:mod:`._compat`), never by name: names and identifiers change between Blender versions. Names
are for the group's own interface (the Group Input / Output nodes), which the builders define.
"""

from __future__ import annotations

import bpy

from . import _compat
from ._compat import socket_type as kind_of

VERSION_KEY = "advgfx_version"
BUILDER_KEY = "advgfx_builder"


def ensure_group(name, version, populate, builder="", tree_type="GeometryNodeTree", modifier=True):
    """The node group ``name`` at ``version`` or newer: created, reused or rebuilt in place.

    Parameters
    ----------
    name : str
    version : int
        Bump it whenever the builder's output changes.
    populate : callable(Tree)
        Adds the interface and the nodes to an empty group.
    builder : str
        Stored on the group (``advgfx_builder``) so the toolkit can recognise its own groups.

    Returns
    -------
    bpy.types.NodeTree
    """
    group = bpy.data.node_groups.get(name)
    if group is not None and group.bl_idname != tree_type:
        raise ValueError(f"a {group.bl_idname} named '{name}' exists: rename it to let the toolkit "
                         f"build its {tree_type}")
    if group is not None and group.library is None and int(group.get(VERSION_KEY, 0)) >= version:
        return group
    if group is None or group.library is not None:
        group = bpy.data.node_groups.new(name, tree_type)
    else:
        group.nodes.clear()
    if modifier and tree_type == "GeometryNodeTree":
        group.is_modifier = True
    tree = Tree(group)
    populate(tree)
    tree.drop_unclaimed_sockets()
    tree.arrange()
    group[VERSION_KEY] = int(version)
    group[BUILDER_KEY] = builder
    _refresh_modifiers(group)
    return group


def _refresh_modifiers(group):
    """Let the modifiers using ``group`` pick up a changed interface (new inputs get their defaults)."""
    for obj in bpy.data.objects:
        for mod in obj.modifiers:
            if mod.type == "NODES" and mod.node_group == group:
                mod.node_group = group
                obj.update_tag()


def ensure_material(name, version, populate):
    """The material ``name`` at ``version`` or newer, with the same rules as :func:`ensure_group`.

    ``populate(Tree)`` gets a helper around the material's emptied shader node tree (without
    group input/output nodes).
    """
    material = bpy.data.materials.get(name)
    if material is not None and material.library is None and int(material.get(VERSION_KEY, 0)) >= version:
        return material
    if material is None or material.library is not None:
        material = bpy.data.materials.new(name)
    if material.node_tree is None:  # Blender < 5: node trees are opt-in
        material.use_nodes = True
    material.node_tree.nodes.clear()
    tree = Tree(material.node_tree, group_nodes=False)
    populate(tree)
    tree.arrange()
    material[VERSION_KEY] = int(version)
    return material


def version_of(group):
    """The toolkit version stored on ``group`` (0 for a group the toolkit did not build)."""
    return int(group.get(VERSION_KEY, 0)) if group is not None else 0


def input_identifiers(group):
    """``{socket name: identifier}`` of the group's inputs (the keys of a modifier's values)."""
    return {item.name: item.identifier for item in group.interface.items_tree
            if item.item_type == "SOCKET" and item.in_out == "INPUT"}


def set_modifier_inputs(modifier, values):
    """Set a Geometry Nodes modifier's inputs by socket name: ``{"Ratio": 0.25, ...}``."""
    ids = input_identifiers(modifier.node_group)
    for name, value in values.items():
        if name not in ids:
            raise ValueError(f"group '{modifier.node_group.name}' has no input '{name}'")
        _compat.set_modifier_input(modifier, ids[name], value)
    # ID properties set from Python do not tag the depsgraph by themselves
    modifier.id_data.update_tag()


def get_modifier_input(modifier, name):
    """The value a Geometry Nodes modifier holds for its group's input ``name``."""
    ids = input_identifiers(modifier.node_group)
    if name not in ids:
        raise ValueError(f"group '{modifier.node_group.name}' has no input '{name}'")
    return _compat.modifier_input(modifier, ids[name])


class Tree:
    """Thin wiring helper around a node tree: ``node()`` with inputs, ``link()``, interface sockets.

    A socket key is ``(socket type, position)`` among the node's enabled sockets of that type
    (:func:`._compat.pick`), or, on the Group Input / Output nodes only, an interface socket's name.
    """

    def __init__(self, tree, group_nodes=True):
        self.tree = tree
        # a rebuilt group keeps the interface sockets whose name, side and type still match:
        # their identifiers, and so the values modifiers hold for them, survive the rebuild
        self._old_sockets = [i for i in getattr(tree, "interface", None).items_tree
                             if i.item_type == "SOCKET"] if hasattr(tree, "interface") else []
        self._claimed = []
        if group_nodes:
            self.group_input = self.tree.nodes.new("NodeGroupInput")
            self.group_output = self.tree.nodes.new("NodeGroupOutput")

    # -- interface ------------------------------------------------------------------------
    def input(self, name, socket_type, default=None, min_value=None, max_value=None, description="",
              **props):
        item = self._socket(name, "INPUT", socket_type)
        return self._setup(item, default, min_value, max_value, description, props)

    def output(self, name, socket_type, description="", **props):
        item = self._socket(name, "OUTPUT", socket_type)
        return self._setup(item, None, None, None, description, props)

    def _socket(self, name, in_out, socket_type):
        interface = self.tree.interface
        item = next((i for i in self._old_sockets if i.name == name and i.in_out == in_out
                     and i.socket_type == socket_type and i not in self._claimed), None)
        if item is None:
            item = interface.new_socket(name, in_out=in_out, socket_type=socket_type)
        self._claimed.append(item)
        # in declaration order among the sockets of its side
        position = sum(1 for i in self._claimed if i.in_out == in_out) - 1
        if in_out == "INPUT":
            position += sum(1 for i in interface.items_tree if i.item_type == "SOCKET" and i.in_out == "OUTPUT")
        interface.move(item, position)
        return item

    def drop_unclaimed_sockets(self):
        for item in self._old_sockets:
            if item not in self._claimed:
                self.tree.interface.remove(item)

    @staticmethod
    def _setup(item, default, min_value, max_value, description, props):
        if default is not None:
            item.default_value = default
        if min_value is not None:
            item.min_value = min_value
        if max_value is not None:
            item.max_value = max_value
        item.description = description
        for key, value in props.items():
            setattr(item, key, value)
        return item.name

    # -- nodes ----------------------------------------------------------------------------
    def node(self, idname, inputs=None, label="", menus=(), **props):
        """A new node; ``props``, then ``menus``, are set before ``inputs`` (they may switch the
        enabled sockets).

        ``inputs`` maps a socket key (see the class) to a constant or to an output socket to link.
        ``menus`` is a sequence of ``(property, value, item)``, the node's menu sockets in order
        (:func:`._compat.set_menu`).
        """
        node = self.tree.nodes.new(idname)
        for key, value in props.items():
            setattr(node, key, value)
        for position, (prop, value, item) in enumerate(menus):
            _compat.set_menu(node, prop, value, item, position)
        if label:
            node.label = label
        for key, value in (inputs or {}).items():
            self.set(node, key, value)
        return node

    def arrange(self, dx=220, dy=190):
        """Lay the nodes out in columns by their depth from the inputs (readable in the editor)."""
        nodes = list(self.tree.nodes)
        depth = dict.fromkeys((n.name for n in nodes), 0)
        for _ in range(len(nodes)):  # longest path; links form a DAG (zones pair without links)
            changed = False
            for link in self.tree.links:
                d = depth[link.from_node.name] + 1
                if d > depth[link.to_node.name]:
                    depth[link.to_node.name] = d
                    changed = True
            if not changed:
                break
        rows = {}
        for node in nodes:
            column = depth[node.name]
            node.location = (column * dx, -rows.get(column, 0) * dy)
            rows[column] = rows.get(column, 0) + 1

    def set(self, node, key, value):
        socket = socket_of(node, node.inputs, key)
        if isinstance(value, bpy.types.NodeSocket):
            self.tree.links.new(value, socket)
        else:
            socket.default_value = value

    def link(self, from_socket, to_socket):
        self.tree.links.new(from_socket, to_socket)

    def inp(self, node, key):
        return socket_of(node, node.inputs, key)

    def out(self, node, key=None):
        """Output ``key`` of ``node``; without a key, its only enabled output."""
        if key is None:
            outputs = _compat.enabled(node.outputs)
            if len(outputs) != 1:
                raise KeyError(f"{node.bl_idname} has {len(outputs)} enabled outputs: name one by "
                               f"(type, position) among {[f'{o.name}:{o.type}' for o in outputs]}")
            return outputs[0]
        return socket_of(node, node.outputs, key)

    # -- small helpers, each one node ---------------------------------------------------------
    def math(self, operation, a, b=None, c=None):
        inputs = {("VALUE", i): v for i, v in enumerate((a, b, c)) if v is not None}
        return self.out(self.node("ShaderNodeMath", inputs, operation=operation), ("VALUE", 0))

    def vmath(self, operation, a, b=None, scale=None):
        """Vector Math; the result is the float output for LENGTH-like operations."""
        inputs = {("VECTOR", i): v for i, v in enumerate((a, b)) if v is not None}
        if scale is not None:
            inputs[("VALUE", 0)] = scale
        node = self.node("ShaderNodeVectorMath", inputs, operation=operation)
        return self.out(node)

    def boolean(self, operation, a, b=None):
        inputs = {("BOOLEAN", i): v for i, v in enumerate((a, b)) if v is not None}
        return self.out(self.node("FunctionNodeBooleanMath", inputs, operation=operation), ("BOOLEAN", 0))

    def switch(self, input_type, condition, if_false, if_true):
        kind = kind_of(input_type)
        first = 1 if kind == "BOOLEAN" else 0  # the Switch condition is the first boolean
        node = self.node("GeometryNodeSwitch", {("BOOLEAN", 0): condition, (kind, first): if_false,
                                                (kind, first + 1): if_true}, input_type=input_type)
        return self.out(node, (kind, 0))

    def compare(self, operation, a, b, data_type="INT"):
        kind = kind_of(data_type)
        node = self.node("FunctionNodeCompare", {(kind, 0): a, (kind, 1): b}, data_type=data_type,
                         operation=operation)
        return self.out(node, ("BOOLEAN", 0))

    def mix(self, data_type, factor, a, b, clamp=False):
        """Mix (uniform factor): ``a (1 - factor) + b factor``."""
        kind = kind_of(data_type)
        first = 1 if kind == "VALUE" else 0  # the factor is the first float
        props = {} if kind == "VALUE" else {"factor_mode": "UNIFORM"}
        node = self.node("ShaderNodeMix", {("VALUE", 0): factor, (kind, first): a, (kind, first + 1): b},
                         data_type=data_type, clamp_factor=clamp, **props)
        return self.out(node, (kind, 0))

    def named_attribute(self, name, data_type):
        """Named Attribute: ``(attribute, exists)`` outputs."""
        kind = kind_of(data_type)
        node = self.node("GeometryNodeInputNamedAttribute", {("STRING", 0): name}, data_type=data_type)
        return self.out(node, (kind, 0)), self.out(node, ("BOOLEAN", 1 if kind == "BOOLEAN" else 0))

    def store(self, geometry, name, value, data_type, domain="POINT"):
        """Store Named Attribute; returns its geometry output."""
        kind = kind_of(data_type)
        node = self.node("GeometryNodeStoreNamedAttribute",
                         {("GEOMETRY", 0): geometry, ("STRING", 0): name,
                          # the Selection is the first boolean
                          (kind, 1 if kind == "BOOLEAN" else 0): value},
                         data_type=data_type, domain=domain)
        return self.out(node, ("GEOMETRY", 0))

    def at_index(self, value, index, data_type, domain="POINT"):
        """Evaluate at Index (not for INT values: Value and Index swapped places in 4.3)."""
        kind = kind_of(data_type)
        if kind == "INT":
            raise ValueError("at_index cannot tell an INT value from the index across versions")
        node = self.node("GeometryNodeFieldAtIndex", {(kind, 0): value, ("INT", 0): index},
                         domain=domain, data_type=data_type)
        return self.out(node, (kind, 0))


GROUP_NODES = ("NodeGroupInput", "NodeGroupOutput")


def socket_of(node, sockets, key):
    """Socket ``key`` of ``sockets`` (``node.inputs`` or ``node.outputs``).

    ``key`` is ``(socket type, position)`` among the enabled sockets of that type; a name only
    on the Group Input / Output nodes, whose sockets are the group's own interface.
    """
    if isinstance(key, tuple):
        return _compat.pick(sockets, *key)
    if node.bl_idname not in GROUP_NODES:
        raise TypeError(f"socket '{key}' of {node.bl_idname}: name sockets of built-in nodes by "
                        f"(type, position), names change between Blender versions")
    for s in _compat.enabled(sockets):
        if s.name == key:
            return s
    names = [s.name for s in _compat.enabled(sockets)]
    raise KeyError(f"no enabled socket '{key}' among {names}")
