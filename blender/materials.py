"""Diffuse reflectance and emission of a Blender material, for the solver.

Only what a diffuse radiosity solver can use is read from the node tree (the active Material
Output's Surface input): Principled BSDF (base colour x (1 - metallic) x (1 - transmission),
emission colour x strength), Diffuse BSDF (colour), Emission (colour x strength), Mix Shader
(blend by its factor's value) and Add Shader (sum). A colour input linked to an Image Texture
uses the average of the image's pixels (in linear colour); other links use the socket's own
value. Materials without nodes use their viewport colour; no material at all is Cycles'
default grey 0.8.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

DEFAULT_RHO = (0.8, 0.8, 0.8)
MAX_RHO = 0.999  # the solver needs rho < 1


@dataclass
class MaterialInfo:
    rho: tuple = DEFAULT_RHO
    emission: tuple = (0.0, 0.0, 0.0)
    two_sided: bool = True
    warnings: list = field(default_factory=list)


def _srgb_to_linear(c: np.ndarray) -> np.ndarray:
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


_image_cache: dict = {}


def image_mean(image) -> np.ndarray | None:
    """Average linear RGB of an image's pixels (alpha ignored), or None when unavailable."""
    key = (image.name_full, image.colorspace_settings.name, tuple(image.size))
    if key in _image_cache:
        return _image_cache[key]
    w, h = image.size
    if w == 0 or h == 0:
        return None
    px = np.empty(w * h * image.channels, dtype=np.float32)
    image.pixels.foreach_get(px)
    px = px.reshape(-1, image.channels).astype(np.float64)
    rgb = px[:, :3] if image.channels >= 3 else np.repeat(px[:, :1], 3, axis=1)
    # Byte images come back in their file's colour space; float images are scene linear.
    if not image.is_float and image.colorspace_settings.name in ("sRGB", "sRGB IEC61966-2.1"):
        rgb = _srgb_to_linear(rgb)
    mean = rgb.mean(axis=0)
    _image_cache[key] = mean
    return mean


def _colour_of(socket, warnings: list) -> np.ndarray:
    """Value of a colour input: its default, or the average of a linked image texture."""
    if socket is None:
        return np.zeros(3)
    if socket.is_linked:
        link = socket.links[0]
        node = link.from_node
        while node.type == 'REROUTE' and node.inputs[0].is_linked:
            node = node.inputs[0].links[0].from_node
        if node.type == 'TEX_IMAGE' and node.image is not None:
            mean = image_mean(node.image)
            if mean is not None:
                return mean
        warnings.append(f"'{socket.node.name}.{socket.name}' is driven by a "
                        f"'{node.bl_idname}' node; its unlinked value is used")
    v = socket.default_value
    try:
        return np.array(v[:3], dtype=float)
    except TypeError:
        return np.full(3, float(v))


def _float_of(socket) -> float:
    if socket is None:
        return 0.0
    return float(socket.default_value)


def _input(node, *names):
    for n in names:
        s = node.inputs.get(n)
        if s is not None:
            return s
    return None


def _shader(socket, warnings: list, depth: int = 0):
    """(rho, emission) arrays of what is plugged into a shader socket."""
    zero = np.zeros(3)
    if socket is None or not socket.is_linked or depth > 32:
        return zero, zero
    node = socket.links[0].from_node
    while node.type == 'REROUTE':
        if not node.inputs[0].is_linked:
            return zero, zero
        node = node.inputs[0].links[0].from_node
    t = node.type
    if t == 'BSDF_PRINCIPLED':
        base = _colour_of(_input(node, "Base Color"), warnings)
        metallic = _float_of(_input(node, "Metallic"))
        transmission = _float_of(_input(node, "Transmission Weight", "Transmission"))
        rho = base * (1.0 - metallic) * (1.0 - transmission)
        em = _colour_of(_input(node, "Emission Color", "Emission"), warnings) \
            * _float_of(_input(node, "Emission Strength"))
        return rho, em
    if t == 'BSDF_DIFFUSE':
        return _colour_of(_input(node, "Color"), warnings), zero
    if t == 'EMISSION':
        return zero, _colour_of(_input(node, "Color"), warnings) * _float_of(_input(node, "Strength"))
    if t == 'ADD_SHADER':
        r1, e1 = _shader(node.inputs[0], warnings, depth + 1)
        r2, e2 = _shader(node.inputs[1], warnings, depth + 1)
        return r1 + r2, e1 + e2
    if t == 'MIX_SHADER':
        fac = node.inputs[0]
        if fac.is_linked:
            warnings.append(f"Mix Shader '{node.name}' factor is linked; its value is used")
        f = min(max(float(fac.default_value), 0.0), 1.0)
        r1, e1 = _shader(node.inputs[1], warnings, depth + 1)
        r2, e2 = _shader(node.inputs[2], warnings, depth + 1)
        return (1 - f) * r1 + f * r2, (1 - f) * e1 + f * e2
    if t in ('HOLDOUT', 'BSDF_TRANSPARENT'):
        return zero, zero
    warnings.append(f"shader node '{node.name}' ({node.bl_idname}) is not diffuse; treated "
                    f"as black")
    return zero, zero


def _output_node(tree):
    outs = [n for n in tree.nodes if n.type == 'OUTPUT_MATERIAL']
    for n in outs:
        if n.is_active_output and n.target in ('ALL', 'CYCLES'):
            return n
    for n in outs:
        if n.target in ('ALL', 'CYCLES'):
            return n
    return outs[0] if outs else None


def material_info(material) -> MaterialInfo:
    """Reflectance and emitted radiance (W/m^2/sr per channel) of a material."""
    if material is None:
        return MaterialInfo()
    warnings: list = []
    import bpy  # only for the version: 5.0 deprecates use_nodes (always on)
    legacy_off = bpy.app.version < (5, 0, 0) and not material.use_nodes
    tree = None if legacy_off else material.node_tree
    if tree is None:
        return MaterialInfo(rho=tuple(np.clip(material.diffuse_color[:3], 0, MAX_RHO)))
    out = _output_node(tree)
    if out is None:
        return MaterialInfo(rho=(0.0, 0.0, 0.0),
                            warnings=[f"material '{material.name}' has no Material Output"])
    rho, em = _shader(out.inputs.get("Surface"), warnings)
    if (rho > MAX_RHO).any():
        warnings.append(f"reflectance {tuple(np.round(rho, 3))} clamped below 1")
    rho = np.clip(rho, 0.0, MAX_RHO)
    em = np.maximum(em, 0.0)
    return MaterialInfo(rho=tuple(rho), emission=tuple(em), two_sided=True,
                        warnings=[f"material '{material.name}': {w}" for w in warnings])
