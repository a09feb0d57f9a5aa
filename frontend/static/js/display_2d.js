// The participant's screen drawn with a Canvas 2D context: the scene's flat layers as
// polygons projected on the CPU, painted in order, then the posts, then the fog.
//
// Why not WebGL where there is no GPU: Chromium's software compositor reads every WebGL
// frame back from the renderer before it can show it, and the thread that drew waits for
// that read-back (~13 ms a frame here); a pose that arrives meanwhile waits with it. A 2D
// canvas without a GPU is rasterised by Skia straight into the memory the compositor
// shows: nothing to read back. The scene is flat (ground, road, two markings, all at
// z ≈ 0) but for the posts, so painting in order needs no depth buffer: each layer
// covers the one before, and nothing flat can hide a post (a ray that meets the ground
// before a post passes below the post's foot). A post is painted as its box's outline.
//
// makeCanvas2d(canvas, { near }) returns the renderer display_view.js drives (null where the
// canvas has no 2D context): build(sceneData) → what draw needs; draw(width, height, views,
// built, clear) paints each view in its viewport ({left, right, camera, basis, lens, sky,
// chunks}: camera.eye, the camera's world axes, tan of its half angles, the sky's rows of
// colour and the chunks to draw), or the clear colour alone without views.

const FOG_STOPS = 12; // colour stops of the fog band below the horizon

const css = (c, alpha = 1) => `rgba(${c[0]},${c[1]},${c[2]},${alpha})`;

