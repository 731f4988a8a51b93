"""Settings stored in the .blend: ``scene.radiosity`` and ``object.radiosity``.

The operators never hand these property groups to the solver: :func:`solver_settings` turns
``scene.radiosity`` into the solver's frozen :class:`~.solver.settings.SolverSettings`.
"""
from __future__ import annotations

import dataclasses

import bpy
from bpy.props import (BoolProperty, CollectionProperty, EnumProperty, FloatProperty,
                       FloatVectorProperty, IntProperty, PointerProperty, StringProperty)

from .solver.settings import SolverSettings

# Blender-side names of the expert thresholds that map 1:1 onto SolverSettings fields.
EXPERT_FIELDS = ("bf_epsilon", "min_area", "shadow_rays", "residual_tolerance",
                 "max_iterations")


def _apply_preset(self, _context):
    """Show the preset's thresholds in the expert fields (CUSTOM keeps what is there)."""
    if self.quality == 'CUSTOM':
        return
    preset = SolverSettings.preset(self.quality)
    for name in EXPERT_FIELDS:  # item assignment: no update callbacks
        self[name] = getattr(preset, name)
    self["link_epsilon"] = 0.0


def _set_custom(self, _context):
    """Editing an expert threshold by hand switches the preset to CUSTOM."""
    if self.quality != 'CUSTOM':
        preset = SolverSettings.preset(self.quality)
        differs = any(abs(getattr(self, n) - getattr(preset, n)) > 1e-12 * max(1.0, abs(getattr(preset, n)))
                      for n in EXPERT_FIELDS) or self.link_epsilon != 0.0
        if differs:
            self["quality"] = 3  # 'CUSTOM' without re-running _apply_preset


_DEFAULT = SolverSettings.preset("MEDIUM")


class RadiosityBakeSummary(bpy.types.PropertyGroup):
    """The last successful bake of the scene, for the panel's summary."""
    valid: BoolProperty(name="Baked", description="A bake of this scene has finished",
                        default=False)
    seconds: FloatProperty(name="Seconds", description="Wall-clock time of the last bake",
                           default=0.0, min=0.0)
    clusters: IntProperty(name="Clusters", description="Clusters the localisation made",
                          default=0, min=0)
    elements: IntProperty(name="Elements", description="Hierarchical elements of the solve",
                          default=0, min=0)
    triangles: IntProperty(name="Triangles", description="Input triangles of the bake",
                           default=0, min=0)
    meshes: IntProperty(name="Meshes", description="Meshes the bake wrote to", default=0,
                        min=0)
    method: StringProperty(name="Method", description="Solver method of the last bake",
                           default="")
    when: StringProperty(name="When", description="Local time the last bake finished",
                         default="")
    output: StringProperty(name="Output", description="Where the last bake's result went",
                           default="")


class RadiosityPreviewCluster(bpy.types.PropertyGroup):
    """One cluster of the last Preview Clusters run (depth first, as the UI list shows)."""
    cluster_id: IntProperty(name="Cluster", description="Index of the cluster in the preview",
                            default=0)
    parent: IntProperty(name="Parent", description="Enclosing cluster (-1: top level)",
                        default=-1)
    depth: IntProperty(name="Depth", description="Recursion depth (0: top level)", default=0)
    surfaces: IntProperty(name="Surfaces", description="Triangles in the cluster", default=0)
    received: FloatProperty(name="Received", description="Light the cluster receives "
                            "(estimate, W)", default=0.0, unit='POWER')
    exchanged: FloatProperty(name="Exchanged", description="Light the cluster exchanges with "
                             "the other clusters (estimate, W)", default=0.0, unit='POWER')
    status: StringProperty(name="Status", description="Detached (solved on its own), or one "
                           "piece (solved with the whole scene)", default="")
    why: StringProperty(name="Why", description="Why the cluster is solved as it is",
                        default="")
    objects: StringProperty(name="Objects", description="Names of the cluster's objects",
                            default="")
    color: FloatVectorProperty(name="Colour", description="Colour of the cluster in the "
                               "preview", subtype='COLOR', size=3, min=0.0, max=1.0,
                               default=(1.0, 1.0, 1.0))
    box_min: FloatVectorProperty(name="Box Min", description="Lower corner of the cluster's "
                                 "box grown by its footprints", size=3, subtype='XYZ')
    box_max: FloatVectorProperty(name="Box Max", description="Upper corner of the cluster's "
                                 "box grown by its footprints", size=3, subtype='XYZ')


