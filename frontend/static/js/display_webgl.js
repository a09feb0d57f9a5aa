// The participant's screen drawn with WebGL2: the scene's meshes on the GPU (or its
// software stand-in, SwiftShader or llvmpipe), for display PCs whose browser composites
// on a GPU.
//
// Drawing is frugal: the flat layers (ground, road, markings) are painted in order without
// depth, so only the posts use the depth buffer; the sky is a strip of coloured rows, not a
// shader per pixel; and multisampling is left off when WebGL runs on a software renderer,
// where it doubled a frame's CPU time (measured at 640×360).
//
// makeWebgl(canvas, { near, skyRows }, rendererName) returns the renderer display_view.js
// drives (null without WebGL2), with the interface of display_2d.js's.

const FAR = 6000.0; // m
const SOFTWARE_RENDERER = /swiftshader|llvmpipe|softpipe|software/i;

// What WebGL draws with here, from a throwaway context: multisampling costs little on a GPU
// and much of the frame on a software renderer.
export function webglRendererName() {
  const spare = typeof OffscreenCanvas === "function" ? new OffscreenCanvas(1, 1) : document.createElement("canvas");
  const probe = spare.getContext("webgl2");
  if (!probe) return null;
  const info = probe.getExtension("WEBGL_debug_renderer_info");
  const name = String(probe.getParameter(info ? info.UNMASKED_RENDERER_WEBGL : probe.RENDERER));
  probe.getExtension("WEBGL_lose_context")?.loseContext();
  return name;
}

export const isSoftwareRenderer = (name) => name !== null && SOFTWARE_RENDERER.test(name);

