"use strict";
(function () {
const D = JSON.parse(document.getElementById("hopper-data").textContent);
const NB = D.grid[0], NH = D.grid[1], C = D.controllers;
const PI = Math.PI;
const $ = (id) => document.getElementById(id);
const fmt = (v, n) => (v < 0 ? "\u2212" : "") + Math.abs(v).toFixed(n);
for (const t of D.notes) { const p = document.createElement("p"); p.textContent = t; $("notes").appendChild(p); }

// ---------------------------------------------------------------- colours
const GRAY = { neither: "#ffffff", a: "#9e9e9e", b: "#000000", both: "#545454" };
const VIRIDIS = [[68,1,84],[72,35,116],[64,67,135],[52,94,141],[41,120,142],[32,144,140],
  [34,167,132],[68,190,112],[121,209,81],[189,222,38],[253,231,37]];
function viridis(x) {
  x = Math.min(1, Math.max(0, x)) * (VIRIDIS.length - 1);
  const k = Math.min(VIRIDIS.length - 2, Math.floor(x)), f = x - k, a = VIRIDIS[k], b = VIRIDIS[k + 1];
  return "rgb(" + [0, 1, 2].map((i) => Math.round(a[i] + f * (b[i] - a[i]))).join(",") + ")";
}

// ---------------------------------------------------------------- map
const map = $("map"), mctx = map.getContext("2d");
const CELL = Math.max(2, Math.min(12, Math.floor(760 / NB)));
const M = { left: 56, top: 10, right: 12, bottom: 44 };
const W = NB * CELL, H = NH * CELL;
map.width = M.left + W + M.right; map.height = M.top + H + M.bottom;
const phiLo = -PI, phiHi = PI;
const dPhi = (phiHi - phiLo) / NB;
const alphaLo = D.hip_angle[0] - 0.5 * (D.hip_angle[1] - D.hip_angle[0] || 1);
const dAlpha = NH > 1 ? D.hip_angle[1] - D.hip_angle[0] : 2 * Math.abs(D.hip_angle[0]) || 1;
const modes = [];
if (C.length >= 2) modes.push({ key: "pair", text: C[0].label + " (gray) vs " + C[1].label + " (black)" });
C.forEach((c, k) => modes.push({ key: "ok" + k, text: c.label + ": balanced at " + D.horizon + " s" }));
C.forEach((c, k) => modes.push({ key: "tf" + k, text: c.label + ": time to fall t_f" }));
for (const m of modes) { const o = document.createElement("option"); o.value = m.key; o.textContent = m.text; $("mode").appendChild(o); }
const ok = (k, i, j) => C[k].success.charCodeAt(i * NH + j) === 49;
const tf = (k, i, j) => C[k].t_fall_ms[i * NH + j] / 1000;
function cellColour(mode, i, j) {
  if (mode === "pair") {
    const a = ok(0, i, j), b = ok(1, i, j);
    return a && b ? GRAY.both : a ? GRAY.a : b ? GRAY.b : GRAY.neither;
  }
  const k = +mode.slice(2);
  if (mode.startsWith("ok")) return ok(k, i, j) ? (C[k].raibert ? GRAY.b : GRAY.a) : GRAY.neither;
  return viridis(tf(k, i, j) / D.horizon);
}
const cellX = (i) => M.left + i * CELL, cellY = (j) => M.top + (NH - 1 - j) * CELL;
function drawMap() {
  const mode = $("mode").value;
  mctx.fillStyle = "#fff"; mctx.fillRect(0, 0, map.width, map.height);
  for (let i = 0; i < NB; i++) for (let j = 0; j < NH; j++) {
    mctx.fillStyle = cellColour(mode, i, j); mctx.fillRect(cellX(i), cellY(j), CELL, CELL);
  }
  if ($("marks").checked && D.recorded) {
    mctx.fillStyle = "rgba(220,40,40,0.85)";
    const s = Math.max(2, Math.round(CELL / 3));
    for (const [i, j] of D.recorded) mctx.fillRect(cellX(i) + (CELL - s) / 2, cellY(j) + (CELL - s) / 2, s, s);
  }
  if (current) {
    mctx.strokeStyle = "#e00000"; mctx.lineWidth = 2;
    mctx.strokeRect(cellX(current.i) - 2, cellY(current.j) - 2, CELL + 4, CELL + 4);
  }
  mctx.strokeStyle = "#000"; mctx.lineWidth = 1; mctx.strokeRect(M.left + 0.5, M.top + 0.5, W, H);
  mctx.fillStyle = "#000"; mctx.font = "12px sans-serif"; mctx.textAlign = "center";
  const names = ["\u2212\u03c0", "\u22123\u03c0/4", "\u2212\u03c0/2", "\u2212\u03c0/4", "0", "\u03c0/4", "\u03c0/2", "3\u03c0/4", "\u03c0"];
  for (let k = 0; k <= 8; k++) {
    const x = M.left + (k / 8) * W;
    mctx.fillRect(x, M.top + H, 1, 4); mctx.fillText(names[k], x, M.top + H + 17);
  }
  mctx.fillText("\u03c6 [rad]", M.left + W / 2, M.top + H + 36);
  mctx.textAlign = "right";
  for (const v of [-1, -0.5, 0, 0.5, 1]) {
    const y = M.top + H - ((v - alphaLo) / (dAlpha * NH)) * H;
    if (y < M.top || y > M.top + H) continue;
    mctx.fillRect(M.left - 4, y, 4, 1); mctx.fillText(String(v), M.left - 6, y + 4);
  }
  mctx.save(); mctx.translate(14, M.top + H / 2); mctx.rotate(-PI / 2); mctx.textAlign = "center";
  mctx.fillText("\u03c6 \u2212 \u03b8 [rad]", 0, 0); mctx.restore();
  drawLegend(mode);
}
function drawLegend(mode) {
  const L = $("legend"); L.textContent = "";
  const add = (colour, text) => {
    const s = document.createElement("span"), i = document.createElement("i");
    i.style.background = colour; s.appendChild(i); s.appendChild(document.createTextNode(text)); L.appendChild(s);
  };
  if (mode === "pair") {
    add(GRAY.a, "only " + C[0].label); add(GRAY.b, "only " + C[1].label);
    add(GRAY.both, "both"); add(GRAY.neither, "neither");
  } else if (mode.startsWith("ok")) {
    const k = +mode.slice(2);
    add(C[k].raibert ? GRAY.b : GRAY.a, "balanced " + D.horizon + " s (" + (100 * C[k].fraction).toFixed(2) + "% of cells)");
    add(GRAY.neither, "fell");
  } else {
    for (const f of [0, 0.25, 0.5, 0.75, 1]) add(viridis(f), "t_f = " + (f * D.horizon).toFixed(2) + " s");
  }
  if (D.recorded) add("rgba(220,40,40,0.85)", "recorded drops (1 cell in " + recordedStep() + " along each axis)");
}
function recordedStep() {
  if (!D.recorded || D.recorded.length < 2) return 1;
  const is = [...new Set(D.recorded.map((c) => c[0]))].sort((a, b) => a - b);
  return is.length > 1 ? is[1] - is[0] : 1;
}
function cellAt(ev) {
  const r = map.getBoundingClientRect();
  const x = (ev.clientX - r.left) * (map.width / r.width) - M.left;
  const y = (ev.clientY - r.top) * (map.height / r.height) - M.top;
  if (x < 0 || y < 0 || x >= W || y >= H) return null;
  return { i: Math.floor(x / CELL), j: NH - 1 - Math.floor(y / CELL) };
}
function describe(i, j) {
  let s = "\u03c6 = " + fmt(D.body_angle[i], 3) + " rad, \u03c6 \u2212 \u03b8 = " + fmt(D.hip_angle[j], 3) +
    " rad (cell " + i + ", " + j + ")";
  C.forEach((c, k) => {
    s += " \u2014 " + c.label + ": " + (ok(k, i, j) ? "balanced, t_f \u2265 " + D.horizon + " s" : "fell, t_f = " + tf(k, i, j).toFixed(3) + " s");
  });
  return s;
}
map.addEventListener("mousemove", (ev) => { const c = cellAt(ev); $("info").textContent = c ? describe(c.i, c.j) : ""; });
map.addEventListener("click", (ev) => { const c = cellAt(ev); if (c) play(c.i, c.j); });
$("mode").addEventListener("change", drawMap);
$("marks").addEventListener("change", drawMap);

// ---------------------------------------------------------------- drops
const drops = C.map((c) => (c.drops || null));
const decoded = C.map(() => new Map());
function frames(k, r) {
  if (!decoded[k].has(r)) {
    const d = drops[k][r], n = d.length / 5, out = new Float64Array(d.length);
    const acc = [0, 0, 0, 0, 0];
    for (let f = 0; f < n; f++) for (let q = 0; q < 5; q++) { acc[q] += d[5 * f + q]; out[5 * f + q] = acc[q] / D.frame_scale; }
    decoded[k].set(r, out);
  }
  return decoded[k].get(r);
}
function nearestRecorded(i, j) {
  let best = -1, bd = Infinity;
  D.recorded.forEach(([a, b], r) => {
    const di = Math.min(Math.abs(a - i), NB - Math.abs(a - i)), dj = b - j, d = di * di + dj * dj;
    if (d < bd) { bd = d; best = r; }
  });
  return best;
}
const anim = $("anim"), actx = anim.getContext("2d");
const withDrops = C.map((c, k) => k).filter((k) => drops[k]);
anim.width = Math.max(320, Math.min(900, 300 * Math.max(1, withDrops.length)));
anim.height = withDrops.length ? 330 : 0;
let current = null, raf = 0;
function play(i, j) {
  if (!D.recorded || !withDrops.length) { $("playing").textContent = "This page has no recorded drops."; return; }
  const r = nearestRecorded(i, j), [ri, rj] = D.recorded[r];
  current = { i: ri, j: rj, r: r, t0: performance.now(), frame: -1 };
  const P = $("player");
  P.dataset.cell = ri + "," + rj;
  P.dataset.playing = D.body_angle[ri].toFixed(4) + "," + D.hip_angle[rj].toFixed(4);
  P.dataset.frame = "-1";
  $("playing").textContent = "Playing \u03c6 = " + fmt(D.body_angle[ri], 3) + " rad, \u03c6 \u2212 \u03b8 = " +
    fmt(D.hip_angle[rj], 3) + " rad (cell " + ri + ", " + rj + (ri !== i || rj !== j ? "; the recorded cell nearest to " + i + ", " + j : "") + ")";
  $("replay").disabled = false;
  drawMap();
  cancelAnimationFrame(raf); raf = requestAnimationFrame(tick);
}
function tick(now) {
  if (!current) return;
  const speed = +$("speed").value;
  const interval = C[withDrops[0]].frame_interval;
  let longest = 0;
  for (const k of withDrops) longest = Math.max(longest, frames(k, current.r).length / 5);
  const f = Math.min(longest - 1, Math.floor(((now - current.t0) / 1000) * speed / interval));
  if (f !== current.frame) { current.frame = f; drawDrops(f); $("player").dataset.frame = String(f); }
  if (f < longest - 1) raf = requestAnimationFrame(tick);
}
$("replay").addEventListener("click", () => { if (current) play(current.i, current.j); });
function drawDrops(f) {
  actx.fillStyle = "#fff"; actx.fillRect(0, 0, anim.width, anim.height);
  const pw = anim.width / withDrops.length;
  withDrops.forEach((k, p) => drawPanel(k, f, p * pw, pw));
}
function drawPanel(k, f, x0, pw) {
  const fr = frames(k, current.r), n = fr.length / 5, g = fr.subarray(5 * Math.min(f, n - 1), 5 * Math.min(f, n - 1) + 5);
  const G = D.geometry, interval = C[k].frame_interval;
  const [xf, yf, th, ph, r] = g;
  const el = [Math.sin(th), Math.cos(th)], eb = [Math.sin(ph), Math.cos(ph)];
  const hip = [xf + r * el[0], yf + r * el[1]];
  const bc = [hip[0] + G.r2 * eb[0], hip[1] + G.r2 * eb[1]];
  const scale = Math.min(pw / 3.2, (anim.height - 40) / 3.0), ground = anim.height - 30;
  const cx = x0 + pw / 2, camera = hip[0];
  const X = (x) => cx + (x - camera) * scale, Y = (y) => ground - y * scale;
  actx.save(); actx.beginPath(); actx.rect(x0, 0, pw, anim.height); actx.clip();
  actx.fillStyle = "#eeeeee"; actx.fillRect(x0, ground, pw, anim.height - ground);
  actx.strokeStyle = "#000"; actx.lineWidth = 1.5; actx.beginPath(); actx.moveTo(x0, ground); actx.lineTo(x0 + pw, ground); actx.stroke();
  actx.strokeStyle = "#999"; actx.lineWidth = 1; actx.font = "10px sans-serif"; actx.fillStyle = "#666"; actx.textAlign = "center";
  const left = camera - pw / 2 / scale, right = camera + pw / 2 / scale;
  for (let m = Math.ceil(left * 2) / 2; m <= right; m += 0.5) {
    actx.beginPath(); actx.moveTo(X(m), ground); actx.lineTo(X(m), ground + 6); actx.stroke();
    if (Math.abs(m - Math.round(m)) < 1e-9) actx.fillText(m.toFixed(0) + " m", X(m), ground + 17);
  }
  const poly = (pts) => { actx.beginPath(); pts.forEach((q, i) => (i ? actx.lineTo(X(q[0]), Y(q[1])) : actx.moveTo(X(q[0]), Y(q[1])))); actx.closePath(); actx.fill(); actx.stroke(); };
  const rect = (start, axis, len, wid) => {
    const nrm = [axis[1], -axis[0]], h = [0.5 * wid * nrm[0], 0.5 * wid * nrm[1]];
    const end = [start[0] + len * axis[0], start[1] + len * axis[1]];
    return [[start[0] + h[0], start[1] + h[1]], [end[0] + h[0], end[1] + h[1]], [end[0] - h[0], end[1] - h[1]], [start[0] - h[0], start[1] - h[1]]];
  };
  actx.strokeStyle = "#000"; actx.lineCap = "round";
  actx.lineWidth = 2; actx.beginPath(); actx.moveTo(X(xf), Y(yf)); actx.lineTo(X(hip[0]), Y(hip[1])); actx.stroke();
  actx.lineWidth = 1; actx.fillStyle = "#ffffff";
  const sl = Math.min(G.sleeve_length, Math.max(r, 0));
  poly(rect([hip[0] - sl * el[0], hip[1] - sl * el[1]], el, sl, G.sleeve_width));
  actx.fillStyle = "#dfe8f4";
  poly(rect([bc[0] - 0.5 * G.body_length * eb[0], bc[1] - 0.5 * G.body_length * eb[1]], eb, G.body_length, G.body_width));
  actx.fillStyle = "#000";
  for (const [q, rad] of [[hip, G.hip_radius], [[xf, yf], G.foot_radius]]) {
    actx.beginPath(); actx.arc(X(q[0]), Y(q[1]), Math.max(2, rad * scale), 0, 2 * PI); actx.fill();
  }
  actx.restore();
  const t = Math.min(f, n - 1) * interval, fell = C[k].drop_fell[current.r], tfall = C[k].drop_t_fall[current.r];
  actx.fillStyle = "#000"; actx.font = "13px sans-serif"; actx.textAlign = "left";
  actx.fillText(C[k].label, x0 + 8, 18);
  actx.font = "12px sans-serif";
  const status = fell ? (f >= n - 1 ? "fell at t_f = " + tfall.toFixed(3) + " s" : "falls at " + tfall.toFixed(3) + " s") : "balanced for " + D.horizon + " s";
  actx.fillText("t = " + Math.min(t, fell ? tfall : D.horizon).toFixed(2) + " s \u2014 " + status, x0 + 8, 34);
  if (x0 > 0) { actx.strokeStyle = "#bbb"; actx.beginPath(); actx.moveTo(x0, 0); actx.lineTo(x0, anim.height); actx.stroke(); }
}

// ---------------------------------------------------------------- survival
function drawSurvival() {
  const cv = $("survival"), S = D.survival;
  if (!S.length) { cv.height = 0; return; }
  cv.width = 760; cv.height = 330;
  const ctx = cv.getContext("2d"), m = { l: 56, t: 12, r: 16, b: 42 }, w = cv.width - m.l - m.r, h = cv.height - m.t - m.b;
  const tmax = Math.max(...S.map((c) => c.t[c.t.length - 1]));
  const X = (t) => m.l + (t / tmax) * w, Y = (s) => m.t + (1 - s) * h;
  ctx.fillStyle = "#fff"; ctx.fillRect(0, 0, cv.width, cv.height);
  ctx.strokeStyle = "#e4e4e4"; ctx.fillStyle = "#000"; ctx.font = "12px sans-serif"; ctx.textAlign = "center";
  const step = tmax > 10 ? 5 : tmax > 4 ? 1 : 0.5;
  for (let t = 0; t <= tmax + 1e-9; t += step) { ctx.beginPath(); ctx.moveTo(X(t), m.t); ctx.lineTo(X(t), m.t + h); ctx.stroke(); ctx.fillText(String(+t.toFixed(2)), X(t), m.t + h + 16); }
  ctx.textAlign = "right";
  for (let s = 0; s <= 1.0001; s += 0.25) { ctx.beginPath(); ctx.moveTo(m.l, Y(s)); ctx.lineTo(m.l + w, Y(s)); ctx.stroke(); ctx.fillText(s.toFixed(2), m.l - 6, Y(s) + 4); }
  ctx.textAlign = "center"; ctx.fillText("t [s]", m.l + w / 2, cv.height - 6);
  ctx.save(); ctx.translate(14, m.t + h / 2); ctx.rotate(-PI / 2); ctx.fillText("S(t): fraction still up", 0, 0); ctx.restore();
  ctx.strokeStyle = "#000"; ctx.strokeRect(m.l + 0.5, m.t + 0.5, w, h);
  const colours = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#17becf"], dashes = [[], [6, 4], [2, 3], [8, 3, 2, 3]];
  ctx.fillStyle = "rgba(255,255,255,0.85)";
  ctx.fillRect(m.l + 6, m.t + h - 26 - 18 * (S.length - 1), 300, 18 * S.length + 6);
  S.forEach((c, k) => {
    ctx.strokeStyle = colours[k % colours.length]; ctx.setLineDash(dashes[k % dashes.length]); ctx.lineWidth = 1.8;
    ctx.beginPath(); ctx.moveTo(X(c.t[0]), Y(c.s[0]));
    for (let q = 1; q < c.t.length; q++) { ctx.lineTo(X(c.t[q]), Y(c.s[q - 1])); ctx.lineTo(X(c.t[q]), Y(c.s[q])); }
    ctx.stroke(); ctx.setLineDash([]);
    ctx.fillStyle = ctx.strokeStyle; ctx.textAlign = "left";
    const ly = m.t + h - 12 - 18 * (S.length - 1 - k);
    ctx.fillRect(m.l + 12, ly - 5, 18, 3);
    ctx.fillText(c.label + "  S(" + c.t[c.t.length - 1] + " s) = " + c.s[c.s.length - 1].toFixed(4), m.l + 36, ly);
  });
}

// ---------------------------------------------------------------- table
function drawTable() {
  const T = D.table;
  if (!T.header.length) return;
  const t = document.createElement("table"), hr = document.createElement("tr");
  for (const h of T.header) { const th = document.createElement("th"); th.textContent = h; hr.appendChild(th); }
  const thead = document.createElement("thead"); thead.appendChild(hr); t.appendChild(thead);
  const tb = document.createElement("tbody");
  for (const row of T.rows) { const tr = document.createElement("tr"); for (const v of row) { const td = document.createElement("td"); td.textContent = v; tr.appendChild(td); } tb.appendChild(tr); }
  t.appendChild(tb); $("table").appendChild(t);
}

window.hopperView = {
  play: play,
  cellCenter: (i, j) => {
    const r = map.getBoundingClientRect(), sx = r.width / map.width, sy = r.height / map.height;
    return { x: r.left + (cellX(i) + CELL / 2) * sx, y: r.top + (cellY(j) + CELL / 2) * sy };
  },
  recorded: D.recorded,
  grid: D.grid,
};
drawMap(); drawSurvival(); drawTable();
const h = /cell=(\d+),(\d+)/.exec(location.hash);
if (h) play(+h[1], +h[2]);
document.body.dataset.ready = "1";
})();
