"""``bpy.ops.radiosity.bake()``: extract -> solve -> write -> report, synchronously."""
from __future__ import annotations

import bpy

from ..blender.bake import BakeError, bake_scene


class RADIOSITY_OT_bake(bpy.types.Operator):
    """Bake diffuse global illumination (hierarchical radiosity) into colour attributes"""
    bl_idname = "radiosity.bake"
    bl_label = "Bake Radiosity"
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context):
        return context.scene is not None and context.mode == 'OBJECT'

    def execute(self, context):
        scene = context.scene
        wm = context.window_manager
        use_bar = not bpy.app.background and wm is not None

        phases = {"extract": 0.0, "cluster": 0.1, "localise": 0.2, "link": 0.3,
                  "solve": 0.6, "write": 0.95}
        progress = None
        if use_bar:
            wm.progress_begin(0.0, 1.0)

            def progress(phase, fraction, message=""):
                base = phases.get(phase, 0.5)
                wm.progress_update(base + 0.05 * min(max(fraction, 0.0), 1.0))
        try:
            report = bake_scene(scene, context.evaluated_depsgraph_get(), progress=progress)
        except BakeError as e:
            self.report({'ERROR'}, str(e))
            return {'CANCELLED'}
        finally:
            if use_bar:
                wm.progress_end()
        for w in report["warnings"][:10]:
            self.report({'WARNING'}, w)
        c = report["counts"]
        self.report({'INFO'}, f"Radiosity baked {c['input_triangles']} triangles onto "
                              f"{c['meshes_written']} mesh(es) in "
                              f"{report['seconds_total']:.2f} s")
        return {'FINISHED'}


classes = (RADIOSITY_OT_bake,)
