"""``advgfx.subdivide``: Catmull-Clark, Doo-Sabin, Loop and Butterfly as sparse refinement operators."""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import bpy
import numpy as np

from ..addon import bridge, reports
from ..addon.geometry.subdivision import butterfly as bf
from ..addon.geometry.subdivision import catmull_clark as cc
from ..addon.geometry.subdivision import doo_sabin as ds
from ..addon.geometry.subdivision import edge_data
from ..addon.geometry.subdivision import loop as lp
from ..addon.geometry.subdivision import partial as selection
from ..addon.geometry.subdivision.transfer import refine_mesh, refine_vertex_groups
from ..addon.geometry.mesh.bounds import bounding_box_diagonal
from ._common import dropped_note, poll_selected_meshes, refuse_dropped, run_on_selected

OP = "subdivide"
SCHEMES = {"CATMULL_CLARK": "Catmull-Clark", "DOO_SABIN": "Doo-Sabin", "LOOP": "Loop", "BUTTERFLY": "Butterfly"}
LIMIT_SCHEMES = {"CATMULL_CLARK": cc, "LOOP": lp}
BOUNDARY = {"SMOOTH": "ALL", "CORNERS": "PRESERVE_CORNERS"}  # ours -> Blender's boundary_smooth
CREASES = ("crease_edge", "crease_vert")
# schemes whose corner data (UVs) is refined with pinched value vertices split per island
SPLIT_FANS = ("BUTTERFLY",)


@dataclass(frozen=True)
class SubdivideSettings:
    scheme: str = "CATMULL_CLARK"
    levels: int = 1
    boundary: str = "SMOOTH"
    use_creases: bool = True
    limit: bool = False
    loop_beta: str = "LOOP"
    tension: float = 1.0 / 16.0
    butterfly_rules: str = "MODIFIED"
    triangulate: bool = False
    selected_only: bool = False
    error_figures: bool = True
    drop_attributes: bool = False

    def check(self):
        if self.scheme not in SCHEMES:
            raise ValueError(f"scheme must be one of {', '.join(SCHEMES)}, got {self.scheme!r}")
        if not 0 <= int(self.levels) <= 8:
            raise ValueError(f"levels must be between 0 and 8, got {self.levels}")
        if self.boundary not in BOUNDARY:
            raise ValueError(f"boundary must be SMOOTH or CORNERS, got {self.boundary!r}")
        if self.limit and self.scheme not in LIMIT_SCHEMES:
            raise ValueError("the limit option exists for Catmull-Clark and Loop only")
        if self.loop_beta not in ("LOOP", "WARREN"):
            raise ValueError(f"Loop's beta must be LOOP or WARREN, got {self.loop_beta!r}")
        if self.butterfly_rules not in ("MODIFIED", "CLASSIC"):
            raise ValueError(f"Butterfly rules must be MODIFIED or CLASSIC, got {self.butterfly_rules!r}")
        if not np.isfinite(self.tension):
            raise ValueError(f"tension must be a number, got {self.tension}")
        if self.limit and self.levels < 1:
            raise ValueError("the limit option needs at least one level")
        if self.selected_only and self.scheme not in selection.SCHEMES:
            raise ValueError(f"{SCHEMES[self.scheme]} can't subdivide the selected faces only: it turns every "
                             "vertex into a face, so the border with the other faces moves; subdivide the "
                             "whole mesh, or use Catmull-Clark, Loop or Butterfly for the selection")
        return self


def _creases(arrays, topo):
    """Blender's crease attributes mapped onto ``topo.edges`` (None where absent)."""
    edge = arrays.attributes.get("crease_edge")
    vert = arrays.attributes.get("crease_vert")
    ec = None
    if edge is not None and edge.domain == "EDGE":
        ec = np.zeros(topo.n_edges)
        idx = topo.edge_index(arrays.edges[:, 0], arrays.edges[:, 1])
        ok = idx >= 0  # loose edges are not part of the face topology
        ec[idx[ok]] = edge.values[ok]
    vc = vert.values if vert is not None and vert.domain == "POINT" else None
    return ec, vc


