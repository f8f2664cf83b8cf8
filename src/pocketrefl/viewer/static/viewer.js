// pocketrefl viewer: relight a reconstructed SVBRDF in real time (WebGL2, no build step).
//
// The fragment shader evaluates Eq. 3 of method.md per texel,
//   rho = d / pi + s * sum_j w_j b_j(theta_h, theta_d),
// with the chart's normalized lobes b_j tabulated by the server (viewer/data.py) on the
// phi_d = 90 degree slice, theta_h spaced as (i / n)^2 * 90 degrees. The view is the texel grid
// seen from a camera 400 mm above the sample's centre (row 0 = the target's y = 0 edge at the
// top, x_mm to the right), lit by a point light or by 16 directional lights standing for the
// procedural sky. The point light's intensity gives irradiance 1 at the default 300 mm.
"use strict";

const VERT = `#version 300 es
out vec2 vUv;
void main() {
  vec2 p = vec2(float((gl_VertexID << 1) & 2), float(gl_VertexID & 2));
  vUv = vec2(p.x, 1.0 - p.y);  // u = (x + 1) / 2, v = 0 at the top edge
  gl_Position = vec4(p * 2.0 - 1.0, 0.0, 1.0);
}`;

const FRAG = `#version 300 es
precision highp float;
precision highp int;
precision highp sampler2DArray;
uniform sampler2D uDiffuse, uSpecular, uNormal, uExtra, uPbrA, uPbrB, uPbrC;
uniform sampler2DArray uLobeIdx, uLobeW, uLobes;
uniform ivec2 uRes;
uniform vec2 uSize;
uniform int uLayers, uLightMode, uShow, uPbr, uSplit, uLobeCount, uNumLights;
uniform vec3 uLight, uCamera;
uniform float uIntensity, uExposure;
uniform vec4 uEnv[32];
in vec2 vUv;
out vec4 outColor;
const float PI = 3.14159265358979;

// v in the frame whose z is n (pocketrefl.svbrdf._kernels._to_frame)
vec3 toFrame(vec3 n, vec3 v) {
  if (n.z > 1.0 - 1e-7) return v;
  float s = sqrt(n.x * n.x + n.y * n.y);
  vec2 k = vec2(-n.y, n.x) / s;
  float c = n.z, sn = -s;
  float kv = k.x * v.x + k.y * v.y;
  vec3 kx = vec3(k.y * v.z, -k.x * v.z, k.x * v.y - k.y * v.x);
  return vec3(v.x * c + kx.x * sn + k.x * kv * (1.0 - c),
              v.y * c + kx.y * sn + k.y * kv * (1.0 - c),
              v.z * c + kx.z * sn);
}

// sum_j w_j b_j(li, lo) over the texel's chart lobes
float lobeSum(ivec2 t, vec3 li, vec3 lo) {
  vec3 h = normalize(li + lo);
  float th = acos(clamp(h.z, -1.0, 1.0));
  float td = acos(clamp(dot(li, h), -1.0, 1.0));
  vec2 st = vec2(td / (0.5 * PI), sqrt(th / (0.5 * PI)));
  float acc = 0.0;
  for (int l = 0; l < uLayers; ++l) {
    vec4 id = texelFetch(uLobeIdx, ivec3(t, l), 0);
    vec4 w = texelFetch(uLobeW, ivec3(t, l), 0);
    for (int c = 0; c < 4; ++c) {
      if (w[c] > 0.0) acc += w[c] * texture(uLobes, vec3(st, id[c])).r;
    }
  }
  return acc;
}

// glTF 2.0 metallic-roughness BRDF with KHR_materials_specular / ior
// (pocketrefl.export._kernels.gltf_brdf)
vec3 gltf(ivec2 t, vec3 li, vec3 lo) {
  vec4 a = texelFetch(uPbrA, t, 0), b = texelFetch(uPbrB, t, 0), c = texelFetch(uPbrC, t, 0);
  float r = b.a, alpha = r * r, a2 = alpha * alpha;
  vec3 h = normalize(li + lo);
  float nh = h.z, vh = abs(dot(lo, h));
  float m1 = 1.0 - vh, s5 = m1 * m1 * m1 * m1 * m1;
  float tt = nh * nh * (a2 - 1.0) + 1.0;
  float D = a2 / (PI * tt * tt);
  float V = 0.5 / (li.z * sqrt(lo.z * lo.z * (1.0 - a2) + a2) + lo.z * sqrt(li.z * li.z * (1.0 - a2) + a2));
  float dv = D * V, w = c.r;
  float fmax = max(b.r, max(b.g, b.b));
  fmax = fmax + (1.0 - fmax) * s5;
  vec3 fd = b.rgb + (1.0 - b.rgb) * s5;
  vec3 diel = (1.0 - w * fmax) * a.rgb / PI + w * fd * dv;
  vec3 metal = (a.rgb + (1.0 - a.rgb) * s5) * dv;
  return (1.0 - a.a) * diel + a.a * metal;
}

vec3 brdf(ivec2 t, vec3 li, vec3 lo, bool pbr) {
  if (li.z <= 0.0 || lo.z <= 0.0) return vec3(0.0);
  if (pbr) return gltf(t, li, lo);
  vec3 d = texelFetch(uDiffuse, t, 0).rgb, s = texelFetch(uSpecular, t, 0).rgb;
  return d / PI + s * lobeSum(t, li, lo);
}

vec3 hue(float x) {
  return clamp(abs(mod(x * 6.0 + vec3(0.0, 4.0, 2.0), 6.0) - 3.0) - 1.0, 0.0, 1.0);
}

vec3 srgb(vec3 x) {
  x = clamp(x, 0.0, 1.0);
  return mix(12.92 * x, 1.055 * pow(x, vec3(1.0 / 2.4)) - 0.055, step(0.0031308, x));
}

void main() {
  ivec2 t = ivec2(min(floor(vUv * vec2(uRes)), vec2(uRes - 1)));
  float scale = exp2(uExposure);
  vec3 col;
  bool pbr = uPbr == 1 && (uSplit == 0 || vUv.x > 0.5);
  if (uShow == 1) col = texelFetch(uDiffuse, t, 0).rgb * scale;
  else if (uShow == 2) col = texelFetch(uSpecular, t, 0).rgb * scale;
  else if (uShow == 3) col = texelFetch(uNormal, t, 0).rgb * 0.5 + 0.5;
  else if (uShow == 4) col = hue(texelFetch(uExtra, t, 0).g / float(max(uLobeCount, 1)));
  else if (uShow == 5) col = vec3(clamp(texelFetch(uExtra, t, 0).r * 5.0, 0.0, 1.0));
  else {
    vec3 p = vec3((vUv.x - 0.5) * uSize.x, (vUv.y - 0.5) * uSize.y, 0.0);
    vec3 n = normalize(texelFetch(uNormal, t, 0).xyz);
    vec3 lo = toFrame(n, normalize(uCamera - p));
    vec3 rad = vec3(0.0);
    if (uLightMode == 0) {
      vec3 d = uLight - p;
      float r2 = dot(d, d);
      vec3 wi = d / sqrt(r2);
      if (wi.z > 0.0) {
        vec3 li = toFrame(n, wi);
        rad = brdf(t, li, lo, pbr) * max(li.z, 0.0) * uIntensity / r2;
      }
    } else {
      for (int k = 0; k < uNumLights; ++k) {
        vec3 wi = uEnv[2 * k].xyz;
        if (wi.z <= 0.0) continue;
        vec3 li = toFrame(n, wi);
        rad += brdf(t, li, lo, pbr) * max(li.z, 0.0) * uEnv[2 * k + 1].rgb;
      }
    }
    col = rad * scale;
  }
  if (uSplit == 1 && uPbr == 1 && abs(vUv.x - 0.5) * float(uRes.x) < 0.5) col = vec3(1.0);
  outColor = vec4(srgb(col), 1.0);
}`;

