"""Every CLI family on every pymeshlab sample mesh: a correct result or a specific refusal.

Each case runs what ``scripts/advgfx.py`` runs for one input: the mesh as the CLI imports it
(Blender's importer, axes as in the file), the CLI's own argument parser, the family's ``run``;
in this process, so Blender starts once, not once per case. A ValueError there is what the CLI
turns into exit status 2 with its message; :func:`test_cli_exit_codes` checks that on real
subprocesses. What each case should give is derived from the mesh (its invariants), not
listed per file:

- subdivision (one level) keeps the Euler characteristic (Doo-Sabin, a dual scheme, has no
  vertex for a vertex without faces: it drops them) and gives the scheme's face count;
  Doo-Sabin and Butterfly refuse a non-manifold surface, naming it;
- Butterfly carries UVs whose corner topology is pinched (bunny10k_textured: islands touching
  at 76 vertices), refining each island on its own, and keeps every seam;
- curvature satisfies Gauss-Bonnet; AO is finite, in [0, 1], 1 on a convex solid;
- fracture gives closed shards whose volumes add up, or refuses an open mesh.
"""

import json
import subprocess
import sys
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

import meshes

pytestmark = pytest.mark.bpy

CLI = Path(__file__).resolve().parents[1] / "scripts" / "advgfx.py"
_ROOT_SAMPLES = meshes.pymeshlab_sample_paths()
SAMPLES = _ROOT_SAMPLES + (sorted(_ROOT_SAMPLES[0].parent.glob("rangemaps/*.ply")) if _ROOT_SAMPLES else [])
# the two large samples (bunny 56k faces, the range map face000 166k): what they accept takes
# a second or more per case, so it runs in the slow tier; the range map's refusals by the schemes
# that need a manifold surface are cheap and stay in the fast one
LARGE = {"bunny", "face000"}

# OBJ normals import as custom normals and sharp edges: Catmull-Clark, Loop and Butterfly carry
# the sharp edges and drop the custom normals as Blender's modifier does (named, not refused);
# Doo-Sabin can't carry edge data, so its runs opt in to dropping them (the refusal is shown by
# subdivision/test_operators_subdivide.py)
DROP = ["--drop-attributes"]
SCHEMES = {  # CLI flags; Loop and Butterfly triangulate polygons (no-op on triangle meshes)
    "catmull-clark": ["--scheme", "catmull-clark"],
    "doo-sabin": ["--scheme", "doo-sabin", *DROP],
    "loop": ["--scheme", "loop", "--triangulate"],
    "butterfly-modified": ["--scheme", "butterfly", "--rules", "modified", "--triangulate"],
    "butterfly-classic": ["--scheme", "butterfly", "--rules", "classic", "--triangulate"],
}
NEEDS_MANIFOLD = {"doo-sabin", "butterfly-modified", "butterfly-classic"}


# advgfx._import's importers and axes: coordinates exactly as in the file
IMPORTERS = {".obj": "obj_import", ".ply": "ply_import"}
AXES = {"forward_axis": "Y", "up_axis": "Z"}
_MESHES = {}   # path -> (imported mesh datablock, the importer's object name)


@lru_cache(maxsize=None)
def _parser():
    """The CLI's parser, after loading the extension as the CLI does (the package imports
    below need it)."""
    import _loader
    import advgfx

    _loader.load_package()
    return advgfx._parser(advgfx._families())


@pytest.fixture(scope="module", autouse=True)
def _library():
    """One empty scene for the module; each sample is imported into it once (:func:`_sample`)."""
    import bpy

    _parser()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    _MESHES.clear()
    yield
    _MESHES.clear()
    bpy.ops.wm.read_factory_settings(use_empty=True)


@pytest.fixture(autouse=True)
def _clean_scene():
    """Whatever a case made (objects, shards, their collections and meshes) goes afterwards."""
    yield
    import bpy

    bpy.data.batch_remove(list(bpy.data.objects) + list(bpy.data.collections))
    bpy.data.orphans_purge(do_recursive=True)


def _imported(path):
    """``path``'s mesh datablock as the CLI's import gives it, and its object's name (imported
    once per module: a factory reset and import per case would cost more than most cases)."""
    import bpy

    if path not in _MESHES:
        before = set(bpy.data.objects)
        getattr(bpy.ops.wm, IMPORTERS[path.suffix])(filepath=str(path), **AXES)
        (obj,) = set(bpy.data.objects) - before
        obj.data.use_fake_user = True   # kept while the cases' objects come and go
        _MESHES[path] = (obj.data, obj.name)
        bpy.data.objects.remove(obj)
    return _MESHES[path]


