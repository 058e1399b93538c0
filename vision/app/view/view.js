// The live view of `fidtrack live --serve`, `fidtrack formation --serve` and `fidtrack slam --serve`: what
// every kind shares (the stream, the plots, the counters' rows, the status) and the live kind (the latest
// annotated frame, per robot the plots of the measurement and the filter's estimate over a sliding window,
// the run's counters). formation.js and slam.js add their kinds to `kinds`; /info's `kind` picks one.
// Everything comes from this page's own server (/info, /stream, /frame.jpg); nothing here writes to the run.
"use strict";

const WINDOW_S = 10;            // the plots' sliding window (s of the frames' timestamps)
const QUANTITIES = [            // [key, label, unit, index into z / x (or w for v1, w1), from]
  ["e12", "e12 distance", "m", 0, "x"],
  ["alpha12", "alpha12 bearing", "rad", 1, "x"],
  ["theta12", "theta12 relative heading", "rad", 2, "x"],
  ["v1", "v1 leader speed", "m/s", 0, "w"],
  ["w1", "w1 leader yaw rate", "rad/s", 1, "w"],
];
const DIGITS = 4;               // the values written as text: 4 decimals (0.1 mm, 0.1 mrad)

const view = { series: {}, records: [], latest: null, run: null, ended: false, frameSeq: -1, kind: null,
               info: null, kinds: {} };
window.fidtrackView = view;     // for a reader of the page (the tests read it)
const kinds = view.kinds;       // name -> {start(info), onRecord(rec), onRun(run), events: {name: handler}, redraw()}

const $ = (id) => document.getElementById(id);
const fmt = (v) => (v === null || v === undefined || !isFinite(v)) ? "-" : Number(v).toFixed(DIGITS);

function setStatus(text, cls) {
  const s = $("status");
  s.textContent = text;
  s.className = "status " + (cls || "");
}

function robotPanel(id) {
  let p = $("robot-" + id);
  if (p) return p;
  p = document.createElement("div");
  p.className = "robot";
  p.id = "robot-" + id;
  const h = document.createElement("h2");
  h.innerHTML = `robot ${id} <span class="upd" id="r${id}-update"></span>`;
  p.appendChild(h);
  const plots = document.createElement("div");
  plots.className = "plots";
  for (const [key, label, unit] of QUANTITIES) {
    const d = document.createElement("div");
    d.className = "plot";
    d.innerHTML = `<canvas id="r${id}-${key}-plot" width="600" height="300" aria-label="${label} (${unit})"></canvas>` +
      `<div class="values">${label} (${unit}): ` +
      (key.startsWith("v") || key.startsWith("w") ? "" :
        `<span class="meas">measured <span id="r${id}-${key}-z">-</span></span>, `) +
      `<span class="est">estimate <span id="r${id}-${key}-x">-</span> ± <span id="r${id}-${key}-2s">-</span></span>` +
      `</div>`;
    plots.appendChild(d);
  }
  p.appendChild(plots);
  $("robots").appendChild(p);
  return p;
}

function onRecord(rec) {
  view.latest = rec;
  view.records.push(rec);
  $("latest-frame").textContent = rec.frame;
  $("latest-t").textContent = Number(rec.t).toFixed(3);
  if (!rec.ok) return;
  const t = rec.t;
  while (view.records.length && view.records[0].t < t - WINDOW_S) view.records.shift();
  for (const r of rec.robots) {
    robotPanel(r.robot_id);
    const s = view.series[r.robot_id] || (view.series[r.robot_id] = []);
    const m = r.measurement, f = r.filter;
    s.push({ t: t, frame: rec.frame, z: m ? m.z : null, x: f ? f.x : null, P: f ? f.P : null,
             w: f ? f.w : null, Pw: f ? f.Pw : null });
    while (s.length && s[0].t < t - WINDOW_S) s.shift();
    for (const [key, , , i, from] of QUANTITIES) {
      const zEl = $(`r${r.robot_id}-${key}-z`);
      if (zEl) zEl.textContent = fmt(m && from === "x" ? m.z[i] : null);
      const est = f ? (from === "x" ? f.x[i] : f.w[i]) : null;
      const cov = f ? (from === "x" ? f.P[i][i] : f.Pw[i][i]) : null;
      $(`r${r.robot_id}-${key}-x`).textContent = fmt(est);
      $(`r${r.robot_id}-${key}-2s`).textContent = fmt(cov === null ? null : 2 * Math.sqrt(cov));
    }
    const p = $("robot-" + r.robot_id);
    p.dataset.frame = rec.frame;
    $(`r${r.robot_id}-update`).textContent = f ? `filter: ${f.update === null ? "predicted" : f.update}` +
      (r.pose_error ? `, pose: ${r.pose_error}` : "") : (r.pose_error ? `pose: ${r.pose_error}` : "no filter");
  }
  dirty = true;
}

