"""Test set-up shared by every tier.

1. A private Blender user profile (``scripts/profile.py``) is made BEFORE ``import bpy``, so
   the tests never read or change the real user's Blender configuration, and the variables
   it sets (``BLENDER_USER_RESOURCES``, ``HOME``, ``XDG_CACHE_HOME``) are in place when
   Blender starts.
2. ``bpy`` is imported first, so ``mathutils`` (which the solver imports lazily for
   ``mathutils.geometry.delaunay_2d_cdt``) exists for the Blender-free solver tests.
3. The repository root is put on ``sys.path`` so the solver tests can ``import solver``
   (the solver uses relative imports only, within ``solver/``).

``rb_profile`` (the loaded ``scripts/profile.py``) is importable by that name from tests.
"""
from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def _load_profile_module():
    # scripts/profile.py shadows the stdlib `profile` module: load it by path.
    if "rb_profile" in sys.modules:
        return sys.modules["rb_profile"]
    spec = importlib.util.spec_from_file_location("rb_profile", REPO / "scripts" / "profile.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["rb_profile"] = module
    spec.loader.exec_module(module)
    return module


rb_profile = _load_profile_module()
PROFILE_ROOT = rb_profile.make_profile()

import bpy  # noqa: E402  (must follow make_profile)
import mathutils  # noqa: E402,F401  (exists only after `import bpy`)

if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))


def pytest_report_header(config):
    return "bpy %s, private Blender profile %s" % (bpy.app.version_string, PROFILE_ROOT)
