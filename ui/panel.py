"""A minimal panel in Render Properties: the main settings and the Bake button."""
import bpy


class RADIOSITY_PT_bake(bpy.types.Panel):
    bl_label = "Radiosity Baker"
    bl_idname = "RADIOSITY_PT_bake"
    bl_space_type = 'PROPERTIES'
    bl_region_type = 'WINDOW'
    bl_context = "render"
    bl_options = {'DEFAULT_CLOSED'}

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        layout.use_property_decorate = False
        props = context.scene.radiosity
        layout.operator("radiosity.bake", icon='RENDER_STILL')
        col = layout.column()
        col.prop(props, "target")
        col.prop(props, "output")
        if props.target == 'VERTEX_COLORS':
            col.prop(props, "attribute_name")
        else:
            col.prop(props, "lightmap_resolution")
            col.prop(props, "lightmap_margin")
            col.prop(props, "lightmap_format")
            col.prop(props, "lightmap_folder")
        col.separator()
        col.prop(props, "method")
        if props.method == 'LOCALISED':
            col.prop(props, "recursion_depth")
        col.prop(props, "use_lod")
        col.prop(props, "quality")
        col.prop(props, "report_path")


class RADIOSITY_PT_expert(bpy.types.Panel):
    bl_label = "Expert Thresholds"
    bl_idname = "RADIOSITY_PT_expert"
    bl_space_type = 'PROPERTIES'
    bl_region_type = 'WINDOW'
    bl_context = "render"
    bl_parent_id = "RADIOSITY_PT_bake"
    bl_options = {'DEFAULT_CLOSED'}

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        layout.use_property_decorate = False
        props = context.scene.radiosity
        col = layout.column()
        for name in ("bf_epsilon", "min_area", "link_epsilon", "shadow_rays",
                     "residual_tolerance", "max_iterations", "seed"):
            col.prop(props, name)


class RADIOSITY_PT_object(bpy.types.Panel):
    bl_label = "Radiosity"
    bl_idname = "RADIOSITY_PT_object"
    bl_space_type = 'PROPERTIES'
    bl_region_type = 'WINDOW'
    bl_context = "object"
    bl_options = {'DEFAULT_CLOSED'}

    @classmethod
    def poll(cls, context):
        return context.object is not None

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        layout.use_property_decorate = False
        props = context.object.radiosity
        layout.prop(props, "participation")
        layout.prop(props, "role")


classes = (RADIOSITY_PT_bake, RADIOSITY_PT_expert, RADIOSITY_PT_object)
