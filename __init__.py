# SPDX-License-Identifier: GPL-3.0-or-later
"""Radiosity Baker: registration only (the manifest, blender_manifest.toml, replaces bl_info)."""

from . import properties, operators, ui

_modules = (properties, operators, ui)


def register():
    for module in _modules:
        module.register()


def unregister():
    for module in reversed(_modules):
        module.unregister()
