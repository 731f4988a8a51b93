"""The built zip installs, enables, disables and re-enables like a user's Install from Disk,
and holds what it should (and nothing it should not)."""
from __future__ import annotations

import re
import shutil
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import bpy
import pytest

rb_profile = sys.modules["rb_profile"]
REPO = rb_profile.REPO
MODULE = rb_profile.MODULE_NAME  # "bl_ext.user_default.radiosity_baker"
PACKAGES = ("embreex", "xatlas", "fast_simplification")
PYTAGS = ("cp311", "cp313")


def _manifest() -> dict:
    with open(REPO / "blender_manifest.toml", "rb") as fh:
        return tomllib.load(fh)


def _operator_registered() -> bool:
    return hasattr(bpy.types, "RADIOSITY_OT_bake")


def test_install_enable_disable_enable(addon_zip):
    # Install from dist/ into the private profile (re-installing over the session's copy
    # when the `addon` fixture ran first) and enable on install.
    module = rb_profile.install_extension(addon_zip)
    assert module.__name__ == MODULE
    assert MODULE in bpy.context.preferences.addons
    installed = Path(module.__file__).resolve()
    assert installed.is_relative_to(rb_profile.current_profile()), installed
    assert installed.parent.name == "radiosity_baker"
    assert installed.parent.parent.name == "user_default"
    assert _operator_registered()
    assert hasattr(bpy.ops.radiosity, "bake")
    assert hasattr(bpy.types.Scene, "radiosity")
    # Blender installed the bundled wheels into the profile's extension site-packages.
    site = (rb_profile.current_profile() / "blender" / "extensions" / ".local" / "lib"
            / ("python%d.%d" % sys.version_info[:2]) / "site-packages")
    installed_dists = {p.name.split("-")[0] for p in site.glob("*.dist-info")}
    assert set(PACKAGES) <= installed_dists, sorted(installed_dists)

    rb_profile.disable()
    assert MODULE not in bpy.context.preferences.addons
    assert not _operator_registered()
    assert not hasattr(bpy.types.Scene, "radiosity")

    rb_profile.enable()
    assert MODULE in bpy.context.preferences.addons
    assert _operator_registered()
    assert "radiosity" in dir(bpy.ops)
    assert hasattr(bpy.types.Scene, "radiosity")


@pytest.mark.parametrize("platform", ["linux-x64", "windows-x64", "macos-arm64", "macos-x64"])
def test_zip_contents(addon_zip, platform):
    """Every platform's zip (built alongside this platform's by the `addon_zip` fixture)."""
    if platform not in _manifest()["platforms"]:
        pytest.skip("%s is not a declared platform" % platform)
    addon_zip = rb_profile.find_zip(platform=platform)
    assert addon_zip is not None, platform
    with zipfile.ZipFile(addon_zip) as zf:
        names = set(zf.namelist())
        assert zf.testzip() is None
        with zf.open("blender_manifest.toml") as fh:
            built = tomllib.load(fh)
    assert "blender_manifest.toml" in names
    assert "__init__.py" in names
    assert "solver/__init__.py" in names
    tops = {n.split("/")[0] for n in names}
    for excluded in ("tests", "benchmarks", "scripts", "scenes", ".ci", "dist", ".venv", "Makefile", "out",
                     "pytest.ini"):
        assert excluded not in tops, excluded
    assert not any("__pycache__" in n or n.endswith(".pyc") for n in names)

    wheels = sorted(n for n in names if n.startswith("wheels/"))
    assert all(n.endswith(".whl") for n in wheels)
    assert not any(n.split("/")[-1].startswith("numpy") for n in wheels)
    # One wheel per package and Python version, all for this zip's platform.
    assert len(wheels) == len(PACKAGES) * len(PYTAGS), wheels
    platform = addon_zip.stem.rsplit("-", 1)[1]  # e.g. linux_x64
    plat_re = {"linux_x64": r"manylinux.*x86_64", "windows_x64": r"win_amd64",
               "macos_arm64": r"macosx_.*arm64", "macos_x64": r"macosx_.*x86_64"}[platform]
    for pkg in PACKAGES:
        for tag in PYTAGS:
            hits = [w for w in wheels if w.split("/")[-1].startswith(pkg + "-")
                    and "-%s-%s-" % (tag, tag) in w]
            assert len(hits) == 1, (pkg, tag, wheels)
            assert re.search(plat_re, hits[0]), hits[0]
    # The built manifest names exactly the wheels the zip carries.
    generated = built["build"]["generated"]
    assert generated["platforms"] == [platform.replace("_", "-")]
    assert sorted(w.removeprefix("./") for w in generated["wheels"]) == wheels
    assert built["id"] == "radiosity_baker"
    assert built["blender_version_min"] == "4.2.0"


