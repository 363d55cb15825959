"""What every operator family shares: running on the selected objects and reporting.

Objects are processed as an artist's scene has them:

- **Edit Mode**: while an object is edited, its mesh or curve data is stale and its attribute
  arrays are empty (the edit copy holds everything). :func:`object_mode` leaves Edit Mode for
  the duration of a run, which writes every edit (unflushed ones included) into the data, and
  enters it again afterwards on the same objects with the same active one; selection and
  hidden state come back from the data (what a family writes there is what the user sees).
- **Linked data**: objects sharing one data block (linked duplicates) are processed once, by
  one of them (:func:`data_groups`); a family writing the data writes it for all its users,
  so the link stays, and every report names the others (``shared_with``).
- **Library data** (linked from another .blend, not editable here) is refused before anything
  is computed.
"""

from __future__ import annotations

from contextlib import contextmanager

import bpy

from ..addon import reports

_KINDS = {"MESH": "mesh", "CURVE": "curve", "CURVES": "curves", "META": "metaball"}


def selected_meshes(context):
    return [o for o in context.selected_objects if o.type == "MESH"]


def poll_selected_meshes(cls, context):
    if not selected_meshes(context):
        cls.poll_message_set("Select at least one mesh object")
        return False
    return True


def check_editable(obj, writes=True, data=True):
    """Raise ValueError if ``obj`` or its data comes from a library file (and so cannot be
    changed here); reading is fine unless ``writes``; ``data=False`` checks the object only (a
    family that changes the object's settings or modifiers, not its data)."""
    if not writes:
        return
    for what, block in (("object", obj), ("data", obj.data if data else None)):
        if block is not None and not is_editable(block):
            source = block.library.filepath if block.library is not None else "a library override"
            raise ValueError(f"{obj.name}: its {what} '{block.name}' is linked from {source} and cannot "
                             "be changed here (make it local first: Object > Relations > Make Local)")


def is_editable(block):
    """True if ``block`` is this file's to change (not linked from a library or an override's)."""
    return block.library is None and block.is_editable


def editable_collection(obj):
    """The first of ``obj``'s collections this file can change (a collection linked from a
    library can't take objects or children), else None (then the scene's)."""
    return next((c for c in obj.users_collection if is_editable(c)), None)


def undo_holds_the_file(context):
    """Called from Edit Mode, make the call's undo step restore the whole file, not only the
    edited data: Blender pushes an edit-data step there, which (4.2, 4.5 and 5.0; 5.3 restores
    it) leaves a setting or a modifier of the object on Ctrl+Z, unless a data block was made
    since the last full step. A temporary one is made and removed (nothing of it stays)."""
    if context.mode.startswith("EDIT"):
        bpy.data.texts.remove(bpy.data.texts.new("advgfx undo"))


def refuse_dropped(obj, dropped, allow, option="Drop Attributes", flag="--drop-attributes"):
    """Never drop data silently: raise ValueError naming the attributes of ``obj``'s data a family
    cannot carry (``dropped``), before anything is written, unless the user opted in
    (``allow``); they are then named in the report's ``dropped_attributes``."""
    if not dropped or allow:
        return
    attributes = getattr(obj.data, "attributes", {})
    named = []
    for name in dropped:
        attr = attributes.get(name)
        named.append(f"{name} ({attr.domain.lower()} {attr.data_type.lower()})" if attr is not None else name)
    raise ValueError(f"{obj.name}: {', '.join(named)} cannot be carried through (only float point and corner "
                     f"data, face data, vertex groups and shape keys are): turn on {option} (CLI {flag}) to "
                     "go on without them, or remove them first")


def dropped_note(report):
    """The summary's tail naming what was dropped (the user opted in)."""
    dropped = report.get("dropped_attributes")
    return f", dropped {', '.join(dropped)}" if dropped else ""


def data_users(data):
    """The objects of this file using ``data`` (e.g. a mesh), in name order."""
    return sorted((o for o in bpy.data.objects if o.data == data), key=lambda o: o.name)


def data_groups(objects, active=None):
    """``[(runner, others)]``: one entry per data block among ``objects`` (in their order).

    ``runner`` is the object the family runs on (the active object when it shares the data,
    else the first); ``others`` every other object of the file using the same data (selected or
    not: the data is what changes). Objects without data (empties) are their own group.
    """
    groups, seen = [], set()
    for obj in objects:
        data = obj.data
        if data is None:
            groups.append((obj, []))
            continue
        if data.session_uid in seen:
            continue
        seen.add(data.session_uid)
        sharing = [o for o in objects if o.data == data]
        runner = active if active in sharing else sharing[0]
        groups.append((runner, [o for o in data_users(data) if o != runner]))
    return groups


def shared_report(report, obj, runner, others):
    """``report`` of ``runner`` as the report of ``obj`` (which shares its data)."""
    names = [o.name for o in (runner, *others) if o != obj]
    return dict(report, object=obj.name, shared_with=names, data=obj.data.name)


