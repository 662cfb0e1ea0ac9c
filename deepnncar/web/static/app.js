// The DeepNNCar dashboard (docs/web.md). Plain JS, no dependencies: the car has no internet to fetch them from.
"use strict";

const PLOT_S = 30;
const COLORS = { theta_lec: "#ff9f40", theta_cv: "#4fc3f7", theta_d: "#ffffff", w_lec: "#e57373", w_cv: "#81c784" };
const DRIVE_KEYS = new Set(["ArrowLeft", "ArrowRight", "ArrowUp", "ArrowDown", " ", "Enter", "a", "b", "x", "y",
                            "A", "B", "X", "Y", "+", "=", "-", "]", "["]);
const dnc = (window.dnc = { frames: 0, telemetryCount: 0, telemetry: null, hello: null, connected: false });
const $ = (id) => document.getElementById(id);
let ws = null;
let seq = 0;
let track = null;
let trail = [];
let plot = [];  // [t, theta_lec, theta_cv, theta_d, w_lec, w_cv]
let lastPlotT = null;
const held = new Set();

function send(fields) {
  if (ws && ws.readyState === WebSocket.OPEN) ws.send(JSON.stringify({ seq: ++seq, ...fields }));
}

function connect() {
  const token = new URLSearchParams(location.search).get("token");
  const url = `${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/ws${token ? "?token=" + encodeURIComponent(token) : ""}`;
  ws = new WebSocket(url);
  ws.binaryType = "blob";
  ws.onopen = () => { dnc.connected = true; $("conn").textContent = ""; };
  ws.onclose = () => { dnc.connected = false; $("conn").textContent = "disconnected, retrying…"; setTimeout(connect, 1000); };
  ws.onmessage = (ev) => (typeof ev.data === "string" ? onText(JSON.parse(ev.data)) : onFrame(ev.data));
}

async function onFrame(blob) {
  const bitmap = await createImageBitmap(blob);
  const c = $("camera");
  c.getContext("2d").drawImage(bitmap, 0, 0, c.width, c.height);
  bitmap.close();
  dnc.frames += 1;
  $("camera-info").textContent = `frame ${dnc.frames}`;
}

function onText(msg) {
  if (msg.type === "hello") onHello(msg);
  else if (msg.type === "history") { trail = msg.trail; plot = msg.plot; lastPlotT = plot.length ? plot[plot.length - 1][0] : null; }
  else if (msg.type === "telemetry") onTelemetry(msg);
}

function onHello(msg) {
  dnc.hello = msg;
  track = msg.track;
  $("key-help").textContent = msg.key_help || "";
  $("pad-help").textContent = msg.pad_help || "";
  $("drive-controls").hidden = msg.replay;
  $("replay-controls").hidden = !msg.replay;
  $("estop").hidden = msg.replay;
  $("map-info").textContent = track ? `${track.name}, ${track.length_m.toFixed(1)} m` : "(simulated HAL only)";
}

const fmt = (v, d = 2, unit = "") => (v === null || v === undefined ? "-" : `${Number(v).toFixed(d)}${unit}`);

function rows(t) {
  const restarts = Object.entries(t.restarts || {}).map(([k, v]) => `${k} ${v}`).join(", ") || "-";
  const lanes = t.lanes ? `${t.lanes[0] ? "L" : "·"}${t.lanes[1] ? "R" : "·"}` : "-";
  return [
    ["mode", t.mode + (t.replay ? " (replay)" : "")],
    ["strategy", t.strategy],
    ["e-stop", t.estop ? `STOP (${t.reason || "-"})` : (t.reason || "off")],
    ["recording", t.recording ? "on" : "off"],
    ["set speed / measured", `${fmt(t.set_speed_mps)} / ${fmt(t.speed_mps)} m/s`],
    ["θ_L / θ_C / θ_D", `${fmt(t.theta_lec)} / ${fmt(t.theta_cv)} / ${fmt(t.theta_d)} %`],
    ["W_L / W_C", `${fmt(t.w_lec)} / ${fmt(t.w_cv)}`],
    ["ν", `${fmt(t.nu_duty)} % (${fmt(t.nu_mps)} m/s)`],
    ["T_R p50 / p99", `${fmt(t.t_r_p50_ms, 1)} / ${fmt(t.t_r_p99_ms, 1)} ms`],
    ["temperature / forecast", `${fmt(t.temperature_c, 1)} / ${fmt(t.forecast_c, 1)} °C`],
    ["offload / fog device", `${t.offload_state || "onboard"} / ${t.fog_device || "-"} (RL on ${t.rl_host || "-"})`],
    ["ν_MAX", fmt(t.v_max_mps, 3, " m/s")],
    ["cycles / missed deadlines", `${t.cycles} / ${t.missed_deadlines}`],
    ["restarts", restarts],
    ["laps / out of track", `${t.laps} / ${t.out_of_track}`],
    ["lanes seen (overlay)", lanes],
    ["applied PWM (steer, throttle)", `${fmt(t.steering_applied)} / ${fmt(t.throttle_applied)} %`],
  ];
}

