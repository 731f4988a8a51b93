"""A private Blender user profile, and installing the built extension into it.

Used by ``tests/conftest.py``, ``tests/blender/conftest.py`` and ``scripts/demo.py``.

The profile is a temporary directory used as ``BLENDER_USER_RESOURCES`` (config, scripts,
extensions), with ``HOME`` and ``XDG_CACHE_HOME`` pointed inside it, so nothing of the
user's own Blender set-up is read or changed.  These variables are read when ``bpy`` is
first imported, so :func:`make_profile` must run BEFORE ``import bpy``.

Note: this file's name shadows the standard library's ``profile`` module, so load it by
path rather than with ``import profile``::

    import importlib.util, pathlib, sys
    _p = pathlib.Path(__file__).resolve().parent / "profile.py"   # adjust to scripts/
    _spec = importlib.util.spec_from_file_location("rb_profile", _p)
    rb_profile = importlib.util.module_from_spec(_spec)
    sys.modules["rb_profile"] = rb_profile
    _spec.loader.exec_module(rb_profile)

    root = rb_profile.make_profile()        # before `import bpy`
    import bpy
    mod = rb_profile.install_extension(rb_profile.find_zip())
"""
from __future__ import annotations

import atexit
import importlib
import os
import shutil
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
EXTENSION_ID = "radiosity_baker"
REPO_ID = "user_default"
MODULE_NAME = "bl_ext.%s.%s" % (REPO_ID, EXTENSION_ID)

#: Environment variables :func:`make_profile` overrides.
PROFILE_VARS = ("BLENDER_USER_RESOURCES", "HOME", "XDG_CACHE_HOME", "XDG_CONFIG_HOME")
#: Name under which the original value of each overridden variable is kept.
_ORIG_PREFIX = "RADIOSITY_ORIG_"
_UNSET = "<unset>"


class ProfileError(RuntimeError):
    """Setting up the profile or installing the extension failed."""


def current_profile() -> Path | None:
    """The active private profile's root, or None when none was made in this process."""
    root = os.environ.get("RADIOSITY_PROFILE")
    return Path(root) if root else None


def make_profile(root: str | os.PathLike | None = None, *, cleanup: bool = True) -> Path:
    """Create a private Blender user profile and point the environment at it.

    Parameters
    ----------
    root : path, optional
        Directory to use; a fresh temporary directory when omitted.
    cleanup : bool
        Remove a temporary ``root`` when the process exits.

    Returns
    -------
    Path
        The profile root.  ``BLENDER_USER_RESOURCES`` = ``root/blender``, ``HOME`` =
        ``root/home``, ``XDG_CACHE_HOME`` = ``root/home/.cache``, ``XDG_CONFIG_HOME`` =
        ``root/home/.config``.

    Idempotent within a process: a second call returns the active profile.  Raises
    :class:`ProfileError` when ``bpy`` was already imported without a private profile
    (Blender has then read the user's real profile).
    """
    active = current_profile()
    if active is not None:
        return active
    if "bpy" in sys.modules:
        raise ProfileError("make_profile() must run before `import bpy`")
    made_temp = root is None
    root = Path(tempfile.mkdtemp(prefix="radiosity-profile-") if made_temp else root).resolve()
    home = root / "home"
    values = {
        "BLENDER_USER_RESOURCES": root / "blender",
        "HOME": home,
        "XDG_CACHE_HOME": home / ".cache",
        "XDG_CONFIG_HOME": home / ".config",
    }
    # Keep the real wheel cache reachable for scripts/build_extension.py run from here.
    if "RADIOSITY_WHEEL_CACHE" not in os.environ:
        real_cache = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
        os.environ["RADIOSITY_WHEEL_CACHE"] = str(Path(real_cache) / "radiosity-baker" / "wheels")
    for name, path in values.items():
        path.mkdir(parents=True, exist_ok=True)
        os.environ[_ORIG_PREFIX + name] = os.environ.get(name, _UNSET)
        os.environ[name] = str(path)
    os.environ["RADIOSITY_PROFILE"] = str(root)
    if made_temp and cleanup:
        atexit.register(shutil.rmtree, root, True)
    return root