def _sample(path):
    """A new object with a copy of ``path``'s imported mesh, in the scene."""
    import bpy

    mesh, name = _imported(path)
    obj = bpy.data.objects.new(name, mesh.copy())
    bpy.context.scene.collection.objects.link(obj)
    return obj


def run_family(path, *argv):
    """``advgfx.py <argv> <path>`` for the one object of ``path``, in this process:
    ``(object, its mesh before, report)``; raises ValueError where the CLI exits with 2."""
    from advanced_graphics_toolkit.addon import bridge

    args = _parser().parse_args([*argv, str(path)])
    obj = _sample(path)
    before = bridge.read_object(obj)
    return obj, before, args.run(obj, args)


@lru_cache(maxsize=None)
def facts(path):
    """What decides each family's answer, from the mesh as the CLI imports it."""
    from advanced_graphics_toolkit.addon import bridge
    from advanced_graphics_toolkit.addon.geometry.mesh.invariants import invariants
    from advanced_graphics_toolkit.addon.geometry.mesh.topology import Topology

    m = bridge.read_mesh(_imported(path)[0])
    topo = Topology(m.n_verts, m.offsets, m.corners)
    inv = invariants(m.positions, m.offsets, m.corners, topo=topo)
    sizes = np.diff(m.offsets)
    return {
        "inv": inv, "V": m.n_verts, "E": topo.n_edges, "F": m.n_faces, "C": int(m.offsets[-1]),
        "triangles": int((sizes - 2).sum()),
        "loose_vertices": int((np.bincount(m.corners, minlength=m.n_verts) == 0).sum()),
        "nonmanifold_vertices": np.flatnonzero(topo.nonmanifold_vertex_mask),
        "boundary_edges": int(topo.boundary_edge_mask.sum()),
        "uv_maps": list(m.uv_maps),
    }


def _marks(path, scheme=None):
    fast = path.stem not in LARGE or (path.stem == "face000" and scheme in NEEDS_MANIFOLD)
    return [] if fast else [pytest.mark.slow]


def _cases():
    return [pytest.param(p, id=p.stem, marks=_marks(p)) for p in SAMPLES]


def _scheme_cases():
    return [pytest.param(s, p, id=f"{s}-{p.stem}", marks=_marks(p, s)) for s in SCHEMES for p in SAMPLES]


def _volume(V, offsets, corners):
    """Signed volume by the divergence theorem over fan triangles (numpy, independent of the
    kernels)."""
    starts, sizes = offsets[:-1], np.diff(offsets)
    total = 0.0
    for k in range(1, int(sizes.max(initial=2)) - 1):
        f = np.flatnonzero(sizes > k + 1)
        a, b, c = (V[corners[starts[f] + j]] for j in (0, k, k + 1))
        total += float(np.einsum("ij,ij->", a, np.cross(b, c))) / 6.0
    return total


def _uv_seam_edges(offsets, corners, uv):
    """Number of edges with two faces whose UVs differ across them (at either end)."""
    nxt = np.arange(corners.size) + 1
    nxt[offsets[1:] - 1] = offsets[:-1]
    a, b = corners, corners[nxt]
    flip = a > b
    lo, hi = np.where(flip, b, a), np.where(flip, a, b)
    uv_lo, uv_hi = np.where(flip[:, None], uv[nxt], uv), np.where(flip[:, None], uv, uv[nxt])
    order = np.lexsort((hi, lo))
    lo, hi, side = lo[order], hi[order], np.concatenate([uv_lo, uv_hi], axis=1)[order]
    pair = (lo[1:] == lo[:-1]) & (hi[1:] == hi[:-1])   # the two sides of one edge, adjacent
    return int((pair & (side[1:] != side[:-1]).any(axis=1)).sum())


