// Drawing a posed mesh: WebGL2 for both modes (texture: the header's
// keyframe warped per triangle; cartoon: crates/receiver's region colours,
// shading and irises), canvas 2D (cartoon only) where WebGL2 is missing.

import { Region } from './model.js';
import { STOCK } from './palette.js';
const IRIS = [84, 120, 160];
const PUPIL = [18, 18, 24];
const CAVITY = 60;

// Software GL (SwiftShader) runs every branch of a shader on every pixel,
// so each job has its own tiny program: the keyframe warp, flat vertex
// colours (the cartoon's shading and the background gradient are linear,
// so per-vertex colours are exact), and the irises, drawn only on the eyes.
const VS = `#version 300 es
in vec2 a_pos; in vec2 a_uv; in vec3 a_colour; in float a_cavity;
uniform vec2 u_size;
out vec2 v_uv; out vec2 v_pix; out vec3 v_colour; out float v_cavity;
void main() {
  vec2 c = (a_pos + 0.5) / u_size * 2.0 - 1.0;
  gl_Position = vec4(c.x, -c.y, 0.0, 1.0);
  v_uv = a_uv; v_pix = a_pos; v_colour = a_colour; v_cavity = a_cavity;
}`;
const HEAD = `#version 300 es
precision mediump float;
in vec2 v_uv; in vec2 v_pix; in vec3 v_colour; in float v_cavity;
out vec4 o;
`;
// `swizzle` is .rgb, or .rrr for a grey keyframe kept as a one-channel
// texture (a quarter of the bytes to fetch: 1.6× faster with software GL).
const fsTexture = (swizzle) => `${HEAD}uniform sampler2D u_tex;
void main() {
  // Outside an old stream's crop the clamped edge repeats (never the cartoon).
  vec3 c = texture(u_tex, v_uv).${swizzle};
  o = vec4(mix(c, vec3(${CAVITY}.0 / 255.0), v_cavity), 1.0);
}`;

/** Whether an image is grey (r = g = b on a sparse sample of its pixels). */
function isGrey(bitmap) {
  if (typeof OffscreenCanvas === 'undefined') return false;
  const c = new OffscreenCanvas(bitmap.width, bitmap.height).getContext('2d', { willReadFrequently: true });
  c.drawImage(bitmap, 0, 0);
  const d = c.getImageData(0, 0, bitmap.width, bitmap.height).data;
  for (let i = 0; i < d.length; i += 4 * 97) if (d[i] !== d[i + 1] || d[i] !== d[i + 2]) return false;
  return true;
}
const FS_COLOUR = `${HEAD}void main() { o = vec4(v_colour, 1.0); }`;
const FS_EYE = `${HEAD}uniform vec3 u_iris[2];
void main() {
  vec3 i = distance(u_iris[0].xy, v_pix) < distance(u_iris[1].xy, v_pix) ? u_iris[0] : u_iris[1];
  float d = distance(i.xy, v_pix);
  vec3 c = mix(v_colour, vec3(${IRIS.join(',')}) / 255.0, clamp(i.z - d + 0.5, 0.0, 1.0));
  o = vec4(mix(c, vec3(${PUPIL.join(',')}) / 255.0, clamp(i.z * 0.42 - d + 0.5, 0.0, 1.0)), 1.0);
}`;

function compile(gl, type, src) {
  const s = gl.createShader(type);
  gl.shaderSource(s, src);
  gl.compileShader(s);
  if (!gl.getShaderParameter(s, gl.COMPILE_STATUS)) throw new Error(gl.getShaderInfoLog(s));
  return s;
}

const ATTRS = ['a_pos', 'a_uv', 'a_colour', 'a_cavity'];

function program(gl, fs) {
  const p = gl.createProgram();
  gl.attachShader(p, compile(gl, gl.VERTEX_SHADER, VS));
  gl.attachShader(p, compile(gl, gl.FRAGMENT_SHADER, fs));
  ATTRS.forEach((a, k) => gl.bindAttribLocation(p, k, a));
  gl.linkProgram(p);
  if (!gl.getProgramParameter(p, gl.LINK_STATUS)) throw new Error(gl.getProgramInfoLog(p));
  return p;
}

