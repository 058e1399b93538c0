// The formation kind of the live view (`fidtrack formation --serve`): the top view of every robot (the true
// poses, each follower's estimate and measurement of its leader, the graph's links with their line of
// sight), per follower the plots of e12, alpha12, theta12 (truth, measurement, estimate) and the counters.
// Each record is one line of steps.jsonl ({"mode": ..., "k", "t", "poses", "followers"}).
"use strict";
(function () {
  const view = window.fidtrackView;
  const $ = (id) => document.getElementById(id);
  const QF = [["e12", "e12 distance", "m", 0], ["alpha12", "alpha12 bearing", "rad", 1],
              ["theta12", "theta12 relative heading", "rad", 2]];
  const WINDOW = 10;          // s of the plots' window and of the trails
  const WHOLLY = 0.999;       // a leader wholly hidden from this fraction on (vision/formation/simulate.py)
  const COLORS = ["#1b1b1b", "#1f5fbf", "#c0392b", "#2e8b3e", "#8e44ad", "#d2691e", "#16a085", "#7f8c8d",
                  "#b7950b", "#34495e"];
  const F = { info: null, mode: null, latest: null, trails: {}, series: {}, box: null };
  view.formation = F;

  const color = (rid) => COLORS[F.info.robots.indexOf(Number(rid)) % COLORS.length];

  // a leader's estimated world pose from its follower's true pose (X, Y, yaw) and the relative state
  // (e12, alpha12, theta12) in the follower's robot frame (vision/track/kinematics.py, relative_state)
  F.leaderPose = function (follower, x) {
    const [X, Y, yaw] = follower, [e, a, th] = x;
    return [X + e * Math.cos(yaw + a), Y + e * Math.sin(yaw + a), yaw + th];
  };

  function start(info) {
    F.info = info;
    document.title = `fidtrack formation ${info.formation}`;
    $("title").textContent = `fidtrack formation ${info.formation}`;
    $("source").textContent = `${info.robots.length} robots, ${info.steps} steps at ${info.rate_hz} Hz per mode, ` +
      `modes ${info.modes.join(", ")}, hold ${info.hold_s} s`;
    for (const rid of info.followers) {
      for (const lead of info.graph[String(rid)]) panel(rid, lead);
    }
  }

  function panel(rid, lead) {
    const id = `f${rid}-${lead}`;
    const p = document.createElement("div");
    p.className = "robot";
    p.id = id;
    p.innerHTML = `<h2>robot ${rid} following ${lead} <span class="upd" id="${id}-status"></span></h2>`;
    const plots = document.createElement("div");
    plots.className = "plots";
    for (const [key, label, unit] of QF) {
      const d = document.createElement("div");
      d.className = "plot";
      d.innerHTML = `<canvas id="${id}-${key}-plot" width="600" height="300" aria-label="${label} (${unit})"></canvas>` +
        `<div class="values">${label} (${unit}): <span class="truth">truth <span id="${id}-${key}-t">-</span></span>, ` +
        `<span class="meas">measured <span id="${id}-${key}-z">-</span></span>, ` +
        `<span class="est">estimate <span id="${id}-${key}-x">-</span></span></div>`;
      plots.appendChild(d);
    }
    p.appendChild(plots);
    $("robots").appendChild(p);
  }

  function grow(x, y) {
    const b = F.box;
    if (!b) { F.box = [x, y, x, y]; return; }
    b[0] = Math.min(b[0], x); b[1] = Math.min(b[1], y); b[2] = Math.max(b[2], x); b[3] = Math.max(b[3], y);
  }

  function onRecord(rec) {
    if (rec.mode !== F.mode) {  // a new mode starts again at t = 0
      F.mode = rec.mode; F.trails = {}; F.series = {};
    }
    F.latest = rec;
    view.latest = rec;
    const t = rec.t;
    for (const [rid, p] of Object.entries(rec.poses)) {
      grow(p[0], p[1]);
      const tr = F.trails[rid] || (F.trails[rid] = []);
      tr.push([t, p[0], p[1]]);
      while (tr.length && tr[0][0] < t - WINDOW) tr.shift();
    }
    for (const [rid, f] of Object.entries(rec.followers)) {
      for (const lead of f.leaders) {
        const id = `f${rid}-${lead}`, L = String(lead);
        const z = f.meas[L], est = f.est[L], tru = f.truth[L];
        const s = F.series[id] || (F.series[id] = []);
        s.push({ t: t, k: rec.k, z: z, x: est ? est.x : null, truth: tru });
        while (s.length && s[0].t < t - WINDOW) s.shift();
        for (const [key, , , i] of QF) {
          const el = $(`${id}-${key}-x`);
          if (!el) continue;
          el.textContent = view.fmt(est ? est.x[i] : null);
          $(`${id}-${key}-z`).textContent = view.fmt(z ? z[i] : null);
          $(`${id}-${key}-t`).textContent = view.fmt(tru ? tru[i] : null);
        }
        const pn = $(id);
        if (pn) {
          pn.dataset.k = rec.k;
          pn.dataset.mode = rec.mode;
          const sg = f.sight[L];
          $(`${id}-status`).textContent = `${rec.mode}: ${f.status}, update ${f.outcome[L]}` +
            (sg.hidden > 0 ? `, ${Math.round(100 * sg.hidden)} % hidden` : "") +
            (sg.out_of_view > 0 ? `, ${Math.round(100 * sg.out_of_view)} % out of view` : "");
        }
      }
    }
    $("f-mode").textContent = rec.mode;
    $("f-k").textContent = rec.k;
    $("f-t").textContent = Number(t).toFixed(2);
    view.setDirty();
  }

  // the points of one plot: {t, z (measured), x (estimate), truth}, no band (a step's row has no covariance)
  F.points = function (rid, lead, key) {
    const i = QF.find((q) => q[0] === key)[3];
    return (F.series[`f${rid}-${lead}`] || []).map((s) => ({
      t: s.t, k: s.k, z: s.z ? s.z[i] : null, x: s.x ? s.x[i] : null, truth: s.truth ? s.truth[i] : null,
      lo: null, hi: null }));
  };

  function onRun(run) {
    view.run = run;
    const tb = $("counters").tBodies[0];
    tb.innerHTML = "";
    const modes = run.modes || {};
    for (const [mode, m] of Object.entries(modes)) {
      view.row(tb, `${mode}: steps`, m.steps === null || m.steps === undefined ? "-" : m.steps, `c-${mode}-steps`);
      view.row(tb, `${mode}: steps per second`, m.steps_per_s ? Number(m.steps_per_s).toFixed(1) : "-",
               `c-${mode}-rate`);
    }
    if (run.view) view.row(tb, "view: records skipped", run.view.records_skipped, "c-records-skipped");
    const th = $("followers").tHead, fb = $("followers").tBodies[0];
    th.innerHTML = "<tr><th>mode, robot</th><th>status</th><th>tracking / predicting / stopped</th>" +
      "<th>occlusions (wholly hidden)</th><th>longest gap (s)</th><th>stops</th><th>events</th></tr>";
    fb.innerHTML = "";
    for (const [mode, m] of Object.entries(modes)) {
      for (const [rid, c] of Object.entries(m.followers)) {
        const tr = document.createElement("tr");
        const sf = c.status_frames || {};
        const cells = [[`${mode}, ${rid}`, null], [c.status || (run.ended ? "ended" : "-"), "status"],
          [`${sf.tracking} / ${sf.predicting} / ${sf.stopped}`, "frames"],
          [`${c.occlusions} (${c.wholly_hidden})`, "occlusions"],
          [Number(c.longest_gap_s).toFixed(2), "gap"], [c.stops, "stops"], [c.events, "events"]];
        for (const [text, key] of cells) {
          const td = document.createElement("td");
          td.className = key ? "v" : "";
          if (key) td.id = `c-${mode}-${rid}-${key}`;
          td.textContent = text;
          tr.appendChild(td);
        }
        fb.appendChild(tr);
      }
    }
  }

  function redraw() {
    const c = $("topview"), g = c.getContext("2d"), W = c.width, H = c.height, rec = F.latest;
    g.fillStyle = "#fff";
    g.fillRect(0, 0, W, H);
    if (!rec || !F.box) return;
    const r = F.info.radius_m, pad = 0.6;
    const b = [F.box[0] - pad, F.box[1] - pad, F.box[2] + pad, F.box[3] + pad];
    const aw = W - 60, ah = H - 50, s = Math.min(aw / (b[2] - b[0]), ah / (b[3] - b[1]));
    const ox = 40 + (aw - s * (b[2] - b[0])) / 2, oy = H - 40 - (ah - s * (b[3] - b[1])) / 2;
    const X = (x) => ox + s * (x - b[0]), Y = (y) => oy - s * (y - b[1]);
    // the grid, every metre (or 0.5 m when small)
    const step = (b[2] - b[0]) > 6 ? 1 : 0.5;
    g.strokeStyle = "#eee"; g.lineWidth = 1; g.fillStyle = "#777"; g.font = "14px system-ui, sans-serif";
    for (let x = Math.ceil(b[0] / step) * step; x <= b[2]; x += step) {
      g.beginPath(); g.moveTo(X(x), Y(b[1])); g.lineTo(X(x), Y(b[3])); g.stroke();
      g.fillText(x.toFixed(1), X(x) - 10, H - 8);
    }
    for (let y = Math.ceil(b[1] / step) * step; y <= b[3]; y += step) {
      g.beginPath(); g.moveTo(X(b[0]), Y(y)); g.lineTo(X(b[2]), Y(y)); g.stroke();
      g.fillText(y.toFixed(1), 2, Y(y) + 4);
    }
    g.fillText("x (m)", W - 50, H - 24);
    g.fillText("y (m)", 4, 14);
    // trails
    for (const [rid, tr] of Object.entries(F.trails)) {
      g.strokeStyle = color(rid); g.globalAlpha = 0.35; g.lineWidth = 1.5; g.beginPath();
      tr.forEach((p, k) => (k ? g.lineTo(X(p[1]), Y(p[2])) : g.moveTo(X(p[1]), Y(p[2]))));
      g.stroke(); g.globalAlpha = 1;
    }
    // the graph's links with their line of sight
    for (const [rid, f] of Object.entries(rec.followers)) {
      const pf = rec.poses[rid];
      for (const lead of f.leaders) {
        const pl = rec.poses[String(lead)], sg = f.sight[String(lead)];
        g.setLineDash(sg.hidden > 0 ? [10, 6] : sg.out_of_view > 0 ? [2, 5] : []);
        g.strokeStyle = sg.hidden > 0 ? "#c0392b" : "#999";
        g.lineWidth = sg.hidden >= WHOLLY ? 4 : 1.5;
        g.beginPath(); g.moveTo(X(pf[0]), Y(pf[1])); g.lineTo(X(pl[0]), Y(pl[1])); g.stroke();
        g.setLineDash([]);
        if (sg.hidden >= WHOLLY) {
          g.fillStyle = "#c0392b"; g.font = "bold 15px system-ui, sans-serif";
          g.fillText("hidden", (X(pf[0]) + X(pl[0])) / 2 + 6, (Y(pf[1]) + Y(pl[1])) / 2 - 6);
        }
      }
    }
    // the robots: true pose, heading, id; a follower's ring by its status
    for (const [rid, p] of Object.entries(rec.poses)) {
      const f = rec.followers[rid];
      g.fillStyle = color(rid); g.globalAlpha = 0.25;
      g.beginPath(); g.arc(X(p[0]), Y(p[1]), s * r, 0, 2 * Math.PI); g.fill(); g.globalAlpha = 1;
      g.strokeStyle = f ? ({ tracking: "#2e8b3e", predicting: "#e67e22", stopped: "#c0392b" }[f.status] || "#333")
                        : "#333";
      g.lineWidth = f ? 3 : 1.5;
      g.beginPath(); g.arc(X(p[0]), Y(p[1]), s * r, 0, 2 * Math.PI); g.stroke();
      g.strokeStyle = color(rid); g.lineWidth = 2.5; g.beginPath(); g.moveTo(X(p[0]), Y(p[1]));
      g.lineTo(X(p[0] + 1.6 * r * Math.cos(p[2])), Y(p[1] + 1.6 * r * Math.sin(p[2]))); g.stroke();
      g.fillStyle = "#111"; g.font = "bold 16px system-ui, sans-serif";
      g.fillText(rid, X(p[0]) - 5, Y(p[1]) + 5);
    }
    // each follower's estimate (dashed ring) and measurement (dot) of its leader, in the follower's colour
    for (const [rid, f] of Object.entries(rec.followers)) {
      const pf = rec.poses[rid];
      for (const lead of f.leaders) {
        const est = f.est[String(lead)], z = f.meas[String(lead)];
        g.strokeStyle = color(rid); g.fillStyle = color(rid);
        if (est && f.outcome[String(lead)] !== "truth") {
          const q = F.leaderPose(pf, est.x);
          g.setLineDash([5, 4]); g.lineWidth = 2;
          g.beginPath(); g.arc(X(q[0]), Y(q[1]), s * r, 0, 2 * Math.PI); g.stroke(); g.setLineDash([]);
        }
        if (z) {
          const q = F.leaderPose(pf, z);
          g.beginPath(); g.arc(X(q[0]), Y(q[1]), 3.5, 0, 2 * Math.PI); g.fill();
        }
      }
    }
    for (const [rid, f] of Object.entries(rec.followers)) {
      for (const lead of f.leaders) {
        const id = `f${rid}-${lead}`;
        for (const [key, label, unit] of QF) {
          const cv = $(`${id}-${key}-plot`);
          if (cv) view.draw(cv, F.points(rid, lead, key), label, unit);
        }
      }
    }
  }

  view.kinds.formation = { start: start, onRecord: onRecord, onRun: onRun, redraw: redraw };
})();