const viewer = (() => {
  const params = new URLSearchParams(location.search);
  const canvas = document.getElementById("view");
  const size = parseInt(params.get("size") || "768", 10);
  canvas.width = size;
  canvas.height = size;
  const status = document.getElementById("status");
  const gl = canvas.getContext("webgl2", { preserveDrawingBuffer: true, antialias: false });
  const state = {
    light: [0, 0, 300], lightMode: 0, show: 0, pbr: 0, split: 0, exposure: 0,
    intensity: 9e4, camera: [0, 0, 400], header: null, ready: false, pbrAvailable: false,
  };
  let prog = null;
  const uni = {};

  function compile(type, src) {
    const s = gl.createShader(type);
    gl.shaderSource(s, src);
    gl.compileShader(s);
    if (!gl.getShaderParameter(s, gl.COMPILE_STATUS)) throw new Error(gl.getShaderInfoLog(s));
    return s;
  }

  function program() {
    const p = gl.createProgram();
    gl.attachShader(p, compile(gl.VERTEX_SHADER, VERT));
    gl.attachShader(p, compile(gl.FRAGMENT_SHADER, FRAG));
    gl.linkProgram(p);
    if (!gl.getProgramParameter(p, gl.LINK_STATUS)) throw new Error(gl.getProgramInfoLog(p));
    return p;
  }

  function view(buf, header, key) {
    const a = header.arrays[key];
    const n = a.shape.reduce((x, y) => x * y, 1);
    return { data: new Float32Array(buf, a.offset, n), shape: a.shape };
  }

  function tex2d(unit, arr, internal, format) {
    const t = gl.createTexture();
    gl.activeTexture(gl.TEXTURE0 + unit);
    gl.bindTexture(gl.TEXTURE_2D, t);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MIN_FILTER, gl.NEAREST);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MAG_FILTER, gl.NEAREST);
    const [h, w] = arr.shape;
    gl.pixelStorei(gl.UNPACK_ALIGNMENT, 1);
    gl.texImage2D(gl.TEXTURE_2D, 0, internal, w, h, 0, format, gl.FLOAT, arr.data);
    return t;
  }

  function tex3d(unit, arr, internal, format, filter) {
    const t = gl.createTexture();
    gl.activeTexture(gl.TEXTURE0 + unit);
    gl.bindTexture(gl.TEXTURE_2D_ARRAY, t);
    gl.texParameteri(gl.TEXTURE_2D_ARRAY, gl.TEXTURE_MIN_FILTER, filter);
    gl.texParameteri(gl.TEXTURE_2D_ARRAY, gl.TEXTURE_MAG_FILTER, filter);
    gl.texParameteri(gl.TEXTURE_2D_ARRAY, gl.TEXTURE_WRAP_S, gl.CLAMP_TO_EDGE);
    gl.texParameteri(gl.TEXTURE_2D_ARRAY, gl.TEXTURE_WRAP_T, gl.CLAMP_TO_EDGE);
    const [d, h, w] = arr.shape;
    gl.texImage3D(gl.TEXTURE_2D_ARRAY, 0, internal, w, h, d, 0, format, gl.FLOAT, arr.data);
    return t;
  }

  const UNITS = { uDiffuse: 0, uSpecular: 1, uNormal: 2, uExtra: 3, uLobeIdx: 4, uLobeW: 5,
                  uLobes: 6, uPbrA: 7, uPbrB: 8, uPbrC: 9 };

  function draw() {
    if (!state.ready) return;
    const h = state.header;
    gl.viewport(0, 0, canvas.width, canvas.height);
    gl.useProgram(prog);
    gl.uniform2i(uni.uRes, h.resolution[0], h.resolution[1]);
    gl.uniform2f(uni.uSize, h.size_mm[0], h.size_mm[1]);
    gl.uniform1i(uni.uLayers, h.layers);
    gl.uniform1i(uni.uLobeCount, h.lobe_names.length);
    gl.uniform1i(uni.uLightMode, state.lightMode);
    gl.uniform1i(uni.uShow, state.show);
    gl.uniform1i(uni.uPbr, state.pbr && state.pbrAvailable ? 1 : 0);
    gl.uniform1i(uni.uSplit, state.split);
    gl.uniform3fv(uni.uLight, state.light);
    gl.uniform3fv(uni.uCamera, state.camera);
    gl.uniform1f(uni.uIntensity, state.intensity);
    gl.uniform1f(uni.uExposure, state.exposure);
    gl.drawArrays(gl.TRIANGLES, 0, 3);
  }

  function setLight(x, y, z) {
    state.light = [x, y, z === undefined ? state.light[2] : z];
    draw();
  }

  // the light follows the pointer: canvas position -> target millimetres (row 0 = y_mm 0)
  function pointer(ev) {
    if (!state.ready || !(ev.buttons & 1)) return;
    const r = canvas.getBoundingClientRect();
    const u = (ev.clientX - r.left) / r.width, v = (ev.clientY - r.top) / r.height;
    const [W, H] = state.header.size_mm;
    setLight((u - 0.5) * W, (v - 0.5) * H);
  }

  // mean time per frame (ms) over n frames drawn in a requestAnimationFrame loop, each
  // finished (a one-pixel readPixels waits for the GPU) before the next
  function measure(n) {
    return new Promise((resolve) => {
      const px = new Uint8Array(4);
      let i = 0, t0 = 0;
      function frame() {
        state.light[0] = Math.sin(i * 0.1) * 20;
        draw();
        gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, px);
        if (i === 0) t0 = performance.now();
        if (i++ < n) requestAnimationFrame(frame);
        else resolve((performance.now() - t0) / n);
      }
      requestAnimationFrame(frame);
    });
  }

  async function loadPbr() {
    const box = document.getElementById("pbr-box");
    const note = document.getElementById("pbr-status");
    const header = await (await fetch("pbr.json")).json();
    if (!header.available) {
      note.textContent = "not available (pocketrefl.export is missing)";
      return false;
    }
    const buf = await (await fetch("pbr.bin")).arrayBuffer();
    tex2d(UNITS.uPbrA, view(buf, header, "pbr_a"), gl.RGBA32F, gl.RGBA);
    tex2d(UNITS.uPbrB, view(buf, header, "pbr_b"), gl.RGBA32F, gl.RGBA);
    tex2d(UNITS.uPbrC, view(buf, header, "pbr_c"), gl.RGBA32F, gl.RGBA);
    const e = header.summary.fit_error_mean;
    note.textContent = `glTF fit, mean error ${(100 * e).toFixed(1)} %`;
    box.disabled = false;
    state.pbrAvailable = true;
    return true;
  }

  async function init() {
    if (!gl) throw new Error("WebGL2 is not available in this browser");
    prog = program();
    for (const name of ["uRes", "uSize", "uLayers", "uLightMode", "uShow", "uPbr", "uSplit",
      "uLobeCount", "uNumLights", "uLight", "uCamera", "uIntensity", "uExposure", "uEnv",
      ...Object.keys(UNITS)]) uni[name] = gl.getUniformLocation(prog, name);
    const header = await (await fetch("data.json")).json();
    const buf = await (await fetch("data.bin")).arrayBuffer();
    state.header = header;
    document.getElementById("title").textContent = `pocketrefl viewer: ${header.name}`;
    tex2d(UNITS.uDiffuse, view(buf, header, "diffuse"), gl.RGBA32F, gl.RGBA);
    tex2d(UNITS.uSpecular, view(buf, header, "specular"), gl.RGBA32F, gl.RGBA);
    tex2d(UNITS.uNormal, view(buf, header, "normal"), gl.RGBA32F, gl.RGBA);
    tex2d(UNITS.uExtra, view(buf, header, "extra"), gl.RGBA32F, gl.RGBA);
    tex3d(UNITS.uLobeIdx, view(buf, header, "lobe_index"), gl.RGBA32F, gl.RGBA, gl.NEAREST);
    tex3d(UNITS.uLobeW, view(buf, header, "lobe_weight"), gl.RGBA32F, gl.RGBA, gl.NEAREST);
    tex3d(UNITS.uLobes, view(buf, header, "lobes"), gl.R16F, gl.RED, gl.LINEAR);
    // placeholders until the PBR fit arrives (every sampler needs a complete texture)
    const one = { data: new Float32Array(4), shape: [1, 1] };
    for (const u of ["uPbrA", "uPbrB", "uPbrC"]) tex2d(UNITS[u], one, gl.RGBA32F, gl.RGBA);
    gl.useProgram(prog);
    for (const [name, unit] of Object.entries(UNITS)) gl.uniform1i(uni[name], unit);
    const env = view(buf, header, "env");
    const nl = Math.min(env.shape[0], 16);
    const packed = new Float32Array(4 * 2 * 16);
    for (let k = 0; k < nl; ++k) {
      for (let c = 0; c < 3; ++c) {
        packed[8 * k + c] = env.data[6 * k + c];
        packed[8 * k + 4 + c] = env.data[6 * k + 3 + c];
      }
    }
    gl.uniform4fv(uni.uEnv, packed);
    gl.uniform1i(uni.uNumLights, nl);
    state.ready = true;
    draw();
    status.textContent = `${header.resolution[0]} x ${header.resolution[1]} texels, ` +
      `k = ${header.k}, ${header.lobe_names.length} chart lobes`;
    bindUi();
    await loadPbr().catch((e) => {
      document.getElementById("pbr-status").textContent = `PBR fit failed: ${e.message}`;
    });
  }

  function bindUi() {
    canvas.addEventListener("pointerdown", (e) => { canvas.setPointerCapture(e.pointerId); pointer(e); });
    canvas.addEventListener("pointermove", pointer);
    for (const el of document.querySelectorAll("input[name=light]"))
      el.addEventListener("change", () => { state.lightMode = +el.value; draw(); });
    for (const el of document.querySelectorAll("input[name=show]"))
      el.addEventListener("change", () => { state.show = +el.value; draw(); });
    const height = document.getElementById("height");
    height.addEventListener("input", () => setLight(state.light[0], state.light[1], +height.value));
    const exposure = document.getElementById("exposure");
    exposure.addEventListener("input", () => { state.exposure = +exposure.value; draw(); });
    document.getElementById("pbr").addEventListener("change", (e) => {
      state.pbr = e.target.checked ? 1 : 0; draw();
    });
    document.getElementById("split").addEventListener("change", (e) => {
      state.split = e.target.checked ? 1 : 0; draw();
    });
  }

  const ready = init().catch((e) => {
    status.textContent = `error: ${e.message}`;
    console.error(e);
    throw e;
  });
  return { state, draw, setLight, measure, ready };
})();
window.viewer = viewer;