/** WebGL2 renderer of one model into one canvas. */
export class GlRenderer {
  constructor(canvas, model) {
    // No MSAA: in texture mode the mesh tiles the whole frame (no silhouette
    // to alias), and with software GL multisampling doubles the draw time.
    const gl = canvas.getContext('webgl2', { antialias: false });
    if (!gl) throw new Error('no WebGL2');
    this.gl = gl;
    this.model = model;
    this.progs = {
      texture: program(gl, fsTexture('rgb')), grey: program(gl, fsTexture('rrr')),
      colour: program(gl, FS_COLOUR), eye: program(gl, FS_EYE),
    };
    // Eye whites last, so the cartoon draws them with the iris program.
    const order = model.triangles.map((_, k) => k);
    order.sort((a, b) => (model.regions[a] === Region.EyeWhite) - (model.regions[b] === Region.EyeWhite));
    this.order = order.map((k) => model.triangles[k]);
    this.eyeStart = order.findIndex((k) => model.regions[k] === Region.EyeWhite);
    if (this.eyeStart < 0) this.eyeStart = order.length;
    const nv = order.length * 3;
    this.pos = new Float32Array(nv * 2);
    const uv = new Float32Array(nv * 2);
    const cavity = new Float32Array(nv);
    const nm = model.neutralMesh.vertices;
    this.slots = order;
    order.forEach((k, slot) => {
      const r = model.regions[k];
      for (let c = 0; c < 3; c++) {
        const v = model.triangles[k][c];
        const o = slot * 3 + c;
        uv[o * 2] = (nm[v][0] + 0.5) / model.width;
        uv[o * 2 + 1] = (nm[v][1] + 0.5) / model.height;
        cavity[o] = r === Region.MouthInside ? 1 : 0;
      }
    });
    const colour = this.vertexColours(STOCK);
    this.vao = gl.createVertexArray();
    gl.bindVertexArray(this.vao);
    const attr = (loc, data, size, usage) => {
      const b = gl.createBuffer();
      gl.bindBuffer(gl.ARRAY_BUFFER, b);
      gl.bufferData(gl.ARRAY_BUFFER, data, usage);
      gl.enableVertexAttribArray(loc);
      gl.vertexAttribPointer(loc, size, gl.FLOAT, false, 0, 0);
      return b;
    };
    this.posBuf = attr(0, this.pos, 2, gl.DYNAMIC_DRAW);
    this.neutralPos = this.order.flatMap((t) => t.map((v) => nm[v]));
    this.uvBuf = attr(1, uv, 2, gl.STATIC_DRAW);
    this.colourBuf = attr(2, colour, 3, gl.STATIC_DRAW);
    attr(3, cavity, 1, gl.STATIC_DRAW);
    for (const p of Object.values(this.progs)) {
      gl.useProgram(p);
      gl.uniform2f(gl.getUniformLocation(p, 'u_size'), model.width, model.height);
    }
    this.uIris = gl.getUniformLocation(this.progs.eye, 'u_iris');
    this.tex = null;
    // Appearance patches (bank.js): their own positions and sample-grid
    // coordinates; no colour or cavity (attributes off read 0).
    this.patchVao = gl.createVertexArray();
    gl.bindVertexArray(this.patchVao);
    this.patchPosBuf = attr(0, new Float32Array(0), 2, gl.DYNAMIC_DRAW);
    this.patchUvBuf = attr(1, new Float32Array(0), 2, gl.DYNAMIC_DRAW);
    gl.bindVertexArray(null);
    /** Patch textures by bank entry id (a slot's new patch is a new entry). */
    this.patchTex = new Map();
  }

