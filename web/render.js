// Drawing a posed mesh: WebGL2 for both modes (texture: the header's
// keyframe warped per triangle; cartoon: crates/receiver's region colours,
// shading and irises), canvas 2D (cartoon only) where WebGL2 is missing.

import { Region } from './model.js';

// crates/receiver/src/render.rs `region_colour`, in Region order.
const COLOURS = [[52, 60, 78], [238, 190, 160], [226, 172, 142], [178, 70, 82], [198, 88, 98], [72, 18, 28], [246, 244, 238], [86, 58, 40]];
const IRIS = [84, 120, 160];
const PUPIL = [18, 18, 24];
const CAVITY = 60;

const VS = `#version 300 es
in vec2 a_pos; in vec2 a_uv; in float a_region; in float a_shade;
uniform vec2 u_size;
out vec2 v_uv; out vec2 v_pix; flat out int v_region; out float v_shade;
void main() {
  vec2 c = (a_pos + 0.5) / u_size * 2.0 - 1.0;
  gl_Position = vec4(c.x, -c.y, 0.0, 1.0);
  v_uv = a_uv; v_pix = a_pos; v_region = int(a_region); v_shade = a_shade;
}`;

const FS = `#version 300 es
precision highp float;
in vec2 v_uv; in vec2 v_pix; flat in int v_region; in float v_shade;
uniform sampler2D u_tex; uniform int u_textured; uniform vec3 u_iris[2]; uniform vec2 u_size;
uniform vec3 u_colours[8];
out vec4 o;
void main() {
  vec3 base = u_colours[v_region] / 255.0;
  if (u_textured == 1) {
    o = v_region == ${Region.MouthInside} ? vec4(vec3(${CAVITY}.0 / 255.0), 1.0) : vec4(texture(u_tex, v_uv).rgb, 1.0);
    return;
  }
  if (v_region == ${Region.EyeWhite}) {
    vec3 i = distance(u_iris[0].xy, v_pix) < distance(u_iris[1].xy, v_pix) ? u_iris[0] : u_iris[1];
    float d = distance(i.xy, v_pix);
    vec3 c = mix(base, vec3(${IRIS.join(',')}) / 255.0, clamp(i.z - d + 0.5, 0.0, 1.0));
    o = vec4(mix(c, vec3(${PUPIL.join(',')}) / 255.0, clamp(i.z * 0.42 - d + 0.5, 0.0, 1.0)), 1.0);
  } else if (v_region == ${Region.Background}) {
    o = vec4(mix(base, vec3(24.0, 28.0, 38.0) / 255.0, v_pix.y / u_size.y), 1.0);
  } else {
    o = vec4(base * clamp(v_shade, 0.0, 1.0), 1.0);
  }
}`;

function compile(gl, type, src) {
  const s = gl.createShader(type);
  gl.shaderSource(s, src);
  gl.compileShader(s);
  if (!gl.getShaderParameter(s, gl.COMPILE_STATUS)) throw new Error(gl.getShaderInfoLog(s));
  return s;
}

