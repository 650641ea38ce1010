// rtcldl robot live view: Server-Sent Events from /events, frames from /frame.jpg.
// No packages, no build step: plain DOM and canvas.
"use strict";
(function () {
  const $ = (id) => document.getElementById(id);
  const WINDOW = 30;                       // s shown in the scrolling plot
  const series = { t: [], E: [], A_P: [], A_R: [] };
  const wd = { t: [], d: [] };
  let events = 0, frames = 0, frameSeq = null, loading = false, geometry = null, mjpeg = false;
  const token = new URLSearchParams(location.hash.slice(1)).get("token");

  function fmt(v, digits, unit) {
    if (v === null || v === undefined) return "–";
    return (typeof v === "number" ? v.toFixed(digits) : String(v)) + (unit || "");
  }

  function overlay(g) {
    const svg = $("overlay");
    const [w, h] = g.frame, [x0, y0, x1, y1] = g.region, mid = (x0 + x1) / 2;
    svg.setAttribute("viewBox", `0 0 ${w} ${h}`);
    let s = `<rect x="${x0}" y="${y0}" width="${x1 - x0}" height="${y1 - y0}" fill="none" stroke="#ffcc00" stroke-width="3"/>`;
    for (const [a, b] of [[x0, mid], [mid, x1]]) {
      for (let c = 1; c < g.cols; c++) {
        const x = a + (b - a) * c / g.cols;
        s += `<line x1="${x}" y1="${y0}" x2="${x}" y2="${y1}" stroke="#ffcc00" stroke-opacity="0.6"/>`;
      }
    }
    for (let r = 1; r < g.rows; r++) {
      const y = y0 + (y1 - y0) * r / g.rows;
      s += `<line x1="${x0}" y1="${y}" x2="${x1}" y2="${y}" stroke="#ffcc00" stroke-opacity="0.6"/>`;
    }
    s += `<line x1="${mid}" y1="${y0 - 8}" x2="${mid}" y2="${y1 + 8}" stroke="#ff5050" stroke-width="3"/>`;
    svg.innerHTML = s;
    const cam = $("cam");
    cam.style.height = (cam.clientWidth * h / w) + "px";
  }

  function colour(v) {                     // diverging blue - white - red on [-1, 1]
    const x = Math.max(-1, Math.min(1, v || 0));
    const lerp = (a, b, f) => Math.round(a + (b - a) * f);
    const [c0, c1] = x < 0 ? [[247, 247, 247], [33, 102, 172]] : [[247, 247, 247], [178, 24, 43]];
    const f = Math.abs(x);
    return `rgb(${lerp(c0[0], c1[0], f)},${lerp(c0[1], c1[1], f)},${lerp(c0[2], c1[2], f)})`;
  }

  function heat(p, g) {
    const cv = $("heat"), ctx = cv.getContext("2d");
    const rows = g ? g.rows : 8, cols = g ? g.cols : 6;
    const cw = cv.width / cols, ch = cv.height / rows;
    for (let r = 0; r < rows; r++) for (let c = 0; c < cols; c++) {
      const v = p[r * cols + c];
      ctx.fillStyle = colour(v);
      ctx.fillRect(c * cw, r * ch, cw - 1, ch - 1);
      ctx.fillStyle = Math.abs(v) > 0.6 ? "#fff" : "#333";
      ctx.font = "11px sans-serif"; ctx.textAlign = "center";
      ctx.fillText(v === null ? "?" : v.toFixed(2), c * cw + cw / 2, r * ch + ch / 2 + 4);
    }
  }

  function axes(ctx, w, h, pad, x0, x1, y0, y1, xlabel) {
    ctx.clearRect(0, 0, w, h);
    ctx.strokeStyle = "#ccd"; ctx.fillStyle = "#667"; ctx.font = "11px sans-serif"; ctx.lineWidth = 1;
    ctx.strokeRect(pad, 6, w - pad - 8, h - 30);
    ctx.textAlign = "right";
    for (let k = 0; k <= 4; k++) {
      const y = y0 + (y1 - y0) * k / 4, py = 6 + (h - 30) * (1 - k / 4);
      ctx.fillText(Math.abs(y) < 100 ? y.toFixed(2) : y.toExponential(1), pad - 4, py + 4);
      ctx.beginPath(); ctx.moveTo(pad, py); ctx.lineTo(w - 8, py); ctx.stroke();
    }
    ctx.textAlign = "center";
    for (let k = 0; k <= 6; k++) {
      const x = x0 + (x1 - x0) * k / 6;
      ctx.fillText(x.toFixed(1), pad + (w - pad - 8) * k / 6, h - 10);
    }
    ctx.fillText(xlabel, w / 2, h);
    return (x, y) => [pad + (w - pad - 8) * (x - x0) / ((x1 - x0) || 1),
                      6 + (h - 30) * (1 - (y - y0) / ((y1 - y0) || 1))];
  }

  function lines(ctx, map, xs, ys, colour) {
    ctx.strokeStyle = colour; ctx.lineWidth = 1.5; ctx.beginPath();
    for (let i = 0; i < xs.length; i++) {
      const [px, py] = map(xs[i], ys[i]);
      if (i === 0) ctx.moveTo(px, py); else ctx.lineTo(px, py);
    }
    ctx.stroke();
  }

  function legend(ctx, items, x) {
    ctx.textAlign = "left"; ctx.font = "12px sans-serif";
    items.forEach(([name, c], k) => { ctx.fillStyle = c; ctx.fillText(name, x + 70 * k, 20); });
  }

  function plot() {
    const cv = $("plot"), ctx = cv.getContext("2d");
    const t = series.t, n = t.length;
    const x1 = n ? t[n - 1] : WINDOW, x0 = x1 - WINDOW;
    let lo = -1, hi = 1;
    for (const k of ["E", "A_P", "A_R"]) for (const v of series[k]) { if (v < lo) lo = v; if (v > hi) hi = v; }
    const map = axes(ctx, cv.width, cv.height, 50, x0, x1, lo, hi, "time (s, ticks × 1/rate)");
    lines(ctx, map, t, series.A_R, "#999");
    lines(ctx, map, t, series.A_P, "#1f77b4");
    lines(ctx, map, t, series.E, "#d62728");
    legend(ctx, [["E", "#d62728"], ["A_P", "#1f77b4"], ["αE", "#999"]], 60);
  }

  function plotWd() {
    const cv = $("wd"), ctx = cv.getContext("2d");
    const n = wd.t.length;
    if (!n) { ctx.clearRect(0, 0, cv.width, cv.height); ctx.fillStyle = "#889";
      ctx.fillText("no learner (or no sample yet)", 60, 40); return; }
    let hi = 1e-6;
    for (const d of wd.d) for (const v of d) if (v > hi) hi = v;
    const map = axes(ctx, cv.width, cv.height, 60, wd.t[0], Math.max(wd.t[n - 1], wd.t[0] + 1), 0, hi, "time (s)");
    const layers = wd.d[0].length;
    for (let l = 0; l < layers; l++) {
      const c = `hsl(${Math.round(300 * l / Math.max(1, layers - 1))},70%,42%)`;
      lines(ctx, map, wd.t, wd.d.map((d) => d[l]), c);
      ctx.fillStyle = c; ctx.textAlign = "left"; ctx.fillText("L" + (l + 1), 66 + 34 * l, 20);
    }
  }

  function append(dst, src, keys) {
    if (src.reset) for (const k of keys) dst[k] = [];
    for (const k of keys) for (const v of src[k]) dst[k].push(v);
  }

  function trim() {
    const n = series.t.length;
    if (!n) return;
    const cut = series.t[n - 1] - WINDOW;
    let i = 0;
    while (i < n && series.t[i] < cut) i++;
    if (i) for (const k in series) series[k].splice(0, i);
  }

  function update(msg) {
    const s = msg.s;
    events += 1;
    document.body.dataset.events = String(events);
    const st = $("state");
    st.textContent = s.state; st.className = "badge state-" + s.state;
    $("reason").textContent = s.reason || "";
    $("tick").textContent = fmt(s.tick, 0);
    $("time").textContent = fmt(s.t, 2, " s");
    $("E").textContent = fmt(s.E, 4);
    $("A_P").textContent = fmt(s.A_P, 4);
    $("A_R").textContent = fmt(s.A_R, 4);
    const h = s.health || {};
    $("rate_hz").textContent = fmt(h.rate_hz, 1, " Hz");
    $("tick_ms_p50").textContent = fmt(h.tick_ms_p50, 2, " ms");
    $("tick_ms_p99").textContent = fmt(h.tick_ms_p99, 2, " ms");
    $("jitter_ms_p99").textContent = fmt(h.jitter_ms_p99, 2, " ms");
    for (const k of ["overruns", "frames_dropped", "link_errors", "reconnects"]) {
      $(k).textContent = h[k] === null || h[k] === undefined ? "n/a" : String(h[k]);
    }
    $("window").textContent = h.window ? `(last ${h.window} ticks)` : "";
    const v = s.view || {};
    $("viewframes").textContent = `${v.frames_encoded || 0} sent, ${v.frames_dropped || 0} skipped`;
    if (s.geometry && JSON.stringify(s.geometry) !== JSON.stringify(geometry)) {
      geometry = s.geometry; overlay(geometry);
    }
    if (s.P) heat(s.P, geometry);
    append(series, msg.series, ["t", "E", "A_P", "A_R"]);
    trim(); plot();
    if (msg.wd && (msg.wd.reset || msg.wd.t.length)) { append(wd, msg.wd, ["t", "d"]); plotWd(); }
    $("noframe").hidden = s.frame_seq !== null;
    $("noframe").textContent = s.kind === "replay" ? "a tick log holds no camera frames (predictors only)" : "no camera frame (yet)";
    if (s.frame_seq !== null && mjpeg) {
      if (!$("frame").src) $("frame").src = "/frame.mjpg";   // the server pushes every new frame
    } else if (s.frame_seq !== null && s.frame_seq !== frameSeq && !loading) {
      loading = true;                      // one frame in flight: a slow browser skips frames
      frameSeq = s.frame_seq;
      $("frame").src = "/frame.jpg?seq=" + s.frame_seq;
    }
  }

  function poll(every) {                   // ?poll=MS: plain requests instead of the event stream
    let cursor = "";
    const next = () => fetch("/state.json" + (cursor ? "?c=" + cursor : ""), { cache: "no-store" })
      .then((r) => r.json())
      .then((msg) => { cursor = msg.cursor; $("conn").textContent = "live (polling)"; update(msg); })
      .catch(() => { $("conn").textContent = "disconnected – retrying"; })
      .finally(() => setTimeout(next, every));
    next();
  }

  function connect() {
    const es = new EventSource("/events");
    es.onopen = () => { $("conn").textContent = "live"; };
    es.onmessage = (ev) => update(JSON.parse(ev.data));
    es.onerror = () => { $("conn").textContent = "disconnected – retrying"; };
  }

  window.addEventListener("DOMContentLoaded", () => {
    const img = $("frame");
    img.onload = () => {
      loading = false; frames += 1;
      const r = $("cam").getBoundingClientRect();   // where the image is, for tests and tools
      document.body.dataset.frames = String(frames);
      document.body.dataset.cam = [r.left, r.top, r.width, r.height].map(Math.round).join(",");
    };
    img.onerror = () => { loading = false; };
    if (token) {
      const b = $("stop");
      b.hidden = false;
      b.onclick = () => fetch("/stop", { method: "POST", headers: { "X-View-Token": token } })
        .then((r) => { b.textContent = r.ok ? "Stopping…" : "Refused (" + r.status + ")"; });
    }
    const every = Number(new URLSearchParams(location.search).get("poll"));
    plot(); plotWd();
    if (every > 0 || !window.EventSource) poll(every > 0 ? every : 500);
    else { mjpeg = true; connect(); }
  });
})();
