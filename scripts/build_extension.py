#!/usr/bin/env python3
"""Build the installable extension zips into ``dist/`` (``make build``).

Steps:

1. Read ``blender_manifest.toml``; its ``wheels`` list is the single source of truth.
2. Fetch every listed wheel into the user cache (``~/.cache/radiosity-baker/wheels``,
   or ``$RADIOSITY_WHEEL_CACHE``) with ``pip download --only-binary=:all: --no-deps
   --python-version X.Y --platform TAG``; a wheel already in the cache is not downloaded
   again.  The exact files are then copied into ``./wheels/`` (gitignored); stray wheels
   there are removed.
3. Run Blender's own extension tool (``blender_ext.py`` found inside the installed ``bpy``
   package): ``validate`` on the source tree (before step 2), ``build --split-platforms``
   into ``dist/``, then ``validate`` on every zip built.

Any error (bad manifest, missing wheel, validator failure) exits non-zero with a one-line
reason on stderr.

Usage::

    python scripts/build_extension.py [--output-dir dist] [--source-dir .] [--force]

Without ``--force`` the build is skipped when every platform zip is newer than every
source file (so ``make build`` is fast when nothing changed).
"""
from __future__ import annotations

import argparse
import importlib.util
import os
import shutil
import subprocess
import sys
import tempfile
import tomllib
import zipfile
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
# Directories never part of the package and never scanned for the up-to-date check.
_SKIP_DIRS = {".git", ".venv", "venv", "dist", "wheels", "out", "build", "__pycache__",
              ".pytest_cache", ".hypothesis"}


class BuildError(Exception):
    """A build step failed; the message is the one-line reason."""


def wheel_cache_dir() -> Path:
    env = os.environ.get("RADIOSITY_WHEEL_CACHE")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "radiosity-baker" / "wheels"


def find_blender_ext() -> Path:
    """Path of ``blender_ext.py`` inside the installed ``bpy`` package (not imported)."""
    spec = importlib.util.find_spec("bpy")
    if spec is None:
        raise BuildError("the bpy package is not installed in %s (run `make venv`)" % sys.executable)
    roots = list(spec.submodule_search_locations or [])
    if spec.origin:
        roots.append(str(Path(spec.origin).parent))
    for root in roots:
        hits = sorted(Path(root).glob("*/scripts/addons_core/bl_pkg/cli/blender_ext.py"))
        if hits:
            return hits[-1]
    raise BuildError("blender_ext.py not found inside the bpy package at %s" % roots)


def find_valid_tags(blender_ext: Path) -> Path | None:
    """Blender's list of valid extension tags (``_bpy_internal/extensions/tags.py``)."""
    scripts = blender_ext.parents[3]
    tags = scripts / "modules" / "_bpy_internal" / "extensions" / "tags.py"
    return tags if tags.is_file() else None


def load_manifest(source_dir: Path) -> dict:
    path = source_dir / "blender_manifest.toml"
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise BuildError("%s does not exist" % path) from None
    except tomllib.TOMLDecodeError as ex:
        raise BuildError("%s is not valid TOML: %s" % (path, ex)) from None


def parse_wheel_filename(filename: str) -> tuple[str, str, str, list[str]]:
    """``name-ver(-build)?-pytag-abi-plat.whl`` -> (name, version, python version, platforms)."""
    if not filename.endswith(".whl"):
        raise BuildError("wheel %r does not end with .whl" % filename)
    parts = filename[:-4].split("-")
    if len(parts) not in (5, 6):
        raise BuildError("wheel filename %r does not follow the wheel spec" % filename)
    name, version, pytag, platform = parts[0], parts[1], parts[-3], parts[-1]
    if not (pytag.startswith("cp") and pytag[2:].isdigit() and len(pytag) >= 4):
        raise BuildError("wheel %r is not a CPython-specific wheel (tag %r)" % (filename, pytag))
    pyver = "%s.%s" % (pytag[2], pytag[3:])
    return name, version, pyver, platform.split(".")


def fetch_wheels(wheels: list[str], source_dir: Path) -> None:
    """Make ``source_dir/wheels`` hold exactly the manifest's wheels (cached downloads)."""
    cache = wheel_cache_dir()
    cache.mkdir(parents=True, exist_ok=True)
    wanted: set[Path] = set()
    for entry in wheels:
        rel = Path(entry)
        dest = (source_dir / rel).resolve()
        if dest.parent != (source_dir / "wheels").resolve():
            raise BuildError("manifest wheel %r is not under ./wheels/" % entry)
        wanted.add(dest)
        cached = cache / dest.name
        if not cached.is_file():
            name, version, pyver, platforms = parse_wheel_filename(dest.name)
            cmd = [sys.executable, "-m", "pip", "download", "--quiet",
                   "--disable-pip-version-check", "--only-binary=:all:", "--no-deps",
                   "--python-version", pyver, "--dest", str(cache)]
            for plat in platforms:
                cmd += ["--platform", plat]
            cmd.append("%s==%s" % (name, version))
            print("fetch: %s" % dest.name, flush=True)
            proc = subprocess.run(cmd)
            if proc.returncode != 0:
                raise BuildError("pip download of %s failed (exit %d)" % (dest.name, proc.returncode))
            if not cached.is_file():
                got = sorted(p.name for p in cache.glob("%s-%s-*.whl" % (name, version)))
                raise BuildError("pip did not produce %s (cache has: %s)" % (dest.name, ", ".join(got)))
        dest.parent.mkdir(parents=True, exist_ok=True)
        if not dest.is_file() or dest.stat().st_size != cached.stat().st_size:
            tmp = dest.with_name(".%s.%d.tmp" % (dest.name, os.getpid()))
            shutil.copy2(cached, tmp)
            os.replace(tmp, dest)  # atomic: a concurrent build never sees half a wheel
    for stray in (source_dir / "wheels").glob("*.whl"):
        if stray.resolve() not in wanted:
            stray.unlink()


