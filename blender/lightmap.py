"""Solver -> Blender for target 'LIGHTMAP': UVs, texels, images, files, preview.

Entry points (called by the bake for ``scene.radiosity.target == 'LIGHTMAP'``):

- :func:`check_lightmap_target` before solving: raises :class:`LightmapError` (a one-line
  message saying what to fix) when the lightmaps could not be written; writes nothing.
- :func:`write_lightmaps` after solving: unwrap (or keep) UVs, rasterise, evaluate,
  dilate, create or replace the images it made, save them; returns a report dict.
- :func:`clear_lightmaps` removes what lightmap bakes made (images, UV maps, previews).

Pipeline per *atlas* (one image): a group of bake targets (mesh data-blocks, see
:mod:`.extract`). By default each mesh gets its own atlas; ``groups`` (or
``scene.radiosity.lightmap_atlas == 'SINGLE'``) put several meshes into one.

1. UVs: ``xatlas`` charts and packs the meshes in world space (the first user's placement)
   at ``lightmap_resolution`` texels per metre (per object: ``object.radiosity.
   lightmap_resolution`` when > 0, by scaling that mesh for the packer), with a padding of
   ``max(1, lightmap_margin)`` texels between charts, into a UV map "RadiosityLightmap"
   (made without changing which UV map is active or rendered). With
   ``lightmap_keep_uvs`` an existing "RadiosityLightmap" is used as it is, and the image
   size follows from its UV area and the resolution.
2. Rasterise (``solver.lightmap.rasterise``): conservative coverage, one triangle and
   barycentric position per texel.
3. Evaluate: ``solution.evaluate(tri, bary, output)`` at a barycentric lattice on every
   input triangle with a spacing of ``lightmap_sample_spacing`` texels (default 4; 1:
   about one evaluation per covered texel; 0 = at every texel centre itself), each texel
   interpolated linearly in its lattice cell. On the Cornell box (benchmarks/lightmap.py)
   a spacing of 4 instead of 2 costs 0.1-0.2 % of RMS error against Cycles and evaluates
   2.5-4x faster (64 and 128 texels/m): the solution varies over elements wider than that. The solution's final gather is a function
   of position, so two charts meeting at a seam see the same values there. Several baked
   users of one mesh get the mean (as the colour attribute does).
4. Dilate every chart ``lightmap_margin`` texels into the empty space around it.
5. Images (RGBA float; alpha 1 on charts and their margin, 0 elsewhere), fake user,
   saved as ``<folder>/<image name>.exr`` (``lightmap_exr_depth`` 'FULL' 32-bit or 'HALF'
   16-bit float; linear, ZIP) or ``.png`` (``lightmap_png_depth`` '8' or '16', tone-mapped
   by ``solver.lightmap.tone_map`` with ``lightmap_tone_map`` 'CLIP' (default) or
   'REINHARD' and ``lightmap_exposure``, sRGB encoded). A saved image then refers to its
   file. When the .blend was never saved and the folder is relative (``//``), there is
   nowhere to write: the image is packed into the .blend instead (the report says so).
6. Preview (``lightmap_preview``): each baked mesh's materials get a node group showing the
   lightmap as emission through a new, active Material Output; the user's nodes and links
   are untouched. :func:`clear_lightmaps` removes it and re-activates the former output.

Settings are read from ``scene.radiosity`` (:mod:`..properties`; any object with the same
attribute names will do, missing ones take these defaults): lightmap_resolution (64), lightmap_margin (2),
lightmap_format ('OPEN_EXR'), lightmap_folder ("//lightmaps/"), lightmap_exr_depth
('FULL'), lightmap_png_depth ('16'), lightmap_tone_map ('CLIP'), lightmap_exposure (0),
lightmap_keep_uvs (False), lightmap_atlas ('OBJECT'), lightmap_preview (False),
lightmap_sample_spacing (4.0), output ('RADIANCE'); per object ``lightmap_resolution``
(0 = the scene's) and ``lightmap_group`` ("" = own atlas; objects with the same group name
share one).

Ownership: meshes whose UV map the bake made carry the ID property
``radiosity_baker_lightmap_uv``; images the bake made carry ``radiosity_baker_lightmap``
(the scene's name); previewed materials carry ``radiosity_baker_lightmap_preview`` (the
name of the output node that was active before). A re-bake replaces only these.
"""
from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass

