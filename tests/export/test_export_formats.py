"""glTF (.glb), MaterialX and texture-set export of a PBR fit (pocketrefl.export)."""

from __future__ import annotations

import json
import os
import shutil
import struct
import subprocess
from pathlib import Path

import cv2
import numpy as np
import pytest
from click.testing import CliRunner
from export_fixtures import random_svbrdf

from pocketrefl import InputError
from pocketrefl.cli import main
from pocketrefl.export import bundle, fit_pbr
from pocketrefl.export.bundle import export
from pocketrefl.svbrdf import save
from pocketrefl.svbrdf.images import read_exr

ROOT = Path(__file__).resolve().parents[2]
VALIDATOR = ROOT / "build" / "gltf-validator"
VALIDATOR_VERSION = "2.0.0-dev.3.10"
# half a code step through the sRGB decoding, whose largest slope (at 1) is 2.4 / 1.055
SRGB_STEP = 0.5 * 2.4 / 1.055 + 1e-6


def _srgb_decode(code, top):
    c = np.asarray(code, float) / top
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


@pytest.fixture(scope="module")
def fit():
    return fit_pbr(random_svbrdf(ry=3, rx=5, seed=11, normal=True))


@pytest.fixture(scope="module")
def flat_fit():
    return fit_pbr(random_svbrdf(ry=2, rx=2, seed=12))


def _read_png(path_or_bytes):
    data = path_or_bytes if isinstance(path_or_bytes, bytes) else Path(path_or_bytes).read_bytes()
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGRA2RGBA if img.shape[2] == 4 else cv2.COLOR_BGR2RGB)
    return img


# --- glTF -------------------------------------------------------------------------------------


def _parse_glb(data: bytes):
    magic, version, length = struct.unpack_from("<4sII", data, 0)
    assert (magic, version, length) == (b"glTF", 2, len(data))
    jlen, jtype = struct.unpack_from("<I4s", data, 12)
    assert jtype == b"JSON" and jlen % 4 == 0
    doc = json.loads(data[20 : 20 + jlen])
    blen, btype = struct.unpack_from("<I4s", data, 20 + jlen)
    assert btype == b"BIN\0" and blen % 4 == 0 and 28 + jlen + blen == len(data)
    return doc, data[28 + jlen : 28 + jlen + blen]


def _view(doc, binary, i):
    v = doc["bufferViews"][i]
    return binary[v.get("byteOffset", 0) : v.get("byteOffset", 0) + v["byteLength"]]


def _accessor(doc, binary, key):
    prim = doc["meshes"][0]["primitives"][0]
    acc = doc["accessors"][prim["attributes"][key]]
    n = {"VEC2": 2, "VEC3": 3, "VEC4": 4}[acc["type"]]
    return np.frombuffer(_view(doc, binary, acc["bufferView"]), np.float32).reshape(-1, n)


@pytest.fixture(scope="module")
def glb(fit, tmp_path_factory):
    out = export(random_svbrdf(seed=11), "gltf", tmp_path_factory.mktemp("g") / "o", fit=fit,
                 name="sample")  # fmt: skip
    return out / "sample.glb"


def test_glb_container_and_material(glb, fit):
    doc, binary = _parse_glb(glb.read_bytes())
    assert doc["asset"]["version"] == "2.0"
    assert set(doc["extensionsUsed"]) == {"KHR_materials_specular", "KHR_materials_ior"}
    mat = doc["materials"][0]
    assert mat["extensions"]["KHR_materials_ior"]["ior"] == pytest.approx(fit.ior)
    tex = doc["textures"]

    def image(info):
        return _read_png(
            _view(doc, binary, doc["images"][tex[info["index"]]["source"]]["bufferView"])
        )

    pbr = mat["pbrMetallicRoughness"]
    mr = image(pbr["metallicRoughnessTexture"])  # glTF: G = roughness, B = metallic, linear
    np.testing.assert_array_equal(mr[..., 1], np.round(fit.roughness * 255))
    np.testing.assert_array_equal(mr[..., 2], np.round(fit.metallic * 255))
    base = image(pbr["baseColorTexture"])  # sRGB
    np.testing.assert_allclose(_srgb_decode(base, 255), fit.base_color, atol=SRGB_STEP / 255)
    spec = mat["extensions"]["KHR_materials_specular"]
    np.testing.assert_array_equal(
        image(spec["specularTexture"])[..., 3], np.round(fit.specular * 255)
    )
    col = image(spec["specularColorTexture"])[..., :3]
    np.testing.assert_allclose(_srgb_decode(col, 255), fit.specular_color, atol=SRGB_STEP / 255)
    nrm = image(mat["normalTexture"]) / 255 * 2 - 1  # OpenGL: green = image up = −y_mm
    np.testing.assert_allclose(nrm, fit.normal * [1, -1, 1], atol=6e-3)
    assert mat["extras"]["pocketrefl_fit"]["texels"] == 15