function row(tbody, label, value, id) {
  const tr = document.createElement("tr");
  tr.innerHTML = `<td>${label}</td><td class="v"${id ? ` id="${id}"` : ""}></td>`;
  tr.lastChild.textContent = value;
  tbody.appendChild(tr);
}

function onRun(run) {
  view.run = run;
  const tb = $("counters").tBodies[0];
  tb.innerHTML = "";
  row(tb, "frames", run.frames, "c-frames");
  row(tb, "frames with a robot", run.frames_with_robot, "c-frames-with-robot");
  row(tb, "unreadable frames", run.unreadable_frames, "c-unreadable");
  row(tb, "rate (fps)", Number(run.fps).toFixed(1), "c-fps");
  row(tb, "failed solves", run.failed_solves, "c-failed");
  row(tb, "gated measurements", run.gated, "c-gated");
  row(tb, "re-locked measurements", run.relocked, "c-relocked");
  row(tb, "refused measurements", run.refused_measurements, "c-refused");
  row(tb, "Joseph-form updates", run.joseph_fallbacks, "c-joseph");
  const resets = Object.entries(run.resets || {}).filter(([, n]) => n);
  row(tb, "filter resets", resets.length ? resets.map(([k, n]) => `${n} after ${k.replace(/_/g, " ")}`).join(", ")
                                         : "none", "c-resets");
  if (run.roi) {
    const why = Object.entries(run.roi.fallback_reasons || {}).map(([k, n]) => `${n} x ${k}`).join(", ");
    row(tb, "ROI frames / whole / scans", `${run.roi.roi_frames} / ${run.roi.full_frames} / ${run.roi.scan_frames}`,
        "c-roi");
    row(tb, "ROI fall-backs", run.roi.fallbacks + (why ? ` (${why})` : ""), "c-fallbacks");
  } else {
    row(tb, "regions of interest", "off", "c-roi");
  }
  if (run.view) {
    row(tb, "view: frames shown", run.view.frames_shown, "c-shown");
    row(tb, "view: frames skipped", run.view.frames_skipped, "c-skipped");
    if (run.view.frames_unencodable) row(tb, "view: frames not encodable", run.view.frames_unencodable, "c-unencodable");
  }
  stages();
}

function median(a) {
  if (!a.length) return NaN;
  const b = a.slice().sort((p, q) => p - q), k = b.length >> 1;
  return b.length % 2 ? b[k] : 0.5 * (b[k - 1] + b[k]);
}

function stages() {
  const tb = $("stages").tBodies[0];
  tb.innerHTML = "";
  const rec = view.latest;
  if (!rec || !rec.timings_ms) return;
  for (const k of Object.keys(rec.timings_ms)) {
    const all = view.records.filter((r) => r.timings_ms && k in r.timings_ms).map((r) => r.timings_ms[k]);
    row(tb, k, `${Number(rec.timings_ms[k]).toFixed(2)} / ${median(all).toFixed(2)}`, "s-" + k);
  }
}

// --- plots: canvas, no library ---------------------------------------------------------------------------

let dirty = false;

