// The SLAM kind of the live view (`fidtrack slam --serve`): the map growing (each scan's points at its
// front-end pose, from the stream's `scan` events), the trajectory, the loop closures as they are tried
// (`closure` events), the latest scan's record (`record`: its scans.jsonl line) and the counters.
"use strict";
(function () {
  const view = window.fidtrackView;
  const $ = (id) => document.getElementById(id);
  const S = { info: null, points: [], poses: [], closures: [], box: null, latest: null, series: [], t0: null };
  view.slam = S;
  const WINDOW = 200;         // scans in the match plots
  // the plotted keys of a scan's record: the scan front end's match, the line loop's lines
  const PLOTS = { scan: [["score", "match score"], ["inliers", "inlier fraction"]],
                  lines: [["matched", "map lines matched"], ["lines", "lines extracted"]] };
  let plots = PLOTS.scan;

  function start(info) {
    S.info = info;
    plots = PLOTS[info.frontend] || PLOTS.scan;
    document.title = "fidtrack slam";
    $("title").textContent = "fidtrack slam";
    $("source").textContent = `${info.log}: ${info.scans} scans, ${info.frontend} front end` +
      (info.frontend === "scan" ? `, ${info.optimizer} pose graph` : `, back end ${info.backend}`);
    const p = document.createElement("div");
    p.className = "robot";
    p.id = "slam-plots";
    p.innerHTML = "<h2>the front end, per scan</h2>";
    const row = document.createElement("div");
    row.className = "plots";
    for (const [key, label] of plots) {
      const d = document.createElement("div");
      d.className = "plot";
      d.innerHTML = `<canvas id="s-${key}-plot" width="600" height="300" aria-label="${label}"></canvas>` +
        `<div class="values">${label}: <span class="est" id="s-${key}">-</span></div>`;
      row.appendChild(d);
    }
    p.appendChild(row);
    $("robots").appendChild(p);
  }

  function grow(x, y) {
    const b = S.box;
    if (!b) { S.box = [x, y, x, y]; return; }
    b[0] = Math.min(b[0], x); b[1] = Math.min(b[1], y); b[2] = Math.max(b[2], x); b[3] = Math.max(b[3], y);
  }

  function onScan(ev) {
    const P = new Float32Array(ev.points);
    S.points.push(P);
    S.poses.push(ev.pose);
    grow(ev.pose[0], ev.pose[1]);
    for (let i = 0; i < P.length; i += 2) grow(P[i], P[i + 1]);
    view.setDirty();
  }

  function onClosure(ev) {
    S.closures.push(ev);
    view.setDirty();
  }

  function onRecord(rec) {
    S.latest = rec;
    view.latest = rec;
    if (S.t0 === null) S.t0 = rec.time;
    const e = { t: rec.time - S.t0, k: rec.k };
    for (const [key] of plots) e[key] = key in rec ? rec[key] : null;
    S.series.push(e);
    while (S.series.length > WINDOW) S.series.shift();
    $("s-k").textContent = rec.k;
    $("s-t").textContent = Number(rec.time).toFixed(3);
    const tb = $("scan").tBodies[0];
    tb.innerHTML = "";
    const pose = rec.pose || [null, null, null];
    view.row(tb, "scan", rec.k, "l-k");
    view.row(tb, "x (m)", view.fmt(pose[0]), "l-x");
    view.row(tb, "y (m)", view.fmt(pose[1]), "l-y");
    view.row(tb, "yaw (rad)", view.fmt(pose[2]), "l-yaw");
    if ("source" in rec) {
      view.row(tb, "pose from", rec.source + (rec.reason ? ` (${rec.reason})` : ""), "l-source");
    } else if ("pose_source" in rec) {
      view.row(tb, "pose from", rec.pose_source, "l-source");
    }
    if ("score" in rec) view.row(tb, "match score", view.fmt(rec.score), "l-score");
    if ("inliers" in rec) view.row(tb, "inlier fraction", view.fmt(rec.inliers), "l-inliers");
    view.row(tb, "seconds", Number(rec.seconds).toFixed(4), "l-seconds");
    for (const [key] of plots) {
      const el = $(`s-${key}`);
      if (el) el.textContent = key in rec ? (Number.isInteger(rec[key]) ? String(rec[key]) : view.fmt(rec[key])) : "-";
    }
    view.setDirty();
  }

  function onRun(run) {
    view.run = run;
    const tb = $("counters").tBodies[0];
    tb.innerHTML = "";
    const c = run.counts || {}, cl = run.closures || {};
    view.row(tb, "scans", run.scans, "c-scans");
    if ("odometry_steps" in c) {  // the scan front end
      view.row(tb, "matched", c.matched, "c-matched");
      view.row(tb, "on odometry", `${c.odometry_steps} (${c.match_failed} failed, ${c.match_refused} refused)`,
               "c-odometry");
    } else if ("dead_reckoning" in c) {  // the line loop
      view.row(tb, "fused", c.fused, "c-fused");
      view.row(tb, "on dead reckoning", c.dead_reckoning, "c-dead-reckoning");
    }
    const rej = Object.entries(cl.rejected || {}).filter(([, n]) => n).map(([k, n]) => `${n} ${k}`).join(", ");
    view.row(tb, "loop closures accepted", cl.accepted === null || cl.accepted === undefined ? "after the loop"
             : cl.accepted, "c-accepted");
    if (cl.candidates !== null && cl.candidates !== undefined) {
      view.row(tb, "loop closure candidates", cl.candidates, "c-candidates");
      view.row(tb, "partial closures", cl.partial, "c-partial");
      view.row(tb, "rejected", rej || "none", "c-rejected");
    }
    view.row(tb, "rate (scans/s)", run.scans_per_s ? Number(run.scans_per_s).toFixed(1) : "-", "c-rate");
    if (run.map_lines !== undefined && run.map_lines !== null) view.row(tb, "map lines", run.map_lines, "c-map-lines");
    if (run.view) view.row(tb, "view: records skipped", run.view.records_skipped, "c-records-skipped");
  }

  S.plotPoints = (key) => S.series.map((s) => ({ t: s.k, k: s.k, z: null, x: s[key], lo: null, hi: null }));

  function redraw() {
    const now = performance.now();
    if (now - (S.drawn || 0) < 200) { view.setDirty(); return; }  // at most 5 redraws a second
    S.drawn = now;
    const c = $("map"), g = c.getContext("2d"), W = c.width, H = c.height;
    g.fillStyle = "#fff";
    g.fillRect(0, 0, W, H);
    if (S.box) {
      const pad = 0.5, b = [S.box[0] - pad, S.box[1] - pad, S.box[2] + pad, S.box[3] + pad];
      const aw = W - 60, ah = H - 50, s = Math.min(aw / (b[2] - b[0]), ah / (b[3] - b[1]));
      const ox = 40 + (aw - s * (b[2] - b[0])) / 2, oy = H - 40 - (ah - s * (b[3] - b[1])) / 2;
      const X = (x) => ox + s * (x - b[0]), Y = (y) => oy - s * (y - b[1]);
      const span = Math.max(b[2] - b[0], b[3] - b[1]), step = span > 40 ? 10 : span > 12 ? 5 : 1;
      g.strokeStyle = "#eee"; g.lineWidth = 1; g.fillStyle = "#777"; g.font = "14px system-ui, sans-serif";
      for (let x = Math.ceil(b[0] / step) * step; x <= b[2]; x += step) {
        g.beginPath(); g.moveTo(X(x), Y(b[1])); g.lineTo(X(x), Y(b[3])); g.stroke();
        g.fillText(String(x), X(x) - 6, H - 8);
      }
      for (let y = Math.ceil(b[1] / step) * step; y <= b[3]; y += step) {
        g.beginPath(); g.moveTo(X(b[0]), Y(y)); g.lineTo(X(b[2]), Y(y)); g.stroke();
        g.fillText(String(y), 2, Y(y) + 4);
      }
      g.fillText("x (m)", W - 50, H - 24);
      g.fillText("y (m)", 4, 14);
      g.fillStyle = "rgba(40, 40, 40, 0.55)";
      for (const P of S.points) for (let i = 0; i < P.length; i += 2) g.fillRect(X(P[i]) - 1, Y(P[i + 1]) - 1, 2, 2);
      for (const cl of S.closures) {
        g.strokeStyle = cl.accepted ? "#2e8b3e" : "#aaa";
        g.lineWidth = cl.accepted ? 2 : 1;
        g.setLineDash(cl.accepted ? [] : [2, 4]);
        g.beginPath(); g.moveTo(X(cl.pi[0]), Y(cl.pi[1])); g.lineTo(X(cl.pj[0]), Y(cl.pj[1])); g.stroke();
        g.beginPath(); g.arc(X(cl.pj[0]), Y(cl.pj[1]), cl.accepted ? 7 : 5, 0, 2 * Math.PI); g.stroke();
      }
      g.setLineDash([]);
      g.strokeStyle = "#1f5fbf"; g.lineWidth = 1.5; g.beginPath();
      S.poses.forEach((p, k) => (k ? g.lineTo(X(p[0]), Y(p[1])) : g.moveTo(X(p[0]), Y(p[1]))));
      g.stroke();
      const p = S.poses[S.poses.length - 1];
      if (p) {
        g.fillStyle = "#c0392b"; g.beginPath(); g.arc(X(p[0]), Y(p[1]), 6, 0, 2 * Math.PI); g.fill();
        g.strokeStyle = "#c0392b"; g.lineWidth = 3; g.beginPath(); g.moveTo(X(p[0]), Y(p[1]));
        g.lineTo(X(p[0]) + 18 * Math.cos(p[2]), Y(p[1]) - 18 * Math.sin(p[2])); g.stroke();
      }
    }
    for (const [key, label] of plots) {
      const cv = $(`s-${key}-plot`);
      if (cv) view.draw(cv, S.plotPoints(key), label, "1", Infinity, "scan");
    }
  }

  view.kinds.slam = { start: start, onRecord: onRecord, onRun: onRun, redraw: redraw,
                      events: { scan: onScan, closure: onClosure } };
})();
