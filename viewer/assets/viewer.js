// mvhr view: the page's script. It reads the JSON block #mvhr-data (written by `mvhr view`, arrays base64-encoded
// little-endian) and draws it with three.js (THREE, THREE.OrbitControls, inlined before this script). It renders on
// demand, not in a loop. State that can be linked is kept in the address's #hash: scene, view, layers, colour.
(function () {
  "use strict";
  var $ = function (id) { return document.getElementById(id); };
  var statusEl = $("status");
  function fail(message) {
    statusEl.textContent = message;
    statusEl.className = "error";
    window.mvhrErrors.push(message);
  }
  if (typeof THREE === "undefined" || typeof THREE.OrbitControls === "undefined") {
    fail("three.js did not load");
    return;
  }
  var data = JSON.parse($("mvhr-data").textContent);
  var palette = data.palette;
  var LAYERS = ["tokens", "meshes", "joints", "cameras", "gt-joints", "gt-meshes", "gt-cameras"];

  function decode(b64, Type) {
    var bin = atob(b64), n = bin.length, bytes = new Uint8Array(n);
    for (var i = 0; i < n; i++) bytes[i] = bin.charCodeAt(i);
    return new Type(bytes.buffer);
  }
  function idColour(id) {  // the palette of the instance maps and overlays
    var c = palette[((id % palette.length) + palette.length) % palette.length];
    return new THREE.Color(c[0] / 255, c[1] / 255, c[2] / 255);
  }
  function confidenceColour(h) {  // blue (0) → grey → orange-red (1)
    var a = [0.23, 0.30, 0.75], m = [0.80, 0.80, 0.80], b = [0.85, 0.30, 0.10];
    var lo = h < 0.5 ? a : m, hi = h < 0.5 ? m : b, t = h < 0.5 ? h * 2 : h * 2 - 1;
    return [lo[0] + (hi[0] - lo[0]) * t, lo[1] + (hi[1] - lo[1]) * t, lo[2] + (hi[2] - lo[2]) * t];
  }
  function esc(s) {
    return String(s).replace(/[&<>"]/g, function (c) {
      return { "&": "&amp;", "<": "&lt;", ">": "&gt;", "\"": "&quot;" }[c];
    });
  }
  function fmt(x, digits) { return x === null || x === undefined ? "–" : Number(x).toFixed(digits); }

  // ---- renderer, camera, controls -------------------------------------------------------------------------------
  var main = $("main");
  var renderer;
  try {
    renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
  } catch (e) {
    fail("WebGL is not available in this browser (" + e.message + ")");
    return;
  }
  renderer.setPixelRatio(window.devicePixelRatio || 1);
  main.insertBefore(renderer.domElement, statusEl);
  var world = new THREE.Scene();
  world.background = new THREE.Color(0x1b1d22);
  var camera = new THREE.PerspectiveCamera(50, 1, 0.01, 1000);
  world.add(camera);
  world.add(new THREE.AmbientLight(0xffffff, 0.5));
  var headlight = new THREE.DirectionalLight(0xffffff, 0.5);  // white light: shading keeps a colour's hue
  headlight.position.set(0, 0, 0);
  headlight.target.position.set(0, 0, -1);
  camera.add(headlight);
  camera.add(headlight.target);
  function render() { renderer.render(world, camera); }
  // OrbitControls (r111) takes the axis it orbits about from camera.up when it is made: made again whenever the
  // view's up direction changes, so that dragging turns the scene about its own up, whatever the frame.
  var controls = null;
  function makeControls() {
    if (controls) controls.dispose();
    controls = new THREE.OrbitControls(camera, renderer.domElement);
    controls.screenSpacePanning = true;
    controls.addEventListener("change", render);
  }

  var state = { scene: 0, view: "overview", colour: "rgb", layers: {} };
  LAYERS.forEach(function (l) { state.layers[l] = $("layer-" + l).checked; });
  var current = null;  // the scene being shown: its data, objects and frame

  // The scene's view (rows of R: the camera's x, y, z axes in world; OpenCV: x right, y down, z forward).
  function axes(c) {
    var R = c.R;
    return {
      x: new THREE.Vector3(R[0], R[1], R[2]), y: new THREE.Vector3(R[3], R[4], R[5]),
      z: new THREE.Vector3(R[6], R[7], R[8]),
      centre: new THREE.Vector3(
        -(R[0] * c.t[0] + R[3] * c.t[1] + R[6] * c.t[2]), -(R[1] * c.t[0] + R[4] * c.t[1] + R[7] * c.t[2]),
        -(R[2] * c.t[0] + R[5] * c.t[1] + R[8] * c.t[2]))
    };
  }
  function toWorld(c, a, x, y, z) {  // a camera-space point (OpenCV axes) in world coordinates
    return a.centre.clone().addScaledVector(a.x, x).addScaledVector(a.y, y).addScaledVector(a.z, z);
  }

  function canvasSize() { return { w: Math.max(1, main.clientWidth), h: Math.max(1, main.clientHeight) }; }
  // Looking through a view: the camera's own intrinsics, the image fitted inside the canvas (letterboxed).
  function setThroughProjection(c) {
    var s = canvasSize(), k = Math.min(s.w / c.width, s.h / c.height);
    var W = s.w / k, H = s.h / k, cx = c.cx + (W - c.width) / 2, cy = c.cy + (H - c.height) / 2;
    var n = camera.near, f = camera.far;
    camera.projectionMatrix.set(
      2 * c.fx / W, 0, 1 - 2 * cx / W, 0,
      0, 2 * c.fy / H, 2 * cy / H - 1, 0,
      0, 0, -(f + n) / (f - n), -2 * f * n / (f - n),
      0, 0, -1, 0);
    var inv = camera.projectionMatrixInverse.copy(camera.projectionMatrix);
    if (inv.invert) inv.invert(); else inv.getInverse(camera.projectionMatrix);
    camera.fov = 2 * Math.atan(H / (2 * c.fy)) * 180 / Math.PI;  // what OrbitControls pans by
  }
  function updateProjection() {
    var s = canvasSize();
    renderer.setSize(s.w, s.h);
    var c = state.view === "overview" ? null : findCamera(state.view);
    if (c) {
      setThroughProjection(c);
    } else {
      camera.fov = 50;
      camera.aspect = s.w / s.h;
      camera.updateProjectionMatrix();
    }
  }
  function findCamera(name) {
    if (!current) return null;
    for (var i = 0; i < current.data.cameras.length; i++)
      if (current.data.cameras[i].name === name) return current.data.cameras[i];
    return null;
  }
  function applyView() {
    if (!current) return;
    var c = state.view === "overview" ? null : findCamera(state.view);
    camera.near = current.radius * 0.005;
    camera.far = current.radius * 50;
    var target;
    if (c) {
      var a = axes(c);
      camera.position.copy(a.centre);
      camera.up.copy(a.y).negate();
      var depth = Math.max(current.radius * 0.1, current.centre.clone().sub(a.centre).dot(a.z));
      target = a.centre.clone().addScaledVector(a.z, depth);
    } else {
      camera.position.copy(current.home.position);
      camera.up.copy(current.home.up);
      target = current.centre.clone();
    }
    makeControls();
    controls.target.copy(target);
    updateProjection();
    controls.update();
    render();
    $("view").value = state.view;
  }

  // ---- building a scene's objects -------------------------------------------------------------------------------
  function disposeAll(obj) {
    obj.traverse(function (o) {
      if (o.geometry) o.geometry.dispose();
      if (o.material) {
        if (o.material.map) o.material.map.dispose();
        o.material.dispose();
      }
    });
  }
  function lines(points, colour) {
    var g = new THREE.BufferGeometry();
    g.setAttribute("position", new THREE.Float32BufferAttribute(points, 3));
    return new THREE.LineSegments(g, new THREE.LineBasicMaterial({ color: colour }));
  }
  function label(text, colour, size) {  // size: the label's height in view-space units at unit depth
    var cv = document.createElement("canvas"), ctx = cv.getContext("2d");
    ctx.font = "bold 40px sans-serif";
    cv.width = Math.ceil(ctx.measureText(text).width) + 16;
    cv.height = 56;
    ctx.font = "bold 40px sans-serif";
    ctx.lineWidth = 8;
    ctx.strokeStyle = "rgba(0,0,0,0.85)";
    ctx.strokeText(text, 8, 42);
    ctx.fillStyle = colour;
    ctx.fillText(text, 8, 42);
    var tex = new THREE.CanvasTexture(cv);
    tex.minFilter = THREE.LinearFilter;
    // The same size on screen at every distance (sizeAttenuation off: the scale is taken at unit depth).
    var s = new THREE.Sprite(new THREE.SpriteMaterial({ map: tex, depthTest: false, transparent: true,
                                                       sizeAttenuation: false }));
    s.scale.set(size * cv.width / cv.height, size, 1);
    s.center.set(0, 0);
    s.renderOrder = 10;
    return s;
  }
  function frusta(cams, colour, radius) {
    var group = new THREE.Group(), pts = [], css = "#" + new THREE.Color(colour).getHexString();
    cams.forEach(function (c) {
      var a = axes(c), d = radius * 0.12;
      var corner = function (u, v) { return toWorld(c, a, (u - c.cx) / c.fx * d, (v - c.cy) / c.fy * d, d); };
      var q = [corner(0, 0), corner(c.width, 0), corner(c.width, c.height), corner(0, c.height)];
      // A tick up from the middle of the image's top edge.
      var mid = corner(c.width / 2, 0), top = corner(c.width / 2, -0.3 * c.height);
      for (var i = 0; i < 4; i++) {
        pts.push(a.centre.x, a.centre.y, a.centre.z, q[i].x, q[i].y, q[i].z);
        var r = q[(i + 1) % 4];
        pts.push(q[i].x, q[i].y, q[i].z, r.x, r.y, r.z);
      }
      pts.push(mid.x, mid.y, mid.z, top.x, top.y, top.z);
      var l = label(c.name, css, 0.035);
      l.position.copy(a.centre);
      group.add(l);
    });
    group.add(lines(pts, colour));
    return group;
  }
  function skeleton(joints, parents, colour, radius, valid) {
    var group = new THREE.Group(), seg = [], dots = [];
    joints.forEach(function (j, k) {
      if (valid && valid.length && !valid[k]) return;
      dots.push(j[0], j[1], j[2]);
      var p = parents ? parents[k] : -1;
      if (p >= 0 && (!valid || !valid.length || valid[p]))
        seg.push(j[0], j[1], j[2], joints[p][0], joints[p][1], joints[p][2]);
    });
    if (seg.length) group.add(lines(seg, colour));
    var g = new THREE.BufferGeometry();
    g.setAttribute("position", new THREE.Float32BufferAttribute(dots, 3));
    group.add(new THREE.Points(g, new THREE.PointsMaterial({ color: colour, size: radius * 0.012 })));
    return group;
  }

  function buildScene(index) {
    if (current) {
      world.remove(current.root);
      disposeAll(current.root);
    }
    var s = data.scenes[index];
    var root = new THREE.Group(), layers = {};
    LAYERS.forEach(function (l) { layers[l] = new THREE.Group(); root.add(layers[l]); });

    // The frame's centre and size: the persons' joints (else the tokens, else the cameras) and the cameras.
    var box = new THREE.Box3(), camBox = new THREE.Box3();
    s.persons.forEach(function (p) { p.joints.forEach(function (j) { box.expandByPoint(new THREE.Vector3(j[0], j[1], j[2])); }); });
    var xyz = s.tokens ? decode(s.tokens.xyz, Float32Array) : null;
    if (box.isEmpty() && xyz) box.setFromArray(xyz);
    s.cameras.forEach(function (c) { camBox.expandByPoint(axes(c).centre); });
    if (box.isEmpty()) box.copy(camBox);
    var centre = box.getCenter(new THREE.Vector3());
    var radius = Math.max(0.05, box.getSize(new THREE.Vector3()).length() / 2);
    s.cameras.forEach(function (c) { radius = Math.max(radius, axes(c).centre.distanceTo(centre)); });

    if (xyz) {
      var g = new THREE.BufferGeometry();
      g.setAttribute("position", new THREE.BufferAttribute(xyz, 3));
      g.setAttribute("color", new THREE.BufferAttribute(new Float32Array(xyz.length), 3));
      var pts = new THREE.Points(g, new THREE.PointsMaterial({ vertexColors: true, size: 1 }));
      pts.name = "tokens";
      layers.tokens.add(pts);
    }
    var faces = s.faces.map(function (f) { return decode(f, Uint32Array); });
    var meshes = [];
    s.persons.forEach(function (p) {
      var g = new THREE.BufferGeometry();
      g.setAttribute("position", new THREE.BufferAttribute(decode(p.vertices, Float32Array), 3));
      g.setIndex(new THREE.BufferAttribute(faces[p.faces], 1));
      g.computeVertexNormals();
      var m = new THREE.Mesh(g, new THREE.MeshLambertMaterial({ color: idColour(p.id), side: THREE.DoubleSide }));
      m.userData.person = p;
      meshes.push(m);
      layers.meshes.add(m);
      layers.joints.add(skeleton(p.joints, s.parents, idColour(p.id).getHex(), radius));
    });
    layers.cameras.add(frusta(s.cameras, 0xffc640, radius));
    if (s.gt) {
      s.gt.persons.forEach(function (p) {
        layers["gt-joints"].add(skeleton(p.joints, s.parents, 0xffffff, radius, p.valid));
        if (!p.vertices) return;
        var g = new THREE.BufferGeometry();
        g.setAttribute("position", new THREE.BufferAttribute(decode(p.vertices, Float32Array), 3));
        g.setIndex(new THREE.BufferAttribute(faces[p.faces], 1));
        g.computeVertexNormals();
        layers["gt-meshes"].add(new THREE.Mesh(g, new THREE.MeshLambertMaterial({
          color: 0xffffff, transparent: true, opacity: 0.35, depthWrite: false, side: THREE.DoubleSide })));
      });
      layers["gt-cameras"].add(frusta(s.gt.cameras, 0x40d8ff, radius));
    }
    world.add(root);

    // Home: behind the first camera, further out and raised along the cameras' mean up direction, looking at the
    // centre (the people), so that the first view's side of the scene faces the user.
    var up = new THREE.Vector3();
    s.cameras.forEach(function (c) { up.sub(axes(c).y); });
    if (up.lengthSq() < 1e-12) up.set(0, 1, 0);
    up.normalize();
    var back = s.cameras.length ? axes(s.cameras[0]).centre.sub(centre) : new THREE.Vector3(0, 0, 1);
    var dist = Math.max(back.length(), radius * 0.5);
    back.normalize();
    var home = { position: centre.clone().addScaledVector(back, dist * 1.45).addScaledVector(up, dist * 0.55), up: up };

    current = { data: s, root: root, layers: layers, meshes: meshes, centre: centre, radius: radius, home: home,
                selected: null };
    state.scene = index;
    fillSidePanel(s);
    applyColours();
    applyPointSize();
    applyLayers();
    if (state.view !== "overview" && !findCamera(state.view)) state.view = "overview";
    applyView();
  }

  // ---- the side panel ------------------------------------------------------------------------------------------
  function fillSidePanel(s) {
    var view = $("view");
    view.innerHTML = "<option value=\"overview\">overview</option>";
    s.cameras.forEach(function (c) {
      var o = document.createElement("option");
      o.value = c.name;
      o.textContent = "through " + c.name;
      view.appendChild(o);
    });
    Array.prototype.forEach.call(document.querySelectorAll(".gt-only"), function (e) {
      e.classList.toggle("hidden", !s.gt);
    });
    var rows = ["<div><b>" + esc(s.name) + "</b> · frame: " + esc(s.frame) + "</div>",
      "<div>" + (s.tokens ? s.tokens.count : 0) + " tokens · " + s.persons.length + " persons · " +
      s.cameras.length + " views" + (s.timing && s.timing.total_s !== null ? " · " + fmt(s.timing.total_s, 3) +
      " s per scene" : "") + "</div>"];
    if (s.gt && s.gt.metrics) {
      var m = s.gt.metrics;
      rows.push("<div>CA-MPJPE " + fmt(m.CA_MPJPE_mm, 1) + " mm · PA-MPJPE " + fmt(m.PA_MPJPE_mm, 1) +
        " mm · camera AE " + fmt(m.AE_deg, 2) + "° · missed " + fmt(m.persons_missed, 0) + " · extra " +
        fmt(m.persons_extra, 0) + "</div>");
    }
    $("summary").innerHTML = rows.join("");

    fillLegend(s);
    $("info").textContent = "click a body";

    var ov = $("overlays");
    ov.innerHTML = "";
    s.cameras.forEach(function (c) {
      if (!c.overlay) return;
      var fig = document.createElement("figure");
      fig.innerHTML = "<img alt=\"overlay " + esc(c.name) + "\" src=\"" + c.overlay + "\"><figcaption>" + esc(c.name) +
        " (click: look through it)</figcaption>";
      fig.addEventListener("click", function () { state.view = c.name; applyView(); saveHash(); });
      ov.appendChild(fig);
    });
    if (!ov.children.length) ov.textContent = "no overlays";
    if (!window.mvhrErrors.length) statusEl.textContent = s.name;
  }

  function fillLegend(s) {
    var legend = [];
    s.persons.forEach(function (p) {
      legend.push("<div><span class=\"swatch\" style=\"background:#" + idColour(p.id).getHexString() +
        "\"></span>person " + p.id + "</div>");
    });
    legend.push("<div><span class=\"line\" style=\"border-color:#ffc640\"></span>estimated camera</div>");
    if (s.gt) {
      legend.push("<div><span class=\"line\" style=\"border-color:#ffffff\"></span>true joints</div>");
      if (s.gt.persons.some(function (p) { return p.vertices; }))
        legend.push("<div><span class=\"swatch\" style=\"background:rgba(255,255,255,0.35)\"></span>" +
          "true meshes</div>");
      legend.push("<div><span class=\"line\" style=\"border-color:#40d8ff\"></span>true camera</div>");
    }
    var mode = { rgb: "tokens: their colour", h: "tokens: human confidence, blue 0 → grey 0.5 → red 1",
                 instance: "tokens: person colour, grey = no person" }[state.colour];
    legend.push("<div>" + mode + "</div>");
    $("legend").innerHTML = legend.join("");
  }

  function applyColours() {
    var s = current.data, pts = current.layers.tokens.children[0];
    if (!pts) return;
    var col = pts.geometry.getAttribute("color").array, n = s.tokens.count;
    var rgb = decode(s.tokens.rgb, Uint8Array);
    var h = s.tokens.h ? decode(s.tokens.h, Uint8Array) : null;
    var inst = s.tokens.instance ? decode(s.tokens.instance, Uint16Array) : null;
    var mode = state.colour;
    if ((mode === "h" && !h) || (mode === "instance" && !inst)) mode = "rgb";
    for (var i = 0; i < n; i++) {
      var r, g, b;
      if (mode === "h") {
        var c = confidenceColour(h[i] / 255);
        r = c[0]; g = c[1]; b = c[2];
      } else if (mode === "instance") {
        if (inst[i] === 0) { r = g = b = 0.35; } else { var q = idColour(inst[i]); r = q.r; g = q.g; b = q.b; }
      } else {
        r = rgb[3 * i] / 255; g = rgb[3 * i + 1] / 255; b = rgb[3 * i + 2] / 255;
      }
      col[3 * i] = r; col[3 * i + 1] = g; col[3 * i + 2] = b;
    }
    pts.geometry.getAttribute("color").needsUpdate = true;
    $("colour").value = state.colour;
  }
  function applyPointSize() {
    var pts = current.layers.tokens.children[0];
    if (pts) pts.material.size = current.radius * 0.0015 * Number($("point-size").value);
  }
  function applyLayers() {
    LAYERS.forEach(function (l) {
      current.layers[l].visible = state.layers[l];
      $("layer-" + l).checked = state.layers[l];
    });
  }

  function select(mesh) {
    current.meshes.forEach(function (m) { m.material.emissive.setHex(m === mesh ? 0x3a3a3a : 0x000000); });
    current.selected = mesh;
    if (!mesh) {
      $("info").textContent = "click a body";
      render();
      return;
    }
    var p = mesh.userData.person, s = current.data, rows = [];
    rows.push("<div><span class=\"swatch\" style=\"background:#" + idColour(p.id).getHexString() +
      "\"></span><b>person " + p.id + "</b></div>");
    rows.push("<div>found in " + p.views.length + " of " + s.cameras.length + " views" +
      (p.views.length ? ": " + p.views.map(esc).join(", ") : "") + "</div>");
    if (s.gt) {
      if (p.match) {
        rows.push("<div>true person " + p.match.gt_id + ": CA-MPJPE " + fmt(p.match.CA_MPJPE_mm, 1) +
          " mm, PA-MPJPE " + fmt(p.match.PA_MPJPE_mm, 1) + " mm</div>");
      } else {
        rows.push("<div>no true person within the match gate (an extra)</div>");
      }
    }
    $("info").innerHTML = rows.join("");
    render();
  }
  var down = null;
  renderer.domElement.addEventListener("mousedown", function (e) {
    down = e.button === 0 ? { x: e.clientX, y: e.clientY } : null;
  });
  renderer.domElement.addEventListener("mouseup", function (e) {  // a left click without a drag selects
    var start = down;
    down = null;
    if (!start || e.button !== 0 || Math.abs(e.clientX - start.x) + Math.abs(e.clientY - start.y) > 4 || !current)
      return;
    var r = renderer.domElement.getBoundingClientRect();
    var ndc = new THREE.Vector2((e.clientX - r.left) / r.width * 2 - 1, -((e.clientY - r.top) / r.height) * 2 + 1);
    var ray = new THREE.Raycaster();
    camera.updateMatrixWorld();
    ray.setFromCamera(ndc, camera);
    var hits = state.layers.meshes ? ray.intersectObjects(current.meshes) : [];
    select(hits.length ? hits[0].object : null);
  });

  // ---- controls and the address's #hash -------------------------------------------------------------------------
  function saveHash() {
    var on = LAYERS.filter(function (l) { return state.layers[l]; });
    var h = "scene=" + encodeURIComponent(data.scenes[state.scene].name) + "&view=" + encodeURIComponent(state.view) +
      "&colour=" + state.colour + "&layers=" + on.join(",");
    if (window.history && window.history.replaceState) window.history.replaceState(null, "", "#" + h);
  }
  function readHash() {  // a malformed part is left out
    var out = {};
    location.hash.replace(/^#/, "").split("&").forEach(function (kv) {
      var i = kv.indexOf("=");
      if (i <= 0) return;
      try {
        out[kv.slice(0, i)] = decodeURIComponent(kv.slice(i + 1));
      } catch (e) { /* not percent-encoded text: ignored */ }
    });
    return out;
  }
  var sceneSel = $("scene");
  data.scenes.forEach(function (s, i) {
    var o = document.createElement("option");
    o.value = String(i);
    o.textContent = s.name;
    sceneSel.appendChild(o);
  });
  $("scene-row").classList.toggle("hidden", data.scenes.length < 2);
  sceneSel.addEventListener("change", function () { buildScene(Number(sceneSel.value)); saveHash(); });
  LAYERS.forEach(function (l) {
    $("layer-" + l).addEventListener("change", function () {
      state.layers[l] = $("layer-" + l).checked;
      applyLayers();
      if (l === "meshes" && !state.layers.meshes) select(null);
      render();
      saveHash();
    });
  });
  $("colour").addEventListener("change", function () {
    state.colour = $("colour").value;
    applyColours();
    fillLegend(current.data);
    render();
    saveHash();
  });
  $("point-size").addEventListener("input", function () { applyPointSize(); render(); });
  $("view").addEventListener("change", function () { state.view = $("view").value; applyView(); saveHash(); });
  $("reset").addEventListener("click", function () { applyView(); });
  window.addEventListener("resize", function () { if (current) { updateProjection(); render(); } });

  if (!data.scenes.length) {
    fail("the page holds no scene");
    return;
  }
  var h = readHash(), start = 0;
  data.scenes.forEach(function (s, i) { if (s.name === h.scene) start = i; });
  if (h.layers !== undefined) {
    var on = h.layers.split(",");
    LAYERS.forEach(function (l) { state.layers[l] = on.indexOf(l) >= 0; });
  }
  if (h.colour === "rgb" || h.colour === "h" || h.colour === "instance") state.colour = h.colour;
  if (h.view) state.view = h.view;
  sceneSel.value = String(start);
  buildScene(start);
  window.mvhrViewer = {
    ready: true,
    loadMs: performance.now(),
    scenes: data.scenes.length,
    camera: camera,  // the three.js camera (for tests and the console)
    home: function () { return current.home; },
    state: function () {
      return { scene: data.scenes[state.scene].name, view: state.view, colour: state.colour,
               layers: JSON.parse(JSON.stringify(state.layers)), selected: current.selected ?
                 current.selected.userData.person.id : null };
    }
  };
  document.body.setAttribute("data-ready", "1");
})();