export function makeCanvas2d(canvas, { near: NEAR }) {
  const context = canvas.getContext("2d", { alpha: false });
  if (!context) return null;

  function build(data) {
    return {
      ground: css(data.ground.colour),
      colours: data.layers.map((l) => css(l.colour)),
      sky: data.sky,
      fog: data.fog,
      chunks: data.chunks.map((chunk) => ({
        world: Float64Array.from(chunk.vertices),
        view: new Float64Array(chunk.vertices.length), // camera coordinates, per view
        outlines: chunk.outlines.map((o) => Int32Array.from(o)),
        posts: chunk.posts.map((corners) => Int32Array.from(corners)),
      })),
      postLayer: data.layers.length - 1, // the last layer, the posts, stands up
      gradients: new Map(),
    };
  }

  // A chunk's vertices in the view's camera coordinates: right, up, depth [m].
  function toView(chunk, eye, { right, up, forward }) {
    const { world, view } = chunk;
    for (let i = 0; i < world.length; i += 3) {
      const dx = world[i] - eye[0], dy = world[i + 1] - eye[1], dz = world[i + 2] - eye[2];
      view[i] = dx * right[0] + dy * right[1] + dz * right[2];
      view[i + 1] = dx * up[0] + dy * up[1] + dz * up[2];
      view[i + 2] = dx * forward[0] + dy * forward[1] + dz * forward[2];
    }
  }

  // Adds the polygon of vertex `indices` (camera coordinates in `view`) to the path, clipped to depth ≥ NEAR (Sutherland-Hodgman,
  // which a single plane leaves a correct polygon for any outline) and projected.
  function trace(view, indices, p) {
    let first = true;
    let j = indices[indices.length - 1] * 3;
    let inFront = view[j + 2] >= NEAR;
    for (let k = 0; k < indices.length; k += 1) {
      const i = indices[k] * 3;
      const nowInFront = view[i + 2] >= NEAR;
      for (let pass = nowInFront === inFront ? 1 : 0; pass < (nowInFront ? 2 : 1); pass += 1) {
        let x, y, z;
        if (pass === 0) { // where the edge crosses the near plane
          const t = (NEAR - view[j + 2]) / (view[i + 2] - view[j + 2]);
          x = view[j] + t * (view[i] - view[j]);
          y = view[j + 1] + t * (view[i + 1] - view[j + 1]);
          z = NEAR;
        } else {
          x = view[i]; y = view[i + 1]; z = view[i + 2];
        }
        const sx = p.cx + (x / z) * p.sx, sy = p.cy - (y / z) * p.sy;
        if (first) context.moveTo(sx, sy);
        else context.lineTo(sx, sy);
        first = false;
      }
      j = i;
      inFront = nowInFront;
    }
    if (!first) context.closePath();
  }

  // Adds a post to the path: the convex hull (Andrew's monotone chain) of its corners'
  // projections, or, where some corner is nearer than NEAR, of the corners beyond it and
  // the points where the lines between corners cross it (the box cut at the near plane).
  const hullPoints = [];
  const hull = [];
  function tracePost(view, corners, p) {
    hullPoints.length = 0;
    const project = (x, y, z) => hullPoints.push([p.cx + (x / z) * p.sx, p.cy - (y / z) * p.sy]);
    for (let a = 0; a < corners.length; a += 1) {
      const i = corners[a] * 3;
      if (view[i + 2] >= NEAR) project(view[i], view[i + 1], view[i + 2]);
      for (let b = a + 1; b < corners.length; b += 1) {
        const j = corners[b] * 3;
        if ((view[i + 2] >= NEAR) === (view[j + 2] >= NEAR)) continue;
        const t = (NEAR - view[i + 2]) / (view[j + 2] - view[i + 2]);
        project(view[i] + t * (view[j] - view[i]), view[i + 1] + t * (view[j + 1] - view[i + 1]), NEAR);
      }
    }
    if (hullPoints.length < 3) return;
    hullPoints.sort((u, w) => u[0] - w[0] || u[1] - w[1]);
    const turn = (o, u, w) => (u[0] - o[0]) * (w[1] - o[1]) - (u[1] - o[1]) * (w[0] - o[0]);
    hull.length = 0;
    for (const pass of [hullPoints, hullPoints.slice().reverse()]) {
      const start = hull.length;
      for (const point of pass) {
        while (hull.length >= start + 2 && turn(hull[hull.length - 2], hull[hull.length - 1], point) <= 0) hull.pop();
        hull.push(point);
      }
      hull.pop(); // each chain's last point starts the other
    }
    hull.forEach(([x, y], k) => (k === 0 ? context.moveTo(x, y) : context.lineTo(x, y)));
    context.closePath();
  }

  // The row [px] at which the ground's points `distance` m from the eye show, on the
  // screen's centre column (elevation −asin(h / d) from an eye h above the ground).
  function groundRow(distance, eyeHeight, pitch, p) {
    const elevation = -Math.asin(Math.min(eyeHeight / distance, 1));
    return p.cy - Math.tan(elevation - pitch) * p.sy;
  }

  // The sky's and the fog's gradients of a view, made once per viewport, lens and eye
  // height (the camera's pitch is fixed; only its yaw and position change).
  function gradients(scene, camera, rows, p, width, height, horizon) {
    const key = `${width} ${height} ${p.sx} ${camera.pitch} ${camera.eye[2]}`;
    const kept = scene.gradients.get(key);
    if (kept) return kept;
    if (scene.gradients.size > 16) scene.gradients.clear();
    const made = { sky: null, fog: null };
    // The sky: a colour stop at each of the view's rows of colour, interpolated between.
    const skyTop = p.cy - rows[rows.length - 1] * p.cy;
    if (horizon > 0) {
      const style = context.createLinearGradient(0, horizon, 0, Math.min(skyTop, horizon - 1));
      rows.forEach((level, row) => {
        const share = row / (rows.length - 1);
        const at = p.cy - level * p.cy;
        const mix = scene.sky.horizon.map((h, c) => Math.round(h + share * (scene.sky.top[c] - h)));
        style.addColorStop(Math.min(Math.max((horizon - at) / (horizon - skyTop), 0), 1), css(mix));
      });
      made.sky = { style };
    }
    // The fog: a band from the horizon down to where the ground is fog.near away, its
    // opacity the fog's share at each row's distance (on the centre column; towards the
    // sides a row lies up to 1/cos(half the field of view) farther, where fog is a little
    // thinner than it should be).
    const [near, far] = [scene.fog.near, scene.fog.far];
    const bottom = groundRow(near, camera.eye[2], camera.pitch, p);
    if (bottom > horizon + 0.01 && horizon < height) {
      const style = context.createLinearGradient(0, horizon, 0, bottom);
      for (let stop = 0; stop <= FOG_STOPS; stop += 1) {
        const share = 1 - stop / FOG_STOPS;
        const row = groundRow(near + share * (far - near), camera.eye[2], camera.pitch, p);
        style.addColorStop(Math.min(Math.max((row - horizon) / (bottom - horizon), 0), 1), css(scene.fog.colour, share));
      }
      made.fog = { style, bottom };
    }
    scene.gradients.set(key, made);
    return made;
  }

  function drawView(scene, view, width, height) {
    const { camera, basis, lens, sky: rows, chunks } = view;
    const p = { cx: width / 2, cy: height / 2, sx: width / 2 / lens.tanHalfWidth, sy: height / 2 / lens.tanHalfHeight };
    const horizon = p.cy - rows[0] * p.cy;
    const { sky, fog } = gradients(scene, camera, rows, p, width, height, horizon);
    if (sky) {
      context.fillStyle = sky.style;
      context.fillRect(0, 0, width, horizon);
    }
    // The ground: everything below the horizon.
    context.fillStyle = scene.ground;
    context.fillRect(0, horizon, width, height - horizon);

    for (const index of chunks) toView(scene.chunks[index], camera.eye, basis);
    for (let layer = 0; layer < scene.postLayer; layer += 1) {
      context.beginPath();
      for (const index of chunks) {
        const chunk = scene.chunks[index];
        const outline = chunk.outlines[layer];
        if (outline.length) trace(chunk.view, outline, p);
      }
      context.fillStyle = scene.colours[layer];
      context.fill();
    }
    // The posts: each the outline of its box, the convex hull of its corners on the screen
    // (all posts are one colour, so their order does not matter).
    context.beginPath();
    for (const index of chunks) {
      const { view: v, posts } = scene.chunks[index];
      for (const corners of posts) tracePost(v, corners, p);
    }
    context.fillStyle = scene.colours[scene.postLayer];
    context.fill();

    if (fog) {
      context.fillStyle = fog.style;
      context.fillRect(0, horizon, width, fog.bottom - horizon);
    }
  }

  function draw(width, height, views, scene, clear) {
    if (canvas.width !== width || canvas.height !== height) {
      canvas.width = width;
      canvas.height = height;
    }
    if (!views) { // each view paints all of its viewport, sky and ground
      context.fillStyle = css(clear);
      context.fillRect(0, 0, width, height);
      return;
    }
    for (const view of views) {
      context.save();
      context.beginPath();
      context.rect(view.left, 0, view.right - view.left, height);
      context.clip(); // no view draws into its neighbour's
      context.translate(view.left, 0);
      drawView(scene, view, view.right - view.left, height);
      context.restore();
    }
  }

  return { kind: "2d", antialias: true, build, drop() {}, draw };
}