function onTelemetry(t) {
  dnc.telemetry = t;
  dnc.telemetryCount += 1;
  const table = $("telemetry");
  table.replaceChildren(...rows(t).map(([k, v]) => {
    const tr = document.createElement("tr");
    const a = document.createElement("td"); a.textContent = k;
    const b = document.createElement("td"); b.textContent = v;
    tr.append(a, b);
    return tr;
  }));
  $("mode").textContent = t.mode;
  $("mode").className = "badge" + (t.estop ? " stop" : "");
  const drv = $("driver");
  drv.textContent = t.replay ? "replay" : ({ you: "you drive", nobody: "nobody drives: any control takes it",
    "another browser": "watching: another browser drives", desk: "watching: the desk client drives" })[t.driver] || t.driver;
  drv.className = "badge" + (t.driver === "you" ? " you" : "");
  $("record").className = t.recording ? "on" : "";
  if (t.plot_point && t.plot_point[0] !== lastPlotT) { plot.push(t.plot_point); lastPlotT = t.plot_point[0]; }
  if (plot.length) { const end = plot[plot.length - 1][0]; while (plot.length && plot[0][0] < end - PLOT_S) plot.shift(); }
  if (t.car) { trail.push([t.car.x, t.car.y]); if (trail.length > 5000) trail.shift(); }
  if (t.replay) { $("seek").max = t.replay_duration_s; $("seek").value = t.replay_t_s; $("play").textContent = t.replay_paused ? "Play" : "Pause";
                  $("replay-time").textContent = `${fmt(t.replay_t_s, 1)} / ${fmt(t.replay_duration_s, 1)} s`; }
  $("laps").textContent = t.lap_times_s && t.lap_times_s.length ? "lap times: " + t.lap_times_s.map((s) => s.toFixed(1) + " s").join(", ") : "";
  drawMap(t);
  drawPlot();
}

function drawMap(t) {
  const c = $("map"), g = c.getContext("2d");
  g.clearRect(0, 0, c.width, c.height);
  if (!track) { g.fillStyle = "#9aa4b1"; g.fillText("no track map on the real car", 12, 20); return; }
  const [tw, th] = track.tarp;
  const s = Math.min(c.width / tw, c.height / th);
  const P = ([x, y]) => [x * s + (c.width - tw * s) / 2, c.height - (y * s + (c.height - th * s) / 2)];
  const line = (pts, color, width, close) => {
    if (!pts.length) return;
    g.beginPath(); g.strokeStyle = color; g.lineWidth = width;
    pts.forEach((p, i) => { const [x, y] = P(p); i ? g.lineTo(x, y) : g.moveTo(x, y); });
    if (close) g.closePath();
    g.stroke();
  };
  line(track.left, "#f5f5f5", 2, true);
  line(track.right, "#f5f5f5", 2, true);
  g.setLineDash([4, 6]); line(track.center, "#5c7fb8", 1, true); g.setLineDash([]);
  line(trail, "#ffd54f", 2, false);
  g.strokeStyle = "#ff1744"; g.lineWidth = 2;
  for (const p of t.offtrack_points || []) { const [x, y] = P(p); g.beginPath(); g.moveTo(x - 5, y - 5); g.lineTo(x + 5, y + 5); g.moveTo(x + 5, y - 5); g.lineTo(x - 5, y + 5); g.stroke(); }
  if (t.car) {
    const [x, y] = P([t.car.x, t.car.y]), h = t.car.heading;
    g.save(); g.translate(x, y); g.rotate(-h); g.fillStyle = "#00e676";
    g.beginPath(); g.moveTo(10, 0); g.lineTo(-7, 6); g.lineTo(-7, -6); g.closePath(); g.fill(); g.restore();
  }
}