# -- subdivision ---------------------------------------------------------------------------
@pytest.mark.parametrize("scheme, path", _scheme_cases())
def test_subdivide(scheme, path):
    fx = facts(path)
    inv = fx["inv"]
    if scheme in NEEDS_MANIFOLD and not inv.manifold:
        with pytest.raises(ValueError) as err:
            run_family(path, "subdivide", *SCHEMES[scheme], "--levels", "1")
        message = str(err.value)
        if scheme == "doo-sabin":
            assert "Doo-Sabin needs a manifold mesh" in message
        else:  # named as invariants counts them, with the first of them
            bad = fx["nonmanifold_vertices"]
            assert inv.nonmanifold_vertices == bad.size > 0
            first = ", ".join(map(str, bad[:5]))
            assert f"the surface has {bad.size} non-manifold vertices" in message
            assert f"(first vertices: {first})" in message
        return
    obj, before, r = run_family(path, "subdivide", *SCHEMES[scheme], "--levels", "1")
    dual = scheme == "doo-sabin"
    assert r["euler_in"] == inv.euler
    assert r["euler"] == inv.euler - (fx["loose_vertices"] if dual else 0)
    faces = {"catmull-clark": fx["C"], "doo-sabin": fx["F"] + fx["E"] + fx["V"] - fx["loose_vertices"]}
    if not (dual and fx["boundary_edges"]):   # Doo-Sabin: a face per face, edge and vertex if closed
        assert r["F"] == faces.get(scheme, 4 * fx["triangles"])
    mesh = obj.data
    assert (len(mesh.vertices), len(mesh.edges), len(mesh.polygons)) == (r["V"], r["E"], r["F"])
    co = np.empty(3 * len(mesh.vertices), np.float32)
    mesh.vertices.foreach_get("co", co)
    co = co.reshape(-1, 3)
    assert np.isfinite(co).all()
    if scheme.startswith("butterfly"):  # interpolating: the input vertices stay put
        np.testing.assert_array_equal(co[:fx["V"]], before.positions.astype(np.float32))
    # UV maps are carried by every scheme, with nothing to split except for Butterfly
    assert sorted(mesh.uv_layers.keys()) == sorted(fx["uv_maps"])
    assert not set(fx["uv_maps"]) & set(r["dropped_attributes"])
    # only what can't be interpolated went: edge data and non-float point / corner data
    for name in r["dropped_attributes"]:
        attr = before.attributes[name]
        assert attr.domain == "EDGE" or attr.data_type not in ("FLOAT", "FLOAT_VECTOR", "FLOAT2", "FLOAT_COLOR"), name
    if scheme != "doo-sabin":  # edge data (sharp_edge) carried; only the custom normals dropped, named
        assert set(r["dropped_attributes"]) <= {"custom_normal"}
        for name, attr in before.attributes.items():
            assert attr.domain != "EDGE" or name in mesh.attributes, name
    if not scheme.startswith("butterfly"):
        assert r["split_corner_vertices"] == {}


@pytest.mark.parametrize("rules", ["modified", "classic"])
def test_butterfly_carries_pinched_uvs(rules):
    """Issue #15: bunny10k_textured's UV islands touch at 76 vertices (its surface is manifold);
    Butterfly refines each island on its own there and keeps every seam."""
    from advanced_graphics_toolkit.addon import bridge

    path = next((p for p in SAMPLES if p.stem == "bunny10k_textured"), None)
    if path is None:
        pytest.skip("pymeshlab's sample meshes are not installed")
    obj, before, r = run_family(path, "subdivide", "--scheme", "butterfly", "--rules", rules, "--levels", "1")
    assert r["split_corner_vertices"] == {"UVMap": 76} and set(r["dropped_attributes"]) <= {"custom_normal"}
    after = bridge.read_object(obj)
    assert after.uv_maps == ["UVMap"] and after.active_uv == "UVMap"
    uv0, uv1 = before.attributes["UVMap"].values, after.attributes["UVMap"].values
    assert uv1.shape == (after.corners.size, 2) and np.isfinite(uv1).all()
    # the input vertices keep exactly their UVs, as many distinct ones at each as before (a
    # seam through a vertex is neither closed nor opened there) ...
    n = before.n_verts
    at_input = after.corners < n
    pairs_in = set(map(tuple, np.c_[before.corners, uv0]))
    assert pairs_in == set(map(tuple, np.c_[after.corners[at_input], uv1[at_input]]))
    # ... and every seam edge is split into two seam edges, no new edge is a seam
    seams = _uv_seam_edges(before.offsets, before.corners, uv0)
    assert seams > 0
    assert _uv_seam_edges(after.offsets, after.corners, uv1) == 2 * seams
    # new UVs lie near their island (no point thrown far off by a mis-read corner topology)
    assert uv1.min() > uv0.min() - 0.05 and uv1.max() < uv0.max() + 0.05