def _face_creases(arrays, s, topo=None, loose=None):
    """The creases on the face topology's edges (or None), once loose edges are refused.
    ``loose``: (E,) bool over ``arrays.edges`` when known (:func:`bridge.read_loose_edges`),
    which spares building the topology unless there are edge creases to map onto it."""
    edge_creases = s.use_creases and "crease_edge" in arrays.attributes
    if loose is None or edge_creases:
        topo = topo or arrays.topology()
        loose = topo.loose_edge_mask
    n_loose = int(np.count_nonzero(loose))
    if n_loose:
        raise ValueError(f"{n_loose} loose edges: {SCHEMES[s.scheme]} here "
                         "needs faces only (delete loose edges or separate them)")
    return _creases(arrays, topo) if s.use_creases else (None, None)


def refine(arrays, settings, topo=None, loose=None):
    """The refinement of ``arrays`` for ``settings`` and the one for its corner data (UVs), which
    is the same scheme without creases on the UV mesh (bpy-free; cached by topology). ``topo``:
    ``arrays.topology()`` when the caller has it already; ``loose``: which edges are loose,
    when known (Loop then needs no general topology unless edge creases are mapped).

    Butterfly's rules need a manifold UV mesh, which is pinched where islands touch at a point:
    its corner data is refined with such points split, one copy per island (:data:`SPLIT_FANS`,
    :func:`..addon.geometry.refine.corner_topology`)."""
    s = settings
    n, offsets, corners = arrays.n_verts, arrays.offsets, arrays.corners
    if s.scheme == "CATMULL_CLARK":
        topo = topo or arrays.topology()
        ec, vc = _face_creases(arrays, s, topo)
    elif s.scheme == "LOOP":   # (it builds its own triangle topology)
        ec, vc = _face_creases(arrays, s, topo, loose)
    if s.scheme == "CATMULL_CLARK":
        ref = cc.catmull_clark_refinement(n, offsets, corners, s.levels, ec, vc, BOUNDARY[s.boundary], s.limit,
                                          topology=topo)
        corner = partial(cc.catmull_clark_refinement, levels=s.levels, boundary="PRESERVE_CORNERS",
                         child_edges=False)
    elif s.scheme == "LOOP":
        ref = lp.loop_refinement(n, offsets, corners, s.levels, s.loop_beta, ec, vc, BOUNDARY[s.boundary],
                                 s.limit, s.triangulate)
        corner = partial(lp.loop_refinement, levels=s.levels, beta=s.loop_beta, boundary="PRESERVE_CORNERS",
                         triangulate=s.triangulate)
    elif s.scheme == "BUTTERFLY":
        ref = bf.butterfly_refinement(n, offsets, corners, s.levels, s.tension, s.butterfly_rules, s.triangulate,
                                      what="the surface")
        # UVs by the same interpolating scheme on the UV mesh (seams are its boundaries)
        corner = partial(bf.butterfly_refinement, levels=s.levels, tension=s.tension,
                         rules=s.butterfly_rules, triangulate=s.triangulate, what="the UV map")
    else:
        ref = ds.doo_sabin_refinement(n, offsets, corners, s.levels)
        # a UV seam is a boundary of the UV mesh, where Doo-Sabin changes the face count, so the
        # UV mesh can't be refined on its own: corner data goes through the refinement's
        # corner-space operator instead (ref.extra['corner_ops'], see doo_sabin's notes)
        corner = None
    return ref, corner