def test_manifest_wheels_match_fetched(addon_zip):
    """The manifest's wheel list is exactly what the fetch step put into ./wheels/, covers
    every platform declared and Python 3.11 and 3.13, and never numpy."""
    manifest = _manifest()
    listed = sorted(Path(w).name for w in manifest["wheels"])
    fetched = sorted(p.name for p in (REPO / "wheels").glob("*.whl"))
    assert listed == fetched
    assert not any(name.startswith("numpy") for name in listed)
    assert len(listed) == len(PACKAGES) * len(PYTAGS) * len(manifest["platforms"])
    assert set(manifest["platforms"]) <= {"linux-x64", "windows-x64", "macos-arm64", "macos-x64"}
    assert {"linux-x64", "windows-x64", "macos-arm64"} <= set(manifest["platforms"])
    assert manifest["license"] == ["SPDX:GPL-3.0-or-later"]
    assert "files" in manifest["permissions"]


def test_all_platform_zips_built(addon_zip):
    manifest = _manifest()
    for platform in manifest["platforms"]:
        found = rb_profile.find_zip(platform=platform)
        assert found is not None, platform
        assert found.name == "radiosity_baker-%s-%s.zip" % (manifest["version"], platform.replace("-", "_"))


@pytest.mark.parametrize("mutation", [
    ('type = "add-on"', 'type = "addon"'),
    ('blender_version_min = "4.2.0"', 'blender_version_min = "four"'),
    ('license = ["SPDX:GPL-3.0-or-later"]', 'license = "GPL"'),
])
def test_broken_manifest_fails_build(tmp_path, mutation):
    """A wrong manifest makes the build exit non-zero and write no zip."""
    old, new = mutation
    src = tmp_path / "src"
    src.mkdir()
    text = (REPO / "blender_manifest.toml").read_text()
    assert old in text
    # Drop the wheels (no 100 MB copy); the mutation alone must fail the build.
    text = re.sub(r"(?ms)^wheels = \[.*?^\]\n", "", text).replace(old, new)
    (src / "blender_manifest.toml").write_text(text)
    shutil.copy(REPO / "__init__.py", src / "__init__.py")
    out = tmp_path / "dist"
    proc = subprocess.run(
        [sys.executable, str(REPO / "scripts" / "build_extension.py"), "--source-dir", str(src),
         "--output-dir", str(out), "--force"],
        env=rb_profile.original_environ(), capture_output=True, text=True, timeout=300)
    assert proc.returncode != 0, proc.stdout + proc.stderr
    assert "build_extension: error:" in proc.stderr
    assert not list(out.glob("*.zip"))


def test_valid_manifest_copy_builds(tmp_path):
    """Control for the test above: the same unmutated, wheel-less copy does build."""
    src = tmp_path / "src"
    src.mkdir()
    text = re.sub(r"(?ms)^wheels = \[.*?^\]\n", "", (REPO / "blender_manifest.toml").read_text())
    (src / "blender_manifest.toml").write_text(text)
    shutil.copy(REPO / "__init__.py", src / "__init__.py")
    out = tmp_path / "dist"
    proc = subprocess.run(
        [sys.executable, str(REPO / "scripts" / "build_extension.py"), "--source-dir", str(src),
         "--output-dir", str(out), "--force"],
        env=rb_profile.original_environ(), capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert len(list(out.glob("radiosity_baker-0.1.0-*.zip"))) == len(_manifest()["platforms"])