def test_glb_quad_size_and_uv_orientation(glb, fit):
    """The quad is the target's size in metres; a vertex's UV (glTF: origin at the image's
    top-left, i.e. the maps' row 0, y_mm = 0) is its (x_mm / W, y_mm / H), with glTF's
    (x, z) = (X, −Y) of our world frame (conventions.md: x_mm = X + W/2, y_mm = Y + H/2)."""
    doc, binary = _parse_glb(glb.read_bytes())
    pos, uv = _accessor(doc, binary, "POSITION"), _accessor(doc, binary, "TEXCOORD_0")
    w, h = fit.size_mm / 1000
    np.testing.assert_allclose(np.ptp(pos, axis=0), [w, 0, h], rtol=1e-6)
    np.testing.assert_allclose(pos[:, 0], uv[:, 0] * w - w / 2, atol=1e-7)
    np.testing.assert_allclose(-pos[:, 2], uv[:, 1] * h - h / 2, atol=1e-7)
    np.testing.assert_allclose(_accessor(doc, binary, "NORMAL"), np.tile([0, 1, 0], (4, 1)))
    tan = _accessor(doc, binary, "TANGENT")  # +u, and bitangent N × T · w = −z = image up
    np.testing.assert_allclose(tan, np.tile([1, 0, 0, 1], (4, 1)))
    idx_acc = doc["accessors"][doc["meshes"][0]["primitives"][0]["indices"]]
    idx = np.frombuffer(_view(doc, binary, idx_acc["bufferView"]), np.uint16)
    a, b, c = pos[idx[:3]]
    assert np.cross(b - a, c - a)[1] > 0  # counter-clockwise seen from +y: front face up


def _validator_module() -> Path:
    """The npm gltf-validator, installed into the git-ignored build/ folder if need be."""
    module = VALIDATOR / "node_modules" / "gltf-validator"
    if module.exists():
        return module
    if not (shutil.which("node") and shutil.which("npm")):
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail("node/npm missing in CI: .ci/run installs the glTF validator")
        pytest.skip("node/npm not available: the Khronos glTF validator cannot run")
    cmd = ["npm", "install", "--prefix", str(VALIDATOR), "--no-audit", "--no-fund",
           f"gltf-validator@{VALIDATOR_VERSION}"]  # fmt: skip
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    if r.returncode != 0 or not module.exists():
        pytest.fail(f"could not install gltf-validator with npm: {r.stderr[-2000:]}")
    return module


@pytest.mark.parametrize("which", ["normal", "flat"])
def test_khronos_validator_reports_no_errors_or_warnings(glb, flat_fit, tmp_path, which):
    module = _validator_module()
    path = glb if which == "normal" else export(
        random_svbrdf(seed=12), "gltf", tmp_path / "o", fit=flat_fit, name="flat"
    ) / "flat.glb"  # fmt: skip
    r = subprocess.run(
        ["node", str(Path(__file__).with_name("validate_gltf.js")), str(path)],
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "NODE_PATH": str(module.parent)},
    )
    assert r.returncode == 0, r.stderr
    report = json.loads(r.stdout)
    issues = report["issues"]
    assert issues["numErrors"] == 0 and issues["numWarnings"] == 0, issues["messages"]
    assert report["info"]["materialCount"] == 1 and report["info"]["totalTriangleCount"] == 2
    assert {"KHR_materials_specular", "KHR_materials_ior"} <= set(report["info"]["extensionsUsed"])


# --- MaterialX --------------------------------------------------------------------------------


def test_materialx_document_validates_against_the_standard_libraries(fit, tmp_path):
    mx = pytest.importorskip("MaterialX")
    out = export(random_svbrdf(seed=11), "materialx", tmp_path / "m", fit=fit, name="sample")
    doc = mx.createDocument()
    mx.readFromXmlFile(doc, str(out / "sample.mtlx"))
    lib = mx.createDocument()
    mx.loadLibraries(mx.getDefaultDataLibraryFolders(), mx.getDefaultDataSearchPath(), lib)
    doc.setDataLibrary(lib)
    ok, msg = doc.validate()
    assert ok, msg
    assert doc.getColorSpace() == "lin_rec709"
    for node in doc.getNodes():
        assert node.getNodeDef() is not None, node.getName()  # every node is a known one
    shaders = {n.getCategory() for n in doc.getNodes() if n.getType() == "surfaceshader"}
    assert shaders == {"gltf_pbr", "open_pbr_surface", "standard_surface"}
    assert len(doc.getMaterialNodes()) == 3
    for img in doc.getNodes("image"):
        f = img.getInput("file")
        assert (out / f.getValueString()).exists()
        want = "srgb_texture" if img.getType() == "color3" else ""
        assert f.getColorSpace() == want, img.getName()
    gl = doc.getNode("SR_sample_gltf_pbr")
    assert gl.getInputValue("ior") == pytest.approx(fit.ior, rel=1e-5)
    assert gl.getInput("normal").getConnectedNode().getCategory() == "normalmap"