def refine_selected(arrays, settings):
    """:func:`refine` of the selected faces only (:mod:`..addon.geometry.subdivision.partial`):
    Edit Mode's face selection (hidden faces never count)."""
    s = settings
    flags = arrays.flags
    selected = np.zeros(arrays.n_faces, bool) if "select_face" not in flags else np.asarray(flags["select_face"], bool)
    selected = selected & ~np.asarray(flags.get("hide_face", np.zeros(arrays.n_faces, bool)), bool)
    options, corner_options, ec, vc = {}, {}, None, None
    if s.scheme in ("CATMULL_CLARK", "LOOP"):
        ec, vc = _face_creases(arrays, s)
        options = {"boundary": BOUNDARY[s.boundary], "limit": s.limit}
        corner_options = {"boundary": "PRESERVE_CORNERS"}
    if s.scheme == "LOOP":
        options.update(beta=s.loop_beta, triangulate=s.triangulate)
        corner_options.update(beta=s.loop_beta, triangulate=s.triangulate)
    elif s.scheme == "BUTTERFLY":
        options = {"tension": s.tension, "rules": s.butterfly_rules, "triangulate": s.triangulate}
        corner_options = dict(options, what="the UV map")
        options["what"] = "the surface"
    ref = selection.partial_refinement(arrays.n_verts, arrays.offsets, arrays.corners, selected, s.scheme,
                                       s.levels, ec, vc, **options)
    corner = partial(selection.partial_refinement, selected=selected, scheme=s.scheme, levels=s.levels,
                     geometry=arrays.corners, **corner_options)
    return ref, corner


def _error_figures(settings, arrays, refined, ref, level_change=bf.level_change_estimate):
    """``limit_error`` (Catmull-Clark, Loop) or ``level_change`` (Butterfly) of the result."""
    figures = {"limit_error": None, "limit_offset": None, "level_change": None}
    if settings.levels < 1 or not settings.error_figures:
        return figures
    module = LIMIT_SCHEMES.get(settings.scheme)
    if module is not None:
        # with the limit option the result lies on the limit surface: what remains is 0, and
        # the distance the control points were moved is reported as limit_offset
        control = ref.apply(arrays.positions, limit=False) if settings.limit else refined.positions
        diagonal = bounding_box_diagonal(control)
        err = module.limit_error(control, ref, diagonal)
        figures.update(limit_error=0.0 if settings.limit else err, limit_offset=err if settings.limit else None)
    elif settings.scheme == "BUTTERFLY":
        # the whole mesh: read off the levels refined (the next level is not built), within 2x of
        # the exact figure; the selection: the exact one, its border held
        figures["level_change"] = level_change(refined.positions, ref)
    return figures


