"""What every operator family shares: running on the selected meshes and reporting."""

from __future__ import annotations


def selected_meshes(context):
    return [o for o in context.selected_objects if o.type == "MESH"]


def poll_selected_meshes(cls, context):
    if not selected_meshes(context):
        cls.poll_message_set("Select at least one mesh object")
        return False
    return True


def run_on_selected(operator, context, run, summary, types=("MESH",)):
    """Call ``run(obj)`` for each selected object of ``types``; see :func:`run_on_objects`."""
    return run_on_objects(operator, [o for o in context.selected_objects if o.type in types], run, summary)


def run_on_objects(operator, objects, run, summary):
    """Call ``run(obj)`` for each object; report ``summary(report)`` or the error.

    ``run`` raises ValueError for bad input (the object is then left as it was). Returns the
    operator's result set: CANCELLED only when every object failed.
    """
    failed = 0
    for obj in objects:
        try:
            report = run(obj)
        except ValueError as err:
            message = str(err)
            operator.report({"ERROR"}, message if obj.name in message else f"{obj.name}: {message}")
            failed += 1
            continue
        operator.report({"INFO"}, summary(report))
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