import bpy
import numpy as np

from ..properties import object_settings
from ..solver.lightmap import dilate, rasterise, tone_map
from .write import read_only

UV_NAME = "RadiosityLightmap"
OWNER_UV = "radiosity_baker_lightmap_uv"
OWNER_IMAGE = "radiosity_baker_lightmap"
OWNER_PREVIEW = "radiosity_baker_lightmap_preview"
PREVIEW_GROUP = "RadiosityLightmapPreview"
PREVIEW_NODE = "RadiosityLightmap Preview"
PREVIEW_OUTPUT = "RadiosityLightmap Output"
MAX_SIZE = 16384           # texels per image side
MAX_UV_MAPS = 8            # Blender's limit per mesh
PACK_SLACK = 1.4           # packed atlas area / chart area, for the size estimate
EVAL_BATCH = 1 << 15       # points per solution.evaluate call (progress granularity)
LINEAR = "Linear Rec.709"  # colour space of float images (scene linear)


class LightmapError(Exception):
    """The lightmaps cannot be baked as set up; the message says what to fix."""


@dataclass(frozen=True)
class Options:
    resolution: float
    margin: int
    fmt: str
    folder: str
    exr_half: bool
    png_depth: int
    tone: str
    exposure: float
    keep_uvs: bool
    atlas: str
    preview: bool
    spacing: float
    output: str


def options(props) -> Options:
    """The lightmap settings of ``scene.radiosity`` (defaults for fields it lacks)."""
    g = lambda name, default: getattr(props, name, default)  # noqa: E731
    o = Options(resolution=float(g("lightmap_resolution", 64.0)),
                margin=int(g("lightmap_margin", 2)), fmt=str(g("lightmap_format", "OPEN_EXR")),
                folder=str(g("lightmap_folder", "//lightmaps/")),
                exr_half=str(g("lightmap_exr_depth", "FULL")) == "HALF",
                png_depth=int(g("lightmap_png_depth", "16")),
                tone=str(g("lightmap_tone_map", "CLIP")),
                exposure=float(g("lightmap_exposure", 0.0)),
                keep_uvs=bool(g("lightmap_keep_uvs", False)),
                atlas=str(g("lightmap_atlas", "OBJECT")),
                preview=bool(g("lightmap_preview", False)),
                spacing=float(g("lightmap_sample_spacing", 4.0)),
                output=str(g("output", "RADIANCE")))
    if not o.resolution > 0:
        raise LightmapError("the lightmap resolution must be more than 0 texels per metre")
    if o.fmt not in ("OPEN_EXR", "PNG"):
        raise LightmapError(f"unknown lightmap format {o.fmt!r}: use OpenEXR or PNG")
    if o.png_depth not in (8, 16):
        raise LightmapError("PNG lightmaps are 8 or 16 bits per channel")
    if o.tone not in ("CLIP", "REINHARD"):
        raise LightmapError(f"unknown tone mapping {o.tone!r}: use CLIP or REINHARD")
    if o.output not in ("RADIANCE", "IRRADIANCE"):
        raise LightmapError(f"unknown output {o.output!r}: use RADIANCE or IRRADIANCE")
    if o.margin < 0:
        raise LightmapError("the lightmap margin cannot be negative")
    return o


# --------------------------------------------------------------------------- groups, names

def _objects_of(ex, target):
    """The (original) objects among a target's users, where they resolve by name."""
    out = []
    for label in target.users:
        ob = bpy.data.objects.get(label.split(" > ")[-1])
        if ob is not None and ob not in out:
            out.append(ob)
    return out


def _density(ex, t: int, opts: Options) -> float:
    """Texels per metre of target ``t``: the largest override among its objects, if any."""
    over = [float(getattr(object_settings(ob), "lightmap_resolution", 0.0))
            for ob in _objects_of(ex, ex.targets[t])]
    over = [v for v in over if v > 0]
    return max(over) if over else opts.resolution