def subdivide_report(obj, settings=SubdivideSettings()):
    """Subdivide ``obj``'s mesh in place (after the whole result is computed) and report.

    The report's ``phase_s`` splits ``time_s`` into ``read`` (the mesh and its topology),
    ``refine`` (the topology steps), ``apply`` (positions and every carried attribute: UVs,
    colours, shape keys, vertex groups, flags), ``error`` (the error figures) and ``write``."""
    settings.check()
    phases = {}
    with reports.stopwatch() as elapsed:
        arrays = bridge.read_object(obj).validate()
        # Catmull-Clark refines on the general topology; the other schemes build their own
        # (or none), so Blender's edge list gives the Euler characteristic and its corner
        # edges which edges are loose, without a sort of the corners here
        before = arrays.topology() if settings.scheme == "CATMULL_CLARK" else None
        loose = (bridge.read_loose_edges(obj.data)
                 if settings.scheme == "LOOP" and not settings.selected_only else None)
        euler_in = arrays.n_verts - (len(arrays.edges) if before is None else before.n_edges) + arrays.n_faces
        phases["read"] = elapsed()
        ref, corner = (refine_selected(arrays, settings) if settings.selected_only
                       else refine(arrays, settings, before, loose))
        phases["refine"] = elapsed()
        refined, dropped, split = refine_mesh(arrays, ref, corner, limit=settings.limit,
                                              exclude=CREASES if settings.use_creases else (),
                                              split_fans=settings.scheme in SPLIT_FANS)
        if settings.selected_only:
            # the faces left as they were keep their edge data and creases; the patch's edge and
            # integer point data go through the patch as through the whole mesh
            kept = selection.keep_rest_attributes(arrays, refined, ref, [*dropped, *CREASES])
            lost = selection.carry_patch_discrete(arrays, refined, ref, [k for k in dropped if k in kept])
            dropped = [k for k in dropped if k not in kept or k in lost]
        elif settings.scheme != "DOO_SABIN":  # edge and integer point data, as Blender's Subsurf
            dropped = edge_data.carry_discrete(arrays, refined, ref, dropped)
        # custom normals are dropped as Blender's modifier drops them, named in the report
        refuse_dropped(obj, edge_data.refused(dropped), settings.drop_attributes)  # nothing is written yet
        # vertex groups: the same operator as positions (names, order, locks, active kept);
        # shape keys went through it inside refine_mesh
        groups, weights, members = bridge.read_vertex_groups(obj)
        vertex_groups = None
        if groups:
            active = obj.vertex_groups.active.name if obj.vertex_groups.active else None
            locks = [g.lock_weight for g in obj.vertex_groups]
            vertex_groups = (groups, *refine_vertex_groups(ref, weights, members), active)
        phases["apply"] = elapsed()
        if settings.selected_only and settings.scheme == "BUTTERFLY":   # the next level holds the border too
            figures = _error_figures(settings, arrays, refined, ref, selection.level_change)
        else:
            figures = _error_figures(settings, *(selection.patch_arrays(arrays, refined, ref)
                                                 if settings.selected_only else (arrays, refined, ref)))
        phases["error"] = elapsed()
        bridge.replace_object_mesh(obj, refined, vertex_groups=vertex_groups)
        for group, lock in zip(obj.vertex_groups, locks if groups else ()):
            group.lock_weight = lock
        phases["write"] = elapsed()
    marks = list(phases.values())
    phase_s = {name: round(t - (marks[i - 1] if i else 0.0), 6) for i, (name, t) in enumerate(phases.items())}
    report = reports.base_report(OP, obj.name, (refined.n_verts, len(refined.edges), refined.n_faces), elapsed())
    report.update({
        "scheme": settings.scheme, "levels": int(settings.levels), "boundary": settings.boundary,
        "limit": bool(settings.limit), **figures,
        "euler_in": int(euler_in), "faces_in": arrays.n_faces,
        "operator_bytes": int(ref.held_nbytes), "dropped_attributes": dropped,
        # corner attribute -> vertices of its own topology where islands touch at a point, refined
        # once per island (Butterfly; see refine())
        "split_corner_vertices": split,
        "vertex_groups": len(groups),
        "shape_keys": [k.name for k in refined.shape_keys],
        "phase_s": phase_s,
    })
    if settings.selected_only:
        k = int(ref.extra["patch"].faces.size)
        report.update(selected_faces=k, scope=f"the {k} selected face{'s' * (k != 1)}")
    reports.store(obj, report)
    return report


def summary(r):
    keys = f", {len(r['shape_keys'])} shape keys refined" if r.get("shape_keys") else ""
    err = (f", limit error {r['limit_error']:.1e}" if r["limit_error"] is not None else
           f", level change {r['level_change']:.1e}" if r["level_change"] is not None else "")
    split = "".join(f", {name}: islands touching at {k} vertices refined apart"
                    for name, k in r.get("split_corner_vertices", {}).items())
    scope = f" ({r['scope']})" if r.get("selected_faces") and not r.get("edit_mode") else ""
    return (f"{r['object']}: {SCHEMES[r['scheme']]} x{r['levels']}{scope}: {r['faces_in']} -> {r['F']} faces, "
            f"euler {r['euler_in']} -> {r['euler']}{err}{split}{keys}{dropped_note(r)}, "
            f"{reports.format_time(r['time_s'])}")


