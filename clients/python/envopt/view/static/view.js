"use strict";
const SIZE = 360, TRAIL = 60, BANNER_MS = 4000;
const PALETTE = ["#d62728", "#1f77b4", "#2ca02c", "#9467bd", "#ff7f0e", "#17becf", "#e377c2", "#8c564b", "#bcbd22", "#7f7f7f"];
const worlds = new Map();
const grid = document.getElementById("grid");
const statusEl = document.getElementById("status");
let daemonUp = null, streaming = false;

function showStatus() {
  const up = streaming && daemonUp !== false;
  statusEl.textContent = !streaming ? "view disconnected, retrying…" : daemonUp === false ? "daemon gone, waiting…" : "live";
  statusEl.className = up ? "live" : "down";
}

function panel(id) {
  let w = worlds.get(id);
  if (w) return w;
  const div = document.createElement("div");
  div.className = "panel";
  div.dataset.world = id;
  const h = document.createElement("h2");
  const name = document.createElement("span");
  name.textContent = id;
  const meta = document.createElement("span");
  meta.className = "meta";
  h.append(name, meta);
  const canvas = document.createElement("canvas");
  const last = document.createElement("div");
  last.className = "last";
  div.append(h, canvas, last);
  const after = [...grid.children].find((c) => c.dataset.world > id);
  grid.insertBefore(div, after || null);
  document.getElementById("empty").style.display = "none";
  w = { id, div, canvas, meta, last, state: null, trails: [], fit: null, ended: null };
  worlds.set(id, w);
  return w;
}

function remove(id) {
  const w = worlds.get(id);
  if (!w) return;
  w.div.remove();
  worlds.delete(id);
  if (!worlds.size) document.getElementById("empty").style.display = "";
}

// Bounds from the spec; without them, the smallest box that held everything seen so far.
function bounds(w) {
  const s = w.state;
  if (s.bounds) return s.bounds;
  let [x0, y0, x1, y1] = w.fit || [Infinity, Infinity, -Infinity, -Infinity];
  for (const [x, y, r, gx, gy] of s.agents) {
    x0 = Math.min(x0, x - r, gx - r); y0 = Math.min(y0, y - r, gy - r);
    x1 = Math.max(x1, x + r, gx + r); y1 = Math.max(y1, y + r, gy + r);
  }
  for (const [x, y, hw, hh] of s.obstacles) {
    x0 = Math.min(x0, x - hw); y0 = Math.min(y0, y - hh); x1 = Math.max(x1, x + hw); y1 = Math.max(y1, y + hh);
  }
  if (!(x1 > x0 && y1 > y0)) [x0, y0, x1, y1] = [0, 0, 1, 1];
  w.fit = [x0, y0, x1, y1];
  return w.fit;
}

function onState(m) {
  const w = panel(m.world);
  const prev = w.state;
  if (m.trails) {
    w.trails = m.trails.map((t) => t.slice());
  } else if (!prev || prev.episode !== m.episode || m.step < prev.step || w.trails.length !== m.agents.length) {
    w.trails = m.agents.map((a) => [[a[0], a[1]]]);
  } else if (m.step !== prev.step) {
    m.agents.forEach((a, i) => { const t = w.trails[i]; t.push([a[0], a[1]]); if (t.length > TRAIL) t.shift(); });
  }
  if (!prev || prev.episode !== m.episode) w.fit = null;
  w.state = m;
  w.meta.textContent = `episode ${m.episode} · step ${m.step} · ${m.agents.length} agents · ${m.obstacles.length} obstacles`;
  draw(w);
}

function fmt(v, d) { return typeof v === "number" ? v.toFixed(d) : "–"; }

function onEpisode(m, fresh) {
  const w = panel(m.world);
  const s = m.summary;
  w.ended = { episode: m.episode, spl: s.spl, at: fresh ? performance.now() : -Infinity };
  const mean = m.seen > 1 ? ` · mean SPL ${fmt(m.spl_mean, 3)} over ${m.seen} episodes` : "";
  w.last.textContent = `episode ${m.episode} ended: SPL ${fmt(s.spl, 3)} · PCTSpeed ${fmt(s.pct_speed, 3)} · success ${fmt(s.success_rate, 2)} · ${s.steps} steps${mean}`;
  if (w.state) draw(w);
}