  /** The grey texture of a bank entry, uploaded once. */
  patchTexture(entry) {
    let t = this.patchTex.get(entry.id);
    if (t) return t;
    const gl = this.gl;
    t = gl.createTexture();
    gl.bindTexture(gl.TEXTURE_2D, t);
    // Rows of any width: a patch is rarely a multiple of 4 samples wide.
    gl.pixelStorei(gl.UNPACK_ALIGNMENT, 1);
    gl.texImage2D(gl.TEXTURE_2D, 0, gl.R8, entry.patch.size[0], entry.patch.size[1], 0, gl.RED, gl.UNSIGNED_BYTE, entry.pixels);
    gl.pixelStorei(gl.UNPACK_ALIGNMENT, 4);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MIN_FILTER, gl.LINEAR);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MAG_FILTER, gl.LINEAR);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_WRAP_S, gl.CLAMP_TO_EDGE);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_WRAP_T, gl.CLAMP_TO_EDGE);
    // Entries no longer in a bank are not drawn again: keep the texture count bounded.
    if (this.patchTex.size >= 64) {
      const [oldest, tex] = this.patchTex.entries().next().value;
      gl.deleteTexture(tex);
      this.patchTex.delete(oldest);
    }
    this.patchTex.set(entry.id, t);
    return t;
  }

  /**
   * Draws `overlays` (Bank.overlays) over the textured mesh: each region's
   * triangles again, sampling the patch where the mesh at the patch's state
   * put each vertex (crates/receiver's `textured_with`, bilinear and clamped).
   */
  drawPatches(mesh, overlays) {
    const gl = this.gl;
    const v = mesh.vertices;
    gl.useProgram(this.progs.grey);
    gl.bindVertexArray(this.patchVao);
    for (const { entry, triangles } of overlays) {
      const { coords, patch } = entry;
      const [w, h] = patch.size;
      const pos = [];
      const uv = [];
      this.model.triangles.forEach((t, k) => {
        if (!triangles[k]) return;
        for (const i of t) {
          pos.push(v[i][0], v[i][1]);
          uv.push((coords[i][0] + 0.5) / w, (coords[i][1] + 0.5) / h);
        }
      });
      if (!pos.length) continue;
      gl.bindBuffer(gl.ARRAY_BUFFER, this.patchPosBuf);
      gl.bufferData(gl.ARRAY_BUFFER, new Float32Array(pos), gl.DYNAMIC_DRAW);
      gl.bindBuffer(gl.ARRAY_BUFFER, this.patchUvBuf);
      gl.bufferData(gl.ARRAY_BUFFER, new Float32Array(uv), gl.DYNAMIC_DRAW);
      gl.bindTexture(gl.TEXTURE_2D, this.patchTexture(entry));
      gl.drawArrays(gl.TRIANGLES, 0, pos.length / 2);
    }
  }

  /** Per-vertex cartoon colours for region colours `palette` (Region order). */
  vertexColours(palette) {
    const model = this.model;
    const nm = model.neutralMesh.vertices;
    const colour = new Float32Array(this.slots.length * 9);
    this.slots.forEach((k, slot) => {
      const r = model.regions[k];
      const base = palette[r];
      for (let c = 0; c < 3; c++) {
        const v = model.triangles[k][c];
        const o = slot * 3 + c;
        let rgb;
        if (r === Region.Background) {
          const t = Math.min(Math.max(nm[v][1] / model.height, 0), 1);
          rgb = base.map((x, i) => x + ([24, 28, 38][i] - x) * t);
        } else if (r === Region.EyeWhite) rgb = base;
        else rgb = base.map((x) => x * Math.min(Math.max(model.shade[v], 0), 1));
        for (let i = 0; i < 3; i++) colour[o * 3 + i] = rgb[i] / 255;
      }
    });
    return colour;
  }

  /** The cartoon's region colours (Region order), e.g. the keyframe's tones. */
  setPalette(palette) {
    const gl = this.gl;
    gl.bindBuffer(gl.ARRAY_BUFFER, this.colourBuf);
    gl.bufferData(gl.ARRAY_BUFFER, this.vertexColours(palette), gl.STATIC_DRAW);
  }

  /**
   * Uses a decoded keyframe (ImageBitmap) for texture mode, covering the
   * frame rectangle `rect` = [x, y, w, h] (null: the whole frame).
   */
  setKeyframe(bitmap, rect = null) {
    const gl = this.gl;
    const [x, y, w, h] = rect && rect[2] > 0 && rect[3] > 0 ? rect : [0, 0, this.model.width, this.model.height];
    const uv = new Float32Array(this.neutralPos.length * 2);
    this.neutralPos.forEach((p, i) => {
      uv[i * 2] = (p[0] + 0.5 - x) / w;
      uv[i * 2 + 1] = (p[1] + 0.5 - y) / h;
    });
    gl.bindBuffer(gl.ARRAY_BUFFER, this.uvBuf);
    gl.bufferData(gl.ARRAY_BUFFER, uv, gl.STATIC_DRAW);
    this.tex = gl.createTexture();
    gl.bindTexture(gl.TEXTURE_2D, this.tex);
    this.grey = isGrey(bitmap);
    if (this.grey) gl.texImage2D(gl.TEXTURE_2D, 0, gl.R8, gl.RED, gl.UNSIGNED_BYTE, bitmap);
    else gl.texImage2D(gl.TEXTURE_2D, 0, gl.RGBA, gl.RGBA, gl.UNSIGNED_BYTE, bitmap);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MIN_FILTER, gl.LINEAR);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MAG_FILTER, gl.LINEAR);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_WRAP_S, gl.CLAMP_TO_EDGE);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_WRAP_T, gl.CLAMP_TO_EDGE);
  }

  get canTexture() {
    return !!this.tex;
  }

  /** Waits for the GPU (a 1-pixel read): for benchmarks only. */
  finish() {
    const gl = this.gl;
    gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, this.px ??= new Uint8Array(4));
  }

  /** Draws `mesh`; in texture mode with `overlays` (Bank.overlays) over it. */
  draw(mesh, textured, overlays = []) {
    const gl = this.gl;
    const v = mesh.vertices;
    const tris = this.order;
    const pos = this.pos;
    for (let k = 0, o = 0; k < tris.length; k++) {
      const t = tris[k];
      for (let c = 0; c < 3; c++, o += 2) {
        pos[o] = v[t[c]][0];
        pos[o + 1] = v[t[c]][1];
      }
    }
    gl.viewport(0, 0, gl.drawingBufferWidth, gl.drawingBufferHeight);
    gl.bindVertexArray(this.vao);
    gl.bindBuffer(gl.ARRAY_BUFFER, this.posBuf);
    gl.bufferSubData(gl.ARRAY_BUFFER, 0, pos);
    const n = tris.length * 3;
    if (textured && this.tex) {
      gl.useProgram(this.grey ? this.progs.grey : this.progs.texture);
      gl.bindTexture(gl.TEXTURE_2D, this.tex);
      gl.drawArrays(gl.TRIANGLES, 0, n);
      if (overlays.length) this.drawPatches(mesh, overlays);
      return;
    }
    gl.useProgram(this.progs.colour);
    gl.drawArrays(gl.TRIANGLES, 0, this.eyeStart * 3);
    gl.useProgram(this.progs.eye);
    const ir = mesh.irises;
    gl.uniform3fv(this.uIris, [ir[0].centre[0], ir[0].centre[1], ir[0].radius, ir[1].centre[0], ir[1].centre[1], ir[1].radius]);
    gl.drawArrays(gl.TRIANGLES, this.eyeStart * 3, n - this.eyeStart * 3);
  }
}

