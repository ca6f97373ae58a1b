// stereofx editor front end: plain JS, no external resources. The session cookie (set by the
// page load with ?token=) authorises every request; everything is drawn from the server's previews.
"use strict";
(() => {
  const $ = (id) => document.getElementById(id);
  const E = (window.__editor = { ready: false, renders: 0, lastRenderMs: null, lastExport: null, errors: [],
                                  busy: 0, version: 0 });
  let S = null;            // last /api/state
  let panel = "fog";
  let scale = 1, PW = 1, PH = 1;
  const IDENTITY = [[0, 0], [1 / 3, 1 / 3], [2 / 3, 2 / 3], [1, 1]];
  let arcPts = IDENTITY.map((p) => p.slice());
  let arcDrag = null;     // index of the arc handle being dragged

  // ---------------------------------------------------------------- helpers
  function status(text, isError) {
    const s = $("status");
    s.textContent = text;
    s.className = isError ? "error" : "";
    if (isError) E.errors.push(text);
  }
  async function api(path, body, opts = {}) {
    const init = { method: body === undefined ? "GET" : "POST", credentials: "same-origin", headers: {} };
    if (body !== undefined) {
      if (body instanceof Blob || body instanceof ArrayBuffer) { init.body = body; init.headers["content-type"] = opts.type; }
      else { init.body = JSON.stringify(body); init.headers["content-type"] = "application/json"; }
    }
    E.busy++;
    try {
      const r = await fetch(path, init);
      if (!r.ok) {
        let msg = r.status + "";
        try { msg = (await r.json()).error || msg; } catch (e) { /* not JSON */ }
        throw new Error(msg);
      }
      return opts.blob ? r : r.headers.get("content-type").startsWith("application/json") ? r.json() : r;
    } finally { E.busy--; }
  }
  const srgbToLin = (c) => (c <= 0.04045 ? c / 12.92 : Math.pow((c + 0.055) / 1.055, 2.4));
  const linToSrgb = (c) => (c <= 0.0031308 ? 12.92 * c : 1.055 * Math.pow(c, 1 / 2.4) - 0.055);
  function hexToLin(hex) {
    return [1, 3, 5].map((i) => +srgbToLin(parseInt(hex.substr(i, 2), 16) / 255).toFixed(5));
  }
  function linToHex(rgb) {
    return "#" + rgb.map((v) => Math.round(Math.min(1, Math.max(0, linToSrgb(Math.min(v, 1)))) * 255)
      .toString(16).padStart(2, "0")).join("");
  }
  function showOutput(input) {
    const o = input.parentElement.querySelector("output");
    if (o) o.textContent = input.value;
  }
  const toFull = (p) => [(p[0] + 0.5) / scale - 0.5, (p[1] + 0.5) / scale - 0.5];
  const toPreview = (p) => [(p[0] + 0.5) * scale - 0.5, (p[1] + 0.5) * scale - 0.5];

  async function watch(name, label) {
    const bar = $("progress");
    bar.hidden = false;
    for (;;) {
      const j = await api("/api/jobs/" + name);
      bar.value = j.fraction;
      if (j.state === "running") {
        status(`${label}: ${j.message} (${j.elapsed_s ?? 0} s)`);
        await new Promise((r) => setTimeout(r, 120));
        continue;
      }
      bar.hidden = true;
      if (j.state === "error") { status(`${label} failed: ${j.error}`, true); throw new Error(j.error); }
      status(`${label}: done in ${j.elapsed_s} s`);
      return j;
    }
  }

  // ---------------------------------------------------------------- images
  function setImage(img, blob) {
    const url = URL.createObjectURL(blob);
    return new Promise((resolve) => {
      // A newer image replacing one still loading aborts that load, which then fires no event: settle
      // its waiter here, or whoever awaits it (and the busy count) would wait forever.
      if (img._settle) img._settle(true);
      const settle = (aborted) => {
        if (aborted) URL.revokeObjectURL(url);
        if (img._settle === settle) img._settle = null;
        resolve();
      };
      img._settle = settle;
      img.onload = () => { if (img.dataset.url) URL.revokeObjectURL(img.dataset.url); img.dataset.url = url; settle(); };
      img.onerror = () => settle(true);
      img.src = url;
    });
  }
  E.setImage = setImage;  // for the browser test of the replaced-while-loading case
  async function loadInto(img, path) {
    const r = await api(path, undefined, { blob: true });
    await setImage(img, await r.blob());
  }

  // Fog requests: one in flight, later changes merged into the next (latest wins).
  let fogInflight = false, fogPending = null;
  function fog(values, commit) {
    if (!fogPending) fogPending = { values: {}, commit: false };
    Object.assign(fogPending.values, values || {});
    fogPending.commit = fogPending.commit || !!commit;
    if (!fogInflight) return pumpFog();
    return fogDone();
  }
  let fogWaiters = [];
  const fogDone = () => new Promise((r) => fogWaiters.push(r));
  async function pumpFog() {
    fogInflight = true;
    E.busy++;
    try {
      while (fogPending) {
        const req = fogPending;
        fogPending = null;
        try {
          const r = await api("/api/fog", req, { blob: true });
          E.lastRenderMs = parseFloat(r.headers.get("x-render-ms"));
          if (panel === "fog") await setImage($("after"), await r.blob());
          E.renders++;
          if (req.commit) await refreshState();
        } catch (e) { status(e.message, true); await refreshState(); }
      }
    } finally {
      E.busy--;
      fogInflight = false;
      const w = fogWaiters; fogWaiters = [];
      w.forEach((f) => f());
    }
    if (panel === "fog") status(`fog preview ${PW}×${PH}: ${E.lastRenderMs?.toFixed(1)} ms render`);
  }

  async function showOverlay() {
    const ov = $("overlay");
    ov.hidden = false;
    if (panel === "fog" && $("show-mask").checked) await loadInto(ov, "/api/preview/mask?v=" + E.version);
    else if (panel === "bokeh" && $("show-matte").checked) await loadInto(ov, "/api/preview/matte?v=" + E.version);
    else { ov.removeAttribute("src"); ov.hidden = true; }
  }

  async function refreshView() {
    const after = $("after");
    if (panel === "fog") await fog({}, false);
    else if (panel === "bokeh") {
      if (S.jobs.bokeh.state === "done") await loadInto(after, "/api/preview/bokeh?v=" + E.version);
      else await loadInto(after, "/api/preview/original");
    } else if (panel === "star") {
      if (S.jobs.star.state === "done") await loadInto(after, "/api/preview/star?v=" + E.version);
      else await loadInto(after, "/api/preview/original");
    } else await loadInto(after, "/api/preview/depth?kind=" + $("depth-kind").value + "&v=" + E.version);
    await showOverlay();
  }

  // ---------------------------------------------------------------- state → controls
  async function refreshState() {
    S = await api("/api/state");
    E.version = S.version;
    $("undo").disabled = !S.undo;
    $("redo").disabled = !S.redo;
    return S;
  }
  function fillControls() {
    const r = S.recipe, f = r.fog, b = r.bokeh, st = r.star;
    $("fog-density").value = f.density_per_m;
    $("fog-omega").value = f.omega;
    $("fog-sigma").value = f.sigma_px ?? Math.max(1, 0.02 * Math.max(...S.size));
    $("fog-air").value = linToHex(f.air);
    $("fog-distance").value = f.distance;
    $("fog-gamma").checked = f.gamma_space;
    $("fog-model").value = f.model || "thesis";
    $("fog-visibility").value = f.visibility_m ?? 200;
    $("fog-layer-top").value = f.layer_top_m ?? 60;
    $("sun-auto").checked = !f.sun;
    if (f.sun) { $("sun-el").value = f.sun[0]; $("sun-az").value = f.sun[1]; }
    $("hf-enable").checked = !!f.height_fog;
    if (f.height_fog) {
      $("hf-falloff").value = f.height_fog.falloff_per_m ?? 0.5;
      $("hf-height").value = f.height_fog.camera_height_m ?? 1.6;
      $("hf-pitch").value = f.height_fog.pitch_deg ?? 0;
    }
    $("arc-enable").checked = !!f.arc;
    if (arcDrag === null) arcPts = (f.arc ? f.arc.points : IDENTITY).map((p) => p.slice());
    $("stroke-count").textContent = `${f.strokes.length} stroke(s)`;
    $("texture-name").textContent = f.texture || "none";
    $("bokeh-f").value = b.f_number;
    $("bokeh-aperture").value = b.aperture;
    $("bokeh-swirl").value = b.swirl;
    $("focus-text").textContent = b.focus_point ? `focus at (${b.focus_point.map((v) => v.toFixed(0)).join(", ")})`
      : "focus: the matted subject (or the centre)";
    $("scribble-count").textContent = `${b.scribbles.length} scribble(s)`;
    $("star-strength").value = st.strength;
    $("star-texture").value = st.texture;
    $("star-variations").value = st.variations;
    $("density-unit").textContent = S.calibrated ? "(per metre)" : "(per median depth)";
    document.querySelectorAll("aside input[type=range]").forEach(showOutput);
    const sel = $("depth-refine");
    if (!sel.options.length) {
      for (const n of ["none", ...S.refiners]) sel.add(new Option(n, n));
    }
    sel.value = r.depth.refine || "none";
    const ul = $("highlights");
    ul.textContent = "";
    for (const h of S.highlights) {
      const li = document.createElement("li");
      const cb = document.createElement("input");
      cb.type = "checkbox"; cb.checked = h.enabled; cb.dataset.index = h.index; cb.className = "hl-toggle";
      const lab = document.createElement("label");
      lab.append(cb, ` #${h.index} at (${h.x}, ${h.y}), r ${h.radius_px} px, ${h.color_class}`);
      li.append(lab);
      ul.append(li);
    }
    if (!S.highlights.length) ul.textContent = "no clipped highlights found";
    drawArc();
  }

  // ---------------------------------------------------------------- arc editor
  const AP = 14, AS = 192; // padding and size of the unit square in the arc SVG
  const ax = (t) => AP + t * AS, ay = (f) => AP + (1 - f) * AS;
  function bez(t) {
    const s = 1 - t, w = [s * s * s, 3 * s * s * t, 3 * s * t * t, t * t * t];
    return [0, 1].map((k) => w.reduce((a, wi, i) => a + wi * arcPts[i][k], 0));
  }
  function drawArc() {
    const svg = $("arc");
    const on = $("arc-enable").checked;
    const pts = [];
    for (let i = 0; i <= 64; i++) { const [x, y] = bez(i / 64); pts.push(`${ax(x).toFixed(1)},${ay(y).toFixed(1)}`); }
    const [p0, p1, p2, p3] = arcPts;
    svg.innerHTML = `<rect class="axis" x="${AP}" y="${AP}" width="${AS}" height="${AS}"/>
      <line class="axis" x1="${ax(0)}" y1="${ay(0)}" x2="${ax(1)}" y2="${ay(1)}" stroke-dasharray="2 3"/>
      <text x="${AP}" y="${AP + AS + 12}">τ = 0 (far)</text><text x="${AP + AS - 50}" y="${AP + AS + 12}">τ = 1 (near)</text>
      <line class="end" x1="${ax(0)}" y1="${ay(p0[1])}" x2="${ax(p0[0])}" y2="${ay(p0[1])}"/>
      <line class="end" x1="${ax(p3[0])}" y1="${ay(p3[1])}" x2="${ax(1)}" y2="${ay(p3[1])}"/>
      <line class="seg" x1="${ax(p0[0])}" y1="${ay(p0[1])}" x2="${ax(p1[0])}" y2="${ay(p1[1])}"/>
      <line class="seg" x1="${ax(p3[0])}" y1="${ay(p3[1])}" x2="${ax(p2[0])}" y2="${ay(p2[1])}"/>
      <polyline class="curve" points="${pts.join(" ")}" opacity="${on ? 1 : 0.35}"/>
      ${arcPts.map((p, i) => `<circle class="handle${i === 0 || i === 3 ? " end-point" : ""}" data-i="${i}" cx="${ax(p[0])}" cy="${ay(p[1])}" r="6"/>`).join("")}`;
  }
  function arcValue() {
    return $("arc-enable").checked ? { points: arcPts.map((p) => p.map((v) => +v.toFixed(4))), extend: [true, true] } : null;
  }
  function clampArc(i, x, y) {
    x = Math.min(1, Math.max(0, x)); y = Math.min(1, Math.max(0, y));
    const P = arcPts;
    if (i === 0) x = Math.min(x, P[1][0], P[2][0], P[3][0] - 0.01);
    if (i === 3) x = Math.max(x, P[1][0], P[2][0], P[0][0] + 0.01);
    if (i === 1 || i === 2) x = Math.min(Math.max(x, P[0][0]), P[3][0]);
    if (i === 1) x = Math.min(x, P[2][0]);
    if (i === 2) x = Math.max(x, P[1][0]);
    P[i] = [x, y];
  }
  function setupArc() {
    const svg = $("arc");
    svg.addEventListener("pointerdown", (e) => {
      const c = e.target.closest("circle.handle");
      if (!c) return;
      arcDrag = +c.dataset.i;
      svg.setPointerCapture(e.pointerId);
      if (!$("arc-enable").checked) $("arc-enable").checked = true;
    });
    svg.addEventListener("pointermove", (e) => {
      if (arcDrag === null) return;
      const r = svg.getBoundingClientRect();
      const x = ((e.clientX - r.left) * 220 / r.width - AP) / AS, y = 1 - ((e.clientY - r.top) * 220 / r.height - AP) / AS;
      clampArc(arcDrag, x, y);
      drawArc();
      fog({ arc: arcValue() }, false);
    });
    const end = async () => {
      if (arcDrag === null) return;
      arcDrag = null;
      E.busy++;
      try { await fog({ arc: arcValue() }, true); await drawCurve(); } finally { E.busy--; }
    };
    svg.addEventListener("pointerup", end);
    svg.addEventListener("pointercancel", end);
    $("arc-enable").addEventListener("change", async () => { drawArc(); await fog({ arc: arcValue() }, true); await drawCurve(); });
  }
  async function drawCurve() {
    const c = await api("/api/curve");
    E.curve = c;
    const svg = $("curve");
    const maxd = c.distance[c.distance.length - 1] || 1;
    const px = (d) => AP + (d / maxd) * AS, py = (f) => AP + (1 - f) * AS;
    const pts = c.distance.map((d, i) => `${px(d).toFixed(1)},${py(c.fog[i]).toFixed(1)}`).join(" ");
    svg.innerHTML = `<rect class="axis" x="${AP}" y="${AP}" width="${AS}" height="${AS}"/>
      <polyline class="curve" points="${pts}"/>
      <text x="${AP}" y="${AP + AS + 12}">0</text><text x="${AP + AS - 70}" y="${AP + AS + 12}">${maxd.toPrecision(3)} ${c.unit}</text>
      <text x="${AP + 2}" y="${AP + 10}">fog 1−τ̂</text>`;
  }

  // ---------------------------------------------------------------- drawing on the photo
  function setupDrawing() {
    const cv = $("draw");
    const ctx = cv.getContext("2d");
    let pts = null, radius = 0;
    const pos = (e) => {
      const r = cv.getBoundingClientRect();
      return [(e.clientX - r.left) * PW / r.width - 0.5, (e.clientY - r.top) * PH / r.height - 0.5];
    };
    const tool = () => panel === "fog" ? document.querySelector("input[name=fog-tool]:checked").value
      : panel === "bokeh" ? document.querySelector("input[name=bokeh-tool]:checked").value : "none";
    cv.addEventListener("pointerdown", async (e) => {
      const t = tool();
      if (t === "none" || !E.ready) return;
      if (t === "focus") {
        const p = toFull(pos(e));
        E.busy++;
        try {
          await api("/api/bokeh", { values: { focus_point: p.map((v) => +v.toFixed(2)) }, commit: true, render: true });
          await refreshState(); fillControls();
          await watch("bokeh", "bokeh preview"); await refreshState(); await refreshView();
        } catch (err) { status(err.message, true); } finally { E.busy--; }
        return;
      }
      pts = [pos(e)];
      radius = +(t === "fg" || t === "bg" ? $("scribble-radius").value : $("brush-radius").value);
      cv.setPointerCapture(e.pointerId);
      ctx.clearRect(0, 0, cv.width, cv.height);
      ctx.lineCap = ctx.lineJoin = "round";
      ctx.lineWidth = 2 * radius;
      ctx.strokeStyle = t === "eraser" ? "rgba(80,160,255,0.5)" : t === "bg" ? "rgba(255,60,60,0.7)"
        : t === "fg" ? "rgba(60,255,60,0.7)" : "rgba(255,140,0,0.5)";
    });
    cv.addEventListener("pointermove", (e) => {
      if (!pts) return;
      const p = pos(e), q = pts[pts.length - 1];
      if (Math.hypot(p[0] - q[0], p[1] - q[1]) < 0.5) return;
      pts.push(p);
      ctx.beginPath(); ctx.moveTo(q[0], q[1]); ctx.lineTo(p[0], p[1]); ctx.stroke();
    });
    const up = async () => {
      if (!pts) return;
      const t = tool(), full = pts.map((p) => toFull(p).map((v) => +v.toFixed(2)));
      pts = null;
      E.busy++;
      try {
        if (t === "brush" || t === "eraser") {
          await api("/api/strokes", { stroke: { points: full, radius_px: +(radius / scale).toFixed(3),
            strength: +$("brush-strength").value, feather: +$("brush-feather").value,
            depth_tolerance: +$("brush-tol").value, erase: t === "eraser" } });
          await refreshState(); fillControls();
          await refreshView();
        } else {
          await api("/api/scribbles", { scribble: { points: full, radius_px: +(radius / scale).toFixed(3), label: t } });
          await refreshState(); fillControls();
          await showOverlay();
          await watch("matte", "matting");
          await refreshState();
          await showOverlay();
        }
      } catch (e) { status(e.message, true); } finally { E.busy--; }
      ctx.clearRect(0, 0, cv.width, cv.height);
    };
    cv.addEventListener("pointerup", up);
    cv.addEventListener("pointercancel", up);
  }

  // ---------------------------------------------------------------- controls
  function heightFogValue() {
    return $("hf-enable").checked ? { falloff_per_m: +$("hf-falloff").value, camera_height_m: +$("hf-height").value,
      pitch_deg: +$("hf-pitch").value } : null;
  }
  function setupControls() {
    const fogRange = { "fog-density": "density_per_m", "fog-omega": "omega", "fog-sigma": "sigma_px" };
    for (const [id, key] of Object.entries(fogRange)) {
      const el = $(id);
      el.addEventListener("input", () => { showOutput(el); fog({ [key]: +el.value }, false); });
      el.addEventListener("change", () => fog({ [key]: +el.value }, true).then(drawCurve));
    }
    $("fog-air").addEventListener("input", () => fog({ air: hexToLin($("fog-air").value) }, false));
    $("fog-air").addEventListener("change", () => fog({ air: hexToLin($("fog-air").value) }, true));
    $("fog-distance").addEventListener("change", () => fog({ distance: $("fog-distance").value }, true).then(drawCurve));
    $("fog-gamma").addEventListener("change", () => fog({ gamma_space: $("fog-gamma").checked }, true));
    for (const id of ["hf-falloff", "hf-height", "hf-pitch"]) {
      $(id).addEventListener("input", () => { showOutput($(id)); if ($("hf-enable").checked) fog({ height_fog: heightFogValue() }, false); });
      $(id).addEventListener("change", () => { if ($("hf-enable").checked) fog({ height_fog: heightFogValue() }, true); });
    }
    $("hf-enable").addEventListener("change", () => fog({ height_fog: heightFogValue() }, true));
    // the physical model (issue 23): its own parameters, re-rendered on the server's prepared preview
    $("fog-model").addEventListener("change", () => fog({ model: $("fog-model").value }, true));
    for (const [id, key] of [["fog-visibility", "visibility_m"], ["fog-layer-top", "layer_top_m"]]) {
      const el = $(id);
      el.addEventListener("input", () => { showOutput(el); fog({ [key]: +el.value }, false); });
      el.addEventListener("change", () => fog({ [key]: +el.value }, true));
    }
    const sunValue = () => ($("sun-auto").checked ? null : [+$("sun-el").value, +$("sun-az").value]);
    for (const id of ["sun-el", "sun-az"]) {
      $(id).addEventListener("input", () => { showOutput($(id)); if (!$("sun-auto").checked) fog({ sun: sunValue() }, false); });
      $(id).addEventListener("change", () => { if (!$("sun-auto").checked) fog({ sun: sunValue() }, true); });
    }
    $("sun-auto").addEventListener("change", () => fog({ sun: sunValue() }, true));
    for (const id of ["brush-radius", "brush-strength", "brush-feather", "brush-tol", "scribble-radius"])
      $(id).addEventListener("input", () => showOutput($(id)));
    $("show-mask").addEventListener("change", showOverlay);
    $("show-matte").addEventListener("change", showOverlay);
    $("strokes-clear").addEventListener("click", async () => {
      await api("/api/strokes", { clear: true }); await refreshState(); fillControls(); await refreshView();
    });
    $("texture-file").addEventListener("change", async () => {
      const f = $("texture-file").files[0];
      if (!f) return;
      try {
        await api("/api/texture", f, { type: f.type || "image/png" });
        await refreshState(); fillControls(); await refreshView();
      } catch (e) { status(e.message, true); }
    });
    $("texture-clear").addEventListener("click", async () => {
      await api("/api/texture/clear", {}); await refreshState(); fillControls(); await refreshView();
    });
    // bokeh
    const bokehSet = async (values, commit) => {
      try {
        await api("/api/bokeh", { values, commit, render: commit });
        if (commit) { await refreshState(); await watch("bokeh", "bokeh preview"); await refreshState(); await refreshView(); }
      } catch (e) { status(e.message, true); }
    };
    for (const id of ["bokeh-f", "bokeh-swirl"]) {
      const el = $(id);
      el.addEventListener("input", () => showOutput(el));
      el.addEventListener("change", () => bokehSet({ [el.dataset.key]: +el.value }, true));
    }
    $("bokeh-aperture").addEventListener("change", () => bokehSet({ aperture: $("bokeh-aperture").value }, true));
    $("bokeh-render").addEventListener("click", () => bokehSet({}, true));
    $("scribbles-clear").addEventListener("click", async () => {
      await api("/api/scribbles", { clear: true }); await refreshState(); fillControls(); await showOverlay();
    });
    // star
    const starSet = async (values) => {
      try {
        await api("/api/star", { values, commit: true, render: true });
        await refreshState(); await watch("star", "stars"); await refreshState(); await refreshView();
      } catch (e) { status(e.message, true); }
    };
    for (const id of ["star-strength", "star-variations"]) {
      const el = $(id);
      el.addEventListener("input", () => showOutput(el));
      el.addEventListener("change", () => starSet({ [el.dataset.key]: +el.value }));
    }
    $("star-texture").addEventListener("change", () => starSet({ texture: $("star-texture").value }));
    $("highlights").addEventListener("change", (e) => {
      if (!e.target.classList.contains("hl-toggle")) return;
      const off = [...document.querySelectorAll(".hl-toggle")].filter((c) => !c.checked).map((c) => +c.dataset.index);
      starSet({ disabled: off });
    });
    // depth
    $("depth-kind").addEventListener("change", refreshView);
    $("depth-refine").addEventListener("change", async () => {
      try {
        await api("/api/refine", { method: $("depth-refine").value });
        await watch("refine", "refinement"); await refreshState(); fillControls(); await refreshView();
      } catch (e) {
        // the server keeps the previous strategy when one fails: show it again, with the reason
        try { await refreshState(); fillControls(); } catch (e2) { /* keep the message below */ }
        status(`refinement failed: ${e.message}`, true);
      }
    });
    // history, split, export
    const step = async (which) => {
      await api("/api/" + which, {}); await refreshState(); fillControls();
      if (S.jobs.refine.state === "running") await watch("refine", "refinement");
      await refreshView(); if (panel === "fog") await drawCurve();
    };
    $("undo").addEventListener("click", () => step("undo"));
    $("redo").addEventListener("click", () => step("redo"));
    document.addEventListener("keydown", (e) => {
      if (!(e.ctrlKey || e.metaKey)) return;
      if (e.key === "z" && !e.shiftKey) { e.preventDefault(); step("undo"); }
      if (e.key === "y" || (e.key === "z" && e.shiftKey)) { e.preventDefault(); step("redo"); }
    });
    const split = () => {
      $("viewer").classList.toggle("split", $("split").checked);
      const v = +$("split-pos").value;
      $("before-clip").style.clipPath = `inset(0 ${100 - v}% 0 0)`;
      $("split-line").style.left = v + "%";
    };
    $("split").addEventListener("change", split);
    $("split-pos").addEventListener("input", split);
    $("export").addEventListener("click", async () => {
      const effect = panel === "depth" ? "fog" : panel;
      E.lastExport = null;
      try {
        await api("/api/export", { effect });
        const j = await watch("export", `export (${effect}, full resolution)`);
        E.lastExport = j.result;
        $("export-result").textContent = `written to ${j.result.folder}: ${Object.values(j.result.files).join(", ")}`;
      } catch (e) { status(e.message, true); }
    });
    // tabs
    document.querySelectorAll("#tabs button").forEach((b) => b.addEventListener("click", async () => {
      E.busy++;
      try { await switchPanel(b); } catch (e) { status(e.message, true); } finally { E.busy--; }
    }));
  }
  async function switchPanel(b) {
    {
      panel = b.dataset.panel;
      document.querySelectorAll("#tabs button").forEach((x) => x.classList.toggle("active", x === b));
      document.querySelectorAll(".panel").forEach((p) => { p.hidden = p.id !== "panel-" + panel; });
      E.panel = panel;
      await refreshView();
      if (panel === "star" && S.jobs.star.state === "idle") {
        await api("/api/star", { commit: false, render: true }); await watch("star", "stars"); await refreshState(); await refreshView();
      }
    }
  }

  // ---------------------------------------------------------------- start
  async function start() {
    setupControls();
    setupArc();
    setupDrawing();
    $("before").src = "/api/preview/original";
    for (;;) {
      try { await refreshState(); } catch (e) { status(e.message, true); return; }
      const d = S.jobs.depth;
      $("progress").hidden = d.state !== "running";
      $("progress").value = d.fraction;
      if (d.state === "error") { status("depth failed: " + d.error, true); return; }
      if (S.ready) break;
      status(`depth: ${d.message} (${d.elapsed_s ?? 0} s)`);
      await new Promise((r) => setTimeout(r, 150));
    }
    $("progress").hidden = true;
    [PW, PH] = S.preview; scale = S.scale;
    const cv = $("draw");
    cv.width = PW; cv.height = PH;
    $("viewer").style.width = PW + "px";      // at most the preview's size, shrunk to fit the window
    $("viewer").style.aspectRatio = `${PW} / ${PH}`;
    fillControls();
    await refreshView();
    await drawCurve();
    E.ready = true;
    E.panel = panel;
    status(`ready: ${S.size[0]}×${S.size[1]}, preview ${PW}×${PH}`);
  }
  start();
})();
