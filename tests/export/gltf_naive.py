"""The glTF 2.0 BRDF written as the spec writes it (Appendix B, KHR_materials_specular/ior).

Slow, obviously-correct numpy reference for ``pocketrefl.export._kernels.gltf_brdf``::

    material = mix(dielectric_brdf, metal_brdf, metallic)
    metal_brdf = conductor_fresnel(f0 = baseColor, bsdf = specular_brdf(α = roughness²))
    dielectric_brdf = fresnel_mix(f0_color = specularColor, ior, weight = specular,
                                  base = diffuse_brdf(baseColor), layer = specular_brdf(α))
"""

from __future__ import annotations

import numpy as np


def specular_brdf(alpha, n_l, n_v, n_h):
    """V · D: Trowbridge-Reitz D and the height-correlated Smith visibility V."""
    a2 = alpha * alpha
    d = a2 / (np.pi * (n_h**2 * (a2 - 1) + 1) ** 2)
    v = 0.5 / (n_l * np.sqrt(n_v**2 * (1 - a2) + a2) + n_v * np.sqrt(n_l**2 * (1 - a2) + a2))
    return v * d


def geometry(wi, wo):
    """(n·l, n·v, n·h, |v·h|) of each direction pair, (N, 1) each."""
    wi, wo = np.atleast_2d(wi).astype(float), np.atleast_2d(wo).astype(float)
    h = wi + wo
    h /= np.linalg.norm(h, axis=1, keepdims=True)
    v_h = np.abs(np.sum(wo * h, axis=1, keepdims=True))
    return wi[:, 2:3], wo[:, 2:3], h[:, 2:3], v_h


def gltf_naive(wi, wo, base_color, metallic, roughness, specular, specular_color, ior, geom=None):
    """ρ (N, 3) of one glTF material, 0 below the horizon (``geom``: :func:`geometry`)."""
    n_l, n_v, n_h, v_h = geometry(wi, wo) if geom is None else geom
    layer = specular_brdf(roughness**2, n_l, n_v, n_h)
    base = np.asarray(base_color, float)[None, :]
    s5 = (1 - v_h) ** 5
    # conductor_fresnel
    metal = layer * (base + (1 - base) * s5)
    # fresnel_mix with KHR_materials_specular's weight and f0 colour, KHR_materials_ior's f0
    f0 = np.minimum(((1 - ior) / (1 + ior)) ** 2 * np.asarray(specular_color, float), 1.0)
    fr = f0[None, :] + (1 - f0[None, :]) * s5
    dielectric = (1 - specular * fr.max(axis=1, keepdims=True)) * base / np.pi
    dielectric = dielectric + specular * fr * layer
    rho = (1 - metallic) * dielectric + metallic * metal
    return np.where((n_l > 0) & (n_v > 0), rho, 0.0)
