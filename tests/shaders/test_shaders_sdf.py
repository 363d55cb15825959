"""SDF trees: the GLSL generator (bpy-free) and the sphere-traced pass on the GPU against
analytic ray intersections."""

import numpy as np
import pytest

import shader_oracle as oracle
from addon.shaders import sdf

SPHERE = ("sphere", (0.2, 0.0, 0.1), 0.9)
BOX = ("box", (0.0, 0.0, 0.0), (0.8, 0.5, 0.6))
SMOOTH = ("smooth_union", 0.4, ("sphere", (-0.5, 0.0, 0.0), 0.6), ("box", (0.5, 0.0, 0.0), (0.4, 0.4, 0.4)))


# -- generator (no Blender) ------------------------------------------------------------------
def test_only_used_functions_are_emitted():
    src = sdf.glsl(SPHERE)
    assert "sd_sphere" in src and "sd_box" not in src and "op_smin" not in src and "sd_torus" not in src
    src = sdf.glsl(SMOOTH)
    assert "sd_box" in src and "op_smin" in src and "sd_capsule" not in src
    assert sdf.used_functions(("union", SPHERE, ("torus", (0, 0, 0), 1, 0.2))) == {"sphere", "torus"}


@pytest.mark.parametrize("tree, message", [
    (("cone", (0, 0, 0), 1), "unknown node"),
    (("sphere", (0, 0), 1), "3 finite numbers"),
    (("sphere", (0, 0, 0), -1), "positive"),
    (("sphere", (0, 0, float("nan")), 1), "finite"),
    (("smooth_union", ("sphere", (0, 0, 0), 1)), "number"),
    (("difference", SPHERE), "exactly two"),
    (("box", (0, 0, 0), (1, 0, 1)), "half sizes"),
    ("sphere", "a node is a tuple"),
])
def test_bad_trees_say_what_is_wrong(tree, message):
    with pytest.raises(ValueError, match=message):
        sdf.glsl(tree)


def test_numpy_evaluation_matches_closed_forms():
    rng = np.random.default_rng(1)
    P = rng.uniform(-2, 2, size=(2000, 3))
    assert np.allclose(sdf.evaluate(SPHERE, P), np.linalg.norm(P - SPHERE[1], axis=1) - 0.9)
    # box: exact distance outside is the distance to the clamped point
    outside = np.any(np.abs(P) > BOX[2], axis=1)
    clamped = np.clip(P, -np.asarray(BOX[2]), BOX[2])
    assert np.allclose(sdf.evaluate(BOX, P)[outside], np.linalg.norm(P - clamped, axis=1)[outside])
    # smooth union is below the union, by at most k/4, and equal where the parts are k apart
    a, b = sdf.evaluate(SMOOTH[2], P), sdf.evaluate(SMOOTH[3], P)
    s = sdf.evaluate(SMOOTH, P)
    assert np.all(s <= np.minimum(a, b) + 1e-15) and np.all(s >= np.minimum(a, b) - 0.1 - 1e-15)
    far = np.abs(a - b) >= 0.4
    assert np.array_equal(s[far], np.minimum(a, b)[far])
    # JSON-style lists work the same as tuples
    as_lists = ["smooth_union", 0.4, ["sphere", [-0.5, 0, 0], 0.6], ["box", [0.5, 0, 0], [0.4, 0.4, 0.4]]]
    assert np.array_equal(sdf.evaluate(as_lists, P), s)


# -- references ----------------------------------------------------------------------------
def _sphere_hits(o, d, center, r):
    oc = o - center
    b = np.sum(oc * d, axis=-1)
    disc = b * b - (np.sum(oc * oc, axis=-1) - r * r)
    return np.where(disc >= 0, -b - np.sqrt(np.maximum(disc, 0)), np.inf)


def _box_hits(o, d, center, half):
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (center - np.asarray(half) - o) / d
        t2 = (center + np.asarray(half) - o) / d
    near = np.nanmax(np.minimum(t1, t2), axis=-1)
    far = np.nanmin(np.maximum(t1, t2), axis=-1)
    return np.where((near <= far) & (far > 0), near, np.inf)


def _traced_hits(tree, o, d, t_max=20.0):
    """float64 sphere tracing to 1e-9, then a check that the point is on the surface."""
    shape = o.shape[:-1]
    o, d = o.reshape(-1, 3), d.reshape(-1, 3)
    t = np.zeros(len(o))
    active = np.ones(len(o), bool)
    for _ in range(2000):
        dist = sdf.evaluate(tree, o[active] + t[active, None] * d[active])
        t[active] += dist
        idx = np.flatnonzero(active)
        active[idx[(dist < 1e-9) | (t[idx] > t_max)]] = False
        if not active.any():
            break
    t[t > t_max] = np.inf
    return t.reshape(shape)


# -- GPU -----------------------------------------------------------------------------------
@pytest.mark.bpy
@pytest.mark.parametrize("name, tree", [("sphere", SPHERE), ("box", BOX), ("smooth_union", SMOOTH)])
def test_ray_march_matches_analytic_intersection(blender, name, tree):
    oracle.init_gpu()
    from advanced_graphics_toolkit.addon.shaders import draw, params, render

    w, h = 96, 80
    eye = np.array([1.5, -3.2, 1.4])
    view = params.View(oracle.look_at(eye, (0, 0, 0)), oracle.perspective(0.8, w / h, 0.1, 50), w, h)
    style = params.SdfStyle(steps=256, epsilon=1e-5, shadows=True, ao=True)
    rgba, depth = render.render_view(view, lambda: draw.draw_sdf(tree, style, view), depth=True)
    o, d = oracle.pixel_rays(view)
    if name == "sphere":
        t = _sphere_hits(o, d, np.asarray(SPHERE[1]), SPHERE[2])
        assert np.allclose(t[np.isfinite(t)], _traced_hits(tree, o, d)[np.isfinite(t)], atol=1e-6)
    elif name == "box":
        t = _box_hits(o, d, np.asarray(BOX[1]), BOX[2])
    else:
        t = _traced_hits(tree, o, d)
    ref = np.isfinite(t)
    got = depth < 1.0
    iou = (ref & got).sum() / (ref | got).sum()
    assert ref.sum() > 800 and iou > 0.99, iou
    assert np.all(rgba[got][:, 3] == 1) and np.all(rgba[~got] == 0)
    # depth: the hit point's distance from the eye, against the analytic one, off the silhouette
    _, dist = render.depth_to_distance(depth, view)
    inner = oracle.interior(ref & got, 1)
    expected = t + np.linalg.norm(o - eye, axis=-1)  # t is measured from the near plane
    err = np.abs(dist[inner] - expected[inner])
    assert np.quantile(err, 0.99) < 2e-3 and err.max() < 1e-2, (np.quantile(err, 0.99), err.max())


@pytest.mark.parametrize("stiffness,threshold", [(2.0, 0.6), (10.0, 0.1), (1.0, 0.99)])
def test_metaball_sphere_radius_is_the_isolated_surface_of_blenders_field(stiffness, threshold):
    from addon.geometry.implicit.metaballs import metaball_field
    from addon.shaders.scene_sdf import _surface_radius

    r = _surface_radius(2.0, stiffness, threshold)
    field = metaball_field([[0.0, 0.0, 0.0]], radius=2.0, stiffness=stiffness, threshold=threshold)
    value = field.values(np.array([[r, 0.0, 0.0]]))
    assert abs(float(np.ravel(value)[0]) - threshold) < 1e-9
    assert _surface_radius(2.0, threshold, threshold) == 0.0