def atlas_groups(ex, opts: Options, groups: dict | None = None) -> dict:
    """{image name: [target indices]}: ``groups`` maps a mesh or object name to an atlas
    name; else objects' ``lightmap_group``; else one atlas per mesh ('OBJECT') or one for
    all ('SINGLE')."""
    out: dict = {}
    for t, target in enumerate(ex.targets):
        name = None
        if groups:
            name = groups.get(target.mesh.name)
            if name is None:
                name = next((groups[u] for u in target.users if u in groups), None)
        if not name:
            name = next((str(getattr(object_settings(ob), "lightmap_group", "")) for ob in
                         _objects_of(ex, target)
                         if getattr(object_settings(ob), "lightmap_group", "")), "")
        if not name and opts.atlas == "SINGLE":
            name = "Scene"
        image = f"Lightmap {name}" if name else f"Lightmap {target.mesh.name}"
        out.setdefault(image, []).append(t)
    return out


def _folder(opts: Options) -> str | None:
    """Absolute folder for the files, or None when relative to a never-saved .blend."""
    if opts.folder.startswith("//") and not bpy.data.filepath:
        return None
    return os.path.abspath(bpy.path.abspath(opts.folder or "//"))


def _ext(opts: Options) -> str:
    return ".exr" if opts.fmt == "OPEN_EXR" else ".png"


def _first_rows(ex, t: int) -> np.ndarray:
    """Solver triangle rows of target ``t``'s first user."""
    rows = np.flatnonzero(ex.tri_target == t)
    oid = ex.scene.object_id[rows]
    return rows[oid == oid.min()] if len(rows) else rows


def _area(tri: np.ndarray) -> float:
    return float(0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]),
                                      axis=1).sum())


def check_lightmap_target(ex, props, groups: dict | None = None) -> None:
    """Raise :class:`LightmapError` if the lightmaps could not be made; writes nothing."""
    opts = options(props)
    folder = _folder(opts)
    if folder is not None:
        probe = folder
        while not os.path.isdir(probe):
            parent = os.path.dirname(probe)
            if os.path.exists(probe) or parent == probe:
                raise LightmapError(f"lightmap folder '{folder}' cannot be created ("
                                    f"'{probe}' is a file): choose another folder")
            probe = parent
        if not os.access(probe, os.W_OK | os.X_OK):
            raise LightmapError(f"lightmap folder '{folder}' is not writable: choose "
                                f"another folder")
    for t in ex.targets:
        mesh = t.mesh
        why = read_only(t)  # linked, library override or not editable
        if why:
            raise LightmapError(why)
        if mesh.is_editmode:
            raise LightmapError(f"mesh '{mesh.name}' is in Edit Mode: leave Edit Mode to bake")
        layer = mesh.uv_layers.get(UV_NAME)
        if layer is None and len(mesh.uv_layers) >= MAX_UV_MAPS:
            raise LightmapError(f"mesh '{mesh.name}' already has {MAX_UV_MAPS} UV maps, "
                                f"Blender's limit: remove one for the '{UV_NAME}' map")
        if layer is not None and not opts.keep_uvs and not mesh.get(OWNER_UV):
            raise LightmapError(f"mesh '{mesh.name}' has a UV map '{UV_NAME}' that the bake "
                                f"did not make: rename it, or keep it (Keep UVs) to bake "
                                f"into it")
        if opts.keep_uvs and layer is None:
            raise LightmapError(f"Keep UVs is on but mesh '{mesh.name}' has no UV map "
                                f"'{UV_NAME}': turn Keep UVs off to unwrap it")
    names = atlas_groups(ex, opts, groups)
    for name, members in names.items():
        img = bpy.data.images.get(name)
        if img is not None and img.get(OWNER_IMAGE) is None:
            raise LightmapError(f"an image '{name}' exists that the bake did not make: "
                                f"rename or remove it")
        texels = sum(_area(ex.scene.triangles[_first_rows(ex, t)]) * _density(ex, t, opts) ** 2
                     for t in members) * PACK_SLACK
        if texels > MAX_SIZE ** 2:
            side = int(math.sqrt(texels))
            raise LightmapError(f"lightmap '{name}' would need about {side} x {side} "
                                f"texels (over {MAX_SIZE}): lower the resolution or split "
                                f"the atlas")


