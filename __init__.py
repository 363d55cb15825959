"""Advanced Graphics Toolkit: classic advanced-graphics algorithms as Blender tools.

The one entry point Blender calls. Modules are imported inside ``register()`` so that the
bpy-free engine (``addon.geometry``) can be imported and tested without Blender.
"""

_modules = []


def register():
    from .addon import ui
    from .operators import family_modules

    # operators before the panels that draw their buttons; each family declares its panel
    families = family_modules()
    for module in families:
        module.register()
    ui.register(families)
    _modules[:] = families + [ui]


def unregister():
    for module in reversed(_modules):
        module.unregister()
    _modules.clear()
    from .addon import reports
    from .addon.geometry import native

    reports.clear()
    native.shutdown()  # the marcher's worker thread