class RadiosityPreviewColour(bpy.types.PropertyGroup):
    """An object's viewport colour from before the preview, restored by Clear Preview."""
    object_name: StringProperty(name="Object", description="Object whose colour the preview "
                                "changed", default="")
    color: FloatVectorProperty(name="Colour", description="The object's colour before the "
                               "preview", size=4, subtype='COLOR', min=0.0, max=1.0,
                               default=(1.0, 1.0, 1.0, 1.0))


class RadiositySceneSettings(bpy.types.PropertyGroup):
    target: EnumProperty(
        name="Target",
        description="Where the bake stores its result",
        items=[('VERTEX_COLORS', "Color Attribute",
                "A face-corner colour attribute on every baked mesh"),
               ('LIGHTMAP', "Lightmap",
                "Float images with a generated UV map named \"RadiosityLightmap\"")],
        default='VERTEX_COLORS')
    output: EnumProperty(
        name="Output",
        description="Which quantity the bake stores",
        items=[('RADIANCE', "Radiance",
                "Outgoing radiance: reflectance x irradiance/pi plus emission (what the surface "
                "looks like)"),
               ('IRRADIANCE', "Irradiance",
                "Incoming light E/pi, without the surface colour (like Cycles' Diffuse bake "
                "with Direct and Indirect but no Color)")],
        default='RADIANCE')
    attribute_name: StringProperty(
        name="Attribute",
        description="Name of the colour attribute the bake creates (or replaces, when an "
                    "earlier bake made it)",
        default="Radiosity")
    name_clash: EnumProperty(
        name="Name Clash",
        description="What the bake does when a mesh already has an attribute of that name "
                    "that the bake did not create (it never overwrites it)",
        items=[('ERROR', "Stop",
                "Stop with an error that names the mesh; nothing is written"),
               ('SUFFIX', "Add Suffix",
                "Write to the first free name with a numeric suffix (\"Radiosity.001\") "
                "on that mesh and keep the user's attribute")],
        default='ERROR')
    method: EnumProperty(
        name="Method",
        description="Solver method",
        items=[('LOCALISED', "Localised",
                "Hierarchical radiosity with scene localisation: clusters of objects are "
                "solved separately, the light they exchange with the rest of the scene "
                "kept; the bake time grows about linearly with the scene's size"),
               ('HIERARCHICAL', "Hierarchical",
                "Plain hierarchical radiosity over the whole scene, no localisation (for "
                "comparison; can be faster on a small scene of one group of objects)")],
        default='LOCALISED')
    recursion_depth: IntProperty(
        name="Recursion Depth",
        description="How many levels of recursive localisation inside clusters",
        default=1, min=0, max=8)
    use_lod: BoolProperty(
        name="Level of Detail",
        description="Simplify the geometry of dim or distant clusters while solving (the "
                    "result is still written on the full-resolution meshes)",
        default=False)
    lod_use_camera: BoolProperty(
        name="Camera Distance",
        description="Also simplify clusters far from the scene camera more (view "
                    "dependent: the bake is then best seen from near that camera)",
        default=False)
    quality: EnumProperty(
        name="Quality",
        description="Preset for the refinement thresholds",
        items=[('DRAFT', "Draft", "Coarse and fast, for previews"),
               ('MEDIUM', "Medium", "Balanced quality and time"),
               ('HIGH', "High", "Fine subdivision and many shadow rays, for final bakes"),
               ('CUSTOM', "Custom", "Use the expert thresholds below")],
        default='MEDIUM', update=_apply_preset)
    bf_epsilon: FloatProperty(
        name="BF Threshold",
        description="Refinement threshold: a link is accepted when the light it carries is "
                    "below this fraction of the scene's mean emitted radiosity (smaller = "
                    "finer)",
        default=_DEFAULT.bf_epsilon, min=1e-6, max=0.999, precision=4, update=_set_custom)
    min_area: FloatProperty(
        name="Minimum Area",
        description="Elements are not subdivided below this fraction of the total receiving "
                    "area",
        default=_DEFAULT.min_area, min=1e-9, max=0.999, precision=7, update=_set_custom)
    link_epsilon: FloatProperty(
        name="Link Threshold",
        description="Lazy linking threshold relative to the scene's mean emitted radiosity; "
                    "0 = automatic (BF threshold / 5)",
        default=0.0, min=0.0, max=0.999, precision=5, update=_set_custom)
    shadow_rays: IntProperty(
        name="Shadow Rays",
        description="Jittered shadow rays per link (more = smoother penumbrae, slower)",
        default=_DEFAULT.shadow_rays, min=1, max=256, update=_set_custom)
    residual_tolerance: FloatProperty(
        name="Residual Tolerance",
        description="The iterative solve stops when the relative change of radiosity falls "
                    "below this",
        default=_DEFAULT.residual_tolerance, min=1e-9, max=0.5, precision=6,
        update=_set_custom)
    max_iterations: IntProperty(
        name="Max Iterations",
        description="Upper limit on solver iterations",
        default=_DEFAULT.max_iterations, min=1, max=100000, update=_set_custom)
    seed: IntProperty(
        name="Seed",
        description="Random seed for the jittered shadow rays: the same scene, settings and "
                    "seed give the same bake, bit for bit",
        default=0, min=0)
    lightmap_resolution: FloatProperty(
        name="Texels per Metre",
        description="Lightmap resolution in texels per metre of surface",
        default=64.0, min=0.1, max=100000.0)
    lightmap_margin: IntProperty(
        name="Margin",
        description="Texels of dilation around each UV island, against bleeding when "
                    "filtered or mipmapped",
        default=2, min=0, max=64)
    lightmap_format: EnumProperty(
        name="Format",
        description="File format of the saved lightmaps",
        items=[('OPEN_EXR', "OpenEXR", "Float, linear (HDR): what engines expect of a "
                                       "lightmap"),
               ('PNG', "PNG", "8 or 16 bits per channel, tone-mapped and sRGB encoded")],
        default='OPEN_EXR')
    lightmap_folder: StringProperty(
        name="Folder",
        description="Folder the lightmaps are saved to (// = relative to the .blend file)",
        default="//lightmaps/", subtype='DIR_PATH')
    lightmap_exr_depth: EnumProperty(
        name="Float",
        description="Precision of the OpenEXR lightmaps",
        items=[('FULL', "Full", "32-bit float per channel"),
               ('HALF', "Half", "16-bit float per channel (half the size, ~3 digits)")],
        default='FULL')
    lightmap_png_depth: EnumProperty(
        name="Depth",
        description="Bits per channel of the PNG lightmaps",
        items=[('8', "8", "8 bits per channel"), ('16', "16", "16 bits per channel")],
        default='16')
    lightmap_tone_map: EnumProperty(
        name="Tone Mapping",
        description="How PNG lightmaps map light above 1 into [0, 1] (OpenEXR stays linear)",
        items=[('CLIP', "Clip", "Scale by the exposure, clip at 1"),
               ('REINHARD', "Reinhard", "Scale by the exposure, then x / (1 + x): keeps "
                                        "highlights")],
        default='CLIP')
    lightmap_exposure: FloatProperty(
        name="Exposure",
        description="PNG lightmaps are multiplied by 2^exposure before tone mapping",
        default=0.0, min=-16.0, max=16.0)
    lightmap_keep_uvs: BoolProperty(
        name="Keep UVs",
        description="Bake into an existing \"RadiosityLightmap\" UV map instead of "
                    "unwrapping again",
        default=False)
    lightmap_atlas: EnumProperty(
        name="Atlas",
        description="How meshes share lightmap images (objects with the same Lightmap "
                    "Group always share one)",
        items=[('OBJECT', "Per Mesh", "One image per mesh"),
               ('SINGLE', "Single", "One image for all baked meshes")],
        default='OBJECT')
    lightmap_preview: BoolProperty(
        name="Preview",
        description="Show the lightmaps in the viewport through a node group added to the "
                    "baked objects' materials (removed again by Clear Lightmaps)",
        default=False)
    lightmap_sample_spacing: FloatProperty(
        name="Sample Spacing",
        description="Texels between evaluations of the solution, interpolated in between "
                    "(1 = about one per texel; 0 = at every texel centre). Larger is faster; "
                    "the default 4 is as accurate as 1 on typical scenes",
        default=4.0, min=0.0, max=16.0)
    report_path: StringProperty(
        name="Report",
        description="When set, write a JSON report of timings, counts and settings to this "
                    "file after a successful bake (// = relative to the .blend file)",
        default="", subtype='FILE_PATH')
    threshold_mode: EnumProperty(
        name="Threshold",
        description="How the detachment threshold is chosen",
        items=[('AUTO', "Automatic",
                "Set from the scene's light: a cluster is detached when the light it "
                "exchanges with the others is below what lazy linking would ignore"),
               ('MANUAL', "Manual", "Use the threshold given below")],
        default='AUTO')
    detach_threshold: FloatProperty(
        name="Detach Threshold",
        description="A cluster is detached when the light it exchanges with another is "
                    "below this fraction of the scene's emitted power (Manual threshold)",
        default=0.002, min=1e-9, max=0.999, precision=5)
    last_bake: PointerProperty(
        type=RadiosityBakeSummary, name="Last Bake",
        description="Summary of the last successful bake")
    preview_clusters: CollectionProperty(
        type=RadiosityPreviewCluster, name="Preview Clusters",
        description="Cluster hierarchy of the last Preview Clusters run")
    preview_index: IntProperty(
        name="Active Cluster", description="Cluster selected in the list", default=0, min=0)
    preview_colours: CollectionProperty(
        type=RadiosityPreviewColour, name="Saved Colours",
        description="Viewport colours the preview changed, restored by Clear Preview")
    preview_active: BoolProperty(
        name="Preview Shown", description="A cluster preview is shown (Clear Preview "
        "removes it)", default=False)