export function makeWebgl(canvas, { near, skyRows }, renderer = webglRendererName()) {
  const antialias = renderer !== null && !isSoftwareRenderer(renderer);
  const gl = canvas.getContext("webgl2", { antialias, alpha: false, desynchronized: true });
  if (!gl) return null;

  function compile(type, source) {
    const shader = gl.createShader(type);
    gl.shaderSource(shader, source);
    gl.compileShader(shader);
    if (!gl.getShaderParameter(shader, gl.COMPILE_STATUS)) throw new Error(gl.getShaderInfoLog(shader));
    return shader;
  }

  function program(vertex, fragment) {
    const p = gl.createProgram();
    gl.attachShader(p, compile(gl.VERTEX_SHADER, vertex));
    gl.attachShader(p, compile(gl.FRAGMENT_SHADER, fragment));
    gl.linkProgram(p);
    if (!gl.getProgramParameter(p, gl.LINK_STATUS)) throw new Error(gl.getProgramInfoLog(p));
    return p;
  }

  const meshProgram = program(`#version 300 es
in vec3 position;
uniform mat4 view;
uniform mat4 projection;
out vec3 eyeSpace;
void main() {
  vec4 relative = view * vec4(position, 1.0);
  eyeSpace = relative.xyz;
  gl_Position = projection * relative;
}`, `#version 300 es
precision highp float;
in vec3 eyeSpace;
uniform vec3 colour;
uniform vec3 fogColour;
uniform vec2 fogRange;
out vec4 fragment;
void main() {
  float distance = length(eyeSpace); // per pixel: the ground is two triangles
  float fog = clamp((distance - fogRange.x) / (fogRange.y - fogRange.x), 0.0, 1.0);
  fragment = vec4(mix(colour, fogColour, fog), 1.0);
}`);

  // The sky: a strip of the view's rows of colour (display_view.js's skyRows) and a last
  // row above the screen; colours are interpolated between rows, so each pixel costs no
  // more than a copy. The ground covers what is below the horizon.
  const skyProgram = program(`#version 300 es
uniform float rowHeight[${skyRows + 1}];
uniform vec3 top;
uniform vec3 horizon;
out vec3 skyColour;
void main() {
  int row = gl_VertexID / 2;
  float share = min(float(row) / float(${skyRows}), 1.0);
  float ndcY = row > ${skyRows} ? 3.0 : rowHeight[row];
  skyColour = mix(horizon, top, share);
  gl_Position = vec4(gl_VertexID % 2 == 0 ? -1.0 : 1.0, ndcY, 0.0, 1.0);
}`, `#version 300 es
precision highp float;
in vec3 skyColour;
out vec4 fragment;
void main() {
  fragment = vec4(skyColour, 1.0);
}`);

  const meshUniforms = Object.fromEntries(
    ["view", "projection", "colour", "fogColour", "fogRange"].map((n) => [n, gl.getUniformLocation(meshProgram, n)]));
  const skyUniforms = Object.fromEntries(
    ["rowHeight", "top", "horizon"].map((n) => [n, gl.getUniformLocation(skyProgram, n)]));
  const skyVao = gl.createVertexArray();
  const rgb = (c) => c.map((v) => v / 255);

  function meshBuffers(vertices, indices, IndexArray) {
    const positionSlot = gl.getAttribLocation(meshProgram, "position");
    const vao = gl.createVertexArray();
    gl.bindVertexArray(vao);
    const vertexBuffer = gl.createBuffer();
    gl.bindBuffer(gl.ARRAY_BUFFER, vertexBuffer);
    gl.bufferData(gl.ARRAY_BUFFER, new Float32Array(vertices), gl.STATIC_DRAW);
    gl.enableVertexAttribArray(positionSlot);
    gl.vertexAttribPointer(positionSlot, 3, gl.FLOAT, false, 0, 0);
    const indexBuffer = gl.createBuffer();
    gl.bindBuffer(gl.ELEMENT_ARRAY_BUFFER, indexBuffer);
    gl.bufferData(gl.ELEMENT_ARRAY_BUFFER, new IndexArray(indices), gl.STATIC_DRAW);
    gl.bindVertexArray(null);
    return { vao, buffers: [vertexBuffer, indexBuffer] };
  }

  // One vertex and one index buffer per chunk; its layers are ranges of the index buffer.
  function buildChunk(chunk) {
    const indices = chunk.layers.flat();
    const IndexArray = chunk.vertices.length / 3 <= 65536 ? Uint16Array : Uint32Array;
    const ranges = [];
    let start = 0;
    for (const layer of chunk.layers) {
      ranges.push([start * IndexArray.BYTES_PER_ELEMENT, layer.length]);
      start += layer.length;
    }
    const type = IndexArray === Uint16Array ? gl.UNSIGNED_SHORT : gl.UNSIGNED_INT;
    return { ...meshBuffers(chunk.vertices, indices, IndexArray), ranges, type };
  }

  function build(data) {
    const ground = { ...meshBuffers(data.ground.vertices, data.ground.faces, Uint32Array),
      count: data.ground.faces.length, colour: rgb(data.ground.colour) };
    return {
      ground, chunks: data.chunks.map(buildChunk), layers: data.layers.map((l) => rgb(l.colour)),
      sky: { top: rgb(data.sky.top), horizon: rgb(data.sky.horizon) },
      fog: { colour: rgb(data.fog.colour), range: [data.fog.near, data.fog.far] },
    };
  }

  function drop(old) {
    for (const mesh of [old.ground, ...old.chunks]) {
      gl.deleteVertexArray(mesh.vao);
      mesh.buffers.forEach((b) => gl.deleteBuffer(b));
    }
  }

  // Column-major view matrix of a camera at `eye` with world axes right, up, forward.
  function viewMatrix(eye, { right: r, up: u, forward: f }) {
    const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    return new Float32Array([
      r[0], u[0], -f[0], 0,
      r[1], u[1], -f[1], 0,
      r[2], u[2], -f[2], 0,
      -dot(r, eye), -dot(u, eye), dot(f, eye), 1,
    ]);
  }

  function projectionMatrix({ tanHalfWidth, tanHalfHeight }) {
    const a = (FAR + near) / (near - FAR), b = (2 * FAR * near) / (near - FAR);
    return new Float32Array([1 / tanHalfWidth, 0, 0, 0, 0, 1 / tanHalfHeight, 0, 0, 0, 0, a, -1, 0, 0, b, 0]);
  }

  function drawLayer(scene, chunks, layer) {
    gl.uniform3fv(meshUniforms.colour, scene.layers[layer]);
    for (const index of chunks) {
      const chunk = scene.chunks[index];
      const [offset, count] = chunk.ranges[layer];
      if (count === 0) continue;
      gl.bindVertexArray(chunk.vao);
      gl.drawElements(gl.TRIANGLES, count, chunk.type, offset);
    }
  }

  function drawView(scene, { camera, basis, lens, sky, chunks }) {
    gl.disable(gl.DEPTH_TEST);
    gl.enable(gl.CULL_FACE);
    gl.useProgram(skyProgram);
    gl.uniform1fv(skyUniforms.rowHeight, sky);
    gl.uniform3fv(skyUniforms.top, scene.sky.top);
    gl.uniform3fv(skyUniforms.horizon, scene.sky.horizon);
    gl.bindVertexArray(skyVao);
    gl.drawArrays(gl.TRIANGLE_STRIP, 0, 2 * (skyRows + 2));

    gl.useProgram(meshProgram);
    gl.uniformMatrix4fv(meshUniforms.view, false, viewMatrix(camera.eye, basis));
    gl.uniformMatrix4fv(meshUniforms.projection, false, projectionMatrix(lens));
    gl.uniform3fv(meshUniforms.fogColour, scene.fog.colour);
    gl.uniform2fv(meshUniforms.fogRange, scene.fog.range);
    // The flat layers lie in one plane (ground, then road, then paint): each covers the one
    // before, in drawing order, so they need no depth test. Only the posts stand up.
    gl.uniform3fv(meshUniforms.colour, scene.ground.colour);
    gl.bindVertexArray(scene.ground.vao);
    gl.drawElements(gl.TRIANGLES, scene.ground.count, gl.UNSIGNED_INT, 0);
    const posts = scene.layers.length - 1;
    for (let layer = 0; layer < posts; layer += 1) drawLayer(scene, chunks, layer);
    gl.enable(gl.DEPTH_TEST);
    gl.depthFunc(gl.LESS);
    drawLayer(scene, chunks, posts);
    gl.bindVertexArray(null);
  }

  // Every view in its own viewport, side by side across the canvas (triangles are clipped
  // to their viewport: no view draws into its neighbour's).
  function draw(width, height, views, scene, clear) {
    if (canvas.width !== width || canvas.height !== height) {
      canvas.width = width;
      canvas.height = height;
    }
    gl.viewport(0, 0, width, height);
    gl.clearColor(clear[0] / 255, clear[1] / 255, clear[2] / 255, 1);
    gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
    if (!views) return;
    for (const view of views) {
      gl.viewport(view.left, 0, view.right - view.left, height);
      drawView(scene, view);
    }
  }

  return { kind: "webgl", antialias, build, drop, draw };
}