function draw(canvas, pts, label, unit, windowS = WINDOW_S, xlabel = "t (s)") {
  const g = canvas.getContext("2d"), W = canvas.width, H = canvas.height;
  const L = 92, R = 12, T = 30, B = 46;
  g.clearRect(0, 0, W, H);
  g.fillStyle = "#fff";
  g.fillRect(0, 0, W, H);
  g.font = "22px system-ui, sans-serif";
  g.fillStyle = "#222";
  g.fillText(`${label} (${unit})`, L, 22);
  if (!pts.length) return;
  const t1 = pts[pts.length - 1].t, t0 = Math.max(pts[0].t, t1 - windowS), span = Math.max(t1 - t0, 1e-3);
  let lo = Infinity, hi = -Infinity;
  for (const p of pts) for (const v of [p.z, p.lo, p.hi, p.x, p.truth]) if (v !== null && v !== undefined && isFinite(v)) {
    lo = Math.min(lo, v); hi = Math.max(hi, v);
  }
  if (!isFinite(lo)) return;
  if (hi - lo < 1e-6) { lo -= 0.5e-3; hi += 0.5e-3; }
  const pad = 0.08 * (hi - lo); lo -= pad; hi += pad;
  const X = (t) => L + (W - L - R) * (t - t0) / span, Y = (v) => T + (H - T - B) * (hi - v) / (hi - lo);
  g.strokeStyle = "#bbb"; g.lineWidth = 1;
  g.strokeRect(L, T, W - L - R, H - T - B);
  g.fillStyle = "#444"; g.font = "18px system-ui, sans-serif";
  const dec = Math.max(0, Math.min(6, Math.ceil(-Math.log10((hi - lo) / 4)) + 1));  // enough to tell ticks apart
  for (let k = 0; k <= 4; k++) {
    const v = lo + (hi - lo) * k / 4;
    g.fillText(v.toFixed(dec), 4, Y(v) + 6);
  }
  g.fillText(xlabel === "t (s)" ? t0.toFixed(1) : String(t0), L, H - 22);
  g.fillText(xlabel, (L + W) / 2 - 16, H - 6);
  const e = xlabel === "t (s)" ? t1.toFixed(1) : String(t1);
  g.fillText(e, W - R - g.measureText(e).width, H - 22);
  const band = pts.filter((p) => p.lo !== null && p.hi !== null && isFinite(p.lo) && isFinite(p.hi));
  if (band.length) {
    g.fillStyle = "rgba(31, 95, 191, 0.18)";
    g.beginPath();
    band.forEach((p, k) => (k ? g.lineTo(X(p.t), Y(p.hi)) : g.moveTo(X(p.t), Y(p.hi))));
    for (let k = band.length - 1; k >= 0; k--) g.lineTo(X(band[k].t), Y(band[k].lo));
    g.closePath(); g.fill();
  }
  if (pts.some((p) => p.truth !== undefined && p.truth !== null)) {
    g.strokeStyle = "#2e8b3e"; g.lineWidth = 1.5; g.beginPath();
    let on = false;
    for (const p of pts) {
      if (p.truth === undefined || p.truth === null || !isFinite(p.truth)) { on = false; continue; }
      on ? g.lineTo(X(p.t), Y(p.truth)) : g.moveTo(X(p.t), Y(p.truth));
      on = true;
    }
    g.stroke();
  }
  g.strokeStyle = "#1f5fbf"; g.lineWidth = 2.5; g.beginPath();
  let on = false;
  for (const p of pts) {
    if (p.x === null || !isFinite(p.x)) { on = false; continue; }
    on ? g.lineTo(X(p.t), Y(p.x)) : g.moveTo(X(p.t), Y(p.x));
    on = true;
  }
  g.stroke();
  g.fillStyle = "#d2691e";
  for (const p of pts) if (p.z !== null && isFinite(p.z)) { g.beginPath(); g.arc(X(p.t), Y(p.z), 3, 0, 2 * Math.PI); g.fill(); }
}

// the points a plot shows: {t, z (measured), x (estimate), lo, hi (x -+ 2 sigma)}
view.points = function (robotId, key) {
  const q = QUANTITIES.find((e) => e[0] === key), i = q[3], from = q[4];
  return (view.series[robotId] || []).map((s) => {
    const x = from === "x" ? (s.x ? s.x[i] : null) : (s.w ? s.w[i] : null);
    const c = from === "x" ? (s.P ? s.P[i][i] : null) : (s.Pw ? s.Pw[i][i] : null);
    const sd = c === null ? null : 2 * Math.sqrt(c);
    return { t: s.t, frame: s.frame, z: from === "x" && s.z ? s.z[i] : null, x: x,
             lo: x === null ? null : x - sd, hi: x === null ? null : x + sd };
  });
};