class RadiosityObjectSettings(bpy.types.PropertyGroup):
    participation: EnumProperty(
        name="Participation",
        description="How the object takes part in the radiosity bake",
        items=[('BAKE', "Bake", "Receives, reflects and blocks light, and gets the result"),
               ('OCCLUDER', "Occluder",
                "Blocks and reflects light but gets no result written"),
               ('IGNORE', "Ignore", "Left out of the bake entirely")],
        default='BAKE', override={'LIBRARY_OVERRIDABLE'})
    role: EnumProperty(
        name="Role",
        description="The object's role in scene localisation",
        items=[('AUTO', "Auto", "Decided from the object's size and position"),
               ('ENVIRONMENT', "Environment",
                "Large architectural surface (floor, wall) that is never detached"),
               ('CLUSTER', "Cluster", "A movable object that may be localised")],
        default='AUTO')
    lod_keep: BoolProperty(
        name="Keep Full Detail",
        description="Never simplify this object for the level of detail (a hero object, "
                    "or one whose exact shape matters to the light)",
        default=False)
    lightmap_resolution: FloatProperty(
        name="Lightmap Texels per Metre",
        description="Lightmap resolution of this object in texels per metre of surface; "
                    "0 = use the scene's resolution",
        default=0.0, min=0.0, max=100000.0)
    lightmap_group: StringProperty(
        name="Lightmap Group",
        description="Objects with the same group name share one lightmap image (empty: "
                    "the scene's Atlas setting)",
        default="")