# --------------------------------------------------------------------------- computation

def _mesh_loop_vertices(mesh) -> np.ndarray:
    vi = np.empty(len(mesh.loops), np.int32)
    mesh.loops.foreach_get("vertex_index", vi)
    return vi


def _unwrap(ex, members, opts: Options):
    """xatlas over the members' meshes. Returns (per member: loop UVs (n_loops,2) in [0,1]
    and chart label per first-user triangle), width, height."""
    import xatlas

    atlas = xatlas.Atlas()
    meta = []
    for t in members:
        mesh = ex.targets[t].mesh
        rows = _first_rows(ex, t)
        loops = ex.tri_loops[rows]
        vi = _mesh_loop_vertices(mesh)
        faces = vi[loops]
        pos = np.zeros((len(mesh.vertices), 3))
        pos[faces.ravel()] = ex.scene.triangles[rows].reshape(-1, 3)
        scale = _density(ex, t, opts) / opts.resolution
        atlas.add_mesh(np.ascontiguousarray(pos * scale, np.float32),
                       np.ascontiguousarray(faces, np.uint32))
        meta.append((rows, loops, len(mesh.loops)))
    pack = xatlas.PackOptions()
    pack.texels_per_unit = float(opts.resolution)
    pack.padding = max(1, int(opts.margin))
    pack.bilinear = True
    pack.bruteForce = False
    atlas.generate(pack_options=pack)
    w, h = int(atlas.width), int(atlas.height)
    if atlas.atlas_count > 1 or max(w, h) > MAX_SIZE:
        raise LightmapError(f"the lightmap atlas would be {w} x {h} texels (over {MAX_SIZE}): "
                            f"lower the resolution")
    out, label0 = [], 0
    for m, (rows, loops, n_loops) in enumerate(meta):
        _vmap, idx, uvs = atlas.get_mesh(m)
        idx = idx.astype(np.int64)
        loop_uv = np.zeros((n_loops, 2))
        loop_uv[loops.ravel()] = uvs[idx].reshape(-1, 2)
        charts = atlas.get_mesh_vertex_assignment(m)[1].astype(np.int64)[idx[:, 0]]
        out.append((loop_uv, charts + label0))
        label0 += int(charts.max(initial=-1)) + 1
    return out, w, h


def _kept_uvs(ex, members, opts: Options):
    """The existing "RadiosityLightmap" UVs, one chart label per mesh, and an image size
    from the resolution: side = sqrt(world area / UV area) * texels per metre."""
    out, a3, auv = [], 0.0, 0.0
    for k, t in enumerate(members):
        mesh = ex.targets[t].mesh
        uv = np.empty(len(mesh.loops) * 2)
        mesh.uv_layers[UV_NAME].uv.foreach_get("vector", uv)
        uv = uv.reshape(-1, 2)
        rows = _first_rows(ex, t)
        tri_uv = uv[ex.tri_loops[rows]]
        d = tri_uv[:, 1] - tri_uv[:, 0], tri_uv[:, 2] - tri_uv[:, 0]
        auv += float(0.5 * np.abs(d[0][:, 0] * d[1][:, 1] - d[0][:, 1] * d[1][:, 0]).sum())
        a3 += _area(ex.scene.triangles[rows]) * (_density(ex, t, opts) / opts.resolution) ** 2
        out.append((uv, np.full(len(rows), k, np.int64)))
    side = int(math.ceil(math.sqrt(a3 / max(auv, 1e-12)) * opts.resolution))
    side = min(max(4, side), MAX_SIZE)
    return out, side, side


def _user_rows(ex, t: int, first: np.ndarray):
    """For each user of target ``t``: (solver rows (m,) matching the first user's triangles
    ``first`` row by row, corner permutation (m,3): first corner c is user corner perm[c])."""
    rows = np.flatnonzero(ex.tri_target == t)
    out = []
    key0 = np.sort(ex.tri_loops[first], 1)
    for oid in np.unique(ex.scene.object_id[rows]):
        r = rows[ex.scene.object_id[rows] == oid]
        key = np.sort(ex.tri_loops[r], 1)
        allk = np.concatenate([key0, key])
        _, inv = np.unique(allk, axis=0, return_inverse=True)
        inv = inv.ravel()
        pos = np.full(inv.max() + 1, -1, np.int64)
        pos[inv[len(key0):]] = np.arange(len(r))
        match = pos[inv[:len(key0)]]
        if (match < 0).any():
            continue  # a user whose triangles differ: left out of the mean
        ru = r[match]
        perm = (ex.tri_loops[ru][:, None, :] == ex.tri_loops[first][:, :, None]).argmax(2)
        out.append((ru, perm))
    return out


