// The live view's page script: reads the server-sent events of /events and
// draws them on canvases. No library, nothing fetched but this server's
// /events. The state is kept in window.monitor (the tests read it).
"use strict";

const M = (window.monitor = {
  kind: null, target: null, colors: {}, stateColors: {}, stateCodes: {},
  t: [], theta: [], phi: [], drive: [], metadata: {}, record: null,
  rows: 0, liveTmax: null, closed: false, ended: false, endWhy: null,
  status: {}, grid: null, theory: null, events: 0, records: 0, errors: [],
  envT: [], envA: [], drawn: 0,
});

function $(id) { return document.getElementById(id); }
function fmt(v, d) { return v === null || v === undefined ? "-" : Number(v).toPrecision(d || 4); }

// ---------------------------------------------------------------- drawing
function niceTicks(lo, hi, n) {
  const span = hi - lo;
  if (!(span > 0)) return [lo];
  const raw = span / n, mag = Math.pow(10, Math.floor(Math.log10(raw)));
  const step = [1, 2, 5, 10].map((f) => f * mag).find((s) => s >= raw) || raw;
  const out = [];
  for (let v = Math.ceil(lo / step) * step; v <= hi + 1e-12 * span; v += step) out.push(+v.toFixed(12));
  return out;
}

function frame(cv, xr, yr, xlabel, ylabel, opt) {
  opt = opt || {};
  const ctx = cv.getContext("2d");
  const W = cv.width, H = cv.height;
  const box = { l: 70, r: W - 15, t: 12, b: H - 42 };
  ctx.clearRect(0, 0, W, H);
  ctx.font = "12px sans-serif";
  ctx.strokeStyle = "#000"; ctx.lineWidth = 1;
  ctx.strokeRect(box.l, box.t, box.r - box.l, box.b - box.t);
  const X = (x) => box.l + ((x - xr[0]) / (xr[1] - xr[0])) * (box.r - box.l);
  const Y = opt.log
    ? (y) => box.b - ((Math.log10(y) - yr[0]) / (yr[1] - yr[0])) * (box.b - box.t)
    : (y) => box.b - ((y - yr[0]) / (yr[1] - yr[0])) * (box.b - box.t);
  ctx.fillStyle = "#000";
  ctx.textAlign = "center"; ctx.textBaseline = "top";
  for (const v of niceTicks(xr[0], xr[1], 8)) {
    const x = X(v);
    ctx.strokeStyle = "#e4e4e4"; ctx.beginPath(); ctx.moveTo(x, box.t); ctx.lineTo(x, box.b); ctx.stroke();
    ctx.fillText(String(+v.toPrecision(6)), x, box.b + 4);
  }
  ctx.textAlign = "right"; ctx.textBaseline = "middle";
  const yt = opt.log ? niceTicks(Math.ceil(yr[0]), Math.floor(yr[1]), 6).filter((v) => Number.isInteger(v))
                     : niceTicks(yr[0], yr[1], 6);
  for (const v of yt) {
    const y = opt.log ? Y(Math.pow(10, v)) : Y(v);
    ctx.strokeStyle = "#e4e4e4"; ctx.beginPath(); ctx.moveTo(box.l, y); ctx.lineTo(box.r, y); ctx.stroke();
    ctx.fillText(opt.log ? "1e" + v : String(+v.toPrecision(6)), box.l - 5, y);
  }
  ctx.textAlign = "center"; ctx.textBaseline = "bottom";
  ctx.fillText(xlabel, (box.l + box.r) / 2, H - 2);
  ctx.save(); ctx.translate(14, (box.t + box.b) / 2); ctx.rotate(-Math.PI / 2);
  ctx.textBaseline = "middle"; ctx.fillText(ylabel, 0, 0); ctx.restore();
  ctx.strokeStyle = "#000"; ctx.strokeRect(box.l, box.t, box.r - box.l, box.b - box.t);
  return { ctx, X, Y, box };
}

function line(f, xs, ys, color, width, dash) {
  const { ctx, X, Y, box } = f;
  ctx.save();
  ctx.beginPath(); ctx.rect(box.l, box.t, box.r - box.l, box.b - box.t); ctx.clip();
  ctx.strokeStyle = color; ctx.lineWidth = width || 1.2; ctx.setLineDash(dash || []);
  ctx.beginPath();
  let pen = false;
  const n = xs.length, stride = Math.max(1, Math.floor(n / (4 * (box.r - box.l))));
  for (let i = 0; i < n; i += stride) {
    const x = xs[i], y = ys[i];
    if (x === null || y === null || !isFinite(x) || !isFinite(y)) { pen = false; continue; }
    const px = X(x), py = Y(y);
    if (pen) ctx.lineTo(px, py); else { ctx.moveTo(px, py); pen = true; }
  }
  ctx.stroke(); ctx.restore();
}