def preference(name: str, fallback):
    """A value of the add-on's preferences (``fallback`` when they are not registered)."""
    addon = bpy.context.preferences.addons.get(__package__) if __package__ else None
    prefs = getattr(addon, "preferences", None) if addon is not None else None
    return getattr(prefs, name, fallback) if prefs is not None else fallback


def quality_chosen(props) -> bool:
    """True when the scene's quality preset was set by hand (not the property's default)."""
    return isinstance(props, bpy.types.PropertyGroup) and props.is_property_set("quality")


def effective_quality(props) -> str:
    """The scene's preset, or the Preferences' default quality when never chosen."""
    if quality_chosen(props):
        return props.quality
    return preference("default_quality", props.quality)


def solver_settings(props) -> SolverSettings:
    """Frozen :class:`SolverSettings` from ``scene.radiosity`` (or anything with its fields).

    Presets give the thresholds; with quality 'CUSTOM' the expert fields do. A scene whose
    quality was never chosen uses the Preferences' default quality; the Preferences' worker
    threads (when not 0) and the manual detach threshold are passed on. Fields the
    solver's dataclass does not (yet) have — method, recursion depth, LOD — are passed only
    when it declares them.
    """
    values = {
        "bf_epsilon": float(props.bf_epsilon), "min_area": float(props.min_area),
        "link_epsilon": float(props.link_epsilon) if props.link_epsilon > 0 else None,
        "shadow_rays": int(props.shadow_rays),
        "residual_tolerance": float(props.residual_tolerance),
        "max_iterations": int(props.max_iterations),
    }
    common = {"seed": int(props.seed), "method": str(props.method),
              "recursion_depth": int(props.recursion_depth), "use_lod": bool(props.use_lod)}
    if getattr(props, "threshold_mode", 'AUTO') == 'MANUAL':
        common["detach_threshold"] = float(props.detach_threshold)
    threads = preference("threads", 0)
    if threads > 0:
        common["threads"] = int(threads)
    known = {f.name for f in dataclasses.fields(SolverSettings)}
    overrides = {k: v for k, v in common.items() if k in known}
    quality = effective_quality(props)
    if quality == 'CUSTOM':
        overrides.update({k: v for k, v in values.items() if k in known})
    settings = SolverSettings.preset(quality, **overrides)
    settings.validate()
    return settings