def _lattice(n: np.ndarray, tri: np.ndarray, bary: np.ndarray):
    """Lattice cells of texel positions. Triangle ``tri[k]`` has an ``n`` x ``n`` barycentric
    lattice (points (i, j), i + j <= n, at barycentric ((n-i-j)/n, i/n, j/n)).
    Returns (point ids (k,3) into the concatenated lattices, weights (k,3), offsets
    (n_tri,) of each triangle's first point)."""
    npts = (n + 1) * (n + 2) // 2
    offset = np.cumsum(npts) - npts
    nn = n[tri].astype(float)
    a, b = bary[:, 1] * nn, bary[:, 2] * nn
    i0 = np.minimum(np.floor(a), nn - 1)
    j0 = np.clip(np.floor(b), 0, nn - 1 - i0)
    fa, fb = a - i0, b - j0
    upper = (fa + fb > 1.0) & (i0 + j0 <= nn - 2)
    fb = np.where(~upper & (fa + fb > 1.0), 1.0 - fa, fb)     # on the lattice's edge
    nt = n[tri]

    def pid(i, j):
        i, j = i.astype(np.int64), j.astype(np.int64)
        return offset[tri] + j * (nt + 1) - j * (j - 1) // 2 + i

    ids = np.where(upper[:, None],
                   np.stack([pid(i0 + 1, j0 + 1), pid(i0, j0 + 1), pid(i0 + 1, j0)], 1),
                   np.stack([pid(i0, j0), pid(i0 + 1, j0), pid(i0, j0 + 1)], 1))
    w = np.where(upper[:, None], np.stack([fa + fb - 1, 1 - fa, 1 - fb], 1),
                 np.stack([1 - fa - fb, fa, fb], 1))
    return ids, w, offset


def _lattice_bary(n: np.ndarray, offset: np.ndarray, pts: np.ndarray):
    """(triangle (m,), barycentric (m,3)) of lattice point ids ``pts``."""
    tri = np.searchsorted(offset, pts, side="right") - 1
    local = pts - offset[tri]
    nt = n[tri]
    # row j holds n + 1 - j points; invert local = j (n + 1) - j (j - 1)/2 + i
    rowstart = lambda jj: jj * (nt + 1) - jj * (jj - 1) // 2  # noqa: E731
    disc = (2 * nt + 3) ** 2 - 8 * local     # float root, then an exact integer fix-up
    j = np.floor(((2 * nt + 3) - np.sqrt(np.maximum(disc, 0))) / 2).astype(np.int64)
    j = np.clip(j, 0, nt)
    j = np.where(rowstart(j) > local, j - 1, j)
    j = np.where(rowstart(j + 1) <= local, j + 1, j)
    i = local - rowstart(j)
    nf = nt.astype(float)
    return tri, np.stack([(nt - i - j) / nf, i / nf, j / nf], 1)


def _evaluate(solution, pts_tri, pts_bary, users_by_tri, output, progress, done, total):
    """Mean over users of solution values at points given on first-user triangles."""
    acc = np.zeros((len(pts_tri), 3))
    cnt = np.zeros(len(pts_tri))
    for ru, perm, sel in users_by_tri:
        m = np.flatnonzero(sel[pts_tri])
        if not len(m):
            continue
        loc = np.searchsorted(np.flatnonzero(sel), pts_tri[m])
        rows = ru[loc]
        b = np.zeros((len(m), 3))
        np.put_along_axis(b, perm[loc], pts_bary[m], axis=1)
        for s in range(0, len(m), EVAL_BATCH):
            part = slice(s, s + EVAL_BATCH)
            acc[m[part]] += solution.evaluate(rows[part], b[part], output)
            cnt[m[part]] += 1
            done[0] += len(m[part])
            if progress:
                progress("write", min(done[0] / max(total, 1), 1.0), "evaluating texels")
    return acc / np.maximum(cnt, 1)[:, None]


