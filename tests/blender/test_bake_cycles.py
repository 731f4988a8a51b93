"""Bakes through ``bpy.ops.radiosity.bake()`` against Cycles.

- one small scene per light type (floor + back wall, so there is indirect light too),
  against a fresh Cycles DIFFUSE bake (DIRECT + INDIRECT, no COLOR, target VERTEX_COLORS):
  the mean E/pi over each receiving mesh within 3 %;
- the Cornell box (``scenes.cornell``) against helper A's cached Cycles reference
  (``benchmarks/data/cornell_cycles.npz``): per-wall mean within 3 %, per-vertex RMS
  relative error within 8 %.

Scenes are built with ``scenes.blender_build.build`` and Cycles is run with
``scripts/cycles_reference.py``'s own ``bake`` (the settings of the reference bakes).
"""
from __future__ import annotations

import sys
from pathlib import Path

import bpy
import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]
if str(REPO / "scripts") not in sys.path:
    sys.path.insert(0, str(REPO / "scripts"))

import cycles_reference as cref  # noqa: E402
from scenes.cornell import cornell_box  # noqa: E402
from scenes.lights import LIGHTS, light_scene  # noqa: E402

CYCLES_SAMPLES = 1024    # a vertex bake of these scenes takes well under a second; at 64
                         # samples the bounce light's noise moved a wall's mean by 1-2 %
RECEIVERS = ("floor", "wall")


def per_vertex(me, name) -> np.ndarray:
    """(V,3) mean of a CORNER colour attribute's RGB over each vertex's corners."""
    col = np.empty(len(me.loops) * 4, dtype=np.float32)
    me.color_attributes[name].data.foreach_get("color", col)
    vi = np.empty(len(me.loops), dtype=np.int64)
    me.loops.foreach_get("vertex_index", vi)
    n = np.bincount(vi, minlength=len(me.vertices))
    s = np.stack([np.bincount(vi, col[c::4].astype(float), len(me.vertices))
                  for c in range(3)], axis=1)
    return s / np.maximum(n, 1)[:, None]


def _radiosity_bake(objs, names, quality="MEDIUM"):
    scene = bpy.context.scene
    props = scene.radiosity
    props.output = 'IRRADIANCE'
    props.quality = quality
    assert bpy.ops.radiosity.bake() == {'FINISHED'}
    return {n: per_vertex(objs[n].data, props.attribute_name) for n in names}


@pytest.mark.parametrize("kind", [*LIGHTS, "emissive_mesh"])
def test_light_type_matches_cycles(addon, solver, kind):
    desc = light_scene(kind)
    objs = cref.new_scene(desc)
    ref, _ = cref.bake(desc, objs, CYCLES_SAMPLES, seed=1)
    ours = _radiosity_bake(objs, RECEIVERS)
    for name in RECEIVERS:
        m_ref, m_ours = ref[name].mean(), ours[name].mean()
        assert m_ref > 1e-3, f"{kind}: {name} is not lit in Cycles"
        assert abs(m_ours / m_ref - 1) < 0.03, \
            f"{kind}/{name}: mean E/pi {m_ours:.5f} vs Cycles {m_ref:.5f}"


CORNELL_REF = REPO / "benchmarks" / "data" / "cornell_cycles.npz"


@pytest.mark.skipif(not CORNELL_REF.exists(), reason="no cached Cycles reference yet")
def test_cornell_box_matches_cycles_reference(addon, solver):
    ref = np.load(CORNELL_REF, allow_pickle=False)
    desc = cornell_box(int(ref["grid"]))
    names = [str(n) for n in ref["objects"]]
    objs = cref.new_scene(desc)
    for n in names:  # same geometry as the reference
        np.testing.assert_allclose(_positions(objs[n]), ref[f"position/{n}"], atol=1e-5)
    ours = _radiosity_bake(objs, names)
    errs = {}
    for n in names:
        m_ref, m_ours = ref[f"value/{n}"].mean(), ours[n].mean()
        errs[n] = m_ours / m_ref - 1
    a = np.concatenate([ours[n].ravel() for n in names])
    b = np.concatenate([ref[f"value/{n}"].ravel() for n in names])
    m = b > 1e-6
    rms = float(np.sqrt(np.mean(((a[m] - b[m]) / b[m]) ** 2)))
    print("cornell mean rel err per wall:", {k: round(v, 4) for k, v in errs.items()},
          "RMS rel err:", round(rms, 4))
    walls = [n for n in names if n in ("floor", "ceiling", "back", "left", "right")]
    assert walls, names
    for n in walls:
        assert abs(errs[n]) < 0.03, f"{n}: mean E/pi off by {100 * errs[n]:.1f} %"
    assert rms < 0.08


def _positions(ob):
    co = np.empty(len(ob.data.vertices) * 3)
    ob.data.vertices.foreach_get("co", co)
    return co.reshape(-1, 3)