@contextmanager
def object_mode(objects=None):
    """Leave Edit Mode (flushing every edit into the data) for the duration, then come back.

    Yields the objects that were in Edit Mode (empty when none was: nothing is then done).
    On exit the same objects are in Edit Mode again (those that still exist and are visible),
    with the same active object and object selection.
    """
    view_layer = bpy.context.view_layer
    editing = [o for o in view_layer.objects if o.mode == "EDIT"]
    if not editing:
        yield []
        return
    active = view_layer.objects.active
    selected = [o for o in view_layer.objects if o.select_get()]
    with bpy.context.temp_override(active_object=editing[0], object=editing[0]):
        bpy.ops.object.mode_set(mode="OBJECT")
    names = [o.name for o in editing]
    try:
        yield editing
    finally:
        _enter_edit_mode(view_layer, names, active, selected)


def _enter_edit_mode(view_layer, names, active, selected):
    back = [bpy.data.objects.get(n) for n in names]
    back = [o for o in back if o is not None and o.name in view_layer.objects and o.visible_get()]
    if back:
        for o in view_layer.objects:
            o.select_set(o in back)
        view_layer.objects.active = active if active in back else back[0]
        with bpy.context.temp_override(active_object=view_layer.objects.active,
                                       object=view_layer.objects.active):
            bpy.ops.object.mode_set(mode="EDIT")
    alive = {o.name for o in view_layer.objects}
    for o in view_layer.objects:
        o.select_set(False)
    for o in selected:
        if o.name in alive:
            o.select_set(True)
    if active is not None and active.name in alive:
        view_layer.objects.active = active


def each_report(objects, run, writes=True, shared=True, active=None):
    """Run ``run(obj) -> report`` once per data block of ``objects``, out of Edit Mode.

    Yields ``(obj, report, error)`` for every object: the report of the object it ran on,
    or a copy for the others sharing the data (with ``shared_with`` and ``data``), or the
    ValueError that refused it (library data when ``writes``; whatever ``run`` raised: the
    data is then as it was). ``shared=False`` runs every object on its own (e.g. a
    modifier-evaluated read, which differs per object). Each report gets ``edit_mode`` when
    the object was in Edit Mode.
    """
    with object_mode() as editing:
        groups = data_groups(objects, active) if shared else [(o, []) for o in objects]
        for runner, others in groups:
            try:
                check_editable(runner, writes)
                report = run(runner)
            except ValueError as err:
                for obj in (runner, *others):
                    if obj in objects:
                        yield obj, None, err
                continue
            for obj in (runner, *others):
                if obj not in objects and obj != runner:
                    continue
                out = report if obj == runner else shared_report(report, obj, runner, others)
                if others:
                    out.setdefault("shared_with", [o.name for o in others])
                    out.setdefault("data", runner.data.name)
                if obj in editing:
                    # say what was used: the whole data unless the family says otherwise
                    out["edit_mode"] = True
                    out.setdefault("scope", f"the whole {_KINDS.get(obj.type, obj.type.lower())}")
                reports.store(obj, out)
                yield obj, out, None


def run_on_selected(operator, context, run, summary, types=("MESH",), **options):
    """Call ``run(obj)`` for each selected object of ``types``; see :func:`run_on_objects`."""
    return run_on_objects(operator, [o for o in context.selected_objects if o.type in types], run, summary,
                          active=context.view_layer.objects.active, **options)


def run_on_objects(operator, objects, run, summary, **options):
    """Call ``run(obj)`` for each object (see :func:`each_report`); report ``summary(report)``
    or the error.

    ``run`` raises ValueError for bad input (the object is then left as it was). Returns the
    operator's result set: CANCELLED only when every object failed.
    """
    failed = 0
    for obj, report, err in each_report(objects, run, **options):
        if err is not None:
            message = str(err)
            operator.report({"ERROR"}, message if obj.name in message else f"{obj.name}: {message}")
            failed += 1
            continue
        operator.report({"INFO"}, summary(report) + sharing_note(report))
    return {"CANCELLED"} if failed == len(objects) else {"FINISHED"}


def start_modal(operator, context):
    """Run ``operator`` modally on a 50 ms timer with a progress bar (see :func:`stop_modal`)."""
    wm = context.window_manager
    wm.progress_begin(0, 100)
    operator._timer = wm.event_timer_add(0.05, window=context.window)
    wm.modal_handler_add(operator)
    return {"RUNNING_MODAL"}


def stop_modal(operator, context):
    """Remove the timer and the progress bar of :func:`start_modal`."""
    wm = context.window_manager
    wm.event_timer_remove(operator._timer)
    wm.progress_end()


def sharing_note(report):
    """The summary's tail for Edit Mode and linked data."""
    note = ""
    if report.get("shared_with"):
        note += f" (data '{report['data']}' shared with {', '.join(report['shared_with'])})"
    if report.get("edit_mode"):
        note += f" (Edit Mode: {report['scope']} used)"
    return note