# --------------------------------------------------------------------------- write

def _save(img, path: str, opts: Options) -> None:
    """Write ``img`` to ``path`` through a temporary scene's output settings."""
    tmp = bpy.data.scenes.new("RadiosityLightmap Save")
    try:
        s = tmp.render.image_settings
        s.file_format = opts.fmt
        s.color_mode = 'RGBA'
        if opts.fmt == "OPEN_EXR":
            s.color_depth = '16' if opts.exr_half else '32'
            s.exr_codec = 'ZIP'
        else:
            s.color_depth = str(opts.png_depth)
            s.compression = 15
        tmp.view_settings.view_transform = 'Standard'
        tmp.view_settings.look = 'None'
        tmp.view_settings.exposure = 0.0
        tmp.view_settings.gamma = 1.0
        img.save_render(path, scene=tmp)
    finally:
        # not bpy.data.scenes.remove: in Blender 4.3's --command (a batch bake) that
        # crashes Blender once a file is open (seen with an empty .blend too)
        bpy.data.batch_remove([tmp])


def _preview_group(img):
    name = f"{PREVIEW_GROUP} {img.name}"
    ng = bpy.data.node_groups.get(name)
    if ng is None:
        ng = bpy.data.node_groups.new(name, 'ShaderNodeTree')
        ng[OWNER_IMAGE] = True
        ng.interface.new_socket("Shader", in_out='OUTPUT', socket_type='NodeSocketShader')
        n = ng.nodes
        out = n.new("NodeGroupOutput")
        uv = n.new("ShaderNodeUVMap")
        uv.uv_map = UV_NAME
        tex = n.new("ShaderNodeTexImage")
        tex.name = "Lightmap"
        tex.interpolation = 'Linear'
        tex.extension = 'EXTEND'
        em = n.new("ShaderNodeEmission")
        ng.links.new(uv.outputs["UV"], tex.inputs["Vector"])
        ng.links.new(tex.outputs["Color"], em.inputs["Color"])
        ng.links.new(em.outputs["Emission"], out.inputs[0])
    ng.nodes["Lightmap"].image = img
    return ng


def _remove_preview(mat) -> None:
    nt = mat.node_tree
    prev = mat.get(OWNER_PREVIEW)
    if nt is None or prev is None:
        return
    for name in (PREVIEW_NODE, PREVIEW_OUTPUT):
        node = nt.nodes.get(name)
        if node is not None:
            nt.nodes.remove(node)
    old = nt.nodes.get(str(prev))
    if old is not None and old.bl_idname == "ShaderNodeOutputMaterial":
        old.is_active_output = True
    del mat[OWNER_PREVIEW]


def _add_preview(mat, img) -> bool:
    nt = mat.node_tree if mat is not None else None
    if nt is None:
        return False
    _remove_preview(mat)
    active = next((n for n in nt.nodes if n.bl_idname == "ShaderNodeOutputMaterial"
                   and n.is_active_output), None)
    grp = nt.nodes.new("ShaderNodeGroup")
    grp.name = grp.label = PREVIEW_NODE
    grp.node_tree = _preview_group(img)
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    out.name = out.label = PREVIEW_OUTPUT
    nt.links.new(grp.outputs[0], out.inputs["Surface"])
    out.is_active_output = True
    mat[OWNER_PREVIEW] = active.name if active is not None else ""
    return True