view.draw = draw;
view.row = row;
view.fmt = fmt;
view.setDirty = () => { dirty = true; };

function redraw() {
  const k = kinds[view.kind];
  if (k && k.redraw && dirty) { dirty = false; k.redraw(); }
  if (dirty) {
    dirty = false;
    for (const id of Object.keys(view.series)) {
      for (const [key, label, unit] of QUANTITIES) {
        const c = $(`r${id}-${key}-plot`);
        if (c) draw(c, view.points(id, key), label, unit);
      }
    }
  }
  requestAnimationFrame(redraw);
}

// --- the frame: one request at a time, the next as soon as the last is shown (the viewer's own rate) ------

async function frames() {
  const img = $("frame");
  let url = null;
  while (!view.ended) {
    try {
      const r = await fetch(`/frame.jpg?after=${view.frameSeq}`, { cache: "no-store" });
      if (r.status !== 200) { await new Promise((ok) => setTimeout(ok, 200)); continue; }
      view.frameSeq = Number(r.headers.get("X-Fidtrack-Seq"));
      const index = r.headers.get("X-Fidtrack-Frame");
      const next = URL.createObjectURL(await r.blob());
      img.src = next;
      try { await img.decode(); } catch (e) { /* a frame cut short: the next one replaces it */ }
      if (url) URL.revokeObjectURL(url);
      url = next;
      $("frame-index").textContent = index;
      img.dataset.frame = index;
    } catch (e) {
      if (!view.ended) await new Promise((ok) => setTimeout(ok, 500));
    }
  }
}

async function info() {
  try {
    const i = view.info || await (await fetch("/info")).json();
    $("source").textContent = `source ${i.source || "?"}, filter ${i.filter}, regions of interest ${i.roi ? "on" : "off"}`;
    const c = i.camera, K = c.K;
    $("camera").textContent =
      `calibration: ${i.calib || "?"}\n${c.width} x ${c.height} px\n` +
      `fx ${K[0][0].toFixed(2)}  fy ${K[1][1].toFixed(2)}  cx ${K[0][2].toFixed(2)}  cy ${K[1][2].toFixed(2)}  ` +
      `skew ${K[0][1].toFixed(3)} (px)\ndistortion ${c.dist.length ? c.dist.map((d) => d.toPrecision(4)).join(", ") : "none"}\n${i.mount}`;
  } catch (e) { /* the run ended before the page asked */ }
}

function stream(k) {
  const es = new EventSource("/stream");
  es.addEventListener("open", () => { if (!view.ended) setStatus("live", "live"); });
  es.addEventListener("record", (ev) => k.onRecord(JSON.parse(ev.data)));
  es.addEventListener("run", (ev) => k.onRun(JSON.parse(ev.data)));
  for (const [name, handler] of Object.entries(k.events || {})) {
    es.addEventListener(name, (ev) => handler(JSON.parse(ev.data)));
  }
  es.addEventListener("end", (ev) => {
    view.ended = true;
    es.close();
    k.onRun(JSON.parse(ev.data));
    setStatus("the run ended", "ended");
    dirty = true;
  });
  es.addEventListener("error", () => { if (!view.ended) setStatus("disconnected (retrying)", ""); });
}

kinds.live = { start: () => { info(); frames(); }, onRecord: onRecord, onRun: onRun };

// the kind first (/info), then its stream; every script of the page has run by DOMContentLoaded
async function boot() {
  let i = null;
  for (let attempt = 0; attempt < 50 && i === null; attempt++) {
    try { i = await (await fetch("/info")).json(); } catch (e) { await new Promise((ok) => setTimeout(ok, 200)); }
  }
  if (i === null) { setStatus("no server", ""); return; }
  view.info = i;
  view.kind = kinds[i.kind] ? i.kind : "live";
  document.body.dataset.kind = view.kind;
  const k = kinds[view.kind];
  k.start(i);
  stream(k);
  requestAnimationFrame(redraw);
}

window.addEventListener("DOMContentLoaded", boot);
