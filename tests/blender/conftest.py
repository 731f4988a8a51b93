"""Fixtures for the Blender tier: the built extension installed in the private profile.

- ``addon`` (session): builds ``dist/`` with ``scripts/build_extension.py`` when it has no
  zip for this platform (or an out-of-date one), installs that zip into the private profile the way a user does
  (``extensions.package_install_files``, repo ``user_default``, enabled on install) and
  returns the installed module ``bl_ext.user_default.radiosity_baker``.
- ``clean_scene`` (function): an empty scene via ``wm.read_homefile(use_empty=True)``, which
  keeps extensions enabled (``read_factory_settings`` would disable them).  Returns
  ``bpy.context.scene``.
- ``blender`` (session): a real Blender 4.2+ executable (``$BLENDER``, else ``blender`` on
  PATH; ``make blender`` provides one) with the built zip installed by Blender's own command
  line into a private profile: a :class:`Blender` (``run(*args)``).
  Skipped, with the reason, where there is none: the bpy module cannot run ``--command``
  or open a window.
"""
from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import bpy
import pytest

rb_profile = sys.modules["rb_profile"]  # loaded by tests/conftest.py
MIN_BLENDER = (4, 2)   # extensions and --command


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


def _blender_version(binary: str) -> tuple | None:
    try:
        out = subprocess.run([binary, "--version"], capture_output=True, text=True,
                             timeout=120).stdout
    except (OSError, subprocess.TimeoutExpired):
        return None
    m = re.search(r"Blender (\d+)\.(\d+)", out)
    return (int(m.group(1)), int(m.group(2))) if m else None


REPO = Path(__file__).resolve().parents[2]
_BUILD = """
import sys, bpy
sys.path.insert(0, r"{repo}")
from scenes.blender_build import build
from scenes.cornell import cornell_box
from scenes.lights import all_lights_scene
from scenes.office import chairs_scene
bpy.ops.wm.read_homefile(use_empty=True)
build({scene})
if {quality!r}:
    bpy.context.scene.radiosity.quality = {quality!r}
bpy.ops.wm.save_as_mainfile(filepath=r"{path}")
"""


class Blender:
    """A real Blender executable with a private profile (``env``)."""

    def __init__(self, executable: str, env: dict):
        self.executable, self.env = executable, env

    def run(self, *args, timeout=900, background=True, wrap=()):
        """Run it with ``args``: ``--background`` unless ``background`` is False; ``wrap``:
        a command to run it under (``xvfb-run ...``)."""
        return subprocess.run([*wrap, self.executable,
                               *(["--background"] if background else []), *args],
                              env=self.env, capture_output=True, text=True, timeout=timeout)

    def build(self, scene_expr: str, path: Path, quality: str = "") -> None:
        """Build ``scene_expr`` (a scene description from ``scenes``, e.g.
        ``"cornell_box(8)"``) in this Blender and save it at ``path``; ``quality``: the
        scene's ``radiosity.quality`` to save with it."""
        proc = self.run("--python-expr", _BUILD.format(repo=REPO, scene=scene_expr,
                                                       quality=quality, path=path))
        assert proc.returncode == 0 and path.is_file(), proc.stdout + proc.stderr


@pytest.fixture(scope="session")
def blender(tmp_path_factory) -> Blender:
    """A real Blender 4.2+ with the built zip installed by its own command line into a
    private profile."""
    binary = os.environ.get("BLENDER") or shutil.which("blender")
    if not binary:
        pytest.skip("no blender executable ($BLENDER or on PATH; `make blender` makes one); "
                    "the bpy module tests cover the handler")
    version = _blender_version(binary)
    if version is None or version < MIN_BLENDER:
        pytest.skip(f"{binary} is Blender {version}, older than 4.2 (extensions)")
    root = tmp_path_factory.mktemp("blender-profile")
    b = Blender(binary, dict(rb_profile.original_environ(), BLENDER_USER_RESOURCES=str(root),
                             HOME=str(root)))
    proc = b.run("--factory-startup", "--command", "extension", "install-file", "--repo",
                 "user_default", "--enable", str(rb_profile.build_zip()), timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return b


def snapshot() -> dict:
    """Everything a bake could leave behind: every data-block by name, every mesh's
    attributes, UV maps and ID properties, every image's pixels' size, the scene's settings."""
    out = {}
    for attr in dir(bpy.data):
        coll = getattr(bpy.data, attr)
        if isinstance(coll, bpy.types.bpy_prop_collection) and attr != "window_managers":
            out[attr] = sorted(i.name_full for i in coll)
    for me in bpy.data.meshes:
        out["mesh " + me.name] = ([(a.name, a.domain, a.data_type) for a in me.attributes],
                                  [uv.name for uv in me.uv_layers], sorted(me.keys()),
                                  me.color_attributes.active_color_index)
    for img in bpy.data.images:
        out["image " + img.name] = tuple(img.size)
    out["scene"] = {k: str(v) for k, v in bpy.context.scene.radiosity.items()}
    return out


class FileGuard:
    """Saves the current file, reopens it and remembers its data (:func:`snapshot`) and its
    bytes on disk; :meth:`assert_unchanged` checks that a failed or cancelled bake left both
    as they were."""

    def __init__(self, tmp_path):
        import hashlib
        self._sha = lambda p: hashlib.sha256(open(p, "rb").read()).hexdigest()
        self.path = str(tmp_path / "scene.blend")
        bpy.ops.wm.save_as_mainfile(filepath=self.path)
        bpy.ops.wm.open_mainfile(filepath=self.path)
        self.on_disk = self._sha(self.path)
        self.before = snapshot()

    def assert_unchanged(self):
        assert snapshot() == self.before
        assert self._sha(self.path) == self.on_disk


@pytest.fixture
def file_guard(tmp_path):
    """``file_guard()`` saves and reopens the current scene and returns a :class:`FileGuard`."""
    return lambda: FileGuard(tmp_path)


@pytest.fixture(name="snapshot")
def snapshot_fixture():
    """The :func:`snapshot` function."""
    return snapshot