def write_lightmaps(ex, solution, props, progress=None, groups: dict | None = None) -> dict:
    """Bake ``solution`` into lightmaps for every target of ``ex`` (see the module
    docstring). Everything is computed before the first change to the file; if saving
    fails, the images and UV maps made are removed again and :class:`LightmapError` is
    raised. Returns {"images": [...], "resolution", "margin", "format", "seconds": {unwrap,
    rasterise, evaluate, dilate, save}, "notes": [...]}."""
    opts = options(props)
    check_lightmap_target(ex, props, groups)
    secs = dict(unwrap=0.0, rasterise=0.0, evaluate=0.0, dilate=0.0, save=0.0)
    notes: list = []
    built = []
    plan = atlas_groups(ex, opts, groups)
    # total work for progress: texels are not known before rasterising: count later
    done = [0]
    for name, members in plan.items():
        t0 = time.perf_counter()
        if progress:
            progress("write", 0.0, f"unwrapping {name}")
        uvs, w, h = (_kept_uvs if opts.keep_uvs else _unwrap)(ex, members, opts)
        t1 = time.perf_counter()
        secs["unwrap"] += t1 - t0
        first = [_first_rows(ex, t) for t in members]
        tri_uv = np.concatenate([uv[ex.tri_loops[r]] for (uv, _), r in zip(uvs, first)])
        labels = np.concatenate([lab for _, lab in uvs])
        px = tri_uv * np.array([w, h], float)
        r = rasterise(px, w, h)
        t2 = time.perf_counter()
        secs["rasterise"] += t2 - t1
        # evaluation points: lattice (spacing > 0) or the texels themselves
        ntri = len(px)
        bounds = np.cumsum([len(f) for f in first])
        users = []
        for k, t in enumerate(members):
            sel = np.zeros(ntri, bool)
            sel[bounds[k] - len(first[k]):bounds[k]] = True
            users += [(ru, perm, sel) for ru, perm in _user_rows(ex, t, first[k])]
        if opts.spacing > 0:
            edge = np.linalg.norm(px - np.roll(px, 1, axis=1), axis=2).max(1)
            n = np.maximum(1, np.ceil(edge / opts.spacing)).astype(np.int64)
            ids, wts, offset = _lattice(n, r.tri, r.bary)
            need, inv = np.unique(ids, return_inverse=True)
            p_tri, p_bary = _lattice_bary(n, offset, need)
            vals = _evaluate(solution, p_tri, p_bary, users, opts.output, progress, done,
                             len(need))
            texval = (vals[inv.reshape(ids.shape)] * wts[..., None]).sum(1)
            n_eval = len(need)
        else:
            texval = _evaluate(solution, r.tri, r.bary, users, opts.output, progress, done,
                               len(r.tri))
            n_eval = len(r.tri)
        done[0] = 0
        if not np.isfinite(texval).all():
            raise LightmapError(f"the solver returned non-finite values for '{name}'; "
                                f"nothing was written")
        t3 = time.perf_counter()
        secs["evaluate"] += t3 - t2
        img = np.zeros((h * w, 3))
        lab = -np.ones(h * w, np.int64)
        img[r.texel] = texval
        lab[r.texel] = labels[r.tri]
        img, lab = dilate(img.reshape(h, w, 3), lab.reshape(h, w), opts.margin)
        rgba = np.zeros((h, w, 4), np.float32)
        rgba[..., :3] = img
        rgba[..., 3] = lab >= 0
        if opts.fmt == "PNG":
            rgba[..., :3] = tone_map(img, opts.tone, opts.exposure)
        secs["dilate"] += time.perf_counter() - t3
        built.append(dict(name=name, members=members, uvs=uvs, w=w, h=h, rgba=rgba,
                          texels=int(len(r.texel)), evaluated=int(n_eval)))

    # ---- write into the file (nothing above changed it)
    t4 = time.perf_counter()
    folder = _folder(opts)
    made_uv, made_img, report_images = [], [], []
    try:
        for b in built:
            for (uv, _), t in zip(b["uvs"], b["members"]):
                mesh = ex.targets[t].mesh
                layer = mesh.uv_layers.get(UV_NAME)
                if layer is None:
                    active, render = mesh.uv_layers.active_index, None
                    render = next((i for i, l in enumerate(mesh.uv_layers)
                                   if l.active_render), None)
                    layer = mesh.uv_layers.new(name=UV_NAME, do_init=False)
                    made_uv.append(mesh)
                    if len(mesh.uv_layers) > 1:
                        mesh.uv_layers.active_index = active
                        if render is not None:
                            mesh.uv_layers[render].active_render = True
                    mesh[OWNER_UV] = True
                if not opts.keep_uvs:
                    layer.uv.foreach_set("vector", uv.astype(np.float32).ravel())
                mesh.update()
            img = bpy.data.images.get(b["name"])
            if img is not None and (img.size[0] != b["w"] or img.size[1] != b["h"]
                                    or not img.is_float or img.source != 'GENERATED'):
                bpy.data.images.remove(img)
                img = None
            if img is None:
                img = bpy.data.images.new(b["name"], b["w"], b["h"], alpha=True,
                                          float_buffer=True)
                made_img.append(img)
            img.use_half_precision = False
            img.colorspace_settings.name = LINEAR if opts.fmt == "OPEN_EXR" else "Non-Color"
            img.alpha_mode = 'STRAIGHT'
            img.pixels.foreach_set(b["rgba"].ravel())
            img.use_fake_user = True
            img[OWNER_IMAGE] = bpy.context.scene.name
            entry = dict(name=img.name, width=b["w"], height=b["h"], texels=b["texels"],
                         evaluated_points=b["evaluated"],
                         meshes=[ex.targets[t].mesh.name for t in b["members"]])
            if folder is not None:
                os.makedirs(folder, exist_ok=True)
                path = os.path.join(folder, bpy.path.clean_name(img.name) + _ext(opts))
                _save(img, path, opts)
                img.filepath_raw = bpy.path.relpath(path) if bpy.data.filepath else path
                img.source = 'FILE'
                img.reload()
                img.colorspace_settings.name = LINEAR if opts.fmt == "OPEN_EXR" else "sRGB"
                entry["file"] = path
            else:
                img.pack()
                entry["packed"] = True
            report_images.append(entry)
            b["image"] = img
        if folder is None and built:
            notes.append("the .blend is not saved and the lightmap folder is relative: the "
                         "images are packed into the .blend instead of written to files")
    except (OSError, RuntimeError) as e:
        for img in made_img:
            bpy.data.images.remove(img)
        for mesh in made_uv:
            layer = mesh.uv_layers.get(UV_NAME)
            if layer is not None:
                mesh.uv_layers.remove(layer)
            if OWNER_UV in mesh:
                del mesh[OWNER_UV]
        raise LightmapError(f"could not save the lightmaps: {e}") from None
    if opts.preview:
        for b in built:
            for t in b["members"]:
                mesh = ex.targets[t].mesh
                if not any(_add_preview(m, b["image"]) for m in mesh.materials if m):
                    notes.append(f"mesh '{mesh.name}' has no node material: no preview")
    secs["save"] += time.perf_counter() - t4
    if progress:
        progress("write", 1.0, "lightmaps written")
    return dict(images=report_images, resolution=opts.resolution, margin=opts.margin,
                format=opts.fmt, output=opts.output, seconds=secs, notes=notes)


