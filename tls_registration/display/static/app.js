// Field display: plan view of the network from /api/state (SSE /events) and /api/map.
// Every string from the graph goes into the DOM as textContent or an attribute, never as HTML.
// Writes (a scan placed by hand, a link excluded) carry the token of the address the display printed.
"use strict";
(function () {
  const SVGNS = "http://www.w3.org/2000/svg";
  const $ = (id) => document.getElementById(id);
  const box = $("planbox"), svg = $("plan"), canvas = $("map");
  let state = null, plan = null, mapRev = -1, view = null, userView = false;
  let selected = null;           // {kind: "scan"|"link", id | a, b}
  let move = null;               // {id, x, y, yaw, x0, y0} while a scan is placed by hand
  let lastLive = null;           // time of the last event received
  const SHAPES = {
    registered: (g, R) => el("circle", { r: R, "class": "shape st-registered" }, g),
    flagged: (g, R) => el("path", { d: "M0," + (-1.3 * R) + " L" + 1.3 * R + ",0 L0," + 1.3 * R + " L" + (-1.3 * R) + ",0 Z", "class": "shape st-flagged" }, g),
    pending: (g, R) => el("circle", { r: R, "class": "shape st-pending" }, g),
    failed: (g, R) => el("path", { d: "M" + -R + "," + -R + " L" + R + "," + R + " M" + R + "," + -R + " L" + -R + "," + R, "class": "shape st-failed" }, g),
  };
  const WORDS = { registered: "registered", flagged: "to check", pending: "pending", failed: "failed" };
  const LINKWORDS = { controlled: "checked by other links", weak: "weakly checked by other links",
    uncontrolled: "not checked by any other link", removed: "left out by the adjustment", unknown: "not adjusted yet" };

  // ------------------------------------------------------------------ token (as Jupyter: ?token=...)
  (function () {
    const q = new URLSearchParams(window.location.search);
    if (q.get("token")) {
      try { sessionStorage.setItem("tls-token", q.get("token")); } catch (e) { /* private mode */ }
      window.tlsToken = q.get("token");
      q.delete("token");
      const rest = q.toString();
      history.replaceState(null, "", window.location.pathname + (rest ? "?" + rest : ""));
    }
  })();
  function token() {
    if (window.tlsToken) return window.tlsToken;
    try { return sessionStorage.getItem("tls-token") || ""; } catch (e) { return ""; }
  }
  function post(path, body) {
    return fetch(path, { method: "POST", cache: "no-store", headers: { "Content-Type": "application/json", "X-TLS-Token": token() },
      body: JSON.stringify(body) }).then((r) => r.text().then((t) => {
      let j = null; try { j = JSON.parse(t); } catch (e) { j = { ok: false, error: t }; }
      j.status = r.status; return j;
    }));
  }

  function el(tag, attrs, parent) {
    const e = document.createElementNS(SVGNS, tag);
    for (const k in attrs) e.setAttribute(k, String(attrs[k]));
    if (parent) parent.appendChild(e);
    return e;
  }
  function hel(tag, cls, text, parent) {
    const e = document.createElement(tag);
    if (cls) e.className = cls;
    if (text !== undefined && text !== null) e.textContent = text;
    if (parent) parent.appendChild(e);
    return e;
  }
  function clear(node) { while (node.firstChild) node.removeChild(node.firstChild); }
  function title(node, text) { const t = el("title", {}, node); t.textContent = text; }
  function cssVar(name) { return getComputedStyle(document.body).getPropertyValue(name).trim(); }
  function mm(v) {
    if (v === null || v === undefined) return "?";
    if (v >= 1000) return (v / 1000).toFixed(2) + " m";
    if (v >= 100) return (v / 10).toFixed(0) + " cm";
    if (v >= 20) return (v / 10).toFixed(1) + " cm";
    return (v < 1 ? v.toPrecision(2) : v.toFixed(1)) + " mm";
  }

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
  const wx = (X) => (X - view.ox) / view.s;
  const wy = (Y) => (view.oy - Y) / view.s;

  // ------------------------------------------------------------------ map (canvas)
  function drawMap() {
    const dpr = window.devicePixelRatio || 1, w = box.clientWidth, h = box.clientHeight;
    canvas.width = Math.round(w * dpr); canvas.height = Math.round(h * dpr);
    const ctx = canvas.getContext("2d");
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    ctx.clearRect(0, 0, w, h);
    if (!plan || !plan.n || !view) return;
    // tall (walls, furniture) dark, flat (floor, ceiling) lighter, but never below 3:1 on the plan
    const lo = hex(cssVar("--gfx-map-light")), hi = hex(cssVar("--gfx-map-dark"));
    const sz = Math.max(1, plan.res * view.s), xy = plan.xy, z = plan.z;
    for (let i = 0, k = 0; i < xy.length; i += 2, k++) {
      const f = z[k] / 255;
      ctx.fillStyle = "rgb(" + Math.round(lo[0] + f * (hi[0] - lo[0])) + "," + Math.round(lo[1] + f * (hi[1] - lo[1])) + "," + Math.round(lo[2] + f * (hi[2] - lo[2])) + ")";
      ctx.fillRect(px(plan.x0 + xy[i] * plan.res), py(plan.y0 + (xy[i + 1] + 1) * plan.res), sz, sz);
    }
  }
  function hex(c) { const m = /#?([0-9a-f]{2})([0-9a-f]{2})([0-9a-f]{2})/i.exec(c) || [0, "99", "99", "99"]; return [parseInt(m[1], 16), parseInt(m[2], 16), parseInt(m[3], 16)]; }

  // ------------------------------------------------------------------ network (svg)
  function drawPlan() {
    if (!state) return;
    if (!view || !userView) fit();
    const byId = {};
    for (const s of state.scans) byId[s.id] = s;
    const G = { edges: $("edges"), ell: $("ellipses"), arrows: $("arrows"), guides: $("guides"), scans: $("scans"), ghost: $("ghost") };
    for (const k in G) clear(G[k]);
    for (const r of state.regs) {
      const a = byId[r.a], b = byId[r.b];
      if (!a || !b || a.x === null || b.x === null) continue;
      const isSel = selected && selected.kind === "link" && selected.a === r.a && selected.b === r.b;
      el("line", { x1: px(a.x), y1: py(a.y), x2: px(b.x), y2: py(b.y), "class": "reg c-" + r.c + (isSel ? " sel" : ""),
        "data-a": r.a, "data-b": r.b, "data-class": r.c }, G.edges);
      const hit = el("line", { x1: px(a.x), y1: py(a.y), x2: px(b.x), y2: py(b.y), "class": "reg-hit", "data-a": r.a, "data-b": r.b }, G.edges);
      title(hit, r.a + " \u2192 " + r.b + ": " + LINKWORDS[r.c]);
      hit.addEventListener("click", (e) => { e.stopPropagation(); select({ kind: "link", a: r.a, b: r.b }); });
    }
    // stationing ellipses, exaggerated so the median one is about 0.4 m on the plan
    const sig = state.scans.filter((s) => s.e && s.e[0] > 0).map((s) => s.e[0]).sort((p, q) => p - q);
    let k = 1;
    if (sig.length) { const med = sig[Math.floor(sig.length / 2)]; k = Math.pow(10, Math.round(Math.log10(0.4 / med))); }
    $("ellscale").textContent = sig.length ? "ellipses: stationing accuracy (1\u03c3) \u00d7 " + k.toLocaleString("en") : "";
    for (const s of state.scans) {
      if (!s.e || s.x === null || !(s.e[0] > 0)) continue;
      el("ellipse", { cx: 0, cy: 0, rx: Math.max(1, s.e[0] * k * view.s), ry: Math.max(1, s.e[1] * k * view.s), "class": "ell",
        transform: "translate(" + px(s.x) + "," + py(s.y) + ") rotate(" + (-s.e[2] * 180 / Math.PI) + ")" }, G.ell);
    }
    const L = Math.max(30, 1.2 * state.spacing_m * view.s * 0.35);
    for (const a of state.arrows) {
      const x = px(a.x), y = py(a.y);
      el("line", { x1: x - a.dx * L / 2, y1: y + a.dy * L / 2, x2: x + a.dx * L / 2, y2: y - a.dy * L / 2,
        "class": "weak-arrow", "marker-end": "url(#arrowhead)", "marker-start": "url(#arrowhead)" }, G.arrows);
    }
    for (const g of state.guides) {
      el("line", { x1: px(g.x), y1: py(g.y), x2: px(g.tx), y2: py(g.ty), "class": "guide", "marker-end": "url(#guidehead)" }, G.guides);
      const c = el("circle", { cx: px(g.tx), cy: py(g.ty), r: Math.max(12, 1.0 * view.s), "class": "guide-spot" }, G.guides);
      title(c, g.t);
      const t = el("text", { x: px(g.tx) + 14, y: py(g.ty) - 14, "class": "guide-label" }, G.guides);
      t.textContent = "next setup";
    }
    const R = Math.max(8, Math.min(14, 0.25 * view.s));
    for (const s of state.scans) {
      if (s.x === null && !(move && move.id === s.id)) continue;
      const isSel = selected && selected.kind === "scan" && selected.id === s.id;
      const g = el("g", { "class": "scan st-" + s.st + " src-" + s.src + (isSel ? " sel" : ""),
        "data-id": s.id, "data-status": s.st, transform: "translate(" + px(s.x) + "," + py(s.y) + ")" }, G.scans);
      if (s.x === null) g.setAttribute("display", "none");
      el("circle", { r: R + 10, "class": "hit" }, g);
      if (isSel) el("circle", { r: R + 6, "class": "ring" }, g);
      (SHAPES[s.st] || SHAPES.pending)(g, R);
      const t = el("text", { x: R + 4, y: -R - 2 }, g);
      t.textContent = String(s.n);
      title(g, s.id + " \u2014 " + (WORDS[s.st] || s.st) + (s.src === "prior" ? " (at its prior)" : ""));
      g.addEventListener("click", (e) => { e.stopPropagation(); if (!move) select({ kind: "scan", id: s.id }); });
    }
    if (move) {
      const g = el("g", { "class": "ghost", "data-id": move.id, transform: "translate(" + px(move.x) + "," + py(move.y) + ")" }, G.ghost);
      el("circle", { r: R + 14, fill: "transparent", "class": "grab" }, g);
      el("circle", { r: R + 4, "class": "shape" }, g);
      const Lh = 3 * R;
      el("line", { x1: 0, y1: 0, x2: Lh * Math.cos(move.yaw), y2: -Lh * Math.sin(move.yaw), "marker-end": "url(#guidehead)" }, g);
    }
    // scale bar
    const m = Math.pow(10, Math.floor(Math.log10(120 / view.s)));
    const nice = [1, 2, 5, 10].map((f) => f * m).filter((v) => v * view.s <= 160).pop() || m;
    $("scale").textContent = "scale: " + Math.round(nice * view.s) + " px = " + nice + " m";
  }

  // ------------------------------------------------------------------ details of the tapped item (on top)
  function select(sel) {
    selected = sel;
    showSelected(true); drawPlan();
  }
  function row(parent, label, text, cls) { const p = hel("p", cls || "", null, parent); hel("b", "", label + ": ", p); p.appendChild(document.createTextNode(text)); return p; }
  function showSelected(scrollUp) {
    const d = $("details");
    clear(d);
    d.className = selected ? "sel" : "muted";
    if (!selected || !state) { hel("p", "", "tap a scan or a link for details", d).id = "selected"; return; }
    if (selected.kind === "scan") showScan(d); else showLink(d);
    if (selected.reply) drawReply(d, selected.reply.status, selected.reply.text);
    if (scrollUp) { const aside = d.parentElement; aside.scrollTop = 0; if (window.innerHeight < document.body.scrollHeight) d.scrollIntoView({ block: "nearest" }); }
  }
  function showScan(d) {
    const s = state.scans.find((x) => x.id === selected.id);
    if (!s) { hel("p", "", selected.id + " is no longer in the network", d); return; }
    d.dataset.kind = "scan"; d.dataset.id = s.id;
    hel("h3", "", s.id + " \u2014 " + (WORDS[s.st] || s.st), d);
    if (s.mm !== null) row(d, "stationing accuracy", mm(s.mm));
    if (s.src === "prior") hel("p", "", "shown at its prior (sensors): not registered", d);
    const short = (s.r || "").split(/;\s*/)[0];
    if (short) hel("p", "", short, d);
    const rest = (s.r || "").split(/;\s*/).slice(1);
    if (rest.length) { const det = hel("details", "", null, d); hel("summary", "", "more", det); for (const t of rest) hel("p", "stats", t, det); }
    const acts = hel("div", "acts", null, d);
    if (s.st === "failed" || s.st === "flagged" || s.src === "prior") {
      const b = hel("button", "", "place by hand", acts);
      b.id = "placebtn"; b.type = "button";
      b.addEventListener("click", () => startMove(s));
    }
  }
  function showLink(d) {
    const r = state.regs.find((x) => x.a === selected.a && x.b === selected.b);
    if (!r) { hel("p", "", "link " + selected.a + " \u2192 " + selected.b + " is no longer drawn", d); return; }
    d.dataset.kind = "link"; d.dataset.a = r.a; d.dataset.b = r.b;
    hel("h3", "", "link " + r.a + " \u2192 " + r.b, d);
    hel("p", "", LINKWORDS[r.c] || r.c, d);
    if (r.ov !== null && r.ov !== undefined) row(d, "overlap", Math.round(100 * r.ov) + " %").dataset.k = "overlap";
    if (r.md !== null && r.md !== undefined) row(d, "cloud-to-cloud", "median " + mm(r.md) + ", 95 % within " + mm(r.p95)).dataset.k = "c2c";
    if (r.fx !== null && r.fx !== undefined) row(d, "if it were wrong", (r.st === "removed" ? "putting it back" : "removing it") + " moves the scans by up to " + mm(r.fx));
    const det = hel("details", "", null, d); hel("summary", "", "statistics", det);
    if (r.rd !== null) hel("p", "stats", "partial redundancy r = " + r.rd.toFixed(2), det);
    if (r.res !== null && r.res !== undefined) hel("p", "stats", "adjustment residual " + r.res.toFixed(3) + " mm", det);
    if (r.rms !== null && r.rms !== undefined) hel("p", "stats", "ICP RMS " + r.rms.toFixed(2) + " mm", det);
    if (r.r) hel("p", "stats", r.r, det);
    const acts = hel("div", "acts", null, d);
    const sb = hel("button", "", "slice", acts); sb.id = "slicebtn"; sb.type = "button";
    sb.addEventListener("click", () => openSlice(r.a, r.b));
    if (r.st !== "removed") {
      const xb = hel("button", "", "exclude this link", acts); xb.id = "excludebtn"; xb.type = "button";
      xb.addEventListener("click", () => {
        if (!window.confirm("Exclude link " + r.a + " \u2192 " + r.b + " from the network?")) return;
        post("/api/exclude_link", { a: r.a, b: r.b }).then((j) => say(d, j, "exclusion sent: the network is adjusted again without it"));
      });
    }
  }
  function say(parent, j, okText) {
    const text = j.status === 200 ? okText : (j.status === 403 ? "refused: " + (j.error || "open the address with the token the display printed") : "not sent: " + (j.error || j.status));
    // kept with the selection: the details are drawn again at every update of the network (the graph's
    // answer to this very request among them), and the crew's confirmation must not vanish with it
    if (selected) selected.reply = { status: String(j.status), text: text };
    drawReply(parent, String(j.status), text);
  }
  function drawReply(parent, status, text) {
    const p = hel("p", "reply", null, parent);
    p.dataset.status = status;
    p.textContent = text;
  }

  // ------------------------------------------------------------------ a scan placed by hand
  function startMove(s) {
    const q = s.x !== null ? s : { x: (bounds()[0] + bounds()[2]) / 2, y: (bounds()[1] + bounds()[3]) / 2 };
    move = { id: s.id, x: q.x, y: q.y, yaw: s.yaw !== undefined && s.yaw !== null ? s.yaw : 0, drag: null };
    $("movebar").hidden = false;
    $("movetext").textContent = "drag " + s.id + " to where it was set up, turn it, then send";
    drawPlan();
  }
  function endMove() { move = null; $("movebar").hidden = true; drawPlan(); }
  $("rotl").addEventListener("click", () => { if (move) { move.yaw += 5 * Math.PI / 180; drawPlan(); } });
  $("rotr").addEventListener("click", () => { if (move) { move.yaw -= 5 * Math.PI / 180; drawPlan(); } });
  $("movecancel").addEventListener("click", endMove);
  $("movesend").addEventListener("click", () => {
    if (!move) return;
    // the precision of the gesture: 12 screen pixels at this zoom (at least 5 cm), the turn step
    const body = { scan: move.id, x: +move.x.toFixed(3), y: +move.y.toFixed(3), yaw_deg: +(move.yaw * 180 / Math.PI).toFixed(2),
      sigma_xy_m: +Math.min(100, Math.max(0.05, 12 / view.s)).toFixed(3), sigma_yaw_deg: 5 };
    const id = move.id;
    post("/api/manual_prealignment", body).then((j) => {
      endMove(); select({ kind: "scan", id: id });
      say($("details"), j, "sent as a prior (\u00b1" + body.sigma_xy_m + " m, \u00b15\u00b0): " + id + " is registered again from there");
    });
  });

  // ------------------------------------------------------------------ slice view of a link
  function openSlice(a, b) {
    $("slicebox").hidden = false;
    $("slicetitle").textContent = "slice through " + a + " and " + b + " (vertical, 8 cm thick)";
    $("slicelegend").textContent = "loading\u2026";
    fetch("/api/slice?a=" + encodeURIComponent(a) + "&b=" + encodeURIComponent(b) + "&thickness=0.08", { cache: "no-store" })
      .then((r) => r.json()).then((sl) => drawSlice(sl, a, b)).catch(() => { $("slicelegend").textContent = "no slice"; });
  }
  $("sliceclose").addEventListener("click", () => { $("slicebox").hidden = true; });
  function drawSlice(sl, a, b) {
    const c = $("slice"), box2 = c.getBoundingClientRect(), dpr = window.devicePixelRatio || 1;
    c.width = Math.round(box2.width * dpr); c.height = Math.round(box2.height * dpr);
    const ctx = c.getContext("2d"); ctx.setTransform(dpr, 0, 0, dpr, 0, 0); ctx.clearRect(0, 0, box2.width, box2.height);
    const leg = $("slicelegend"); clear(leg);
    if (sl.error) { leg.textContent = sl.error; c.dataset.na = "0"; c.dataset.nb = "0"; return; }
    let u0 = Infinity, u1 = -Infinity, z0 = Infinity, z1 = -Infinity;
    for (const arr of [sl.pa, sl.pb]) for (let i = 0; i < arr.length; i += 2) { u0 = Math.min(u0, arr[i]); u1 = Math.max(u1, arr[i]); z0 = Math.min(z0, arr[i + 1]); z1 = Math.max(z1, arr[i + 1]); }
    if (!isFinite(u0)) { leg.textContent = "no points in the slab"; return; }
    const W = box2.width, H = box2.height - 30, s = Math.min((W - 20) / Math.max(u1 - u0, 0.1), (H - 20) / Math.max(z1 - z0, 0.1));
    const X = (u) => 10 + (u - u0) * s, Y = (z) => 10 + (z1 - z) * s;
    const col = { pa: cssVar("--gfx-scan-a"), pb: cssVar("--gfx-scan-b") };
    const r = Math.round(Math.max(2, Math.min(4, 0.01 * s)));
    for (const key of ["pa", "pb"]) {
      ctx.fillStyle = col[key];
      const arr = sl[key];
      for (let i = 0; i < arr.length; i += 2) ctx.fillRect(Math.round(X(arr[i])) - 1, Math.round(Y(arr[i + 1])) - 1, r, r);
    }
    // scale bar
    const m = Math.pow(10, Math.floor(Math.log10(150 / s)));
    const nice = [1, 2, 5, 10].map((f) => f * m).filter((v) => v * s <= 200).pop() || m;
    ctx.fillStyle = cssVar("--text-main"); ctx.fillRect(12, box2.height - 18, nice * s, 5);
    ctx.font = "16px system-ui, sans-serif"; ctx.fillText((nice >= 1 ? nice + " m" : Math.round(nice * 100) + " cm"), 18 + nice * s, box2.height - 12);
    c.dataset.na = String(sl.n_pa); c.dataset.nb = String(sl.n_pb); c.dataset.scale = String(nice);
    hel("span", "sw-a", "\u25A0 " + a + " (" + sl.n_pa + " points)", leg);
    leg.appendChild(document.createTextNode("   "));
    hel("span", "sw-b", "\u25A0 " + b + " (" + sl.n_pb + " points)", leg);
    leg.appendChild(document.createTextNode("   a wall seen twice is doubled: the link is off"));
  }

  // ------------------------------------------------------------------ lists
  function warningItem(w, parent, cls) {
    const li = hel("li", cls + " lvl-" + w.lvl, null, parent);
    li.dataset.kind = w.k; li.dataset.subject = w.s.join(" "); li.dataset.level = String(w.lvl);
    if (w.mm !== null && w.mm !== undefined) li.dataset.effectMm = String(w.mm);
    hel("span", "t", w.t, li);
    if (w.g) hel("span", "g", "\u2192 " + w.g, li);
    li.addEventListener("click", () => {
      // the statistics one tap away
      const d = li.querySelector(".d");
      if (d) d.remove(); else if (w.d) hel("span", "d", w.d, li);
      if (w.s.length === 2) select({ kind: "link", a: w.s[0], b: w.s[1] });
      else if (w.s.length === 1) select({ kind: "scan", id: w.s[0] });
    });
  }
  function drawLists() {
    const c = state.counts;
    for (const k of ["registered", "flagged", "pending", "failed"]) $("n-" + k).textContent = String(c[k] || 0);
    const W = $("warnings"), N = $("notes"); clear(W); clear(N);
    const warn = state.warnings.filter((w) => w.lvl > 0), notes = state.warnings.filter((w) => w.lvl === 0);
    $("n-warnings").textContent = String(warn.length);
    $("n-notes").textContent = String(notes.length);
    if (!warn.length) hel("li", "none", "no warnings", W);
    for (const w of warn) warningItem(w, W, "warning");
    for (const w of notes) warningItem(w, N, "note");
    const U = $("guidance"); clear(U);
    const gs = state.guides.map((g) => g.t);
    if (!gs.length) hel("li", "none", state.scans.length ? "the network is closed: continue as planned" : "no scans yet", U);
    for (const t of gs) hel("li", "guide-item", t, U);
    $("bundle").textContent = state.bundle ? "Bundle: " + state.bundle.t : "\u2013";
    $("globaltest").textContent = state.bundle ? state.bundle.global : "\u2013";
    $("globalstats").textContent = state.global && state.global.text ? state.global.text : "";
    const age = state.last_adjustment ? Math.max(0, Math.round(state.time - state.last_adjustment)) : null;
    const sess = state.session > 1 ? "session " + state.session + " (graph restarted) \u00b7 " : "";
    $("adjusted").textContent = sess + (state.adjustments ? "adjustment #" + state.adjustments + " (" + (age === null ? "" : age + " s ago") + ")" : "waiting for the first adjustment");
    document.body.dataset.session = String(state.session);
    document.body.dataset.rev = String(state.rev);
    document.body.dataset.adjustments = String(state.adjustments);
    showEnded();
    showSelected(false);
  }
  function clock(t) { return new Date(1000 * t).toLocaleTimeString("en-GB"); }
  function showEnded(lost) {
    const e = $("ended");
    let text = "";
    if (state && state.ended) text = "The run has ended (" + clock(state.ended) + "): the final state is shown.";
    else if (lost && state) text = "The display stopped (last update " + clock(lastLive || state.time) + "): the final state is shown.";
    e.hidden = !text; e.textContent = text;
    document.body.dataset.ended = text ? "1" : "0";
    const conn = $("conn");
    if (state && state.ended) { conn.textContent = "run ended"; conn.className = "conn-ended"; }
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
    state = s; lastLive = s.time;
    drawLists(); drawPlan();
    if (s.map_rev !== mapRev) { mapRev = s.map_rev; loadMap(s.map_rev); } else drawMap();
  }

  // ------------------------------------------------------------------ live updates
  function connect() {
    const conn = $("conn");
    const es = new EventSource("/events");
    es.addEventListener("state", (ev) => {
      conn.textContent = "live"; conn.className = "conn-live";
      onState(JSON.parse(ev.data));
    });
    // the server is gone (the run stopped it): keep the last state on the page and say so
    es.onerror = () => { if (!(state && state.ended)) { conn.textContent = "reconnecting\u2026"; conn.className = "conn-lost"; } showEnded(true); };
  }

  // ------------------------------------------------------------------ zoom / pan / pinch / drag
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
  const pointers = new Map();
  let pinch = null, pan = null;
  function local(e) { const r = box.getBoundingClientRect(); return { x: e.clientX - r.left, y: e.clientY - r.top }; }
  box.addEventListener("pointerdown", (e) => {
    if (e.target.closest && (e.target.closest("#tools") || e.target.closest("#movebar") || e.target.closest("#legend"))) return;
    pointers.set(e.pointerId, local(e));
    if (pointers.size === 2) {
      const [p, q] = Array.from(pointers.values());
      pinch = { d: Math.hypot(p.x - q.x, p.y - q.y) }; pan = null;
    } else if (move && e.target.closest && e.target.closest("#ghost")) {
      move.drag = local(e);
    } else {
      pan = local(e);
    }
  });
  function up(e) { pointers.delete(e.pointerId); if (pointers.size < 2) pinch = null; pan = null; if (move) move.drag = null; }
  window.addEventListener("pointerup", up); window.addEventListener("pointercancel", up);
  window.addEventListener("pointermove", (e) => {
    if (!view || !pointers.has(e.pointerId)) return;
    const p = local(e);
    pointers.set(e.pointerId, p);
    if (pinch && pointers.size === 2) {
      const [a, b] = Array.from(pointers.values());
      const d = Math.hypot(a.x - b.x, a.y - b.y);
      if (pinch.d > 0 && d > 0) zoom(d / pinch.d, (a.x + b.x) / 2, (a.y + b.y) / 2);
      pinch.d = d;
      return;
    }
    if (move && move.drag) {
      move.x += (p.x - move.drag.x) / view.s; move.y -= (p.y - move.drag.y) / view.s; move.drag = p;
      drawPlan();
      return;
    }
    if (!pan) return;
    const dx = p.x - pan.x, dy = p.y - pan.y;
    if (Math.abs(dx) + Math.abs(dy) < 3) return;
    userView = true; view.ox += dx; view.oy += dy; pan = p;
    drawMap(); drawPlan();
  });
  window.addEventListener("resize", () => { if (!userView) fit(); drawMap(); drawPlan(); });

  // ------------------------------------------------------------------ high contrast (kept on this tablet)
  function setHc(on) {
    document.body.classList.toggle("hc", on);
    $("hc").setAttribute("aria-pressed", on ? "true" : "false");
    try { localStorage.setItem("tls-hc", on ? "1" : "0"); } catch (e) { /* private mode */ }
    drawMap(); drawPlan();
  }
  $("hc").addEventListener("click", () => setHc(!document.body.classList.contains("hc")));
  try { if (localStorage.getItem("tls-hc") === "1") setHc(true); } catch (e) { /* private mode */ }

  fetch("/api/state", { cache: "no-store" }).then((r) => r.json()).then(onState).catch(() => {});
  connect();
})();