# --- texture set ------------------------------------------------------------------------------


@pytest.mark.parametrize("bits", [8, 16])
def test_texture_set_names_and_encodings(fit, tmp_path, bits):
    out = export(random_svbrdf(seed=11), "textures", tmp_path / "t", fit=fit, name="sample",
                 bits=bits)  # fmt: skip
    top = 255 if bits == 8 else 65535
    names = {p.name for p in out.iterdir()}
    for suffix in ("BaseColor", "Metallic", "Roughness", "ORM", "Specular", "SpecularColor",
                   "Normal"):  # fmt: skip
        assert {f"sample_{suffix}.png", f"sample_{suffix}.exr"} <= names
    assert {"sample_FitError.exr", "pbr_fit.json", "fit_error.png"} <= names
    tol = SRGB_STEP / top
    for suffix, values, srgb in (
        ("BaseColor", fit.base_color, True),
        ("SpecularColor", fit.specular_color, True),
        ("Metallic", fit.metallic, False),
        ("Roughness", fit.roughness, False),
        ("Specular", fit.specular, False),
    ):
        img = _read_png(out / f"sample_{suffix}.png")
        assert img.dtype == (np.uint8 if bits == 8 else np.uint16)
        dec = _srgb_decode(img, top) if srgb else img / top
        np.testing.assert_allclose(dec, values, atol=tol if srgb else 0.5 / top + 1e-9)
        np.testing.assert_array_equal(read_exr(out / f"sample_{suffix}.exr"), values)
    orm = _read_png(out / "sample_ORM.png") / top
    np.testing.assert_allclose(orm[..., 0], 1.0)
    np.testing.assert_allclose(orm[..., 1:], np.dstack([fit.roughness, fit.metallic]),
                               atol=0.5 / top)  # fmt: skip
    nrm = _read_png(out / "sample_Normal.png") / top * 2 - 1
    np.testing.assert_allclose(nrm, fit.normal * [1, -1, 1], atol=1.0 / top + 1e-6)
    np.testing.assert_array_equal(read_exr(out / "sample_FitError.exr"), fit.fit_error)
    doc = json.loads((out / "pbr_fit.json").read_text())
    assert doc["format"] == "pocketrefl-pbr/1" and doc["ior"] == pytest.approx(fit.ior)
    assert doc["files"]["textures"]["BaseColor"]["colorspace"] == "srgb"
    assert doc["files"]["textures"]["Roughness"]["colorspace"] == "linear"


def test_no_normal_map_without_one(flat_fit, tmp_path):
    out = export(random_svbrdf(seed=12), "textures", tmp_path / "t", fit=flat_fit, name="f")
    assert not (out / "f_Normal.png").exists()


# --- the run: atomic output, CLI --------------------------------------------------------------


def test_failed_export_leaves_nothing(fit, tmp_path, monkeypatch):
    target = tmp_path / "o"
    export(random_svbrdf(seed=11), "gltf", target, fit=fit, name="first")

    def boom(*a, **k):
        raise RuntimeError("disk full")

    monkeypatch.setattr(bundle, "write_glb", boom)
    with pytest.raises(RuntimeError):
        export(random_svbrdf(seed=11), "gltf", target, fit=fit, name="second")
    assert (target / "first.glb").exists()  # the previous result is intact
    assert [p.name for p in tmp_path.iterdir()] == ["o"]  # no partial folder left behind


def test_cli_export(tmp_path):
    sv = random_svbrdf(ry=2, rx=3, seed=13)
    save(sv, tmp_path / "my sample")
    runner = CliRunner()
    r = runner.invoke(main, ["export", str(tmp_path / "my sample"), "--to", "gltf", "-o",
                             str(tmp_path / "o"), "--no-progress"])  # fmt: skip
    assert r.exit_code == 0, r.output
    assert (tmp_path / "o" / "my_sample.glb").exists()
    assert "PBR fit error" in r.output
    r = runner.invoke(main, ["export", str(tmp_path / "nope"), "--to", "gltf", "-o",
                             str(tmp_path / "o2")])  # fmt: skip
    assert r.exit_code == 2 and "svbrdf.json" in r.output and "Traceback" not in r.output
    r = runner.invoke(main, ["export", str(tmp_path / "my sample"), "--to", "obj", "-o", "x"])
    assert r.exit_code == 2


def test_bad_arguments(fit, tmp_path):
    with pytest.raises(InputError, match="export target"):
        export(random_svbrdf(seed=11), "usd", tmp_path / "o", fit=fit)
    with pytest.raises(InputError, match="bits"):
        export(random_svbrdf(seed=11), "textures", tmp_path / "o", fit=fit, bits=12)
