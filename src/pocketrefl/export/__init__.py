"""Use the result: standard PBR parameters fitted to the SVBRDF, glTF, MaterialX, textures."""

from .pbr import PBRFit, fit_pbr, gltf_brdf

__all__ = ["PBRFit", "fit_pbr", "gltf_brdf"]
