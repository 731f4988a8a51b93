"""Fixtures for the Blender tier: the built extension installed in the private profile.

- ``addon`` (session): builds ``dist/`` with ``scripts/build_extension.py`` when it has no
  zip for this platform (or an out-of-date one), installs that zip into the private profile the way a user does
  (``extensions.package_install_files``, repo ``user_default``, enabled on install) and
  returns the installed module ``bl_ext.user_default.radiosity_baker``.
- ``clean_scene`` (function): an empty scene via ``wm.read_homefile(use_empty=True)``, which
  keeps extensions enabled (``read_factory_settings`` would disable them).  Returns
  ``bpy.context.scene``.
"""
from __future__ import annotations

import sys

import bpy
import pytest

rb_profile = sys.modules["rb_profile"]  # loaded by tests/conftest.py


@pytest.fixture(scope="session")
def addon_zip():
    """Path of this platform's built zip in ``dist/``.

    Runs ``scripts/build_extension.py``, which builds when ``dist/`` has no zip or the
    sources are newer than it, and returns at once when it is up to date; so a plain
    ``pytest`` never tests a stale zip.
    """
    return rb_profile.build_zip()


@pytest.fixture(scope="session")
def addon(addon_zip):
    """The installed, enabled extension module (``bl_ext.user_default.radiosity_baker``)."""
    if not rb_profile.is_enabled():
        module = rb_profile.install_extension(addon_zip)
    else:
        module = sys.modules[rb_profile.MODULE_NAME]
    assert rb_profile.MODULE_NAME in bpy.context.preferences.addons
    return module


@pytest.fixture
def clean_scene(addon):
    """An empty scene, with the extension still enabled."""
    bpy.ops.wm.read_homefile(use_empty=True)
    assert rb_profile.MODULE_NAME in bpy.context.preferences.addons
    return bpy.context.scene


@pytest.fixture
def solver(addon):
    """The solver package inside the installed extension."""
    import importlib

    return importlib.import_module(f"{addon.__name__}.solver")
