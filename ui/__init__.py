"""User interface: panels in Render and Object Properties."""
import bpy

from . import panel

classes = (*panel.classes,)


def register():
    for cls in classes:
        bpy.utils.register_class(cls)


def unregister():
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
