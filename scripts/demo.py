#!/usr/bin/env python3
"""Demo: bake the Cornell box with the installed extension and render a picture of it.

Usage::

    python scripts/demo.py [--grid 16] [--quality MEDIUM] [--samples 8] [--out out]

1. makes a private Blender profile (``scripts/profile.py``), builds the zip when ``dist/``
   has none (or with ``--rebuild``) and installs it the way a user does;
2. builds helper A's Cornell box (``scenes.cornell`` via ``scenes.blender_build``);
3. bakes with ``bpy.ops.radiosity.bake()`` (output RADIANCE), writing
   ``out/demo_report.json``; saves ``out/demo.blend`` (the user's materials, plus the
   "Radiosity" colour attribute);
4. renders ``out/demo.png`` (320 x 240, Cycles, few samples): every material replaced by
   Color Attribute "Radiosity" -> Emission, so the picture shows exactly the baked colours
   (the replacement is not saved in demo.blend).
"""
from __future__ import annotations

import argparse
import importlib.util
import json
import math
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent

_spec = importlib.util.spec_from_file_location("rb_profile", REPO / "scripts" / "profile.py")
rb_profile = importlib.util.module_from_spec(_spec)
sys.modules["rb_profile"] = rb_profile
_spec.loader.exec_module(rb_profile)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument("--grid", type=int, default=16, help="Cornell box wall resolution")
    ap.add_argument("--quality", default="MEDIUM", choices=("DRAFT", "MEDIUM", "HIGH"))
    ap.add_argument("--samples", type=int, default=8, help="Cycles samples of the picture")
    ap.add_argument("--out", type=Path, default=REPO / "out")
    ap.add_argument("--rebuild", action="store_true", help="rebuild the zip first")
    args = ap.parse_args(argv)

    rb_profile.make_profile()  # before `import bpy`
    import bpy
    from mathutils import Euler

    sys.path.insert(0, str(REPO))
    from scenes.blender_build import build
    from scenes.cornell import cornell_box

    zip_path = rb_profile.build_zip(force=True) if args.rebuild else \
        (rb_profile.find_zip() or rb_profile.build_zip())
    rb_profile.install_extension(zip_path)
    print(f"demo: installed {zip_path.name}")

    out = args.out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    objs = build(cornell_box(args.grid))
    props = scene.radiosity
    props.output = 'RADIANCE'
    props.quality = args.quality
    props.report_path = str(out / "demo_report.json")

    t0 = time.perf_counter()
    result = bpy.ops.radiosity.bake()
    print(f"demo: bake {result} in {time.perf_counter() - t0:.1f} s")
    if result != {'FINISHED'}:
        return 1

    cam = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    cam.data.lens = 30.0
    cam.location = (0.0, -3.4, 1.0)
    cam.rotation_euler = Euler((math.radians(90), 0.0, 0.0))
    scene.collection.objects.link(cam)
    scene.camera = cam
    bpy.ops.wm.save_as_mainfile(filepath=str(out / "demo.blend"))
    print(f"demo: wrote {out / 'demo.blend'}")

    # preview materials: the baked attribute shown as emission (not saved in demo.blend)
    attr = props.attribute_name
    for ob in objs.values():
        if ob.type != 'MESH':
            ob.visible_camera = False
            continue
        mat = bpy.data.materials.new(f"Preview {ob.name}")
        if bpy.app.version < (5, 0, 0):
            mat.use_nodes = True
        nt = mat.node_tree
        nt.nodes.clear()
        col = nt.nodes.new("ShaderNodeVertexColor")
        col.layer_name = attr
        em = nt.nodes.new("ShaderNodeEmission")
        outn = nt.nodes.new("ShaderNodeOutputMaterial")
        nt.links.new(col.outputs["Color"], em.inputs["Color"])
        nt.links.new(em.outputs["Emission"], outn.inputs["Surface"])
        ob.data.materials.clear()
        ob.data.materials.append(mat)
    for ob in scene.objects:
        if ob.type == 'LIGHT':
            ob.hide_render = True  # the picture shows the bake only
    r = scene.render
    r.engine = 'CYCLES'
    r.resolution_x, r.resolution_y, r.resolution_percentage = 320, 240, 100
    r.image_settings.file_format = 'PNG'
    r.filepath = str(out / "demo.png")
    scene.cycles.samples = args.samples
    scene.cycles.use_denoising = False
    scene.cycles.device = 'CPU'
    scene.view_settings.view_transform = 'Standard'
    t0 = time.perf_counter()
    bpy.ops.render.render(write_still=True)
    print(f"demo: wrote {out / 'demo.png'} in {time.perf_counter() - t0:.1f} s")

    report = json.load(open(out / "demo_report.json"))
    print("demo: phases (s):", {k: round(v, 3) for k, v in report["phases"].items()})
    print("demo: counts:", report["counts"])
    return 0


if __name__ == "__main__":
    sys.exit(main())