function drawPlot() {
  const c = $("plot"), g = c.getContext("2d");
  g.clearRect(0, 0, c.width, c.height);
  g.strokeStyle = "#30363f"; g.lineWidth = 1;
  for (const d of [10, 15, 20]) { const y = c.height - ((d - 8) / 14) * c.height; g.beginPath(); g.moveTo(0, y); g.lineTo(c.width, y); g.stroke(); g.fillStyle = "#6b7480"; g.fillText(`${d}%`, 2, y - 2); }
  if (!plot.length) return;
  const end = plot[plot.length - 1][0];
  const X = (t) => c.width - ((end - t) / PLOT_S) * c.width;
  const series = [[1, COLORS.theta_lec, (v) => (v - 8) / 14], [2, COLORS.theta_cv, (v) => (v - 8) / 14],
                  [3, COLORS.theta_d, (v) => (v - 8) / 14], [4, COLORS.w_lec, (v) => v], [5, COLORS.w_cv, (v) => v]];
  for (const [i, color, norm] of series) {
    g.beginPath(); g.strokeStyle = color; g.lineWidth = i === 3 ? 2 : 1.2;
    let started = false;
    for (const p of plot) {
      if (p[i] === null || p[i] === undefined) { started = false; continue; }
      const x = X(p[0]), y = c.height - norm(p[i]) * c.height;
      started ? g.lineTo(x, y) : g.moveTo(x, y); started = true;
    }
    g.stroke();
  }
}

// --- input: keys and buttons go to the car as they happen; the pad's state (or a bare heartbeat) at 30 Hz ---
function isTyping(ev) { return ev.target instanceof HTMLInputElement && ev.target.type !== "range"; }

window.addEventListener("keydown", (ev) => {
  if (!DRIVE_KEYS.has(ev.key) || isTyping(ev)) return;
  ev.preventDefault();
  if (ev.repeat) return;
  held.add(ev.key);
  send({ key: ev.key, down: true });
});
window.addEventListener("keyup", (ev) => {
  if (!DRIVE_KEYS.has(ev.key)) return;
  held.delete(ev.key);
  send({ key: ev.key, down: false });
});
window.addEventListener("blur", () => { for (const k of held) send({ key: k, down: false }); held.clear(); });

function padState() {
  const pads = navigator.getGamepads ? navigator.getGamepads() : [];
  for (const p of pads) {
    if (p && p.connected) {
      $("pad").textContent = `gamepad: ${p.id} (${p.mapping || "non-standard"} mapping)`;
      return { pad_axes: p.axes.slice(0, 8).map((v) => Math.max(-1, Math.min(1, v))),
               pad_buttons: p.buttons.slice(0, 24).map((b) => Math.max(0, Math.min(1, b.value))) };
    }
  }
  return {};
}
setInterval(() => send(padState()), 33);

for (const b of document.querySelectorAll("button[data-request]")) {
  b.addEventListener("click", () => send({ request: b.dataset.request }));
}
$("estop").addEventListener("click", () => send({ request: "estop" }));
$("speed").addEventListener("input", (ev) => { $("speed-value").textContent = `${Number(ev.target.value).toFixed(2)} m/s`; send({ set_speed_mps: Number(ev.target.value) }); });
$("play").addEventListener("click", () => send({ request: dnc.telemetry && dnc.telemetry.replay_paused ? "play" : "pause" }));
$("seek").addEventListener("change", (ev) => send({ seek_s: Number(ev.target.value) }));

connect();