class _Defaults:
    """Read-only stand-in with a property group's default values."""

    def __init__(self, cls):
        self._props = cls.bl_rna.properties

    def __getattr__(self, name):
        try:
            return self._props[name].default
        except KeyError:
            raise AttributeError(name) from None


def scene_settings(scene):
    """``scene.radiosity`` without creating it: reading an unset PointerProperty makes Blender
    store an (empty) property group, which would change the file even for a failed bake."""
    if scene.is_property_set("radiosity"):
        return scene.radiosity
    return _Defaults(RadiositySceneSettings)


def object_settings(ob):
    """``object.radiosity`` (or its defaults when never set), without creating it."""
    if ob.is_property_set("radiosity"):
        return ob.radiosity
    return _Defaults(RadiosityObjectSettings)


classes = (RadiosityBakeSummary, RadiosityPreviewCluster, RadiosityPreviewColour,
           RadiositySceneSettings, RadiosityObjectSettings)


def register():
    for cls in classes:
        bpy.utils.register_class(cls)
    bpy.types.Scene.radiosity = PointerProperty(
        type=RadiositySceneSettings, name="Radiosity", description="Radiosity Baker settings")
    bpy.types.Object.radiosity = PointerProperty(
        type=RadiosityObjectSettings, name="Radiosity",
        description="Radiosity Baker settings of this object",
        override={'LIBRARY_OVERRIDABLE'})  # participation can be set on an override object


def unregister():
    del bpy.types.Object.radiosity
    del bpy.types.Scene.radiosity
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