# -- curvature and AO ------------------------------------------------------------------------
@pytest.mark.parametrize("path", _cases())
def test_curvature_gauss_bonnet(path):
    inv = facts(path)["inv"]
    obj, _, r = run_family(path, "curvature")
    assert r["euler"] == inv.euler
    assert abs(r["gauss_bonnet_residual"]) < 1e-9 * (1 + 2 * np.pi * abs(inv.euler))
    k = np.empty(len(obj.data.vertices), np.float32)
    obj.data.attributes["angle_deficit"].data.foreach_get("value", k)
    assert np.isfinite(k).all()


@pytest.mark.parametrize("path", _cases())
def test_ambient_occlusion(path):
    fx = facts(path)
    obj, _, r = run_family(path, "bake-ao", "--samples", "8", "--occluders", "self", "--seed", "1")
    ao = np.empty(len(obj.data.vertices), np.float32)
    obj.data.attributes["ao"].data.foreach_get("value", ao)
    assert np.isfinite(ao).all() and ao.min() >= 0 and ao.max() <= 1
    assert 0 <= r["ao_mean"] <= 1
    assert r["unshaded"] == fx["loose_vertices"]   # a vertex without faces has no hemisphere
    if path.stem == "cube":  # convex: nothing of itself occludes it
        np.testing.assert_array_equal(ao, 1)


# -- fracture ------------------------------------------------------------------------------
@pytest.mark.parametrize("path", _cases())
def test_fracture(path):
    import bpy
    from advanced_graphics_toolkit.addon import bridge
    from advanced_graphics_toolkit.addon.geometry.mesh.topology import Topology

    fx = facts(path)
    if fx["boundary_edges"]:
        with pytest.raises(ValueError, match=rf"not closed \({fx['boundary_edges']} boundary edges in "
                                             rf"{fx['inv'].boundary_loops} holes\)"):
            run_family(path, "fracture", "--cells", "4")
        return
    obj, before, r = run_family(path, "fracture", "--cells", "4", "--seed", "2")
    assert 1 <= r["shards"] == r["closed_shards"] and r["volume_error"] < 1e-9
    shards = list(bpy.data.collections[r["collection"]].objects)
    assert len(shards) == r["shards"]
    total = 0.0
    for shard in shards:
        m = bridge.read_object(shard)
        topo = Topology(m.n_verts, m.offsets, m.corners)
        assert not topo.boundary_edge_mask.any() and topo.is_oriented
        total += _volume(m.positions, m.offsets, m.corners)   # origins move, volumes don't
    whole = _volume(before.positions, before.offsets, before.corners)
    assert abs(total - whole) < 1e-5 * abs(whole)


# -- the CLI itself ----------------------------------------------------------------------------
def test_cli_exit_codes():
    """Issue #15 as users run it: Butterfly (both rule sets, one process each, side by side)
    takes bunny10k_textured with its UVs and refuses the range map's non-manifold surface in
    the same call: exit 2, one line naming the file, the topology and the count."""
    by_name = {p.stem: p for p in SAMPLES}
    if not {"bunny10k_textured", "face000"} <= set(by_name):
        pytest.skip("pymeshlab's sample meshes are not installed")
    bunny, scan = by_name["bunny10k_textured"], by_name["face000"]
    calls = [["subdivide", "--scheme", "butterfly", "--rules", rules, "--levels", "1", bunny, scan]
             for rules in ("modified", "classic")]
    procs = [subprocess.Popen([sys.executable, str(CLI), *map(str, c)], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for c in calls]
    outs = [p.communicate(timeout=300) for p in procs]
    for proc, (out, err) in zip(procs, outs):
        assert proc.returncode == 2, err
    bad = facts(scan)["nonmanifold_vertices"]
    for out, err in outs:
        (line,) = [json.loads(s) for s in out.splitlines() if s.strip()]
        assert line["object"] == "bunny10k_textured" and line["split_corner_vertices"] == {"UVMap": 76}
        assert line["euler"] == line["euler_in"] == facts(bunny)["inv"].euler
        (refusal,) = [s for s in err.splitlines() if s.startswith("advgfx:")]
        assert str(scan) in refusal and f"the surface has {bad.size} non-manifold vertices" in refusal
        assert len(refusal) - len(str(scan)) < 400
