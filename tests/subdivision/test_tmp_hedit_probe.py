import time, numpy as np, pytest
def test_probe(blender):
    import bpy
    bpy.ops.mesh.primitive_cube_add()
    obj = bpy.context.object
    obj.data.edges[0].use_seam = True
    bpy.ops.advgfx.subdivide(levels=1)
    print("\nSEAMS after", sum(e.use_seam for e in obj.data.edges), bpy.app.version)
    # timing: a 100k-face torus with seams and sharp edges, 1 level
    bpy.ops.mesh.primitive_torus_add(major_segments=400, minor_segments=256)
    t = bpy.context.object; m = t.data
    rng = np.random.default_rng(0)
    for name in ("sharp_edge", "uv_seam"):
        m.attributes.new(name, "BOOLEAN", "EDGE").data.foreach_set("value", rng.random(len(m.edges)) < 0.1)
    m.attributes.new("ids", "INT", "POINT").data.foreach_set("value", rng.integers(0, 9, len(m.vertices)))
    from advanced_graphics_toolkit.addon import bridge, reports
    from advanced_graphics_toolkit.addon.geometry.subdivision import catmull_clark as cc, edge_data
    from advanced_graphics_toolkit.addon.geometry.subdivision.transfer import refine_mesh
    arrays = bridge.read_object(t).validate()
    for lv in (1, 2):
        ref = cc.catmull_clark_refinement(len(arrays.positions), arrays.offsets, arrays.corners, lv)
        refined, dropped, _ = refine_mesh(arrays, ref)
        best = 1e9
        for _ in range(3):
            r2 = refine_mesh(arrays, ref)[0]
            t0 = time.perf_counter(); edge_data.carry_discrete(arrays, r2, ref, dropped); best = min(best, time.perf_counter() - t0)
        # the operator end to end (a copy each round) beside Blender's modifier applied
        ops, mods = [], []
        for _ in range(2):
            c = t.copy(); c.data = t.data.copy(); bpy.context.scene.collection.objects.link(c)
            bpy.ops.object.select_all(action="DESELECT"); c.select_set(True); bpy.context.view_layer.objects.active = c
            t0 = time.perf_counter(); bpy.ops.advgfx.subdivide(levels=lv); ops.append(time.perf_counter() - t0)
            rep = reports.get(c, "subdivide")
            d = t.copy(); d.data = t.data.copy(); bpy.context.scene.collection.objects.link(d)
            bpy.ops.object.select_all(action="DESELECT"); d.select_set(True); bpy.context.view_layer.objects.active = d
            mod = d.modifiers.new("s", "SUBSURF"); mod.levels = lv; mod.use_limit_surface = False
            t0 = time.perf_counter(); bpy.ops.object.modifier_apply(modifier="s"); mods.append(time.perf_counter() - t0)
        print(f"LEVEL {lv}: F {len(m.polygons)} -> {rep['F']}, carry_discrete {best*1e3:.1f} ms, op {min(ops):.3f} s, "
              f"Blender apply {min(mods):.3f} s, op/blender {min(ops)/min(mods):.2f}, carry/op {best/min(ops):.1%}, dropped {rep['dropped_attributes']}")