def expected_zips(manifest: dict, output_dir: Path) -> list[Path]:
    stem = "%s-%s" % (manifest["id"], manifest["version"])
    return [output_dir / ("%s-%s.zip" % (stem, p.replace("-", "_"))) for p in manifest["platforms"]]


def newest_source_mtime(source_dir: Path) -> float:
    newest = 0.0
    for root, dirs, files in os.walk(source_dir):
        dirs[:] = [d for d in dirs if d not in _SKIP_DIRS]
        try:  # a deleted file changes its directory's mtime
            newest = max(newest, os.stat(root).st_mtime)
        except OSError:
            pass
        for f in files:
            try:
                newest = max(newest, os.stat(os.path.join(root, f)).st_mtime)
            except OSError:
                pass
    return newest


def run_tool(blender_ext: Path, args: list[str], what: str) -> None:
    cmd = [sys.executable, str(blender_ext), *args]
    proc = subprocess.run(cmd)
    if proc.returncode != 0:
        raise BuildError("%s failed (blender_ext.py exit %d)" % (what, proc.returncode))


def check_zip(zip_path: Path, manifest: dict) -> None:
    with zipfile.ZipFile(zip_path) as zf:
        names = zf.namelist()
    for required in ("blender_manifest.toml", "__init__.py"):
        if required not in names:
            raise BuildError("%s lacks %s" % (zip_path.name, required))
    bad = [n for n in names if n.split("/")[0] in ("tests", "benchmarks", "scripts", "scenes", ".ci", "dist", ".venv")]
    if bad:
        raise BuildError("%s contains excluded files, e.g. %s" % (zip_path.name, bad[0]))
    if manifest.get("wheels") and not any(n.startswith("wheels/") and n.endswith(".whl") for n in names):
        raise BuildError("%s contains no wheels" % zip_path.name)


def build(source_dir: Path, output_dir: Path, force: bool = False) -> list[Path]:
    manifest = load_manifest(source_dir)
    for key in ("id", "version", "platforms"):
        if key not in manifest:
            raise BuildError("blender_manifest.toml lacks %r" % key)
    wheels = manifest.get("wheels") or []
    if not isinstance(wheels, list):
        raise BuildError("blender_manifest.toml: wheels must be a list")
    zips = expected_zips(manifest, output_dir)
    have_wheels = all((source_dir / w).is_file() for w in wheels)
    if not force and have_wheels and all(z.is_file() for z in zips):
        oldest = min(z.stat().st_mtime for z in zips)
        if oldest > newest_source_mtime(source_dir):
            print("build: up to date (%s)" % ", ".join(z.name for z in zips))
            return zips

    blender_ext = find_blender_ext()
    tags = find_valid_tags(blender_ext)
    tag_args = ["--valid-tags", str(tags)] if tags else []
    # Validate the manifest first (it does not need the wheels), then fetch them.
    run_tool(blender_ext, ["validate", *tag_args, str(source_dir)], "validate of %s" % source_dir)

    fetch_wheels(wheels, source_dir)

    output_dir.mkdir(parents=True, exist_ok=True)
    # Build and validate in a private folder, then move the zips into place atomically, so
    # a concurrent install from dist/ never sees a missing or half-written zip.
    staging = Path(tempfile.mkdtemp(prefix=".build-", dir=output_dir))
    try:
        run_tool(blender_ext, ["build", *tag_args, "--split-platforms",
                               "--source-dir", str(source_dir), "--output-dir", str(staging)],
                 "build")
        for z in zips:
            staged = staging / z.name
            if not staged.is_file():
                raise BuildError("expected %s was not built" % z.name)
            run_tool(blender_ext, ["validate", *tag_args, str(staged)], "validate of %s" % z.name)
            check_zip(staged, manifest)
        for z in zips:
            os.replace(staging / z.name, z)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    keep = {z.name for z in zips}
    for old in output_dir.glob("%s-*.zip" % manifest["id"]):
        if old.name not in keep:
            old.unlink()
    print("build: %d zips in %s" % (len(zips), output_dir))
    return zips


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--source-dir", type=Path, default=REPO)
    ap.add_argument("--output-dir", type=Path, default=None,
                    help="default: <source-dir>/dist")
    ap.add_argument("--force", action="store_true", help="rebuild even when up to date")
    args = ap.parse_args(argv)
    source_dir = args.source_dir.resolve()
    output_dir = (args.output_dir or source_dir / "dist").resolve()
    try:
        build(source_dir, output_dir, force=args.force)
    except BuildError as ex:
        print("build_extension: error: %s" % ex, file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