def original_environ() -> dict[str, str]:
    """A copy of ``os.environ`` with the profile's overrides undone (for subprocesses
    such as the build that must see the real home and caches)."""
    env = dict(os.environ)
    for name in PROFILE_VARS:
        orig = env.pop(_ORIG_PREFIX + name, None)
        if orig is None:
            continue
        if orig == _UNSET:
            env.pop(name, None)
        else:
            env[name] = orig
    env.pop("RADIOSITY_PROFILE", None)
    return env


def platform_tag() -> str:
    """This machine's Blender platform as used in the zip names, e.g. ``linux_x64``."""
    import platform
    machine = platform.machine().lower()
    arch = {"x86_64": "x64", "amd64": "x64", "arm64": "arm64", "aarch64": "arm64"}.get(machine, machine)
    system = {"linux": "linux", "darwin": "macos", "win32": "windows"}.get(sys.platform, sys.platform)
    return "%s_%s" % (system, arch)


def find_zip(dist: str | os.PathLike | None = None, platform: str | None = None) -> Path | None:
    """The built zip for ``platform`` (default: this machine) in ``dist`` (default: the
    repository's ``dist/``), the highest version when several; None when there is none."""
    dist = Path(dist) if dist is not None else REPO / "dist"
    platform = (platform or platform_tag()).replace("-", "_")
    hits = sorted(dist.glob("%s-*-%s.zip" % (EXTENSION_ID, platform)),
                  key=lambda p: [int(x) if x.isdigit() else x
                                 for x in p.name.split("-")[1].split(".")])
    return hits[-1] if hits else None


def is_enabled(module_name: str = MODULE_NAME) -> bool:
    """Whether ``module_name`` is an enabled add-on (``preferences.addons``)."""
    import bpy
    return module_name in bpy.context.preferences.addons


def install_extension(zip_path: str | os.PathLike, repo: str = REPO_ID, enable: bool = True):
    """Install ``zip_path`` into the private profile the way a user does (Install from
    Disk) and, with ``enable``, enable it.  Returns the installed module
    (``bl_ext.user_default.radiosity_baker``).

    Raises :class:`ProfileError` when no private profile is active, the zip is missing, or
    the add-on is not enabled afterwards (checked in ``preferences.addons``; the
    operator's return value is not trusted).
    """
    if current_profile() is None:
        raise ProfileError("no private profile: call make_profile() before `import bpy`")
    zip_path = Path(zip_path).resolve()
    if not zip_path.is_file():
        raise ProfileError("extension zip not found: %s" % zip_path)
    import bpy
    module_name = "bl_ext.%s.%s" % (repo, EXTENSION_ID)
    try:
        bpy.ops.extensions.package_install_files(
            filepath=str(zip_path), repo=repo, enable_on_install=enable)
    except RuntimeError as ex:  # the operator raises when enabling the add-on fails
        raise ProfileError("installing %s failed: %s" % (zip_path.name, ex)) from ex
    if enable and module_name not in bpy.context.preferences.addons:
        raise ProfileError("installing %s did not enable %s" % (zip_path.name, module_name))
    return importlib.import_module(module_name)


def enable(module_name: str = MODULE_NAME):
    """Enable an installed add-on; returns its module."""
    import bpy
    try:
        bpy.ops.preferences.addon_enable(module=module_name)
    except RuntimeError as ex:
        raise ProfileError("enabling %s failed: %s" % (module_name, ex)) from ex
    if module_name not in bpy.context.preferences.addons:
        raise ProfileError("could not enable %s" % module_name)
    return importlib.import_module(module_name)


def disable(module_name: str = MODULE_NAME) -> None:
    """Disable an enabled add-on."""
    import bpy
    bpy.ops.preferences.addon_disable(module=module_name)
    if module_name in bpy.context.preferences.addons:
        raise ProfileError("could not disable %s" % module_name)


def build_zip(force: bool = False) -> Path:
    """Run ``scripts/build_extension.py`` (real home and caches) and return this platform's
    zip.  Raises :class:`ProfileError` when the build fails."""
    import subprocess
    cmd = [sys.executable, str(REPO / "scripts" / "build_extension.py")]
    if force:
        cmd.append("--force")
    proc = subprocess.run(cmd, cwd=str(REPO), env=original_environ(),
                          capture_output=True, text=True)
    if proc.returncode != 0:
        raise ProfileError("build failed (exit %d):\n%s%s" % (proc.returncode, proc.stdout, proc.stderr))
    found = find_zip()
    if found is None:
        raise ProfileError("build succeeded but no %s zip is in dist/" % platform_tag())
    return found