/** WebGL2 renderer of one model into one canvas. */
export class GlRenderer {
  constructor(canvas, model) {
    const gl = canvas.getContext('webgl2', { antialias: true, preserveDrawingBuffer: true });
    if (!gl) throw new Error('no WebGL2');
    this.gl = gl;
    this.model = model;
    const p = gl.createProgram();
    gl.attachShader(p, compile(gl, gl.VERTEX_SHADER, VS));
    gl.attachShader(p, compile(gl, gl.FRAGMENT_SHADER, FS));
    gl.linkProgram(p);
    if (!gl.getProgramParameter(p, gl.LINK_STATUS)) throw new Error(gl.getProgramInfoLog(p));
    this.p = p;
    gl.useProgram(p);
    const tris = model.triangles;
    const nv = tris.length * 3;
    this.pos = new Float32Array(nv * 2);
    const uv = new Float32Array(nv * 2);
    const region = new Float32Array(nv);
    const shade = new Float32Array(nv);
    const nm = model.neutralMesh.vertices;
    tris.forEach((t, k) => {
      for (let c = 0; c < 3; c++) {
        const v = t[c];
        const o = k * 3 + c;
        uv[o * 2] = (nm[v][0] + 0.5) / model.width;
        uv[o * 2 + 1] = (nm[v][1] + 0.5) / model.height;
        region[o] = model.regions[k];
        shade[o] = model.shade[v];
      }
    });
    this.vao = gl.createVertexArray();
    gl.bindVertexArray(this.vao);
    const attr = (name, data, size, usage) => {
      const b = gl.createBuffer();
      gl.bindBuffer(gl.ARRAY_BUFFER, b);
      gl.bufferData(gl.ARRAY_BUFFER, data, usage);
      const loc = gl.getAttribLocation(p, name);
      gl.enableVertexAttribArray(loc);
      gl.vertexAttribPointer(loc, size, gl.FLOAT, false, 0, 0);
      return b;
    };
    this.posBuf = attr('a_pos', this.pos, 2, gl.DYNAMIC_DRAW);
    attr('a_uv', uv, 2, gl.STATIC_DRAW);
    attr('a_region', region, 1, gl.STATIC_DRAW);
    attr('a_shade', shade, 1, gl.STATIC_DRAW);
    gl.uniform2f(gl.getUniformLocation(p, 'u_size'), model.width, model.height);
    gl.uniform3fv(gl.getUniformLocation(p, 'u_colours'), new Float32Array(COLOURS.flat()));
    this.uIris = gl.getUniformLocation(p, 'u_iris');
    this.uTextured = gl.getUniformLocation(p, 'u_textured');
    this.tex = null;
  }

  /** Uses a decoded keyframe (ImageBitmap) for texture mode. */
  setKeyframe(bitmap) {
    const gl = this.gl;
    this.tex = gl.createTexture();
    gl.bindTexture(gl.TEXTURE_2D, this.tex);
    gl.texImage2D(gl.TEXTURE_2D, 0, gl.RGBA, gl.RGBA, gl.UNSIGNED_BYTE, bitmap);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MIN_FILTER, gl.LINEAR);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MAG_FILTER, gl.LINEAR);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_WRAP_S, gl.CLAMP_TO_EDGE);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_WRAP_T, gl.CLAMP_TO_EDGE);
  }

  get canTexture() {
    return !!this.tex;
  }

  draw(mesh, textured) {
    const gl = this.gl;
    const v = mesh.vertices;
    const tris = this.model.triangles;
    for (let k = 0; k < tris.length; k++) {
      const t = tris[k];
      for (let c = 0; c < 3; c++) {
        const o = (k * 3 + c) * 2;
        this.pos[o] = v[t[c]][0];
        this.pos[o + 1] = v[t[c]][1];
      }
    }
    gl.viewport(0, 0, gl.drawingBufferWidth, gl.drawingBufferHeight);
    gl.useProgram(this.p);
    gl.bindVertexArray(this.vao);
    gl.bindBuffer(gl.ARRAY_BUFFER, this.posBuf);
    gl.bufferSubData(gl.ARRAY_BUFFER, 0, this.pos);
    const ir = mesh.irises;
    gl.uniform3fv(this.uIris, new Float32Array([ir[0].centre[0], ir[0].centre[1], ir[0].radius, ir[1].centre[0], ir[1].centre[1], ir[1].radius]));
    const tex = textured && this.tex;
    gl.uniform1i(this.uTextured, tex ? 1 : 0);
    if (tex) gl.bindTexture(gl.TEXTURE_2D, this.tex);
    gl.drawArrays(gl.TRIANGLES, 0, tris.length * 3);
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

  draw(mesh) {
    const { ctx, model } = this;
    const v = mesh.vertices;
    model.triangles.forEach((t, k) => {
      const r = model.regions[k];
      const s = r === Region.Background || r === Region.EyeWhite ? 1 : (model.shade[t[0]] + model.shade[t[1]] + model.shade[t[2]]) / 3;
      const c = COLOURS[r].map((x) => Math.round(x * s));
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