def has_lightmaps(scene) -> bool:
    """Whether lightmap bakes of ``scene`` left anything :func:`clear_lightmaps` removes."""
    if any(i.get(OWNER_IMAGE) == scene.name for i in bpy.data.images):
        return True
    return any(ob.type == 'MESH' and ob.data is not None and ob.data.get(OWNER_UV)
               for ob in scene.objects)


def clear_lightmaps(scene) -> None:
    """Remove what lightmap bakes of ``scene`` made: its images (files on disk stay), the
    "RadiosityLightmap" UV maps the bake created on the scene's meshes, and the previews
    (node groups, preview nodes; the former active outputs are re-activated)."""
    meshes = {ob.data for ob in scene.objects if ob.type == 'MESH' and ob.data is not None}
    for mesh in meshes:
        if mesh.get(OWNER_UV):
            layer = mesh.uv_layers.get(UV_NAME)
            if layer is not None:
                mesh.uv_layers.remove(layer)
            del mesh[OWNER_UV]
        for mat in mesh.materials:
            if mat is not None:
                _remove_preview(mat)
    for img in [i for i in bpy.data.images if i.get(OWNER_IMAGE) == scene.name]:
        for ng in [g for g in bpy.data.node_groups if g.get(OWNER_IMAGE)
                   and g.name == f"{PREVIEW_GROUP} {img.name}"]:
            bpy.data.node_groups.remove(ng)
        bpy.data.images.remove(img)