function legend(el, items) {
  el.innerHTML = items.map(([c, label, dash]) =>
    `<span class="swatch" style="background:${dash ? "repeating-linear-gradient(90deg," + c + " 0 4px,transparent 4px 7px)" : c}"></span>${label}`
  ).join("");
}

// ---------------------------------------------------------------- a record
function blockSeconds() {
  const f = (M.metadata.parameters || {}).f_r;
  return f ? Math.max(1.0, 1.5 / f) : 1.0;
}

function updateEnvelope() {
  // half peak-to-peak amplitude of theta per block (as the classifier's envelope)
  const b = blockSeconds();
  M.envT = []; M.envA = [];
  let k0 = null, lo = Infinity, hi = -Infinity;
  for (let i = 0; i < M.t.length; i++) {
    const k = Math.floor(M.t[i] / b), v = M.theta[i];
    if (k0 !== null && k !== k0) {
      if (hi > lo) { M.envT.push((k0 + 0.5) * b); M.envA.push(0.5 * (hi - lo)); }
      lo = Infinity; hi = -Infinity;
    }
    k0 = k;
    if (v !== null) { lo = Math.min(lo, v); hi = Math.max(hi, v); }
  }
}

function drawRecord() {
  const prm = M.metadata.parameters || {};
  const tEnd = Math.max(prm.duration || 0, M.t.length ? M.t[M.t.length - 1] : 1, 1);
  let amp = 0.05;
  for (const arr of [M.theta, M.phi, M.drive]) for (const v of arr) if (v !== null) amp = Math.max(amp, Math.abs(v));
  const src = M.metadata.backend && M.metadata.backend !== "sim" ? "experiment" : "simulation";
  const c = M.colors[src] || "#D55E00";
  const f = frame($("series"), [0, tEnd], [-1.05 * amp, 1.05 * amp], "time t [s]", "angle [rad]");
  line(f, M.t, M.drive, "#888888", 0.8);
  line(f, M.t, M.phi, c, 1.0, [5, 3]);
  line(f, M.t, M.theta, c, 1.3);
  legend($("legend"), [[c, "&theta; (real pendulum)"], [c, "&phi; (virtual pendulum)", true],
                       ["#888888", "drive [rad]"]]);
  updateEnvelope();
  const pos = M.envA.filter((v) => v > 0);
  const lo = pos.length ? Math.floor(Math.log10(Math.min(...pos))) : -3;
  const hi = pos.length ? Math.ceil(Math.log10(Math.max(...pos)) + 1e-9) : 0;
  const g = frame($("envelope"), [0, tEnd], [Math.min(lo, hi - 1), Math.max(hi, lo + 1)],
                  "time t [s]", "envelope of theta [rad]", { log: true });
  line(g, M.envT, M.envA, c, 1.5);
  M.drawn = M.t.length;
}

function showStatus() {
  const s = M.status, lines = [];
  const prm = M.metadata.parameters || {};
  if (M.kind !== "record" && M.grid) lines.push(`grid: ${M.grid.done} of ${M.grid.points} points done`);
  if (M.t.length || s.rows) {
    lines.push(`t = ${fmt(s.t_s, 4)} s of ${fmt(prm.duration, 3)} s, ${s.rows} samples; ` +
               `state so far: ${s.state || "-"}`);
    lines.push(`envelope growth ${fmt(s.growth_per_s, 3)} +- ${fmt(s.growth_se_per_s, 2)} 1/s, ` +
               `amplitude ${fmt(s.amplitude_rad, 3)} rad` +
               (s.lateness_p99_s !== undefined ? `, lateness p99 ${fmt(1e3 * s.lateness_p99_s, 3)} ms` : ""));
  }
  if (s.closed) {
    const fs = s.final_state || {};
    lines.push(`record closed (${s.stopped}): final state ${fs.state || "-"}, X = ${fmt(fs.X_rad, 4)} rad`);
  }
  if (M.ended) lines.push(`stream ended: ${M.endWhy}`);
  $("status").textContent = lines.join("\n") || "waiting for data";
}