function draw(w) {
  const s = w.state;
  const [x0, y0, x1, y1] = bounds(w);
  const scale = SIZE / Math.max(x1 - x0, y1 - y0);
  const cw = Math.round((x1 - x0) * scale), ch = Math.round((y1 - y0) * scale);
  const dpr = window.devicePixelRatio || 1;
  const c = w.canvas;
  if (c.width !== Math.round(cw * dpr) || c.height !== Math.round(ch * dpr)) {
    c.width = Math.round(cw * dpr); c.height = Math.round(ch * dpr);
    c.style.width = cw + "px"; c.style.height = ch + "px";
  }
  const g = c.getContext("2d");
  g.setTransform(dpr, 0, 0, dpr, 0, 0);
  const X = (x) => (x - x0) * scale, Y = (y) => (y1 - y) * scale;
  g.fillStyle = "#fafafa"; g.fillRect(0, 0, cw, ch);
  g.strokeStyle = "#90a4ae"; g.lineWidth = 1; g.strokeRect(0.5, 0.5, cw - 1, ch - 1);
  for (const [x, y, hw, hh] of s.obstacles) {
    g.fillStyle = "#8d96a0"; g.fillRect(X(x - hw), Y(y + hh), 2 * hw * scale, 2 * hh * scale);
    g.strokeStyle = "#546e7a"; g.strokeRect(X(x - hw), Y(y + hh), 2 * hw * scale, 2 * hh * scale);
  }
  w.trails.forEach((t, i) => {
    if (t.length < 2) return;
    g.strokeStyle = PALETTE[i % PALETTE.length]; g.globalAlpha = 0.45; g.lineWidth = 2;
    g.beginPath(); g.moveTo(X(t[0][0]), Y(t[0][1]));
    for (const [x, y] of t) g.lineTo(X(x), Y(y));
    g.stroke(); g.globalAlpha = 1;
  });
  s.agents.forEach(([x, y, r, gx, gy], i) => {
    const col = PALETTE[i % PALETTE.length], rr = Math.max(r * scale, 3);
    g.strokeStyle = col; g.lineWidth = 2;
    g.beginPath(); g.arc(X(gx), Y(gy), rr, 0, 2 * Math.PI); g.stroke();
    g.beginPath(); g.moveTo(X(gx) - rr * 0.6, Y(gy)); g.lineTo(X(gx) + rr * 0.6, Y(gy));
    g.moveTo(X(gx), Y(gy) - rr * 0.6); g.lineTo(X(gx), Y(gy) + rr * 0.6); g.stroke();
  });
  s.agents.forEach(([x, y, r], i) => {
    g.fillStyle = PALETTE[i % PALETTE.length]; g.strokeStyle = "#263238"; g.lineWidth = 1;
    g.beginPath(); g.arc(X(x), Y(y), Math.max(r * scale, 3), 0, 2 * Math.PI); g.fill(); g.stroke();
  });
  const e = w.ended;
  if (e && performance.now() - e.at < BANNER_MS) {
    const bw = Math.min(cw - 20, 240), bh = 58, bx = (cw - bw) / 2, by = (ch - bh) / 2;
    g.fillStyle = "rgba(255,255,255,0.9)"; g.fillRect(bx, by, bw, bh);
    g.strokeStyle = "#263238"; g.strokeRect(bx, by, bw, bh);
    g.fillStyle = "#263238"; g.textAlign = "center"; g.textBaseline = "middle";
    g.font = "13px system-ui, sans-serif"; g.fillText(`episode ${e.episode} ended`, cw / 2, by + 16);
    g.font = "bold 20px system-ui, sans-serif"; g.fillText(`SPL ${fmt(e.spl, 3)}`, cw / 2, by + 39);
  }
}

function onMessage(ev) {
  const m = JSON.parse(ev.data);
  if (m.snapshot) {
    document.getElementById("where").textContent = `namespace ${m.namespace} · daemon ${m.endpoint}`;
    const keep = new Set(m.worlds.map((s) => s.world));
    for (const id of [...worlds.keys()]) if (!keep.has(id)) remove(id);
  }
  if (m.daemon !== undefined && m.daemon !== null) daemonUp = m.daemon;
  showStatus();
  for (const id of m.removed) remove(id);
  for (const s of m.worlds) onState(s);
  for (const e of m.episodes) onEpisode(e, !m.snapshot);
}

// Banners time out even when their world stops moving.
setInterval(() => { for (const w of worlds.values()) if (w.ended && w.state && performance.now() - w.ended.at < BANNER_MS + 1000) draw(w); }, 500);

// EventSource retries a dropped stream by itself, but not one refused (503: too many pages):
// then a new one, every 5 s.
function connect() {
  const source = new EventSource("events");
  source.onopen = () => { streaming = true; showStatus(); };
  source.onerror = () => {
    streaming = false; showStatus();
    if (source.readyState === EventSource.CLOSED) setTimeout(connect, 5000);
  };
  source.onmessage = onMessage;
}
connect();
