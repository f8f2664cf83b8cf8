"""A MaterialX document of the fitted material, textured from the texture set.

Three shaders over the same image nodes (docs/export.md says which is exact):

* ``gltf_pbr`` (MaterialX's glTF shading model): the fitted glTF parameters unchanged, so it
  renders the fitted BRDF;
* ``open_pbr_surface`` (OpenPBR 1.x) and ``standard_surface``: base colour, metalness,
  specular weight / colour / roughness / IOR mapped one to one. Their dielectric Fresnel is the
  exact one of the IOR, not Schlick's, and their specular colour tints it, so they are close
  to, not equal to, the fitted glTF BRDF.

Colour images carry ``colorspace="srgb_texture"`` and the document ``colorspace="lin_rec709"``
(linear Rec.709 primaries, as glTF's linear values); data images (metallic, roughness,
specular, normal) carry no colour space, so they are read raw. The normal map (OpenGL
convention, textures.py) goes through a ``normalmap`` node.
"""

from __future__ import annotations

import os
from pathlib import Path

from .._shared.errors import InputError
from .._shared.io import atomic_path
from .pbr import PBRFit

__all__ = ["materialx_document", "write_materialx", "SHADERS"]

SHADERS = ("gltf_pbr", "open_pbr_surface", "standard_surface")

# shader -> (base colour, metalness, roughness, specular weight, specular colour, IOR, normal)
_INPUTS = {
    "gltf_pbr": ("base_color", "metallic", "roughness", "specular", "specular_color", "ior",
                 "normal"),
    "open_pbr_surface": ("base_color", "base_metalness", "specular_roughness", "specular_weight",
                         "specular_color", "specular_ior", "geometry_normal"),
    "standard_surface": ("base_color", "metalness", "specular_roughness", "specular",
                         "specular_color", "specular_IOR", "normal"),
}  # fmt: skip


def _mx():
    try:
        import MaterialX as mx
    except ImportError:  # pragma: no cover - the export extra installs it
        raise InputError(
            "MaterialX export needs the 'materialx' package",
            hint="pip install 'pocketrefl[export]'",
        ) from None
    return mx


def materialx_document(fit: PBRFit, files: dict[str, str], name: str = "pocketrefl"):
    """A MaterialX ``Document`` of the fit; ``files`` maps texture-set suffixes to file paths
    (relative to the document), as :func:`~pocketrefl.export.textures.write_texture_set`
    names them (``BaseColor``, ``Metallic``, ``Roughness``, ``Specular``, ``SpecularColor``,
    optionally ``Normal``)."""
    mx = _mx()
    doc = mx.createDocument()
    doc.setColorSpace("lin_rec709")
    doc.setDocString(f"pocketrefl PBR fit of '{name}': {fit.summary()}")

    def image(suffix: str, kind: str, srgb: bool):
        node = doc.addNode("image", f"{name}_{suffix}", kind)
        inp = node.setInputValue("file", files[suffix], "filename")
        if srgb:
            inp.setColorSpace("srgb_texture")
        return node

    imgs = [
        image("BaseColor", "color3", True),
        image("Metallic", "float", False),
        image("Roughness", "float", False),
        image("Specular", "float", False),
        image("SpecularColor", "color3", True),
    ]
    normal = None
    if "Normal" in files and fit.normal is not None:
        raw = image("Normal", "vector3", False)
        normal = doc.addNode("normalmap", f"{name}_normalmap", "vector3")
        normal.addInput("in", "vector3").setConnectedNode(raw)
    for shader in SHADERS:
        names = _INPUTS[shader]
        sh = doc.addNode(shader, f"SR_{name}_{shader}", "surfaceshader")
        for inp_name, node in zip(names[:5], imgs, strict=True):
            sh.addInput(inp_name, node.getType()).setConnectedNode(node)
        sh.setInputValue(names[5], float(fit.ior), "float")
        if shader != "gltf_pbr":
            sh.setInputValue("base" if shader == "standard_surface" else "base_weight", 1.0)
        if normal is not None:
            sh.addInput(names[6], "vector3").setConnectedNode(normal)
        mat = doc.addMaterialNode(f"M_{name}_{shader}", sh)
        mat.setDocString(f"pocketrefl PBR fit, {shader}")
    ok, msg = doc.validate()
    if not ok:  # pragma: no cover - a bug here, not bad input
        raise RuntimeError(f"MaterialX document does not validate: {msg}")
    return doc


def write_materialx(
    fit: PBRFit, path: str | os.PathLike[str], files: dict[str, str], name: str = "pocketrefl"
) -> Path:
    """Write :func:`materialx_document` as XML, atomically, to ``path`` (``.mtlx``)."""
    mx = _mx()
    path = Path(path)
    text = mx.writeToXmlString(materialx_document(fit, files, name))
    with atomic_path(path) as tmp:
        Path(tmp).write_text(text)
    return path