/** Canvas 2D fallback: the cartoon with flat-shaded triangles. */
export class CanvasRenderer {
  constructor(canvas, model) {
    this.ctx = canvas.getContext('2d');
    this.model = model;
  }

  get canTexture() {
    return false;
  }

  setKeyframe() {}

  /** The cartoon's region colours (Region order). */
  setPalette(palette) {
    this.palette = palette;
  }

  finish() {}

  draw(mesh) {
    const { ctx, model } = this;
    // Model pixels to the canvas's device pixels.
    ctx.setTransform(ctx.canvas.width / model.width, 0, 0, ctx.canvas.height / model.height, 0, 0);
    const v = mesh.vertices;
    model.triangles.forEach((t, k) => {
      const r = model.regions[k];
      const s = r === Region.Background || r === Region.EyeWhite ? 1 : (model.shade[t[0]] + model.shade[t[1]] + model.shade[t[2]]) / 3;
      const c = (this.palette ?? STOCK)[r].map((x) => Math.round(x * s));
      ctx.fillStyle = `rgb(${c.join(',')})`;
      ctx.strokeStyle = ctx.fillStyle;
      ctx.beginPath();
      ctx.moveTo(v[t[0]][0] + 0.5, v[t[0]][1] + 0.5);
      ctx.lineTo(v[t[1]][0] + 0.5, v[t[1]][1] + 0.5);
      ctx.lineTo(v[t[2]][0] + 0.5, v[t[2]][1] + 0.5);
      ctx.closePath();
      ctx.fill();
      ctx.stroke();
    });
    for (const i of mesh.irises) {
      ctx.fillStyle = `rgb(${IRIS.join(',')})`;
      ctx.beginPath();
      ctx.arc(i.centre[0] + 0.5, i.centre[1] + 0.5, i.radius, 0, 2 * Math.PI);
      ctx.fill();
    }
  }
}
