"""Add-on preferences (Edit > Preferences > Add-ons > Radiosity Baker): workers and
the default quality of scenes whose quality was never chosen."""
import bpy
from bpy.props import EnumProperty, IntProperty

from ..solver.settings import SolverSettings

ROOT = __package__.rpartition(".")[0]   # the add-on package (bl_ext.<repo>.radiosity_baker)


class RadiosityPreferences(bpy.types.AddonPreferences):
    bl_idname = ROOT

    threads: IntProperty(
        name="Workers",
        description="Worker processes the solver runs independent clusters in (threads "
                    "where the system cannot fork processes; 0 = the solver's default, "
                    f"{SolverSettings().threads})",
        default=0, min=0, max=256)
    default_quality: EnumProperty(
        name="Default Quality",
        description="Quality preset of scenes whose quality was never chosen in the "
                    "Radiosity panel",
        items=[('DRAFT', "Draft", "Coarse and fast, for previews"),
               ('MEDIUM', "Medium", "Balanced quality and time"),
               ('HIGH', "High", "Fine subdivision and many shadow rays, for final bakes")],
        default='MEDIUM')

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        layout.prop(self, "threads")
        layout.prop(self, "default_quality")


classes = (RadiosityPreferences,)