class ADVGFX_OT_subdivide(bpy.types.Operator):
    """Subdivide the selected meshes (Catmull-Clark, Doo-Sabin, Loop or Butterfly); creases, UVs,
    colours, vertex groups, shape keys and face attributes are carried through"""

    bl_idname = "advgfx.subdivide"
    bl_label = "Subdivide"
    bl_options = {"REGISTER", "UNDO"}

    scheme: bpy.props.EnumProperty(
        name="Scheme", default="CATMULL_CLARK",
        items=(("CATMULL_CLARK", "Catmull-Clark", "Approximating quad scheme (Catmull, Clark 1978); "
                "agrees with Blender's Subdivision Surface modifier"),
               ("DOO_SABIN", "Doo-Sabin", "Dual quadratic scheme (Doo, Sabin 1978)"),
               ("LOOP", "Loop", "Approximating triangle scheme (Loop 1987)"),
               ("BUTTERFLY", "Butterfly", "Interpolating triangle scheme (Dyn, Gregory, Levin 1990; "
                "Zorin, Schr\u00f6der, Sweldens 1996)")))
    levels: bpy.props.IntProperty(name="Levels", default=1, min=0, max=8, soft_max=4)
    boundary: bpy.props.EnumProperty(
        name="Boundary", default="SMOOTH",
        items=(("SMOOTH", "Smooth All", "Boundaries as cubic B-spline curves"),
               ("CORNERS", "Keep Corners", "Boundary vertices with two edges stay sharp corners")))
    use_creases: bpy.props.BoolProperty(name="Use Creases", default=True,
                                        description="Use the mesh's edge and vertex creases")
    limit: bpy.props.BoolProperty(name="Limit Surface", default=False,
                                  description="Move the result onto the limit surface (Catmull-Clark, Loop)")
    loop_beta: bpy.props.EnumProperty(
        name="Vertex Weights", default="LOOP",
        items=(("LOOP", "Loop", "Loop's beta(n) = (5/8 - (3/8 + cos(2\u03c0/n)/4)\u00b2) / n"),
               ("WARREN", "Warren", "Warren's simplified beta = 3/(8n), 3/16 for n = 3")))
    tension: bpy.props.FloatProperty(name="Tension", default=1.0 / 16.0, soft_min=0.0, soft_max=0.125,
                                     description="Butterfly tension w (1/16 is the classic stencil)")
    butterfly_rules: bpy.props.EnumProperty(
        name="Rules", default="MODIFIED",
        items=(("MODIFIED", "Modified", "Zorin's rules at extraordinary and boundary vertices"),
               ("CLASSIC", "Classic", "The plain 8-point stencil everywhere")))
    triangulate: bpy.props.BoolProperty(name="Triangulate", default=False,
                                        description="Fan-triangulate polygons first (Loop and Butterfly need triangles)")
    selected_only: bpy.props.BoolProperty(
        name="Selected Faces Only", default=False,
        description="Subdivide only the selected faces (Edit Mode's face selection), their border held: "
                    "the faces around gain the new border vertices (Catmull-Clark, Loop, Butterfly)")
    drop_attributes: bpy.props.BoolProperty(
        name="Drop Attributes", default=False,
        description="Subdivide even when some attributes can't be carried (Doo-Sabin's edge data, "
                    "integer corner data): they are removed and named in the report; off, such meshes "
                    "are refused with their names. Sharp edges, seams and integer point data are carried; "
                    "custom normals are dropped (and named) as Blender's Subdivision Surface drops them")
    error_figures: bpy.props.BoolProperty(
        name="Error Figures", default=True,
        description="Report the limit error (Catmull-Clark, Loop) or the level change (Butterfly); "
                    "off saves their cost: 5-20% of a click at levels 1-2 (scripts/bench_operators.py)")

    poll = classmethod(poll_selected_meshes)

    def draw(self, context):
        layout = self.layout
        layout.prop(self, "scheme")
        layout.prop(self, "levels")
        if self.scheme in ("CATMULL_CLARK", "LOOP"):
            layout.prop(self, "boundary")
            layout.prop(self, "use_creases")
            layout.prop(self, "limit")
        if self.scheme == "LOOP":
            layout.prop(self, "loop_beta")
        if self.scheme == "BUTTERFLY":
            layout.prop(self, "tension")
            layout.prop(self, "butterfly_rules")
        if self.scheme in ("LOOP", "BUTTERFLY"):
            layout.prop(self, "triangulate")
        if self.scheme != "DOO_SABIN":
            layout.prop(self, "selected_only")
            layout.prop(self, "error_figures")
        layout.prop(self, "drop_attributes")

    def execute(self, context):
        settings = SubdivideSettings(self.scheme, self.levels, self.boundary, self.use_creases,
                                     self.limit and self.scheme in LIMIT_SCHEMES, self.loop_beta,
                                     self.tension, self.butterfly_rules, self.triangulate,
                                     selected_only=self.selected_only, error_figures=self.error_figures,
                                     drop_attributes=self.drop_attributes)
        return run_on_selected(self, context, lambda obj: subdivide_report(obj, settings), summary)