// ---------------------------------------------------------------- a grid
function drawGrid() {
  const G = M.grid; if (!G) return;
  const w = G.wbar, a = G.abar;
  const dw = w.length > 1 ? (w[w.length - 1] - w[0]) / (w.length - 1) : 0.1;
  const da = a.length > 1 ? (a[a.length - 1] - a[0]) / (a.length - 1) : 0.1;
  const xr = [w[0] - dw / 2, w[w.length - 1] + dw / 2], yr = [Math.max(0, a[0] - da / 2), a[a.length - 1] + da / 2];
  const f = frame($("grid"), xr, yr, "frequency ratio wbar (dimensionless)", "coupling abar (dimensionless)");
  const names = Object.keys(M.stateCodes);
  const colour = {}; for (const k of names) colour[M.stateCodes[k]] = M.stateColors[k];
  const { ctx, X, Y } = f;
  for (let i = 0; i < a.length; i++) for (let j = 0; j < w.length; j++) {
    const s = G.state[i][j];
    if (s < 0) continue;
    ctx.fillStyle = colour[s] || "#fff";
    const x0 = X(w[j] - dw / 2), x1 = X(w[j] + dw / 2), y0 = Y(a[i] + da / 2), y1 = Y(a[i] - da / 2);
    ctx.fillRect(x0, y0, x1 - x0 + 0.5, y1 - y0 + 0.5);
  }
  const th = M.theory, tc = M.colors.theory || "#0072B2";
  if (th && th.continuous) line(f, th.continuous.wbar, th.continuous.abar, tc, 1.5, [2, 3]);
  if (th && th.sampled) line(f, th.sampled.wbar, th.sampled.abar, tc, 1.5);
  const items = names.map((k) => [M.stateColors[k], "final state: " + k]);
  if (th) items.push([tc, "linear theory, continuous", true], [tc, "linear theory, sampled"]);
  legend($("grid-legend"), items);
}

// ---------------------------------------------------------------- events
let pending = false;
function redraw() {
  if (pending) return;
  pending = true;
  requestAnimationFrame(() => {
    pending = false;
    if (M.kind === "record" || M.kind === "campaign") drawRecord();
    if (M.kind === "sweep" || M.kind === "campaign") drawGrid();
    showStatus();
  });
}

const es = new EventSource("events");
function on(name, fn) {
  es.addEventListener(name, (ev) => {
    M.events += 1;
    try { fn(JSON.parse(ev.data)); } catch (err) { M.errors.push(String(err)); }
    redraw();
  });
}
on("meta", (d) => {
  M.kind = d.kind; M.target = d.target; M.colors = d.colors; M.stateColors = d.state_colors;
  M.stateCodes = d.state_codes;
  $("title").textContent = `interreality: live view of the ${d.kind} ${d.target}`;
  $("params").textContent = "following " + d.target;
  if (d.kind !== "sweep") $("record-view").classList.remove("hidden");
  if (d.kind !== "record") $("grid-view").classList.remove("hidden");
});
on("record", (d) => {
  M.records += 1;
  M.metadata = d.metadata; M.record = d.path;
  M.t = []; M.theta = []; M.phi = []; M.drive = []; M.closed = false; M.status = {};
  const p = d.metadata.parameters || {};
  $("params").textContent = `${d.path}: wbar = ${p.wbar}, abar = ${p.abar} (a_v = ${fmt(p.a_v)}, ` +
    `a_r = ${fmt(p.a_r)}), beta = ${p.beta} 1/s, f_r = ${p.f_r} Hz, dt = ${p.dt} s, ` +
    `backend ${d.metadata.backend}`;
});
on("rows", (d) => {
  M.t.push(...d.t_s); M.theta.push(...d.theta_rad); M.phi.push(...d.phi_rad); M.drive.push(...d.drive_rad);
  M.rows = M.t.length;
  if (!M.closed && d.t_s.length) M.liveTmax = d.t_s[d.t_s.length - 1];
});
on("status", (d) => { M.status = d; if (d.closed) M.closed = true; });
on("grid", (d) => { M.grid = d; });
on("theory", (d) => { M.theory = d; });
on("end", (d) => { M.ended = true; M.endWhy = d.why; es.close(); });
es.onerror = () => {
  if (!M.ended) M.errors.push("connection lost at " + new Date().toISOString());
};
