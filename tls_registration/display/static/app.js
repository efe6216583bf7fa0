// Field display: plan view of the network from /api/state (SSE /events) and /api/map.
// Every string from the graph goes into the DOM as textContent or an attribute, never as HTML.
"use strict";
(function () {
  const SVGNS = "http://www.w3.org/2000/svg";
  const $ = (id) => document.getElementById(id);
  const box = $("planbox"), svg = $("plan"), canvas = $("map");
  let state = null, plan = null, mapRev = -1, view = null, userView = false, selected = null;

  function el(tag, attrs, parent) {
    const e = document.createElementNS(SVGNS, tag);
    for (const k in attrs) e.setAttribute(k, String(attrs[k]));
    if (parent) parent.appendChild(e);
    return e;
  }
  function clear(node) { while (node.firstChild) node.removeChild(node.firstChild); }
  function title(node, text) { const t = el("title", {}, node); t.textContent = text; }

  // ------------------------------------------------------------------ view (world m -> px, +y up)
  function bounds() {
    let x0 = Infinity, y0 = Infinity, x1 = -Infinity, y1 = -Infinity;
    const add = (x, y) => { if (x === null || y === null) return; x0 = Math.min(x0, x); x1 = Math.max(x1, x); y0 = Math.min(y0, y); y1 = Math.max(y1, y); };
    if (state) for (const s of state.scans) add(s.x, s.y);
    if (plan && plan.n && plan.bbox) { add(plan.bbox[0], plan.bbox[1]); add(plan.bbox[2], plan.bbox[3]); }
    if (!isFinite(x0)) { x0 = -5; y0 = -5; x1 = 5; y1 = 5; }
    const pad = Math.max(1, 0.05 * Math.max(x1 - x0, y1 - y0));
    return [x0 - pad, y0 - pad, x1 + pad, y1 + pad];
  }
  function fit() {
    const [x0, y0, x1, y1] = bounds();
    const w = box.clientWidth, h = box.clientHeight;
    const s = Math.min(w / (x1 - x0), h / (y1 - y0));
    view = { s: s, ox: w / 2 - s * (x0 + x1) / 2, oy: h / 2 + s * (y0 + y1) / 2 };
  }
  const px = (x) => view.ox + view.s * x;
  const py = (y) => view.oy - view.s * y;

  // ------------------------------------------------------------------ map (canvas)
  function drawMap() {
    const dpr = window.devicePixelRatio || 1, w = box.clientWidth, h = box.clientHeight;
    canvas.width = Math.round(w * dpr); canvas.height = Math.round(h * dpr);
    const ctx = canvas.getContext("2d");
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    ctx.clearRect(0, 0, w, h);
    if (!plan || !plan.n || !view) return;
    const sz = Math.max(1, plan.res * view.s), xy = plan.xy, z = plan.z;
    for (let i = 0, k = 0; i < xy.length; i += 2, k++) {
      const g = 222 - Math.round(0.75 * z[k]);       // tall (walls, furniture) dark, flat (floor, ceiling) light
      ctx.fillStyle = "rgb(" + g + "," + g + "," + (g + 8) + ")";
      ctx.fillRect(px(plan.x0 + xy[i] * plan.res), py(plan.y0 + (xy[i + 1] + 1) * plan.res), sz, sz);
    }
  }

  // ------------------------------------------------------------------ network (svg)
  function drawPlan() {
    if (!state) return;
    if (!view || !userView) fit();
    const byId = {};
    for (const s of state.scans) byId[s.id] = s;
    const G = { edges: $("edges"), ell: $("ellipses"), arrows: $("arrows"), guides: $("guides"), scans: $("scans") };
    for (const k in G) clear(G[k]);
    for (const r of state.regs) {
      const a = byId[r.a], b = byId[r.b];
      if (!a || !b || a.x === null || b.x === null) continue;
      const ln = el("line", { x1: px(a.x), y1: py(a.y), x2: px(b.x), y2: py(b.y), "class": "reg c-" + r.c,
        "data-a": r.a, "data-b": r.b, "data-class": r.c }, G.edges);
      title(ln, r.a + " \u2192 " + r.b + ": " + (r.c === "removed" ? "removed as a blunder" : r.c) +
        (r.rd === null ? "" : " (r = " + r.rd.toFixed(2) + ")") + (r.r ? "\n" + r.r : ""));
    }
    // stationing ellipses, exaggerated so the median one is about 0.4 m on the plan
    const sig = state.scans.filter((s) => s.e && s.e[0] > 0).map((s) => s.e[0]).sort((p, q) => p - q);
    let k = 1;
    if (sig.length) { const med = sig[Math.floor(sig.length / 2)]; k = Math.pow(10, Math.round(Math.log10(0.4 / med))); }
    $("ellscale").textContent = sig.length ? "ellipses: stationing accuracy (1\u03c3) \u00d7 " + k.toLocaleString("en") : "";
    for (const s of state.scans) {
      if (!s.e || s.x === null || !(s.e[0] > 0)) continue;
      const e = el("ellipse", { cx: 0, cy: 0, rx: Math.max(1, s.e[0] * k * view.s), ry: Math.max(1, s.e[1] * k * view.s), "class": "ell",
        transform: "translate(" + px(s.x) + "," + py(s.y) + ") rotate(" + (-s.e[2] * 180 / Math.PI) + ")" }, G.ell);
      title(e, s.id + ": stationing accuracy " + (s.mm === null ? "?" : s.mm.toFixed(1) + " mm"));
    }
    const L = Math.max(30, 1.2 * state.spacing_m * view.s * 0.35);
    for (const a of state.arrows) {
      const x = px(a.x), y = py(a.y);
      const ln = el("line", { x1: x - a.dx * L / 2, y1: y + a.dy * L / 2, x2: x + a.dx * L / 2, y2: y - a.dy * L / 2,
        "class": "weak-arrow", "marker-end": "url(#arrowhead)", "marker-start": "url(#arrowhead)" }, G.arrows);
      title(ln, a.a + " \u2192 " + a.b + ": " + a.t);
    }
    for (const g of state.guides) {
      el("line", { x1: px(g.x), y1: py(g.y), x2: px(g.tx), y2: py(g.ty), "class": "guide", "marker-end": "url(#guidehead)" }, G.guides);
      const c = el("circle", { cx: px(g.tx), cy: py(g.ty), r: Math.max(10, 1.0 * view.s), "class": "guide-spot" }, G.guides);
      title(c, g.t);
      const t = el("text", { x: px(g.tx) + 12, y: py(g.ty) - 12, "class": "guide-label" }, G.guides);
      t.textContent = "next setup";
    }
    const R = Math.max(7, Math.min(14, 0.25 * view.s));
    for (const s of state.scans) {
      if (s.x === null) continue;
      const g = el("g", { "class": "scan st-" + s.st + " src-" + s.src + (selected === s.id ? " sel" : ""),
        "data-id": s.id, "data-status": s.st, transform: "translate(" + px(s.x) + "," + py(s.y) + ")" }, G.scans);
      el("circle", { r: R }, g);
      const t = el("text", { x: R + 2, y: -R + 2 }, g);
      t.textContent = String(s.n);
      title(g, s.id + " \u2014 " + s.st + (s.src === "prior" ? " (at its prior)" : "") + (s.r ? "\n" + s.r : ""));
      g.addEventListener("click", () => { selected = s.id; showSelected(); drawPlan(); });
    }
    // scale bar
    const m = Math.pow(10, Math.floor(Math.log10(120 / view.s)));
    const nice = [1, 2, 5, 10].map((f) => f * m).filter((v) => v * view.s <= 160).pop() || m;
    $("scale").textContent = "scale: " + Math.round(nice * view.s) + " px = " + nice + " m";
  }

  function showSelected() {
    const p = $("selected");
    const s = state && state.scans.find((x) => x.id === selected);
    if (!s) { p.textContent = "tap a scan for details"; p.className = "muted"; return; }
    p.className = "";
    p.textContent = s.id + " \u2014 " + s.st + (s.mm !== null ? ", stationing " + s.mm.toFixed(1) + " mm" : "") + (s.r ? ": " + s.r : "");
  }

  function drawLists() {
    const c = state.counts;
    for (const k of ["registered", "flagged", "pending", "failed"]) $("n-" + k).textContent = String(c[k] || 0);
    const W = $("warnings"); clear(W);
    $("n-warnings").textContent = String(state.warnings.length);
    if (!state.warnings.length) { const li = document.createElement("li"); li.className = "none"; li.textContent = "no warnings"; W.appendChild(li); }
    for (const w of state.warnings) {
      const li = document.createElement("li");
      li.className = "warning lvl-" + w.lvl;
      li.dataset.kind = w.k; li.dataset.subject = w.s.join(" ");
      const t = document.createElement("span"); t.className = "t"; t.textContent = w.t; li.appendChild(t);
      if (w.g) { const g = document.createElement("span"); g.className = "g"; g.textContent = "\u2192 " + w.g; li.appendChild(g); }
      li.addEventListener("click", () => { selected = w.s[w.s.length - 1] || null; showSelected(); drawPlan(); });
      W.appendChild(li);
    }
    const U = $("guidance"); clear(U);
    const gs = state.guides.map((g) => g.t);
    if (!gs.length) { const li = document.createElement("li"); li.className = "none"; li.textContent = state.scans.length ? "the network is closed: continue as planned" : "no scans yet"; U.appendChild(li); }
    for (const t of gs) { const li = document.createElement("li"); li.className = "guide-item"; li.textContent = t; U.appendChild(li); }
    const gt = state.global;
    $("globaltest").textContent = gt && gt.text ? "global test " + gt.text : "\u2013";
    const age = state.last_adjustment ? Math.max(0, Math.round(state.time - state.last_adjustment)) : null;
    const sess = state.session > 1 ? "session " + state.session + " (graph restarted) \u00b7 " : "";
    $("adjusted").textContent = sess + (state.adjustments ? "adjustment #" + state.adjustments + " (" + (age === null ? "" : age + " s ago") + ")" : "waiting for the first adjustment");
    document.body.dataset.session = String(state.session);
    document.body.dataset.rev = String(state.rev);
    document.body.dataset.adjustments = String(state.adjustments);
    showSelected();
  }

  function loadMap(rev) {
    fetch("/api/map?rev=" + rev, { cache: "no-store" }).then((r) => r.json()).then((m) => {
      plan = m; mapRev = m.rev;
      if (!userView) fit();
      drawMap(); drawPlan();
      document.body.dataset.mapPoints = String(m.n);
    }).catch(() => { mapRev = -1; });
  }

  function onState(s) {
    state = s;
    drawLists(); drawPlan();
    if (s.map_rev !== mapRev) { mapRev = s.map_rev; loadMap(s.map_rev); } else drawMap();
  }

  // ------------------------------------------------------------------ live updates
  function connect() {
    const conn = $("conn");
    const es = new EventSource("/events");
    es.addEventListener("state", (ev) => { conn.textContent = "live"; conn.className = "conn-live"; onState(JSON.parse(ev.data)); });
    es.onerror = () => { conn.textContent = "reconnecting\u2026"; conn.className = "conn-lost"; };
  }

  // ------------------------------------------------------------------ zoom / pan (mouse and touch)
  function zoom(f, cx, cy) {
    if (!view) return;
    userView = true;
    view.ox = cx - f * (cx - view.ox); view.oy = cy - f * (cy - view.oy); view.s *= f;
    drawMap(); drawPlan();
  }
  $("fit").addEventListener("click", () => { userView = false; fit(); drawMap(); drawPlan(); });
  $("zin").addEventListener("click", () => zoom(1.5, box.clientWidth / 2, box.clientHeight / 2));
  $("zout").addEventListener("click", () => zoom(1 / 1.5, box.clientWidth / 2, box.clientHeight / 2));
  box.addEventListener("wheel", (e) => { e.preventDefault(); const r = box.getBoundingClientRect(); zoom(e.deltaY < 0 ? 1.2 : 1 / 1.2, e.clientX - r.left, e.clientY - r.top); }, { passive: false });
  let drag = null;
  box.addEventListener("pointerdown", (e) => { if (e.target.closest && e.target.closest("#tools")) return; drag = { x: e.clientX, y: e.clientY }; });
  window.addEventListener("pointerup", () => { drag = null; });
  window.addEventListener("pointermove", (e) => {
    if (!drag || !view) return;
    const dx = e.clientX - drag.x, dy = e.clientY - drag.y;
    if (Math.abs(dx) + Math.abs(dy) < 3) return;
    userView = true; view.ox += dx; view.oy += dy; drag = { x: e.clientX, y: e.clientY };
    drawMap(); drawPlan();
  });
  window.addEventListener("resize", () => { if (!userView) fit(); drawMap(); drawPlan(); });

  fetch("/api/state", { cache: "no-store" }).then((r) => r.json()).then(onState).catch(() => {});
  connect();
})();
