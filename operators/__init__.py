"""Operators: ``radiosity.bake`` and the ``radiosity_bake`` command-line handler."""
import bpy

from . import bake, cli

classes = (*bake.classes,)


def register():
    for cls in classes:
        bpy.utils.register_class(cls)
    cli.register()


def unregister():
    cli.unregister()
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