PANEL = {
    "label": "Subdivision",
    "order": 10,
    "operators": (("advgfx.subdivide", "Subdivide", "MOD_SUBSURF"),),
    "report_op": OP,
    "report_fields": (("scheme", "Scheme"), ("levels", "Levels"), ("faces_in", "Faces in"),
                      ("euler_in", "Euler in"), ("limit_error", "Limit error"),
                      ("level_change", "Level change"),
                      ("operator_bytes", "Operator bytes")),
}


def cli_family():
    def add_arguments(parser):
        parser.add_argument("--scheme", choices=("catmull-clark", "doo-sabin", "loop", "butterfly"),
                            default="catmull-clark")
        parser.add_argument("--levels", type=int, default=1)
        parser.add_argument("--boundary", choices=("smooth", "corners"), default="smooth")
        parser.add_argument("--no-creases", action="store_true", help="ignore the mesh's creases")
        parser.add_argument("--limit", action="store_true", help="push the result onto the limit surface")
        parser.add_argument("--beta", choices=("loop", "warren"), default="loop", help="Loop's vertex weights")
        parser.add_argument("--tension", type=float, default=1.0 / 16.0, help="Butterfly tension w")
        parser.add_argument("--rules", choices=("modified", "classic"), default="modified",
                            help="Butterfly: Zorin's rules where they apply, or the plain 8-point stencil")
        parser.add_argument("--triangulate", action="store_true",
                            help="fan-triangulate polygons first (Loop, Butterfly)")
        parser.add_argument("--no-error", action="store_true",
                            help="skip the error figures (limit_error, level_change are then null)")
        parser.add_argument("--drop-attributes", action="store_true",
                            help="go on when attributes can't be carried (Doo-Sabin's edge data, integer "
                                 "corner data): they are removed and listed in dropped_attributes (default: "
                                 "refused; custom normals are always dropped and listed, as Blender's modifier)")

    def run(obj, args):
        settings = SubdivideSettings(args.scheme.upper().replace("-", "_"), args.levels,
                                     args.boundary.upper(), not args.no_creases, args.limit,
                                     args.beta.upper(), args.tension, args.rules.upper(), args.triangulate,
                                     error_figures=not args.no_error, drop_attributes=args.drop_attributes)
        return subdivide_report(obj, settings)

    return OP, "Catmull-Clark, Doo-Sabin, Loop and Butterfly subdivision", add_arguments, run


DEMO_ORDER = 10  # geometry first: later steps (curvature, shaders) see the smooth cube


def demo(objects):
    """Catmull-Clark on the demo cube, so the picture shows a smooth cube beside the others."""
    return [subdivide_report(obj, SubdivideSettings(levels=2)) for obj in objects if obj.name == "Cube"]


classes = (ADVGFX_OT_subdivide,)
register, unregister = bpy.utils.register_classes_factory(classes)
