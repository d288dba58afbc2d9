// RetiNav page: live microscope frames over the WebSocket, clicks become tasks, STOP always at hand.
"use strict";

const params = new URLSearchParams(location.search);
const token = params.get("token");
const $ = (id) => document.getElementById(id);
const canvas = $("frame");
const ctx = canvas.getContext("2d");
const plot = $("plot");
const pctx = plot.getContext("2d");

let ws = null;
let shownFrame = null;   // id of the frame on screen: a click names it
let shownTime = null;    // its simulator time [s]
let lastBitmap = null;
let goal = null;         // [u, v] of the last navigation click
let waypoints = [];      // [[u, v], ...] in vessel mode
let dragging = -1;
let state = null;
let forcepsAsked = null;  // {episode, until}: a reset asked for with the Forceps box's setting, not yet seen
const history = [];      // [t, distance]

function mode() { return document.querySelector("input[name=mode]:checked").value; }
function message(text) { $("message").textContent = text; }

function connect() {
  const proto = location.protocol === "https:" ? "wss:" : "ws:";
  const q = token ? "?token=" + encodeURIComponent(token) : "";
  ws = new WebSocket(`${proto}//${location.host}/api/v1/ws${q}`);
  ws.binaryType = "arraybuffer";
  ws.onopen = () => {
    $("conn").textContent = "live"; $("conn").className = "pill ok";
    // a restarted service counts its frames from 1 again: the frame on screen is nobody's now
    shownFrame = null; shownTime = null;
  };
  ws.onclose = () => {
    forcepsAsked = null;  // a reset asked for may never be answered: show the state again
    $("conn").textContent = "disconnected"; $("conn").className = "pill bad";
    setTimeout(connect, 1000);
  };
  ws.onmessage = async (ev) => {
    if (typeof ev.data === "string") { onText(JSON.parse(ev.data)); return; }
    const view = new DataView(ev.data);
    const id = Number(view.getBigUint64(0, true));
    try {
      const bmp = await createImageBitmap(new Blob([ev.data.slice(24)], { type: "image/jpeg" }));
      if (shownFrame !== null && id < shownFrame) return;  // frames only move forward
      lastBitmap = bmp;
      shownFrame = id;
      shownTime = view.getFloat64(8, true);
      $("frame-id").textContent = String(id);
      draw();
    } finally {
      // once shown (or dropped): the server sends the next frame only then, so a page that stalled
      // resumes on the newest frame, not on a backlog of old ones that a click would be refused on
      const sock = ev.target;
      if (sock.readyState === WebSocket.OPEN) sock.send(JSON.stringify({ type: "ack", frame_id: id }));
    }
  };
}

function onText(msg) {
  if (msg.type === "state") { state = msg; showState(); }
  else if (msg.type === "task") { message(`task ${msg.id} started`); }
  else if (msg.type === "error") { message(`${msg.status}: ${typeof msg.detail === "string" ? msg.detail : JSON.stringify(msg.detail)}`); }
  else if (msg.type === "stopped") { message("stopped"); }
  else if (msg.type === "reset") { message(`ready (episode ${msg.episode})`); }
}

// The 3-D view from another site than the page, where the page is on loopback: the browser then runs it in
// a process of its own. From the same site it shares the page's, and on software WebGL its first load
// froze the page (frames, STOP, the heartbeat) for about 9 s.
function sceneHost() {
  const h = location.hostname;
  return h === "127.0.0.1" ? "localhost" : h === "localhost" ? "127.0.0.1" : h;
}

function fmt(x, d = 3) { return x === null || x === undefined ? "—" : Number(x).toFixed(d); }

let lastTaskId = null;
async function showState() {
  const s = state;
  // a view that lags (a slow link or a busy machine) says so: a goal clicked on it may be refused as old
  // (negative: the frame is from before a reset, whose clock starts again; a goal on it is refused)
  const age = shownTime === null ? null : s.time - shownTime;
  $("frame-age").textContent = age === null ? "—" : age < 0 ? "stale" : fmt(age, 1) + " s";
  $("frame-age").classList.toggle("lagging", age !== null && (age < 0 || age > 1.0));
  $("distance").textContent = fmt(s.tip_to_retina_mm) + " mm";
  $("sclera").textContent = fmt(s.sclera_error_mm, 4) + " mm";
  $("perception").textContent = s.perception;
  $("uncertainty").textContent = s.uncertainty_mm == null ? "—" : fmt(s.uncertainty_mm) + " mm";
  // localized, or what the tasks have seen of the retina so far: its points and the sphere they fit
  const known = s.known_retina;
  const n = known ? known.points : 0;
  const seen = n ? `${n} retina point${n === 1 ? "" : "s"} known` : "no retina point known";
  const running = known && known.running ? `, running fit r = ${fmt(known.running.radius)} mm` : "";
  $("eye").textContent = s.eye_estimate ? `r = ${fmt(s.eye_estimate.radius)} mm` : `not localized · ${seen}${running}`;
  $("stop").classList.toggle("latched", s.stopped);
  $("role").textContent = token ? "controller" : "viewer (read-only)";
  // the box shows the state (whoever set it, API clients too), but what was asked until a newer episode
  // comes or the ask is 5 s old (a reset refused, e.g. to a viewer, leaves the episode as it was)
  if (forcepsAsked && (s.episode > forcepsAsked.episode || performance.now() > forcepsAsked.until)) forcepsAsked = null;
  if (!forcepsAsked) $("forceps").checked = Boolean(s.distractor);
  if (s.active_task) {
    lastTaskId = s.active_task.id;
    $("task-status").textContent = `${s.active_task.kind} ${s.active_task.id}: running`;
    $("progress").textContent = s.active_task.progress == null ? "—" : Math.round(100 * s.active_task.progress) + "%";
    // the goal marker follows the clicked point as the eye moves (the task tracks it in the image)
    if (s.active_task.kind === "navigate" && s.active_task.targets_uv && goal) {
      goal = s.active_task.targets_uv[0]; draw();
    }
  } else if (lastTaskId) {
    const r = await fetch(`/api/v1/tasks/${lastTaskId}`);
    if (r.ok) {
      const t = await r.json();
      $("task-status").textContent = `${t.kind} ${t.id}: ${t.status}`;
      $("progress").textContent = t.progress == null ? "—" : Math.round(100 * t.progress) + "%";
      if (t.status !== "running" && t.status !== "pending") {
        message(t.reason || `${t.kind} ${t.id}: ${t.status}`);  // "started" must not outlive the task
        lastTaskId = null;
      }
    }
  }
  if (s.viser_port && !$("viser").src) $("viser").src = `http://${sceneHost()}:${s.viser_port}/`;
  $("viser-title").textContent = s.scene_fault ? `3-D view: off (${s.scene_fault})` : "3-D view";
  history.push([s.time, s.tip_to_retina_mm]);
  while (history.length && history[history.length - 1][0] - history[0][0] > 20) history.shift();
  if (history.length > 1 && history[history.length - 1][0] < history[history.length - 2][0]) history.splice(0, history.length - 1);
  drawPlot();
}

function drawPlot() {
  const w = plot.width, h = plot.height;
  pctx.clearRect(0, 0, w, h);
  if (history.length < 2) return;
  const t1 = history[history.length - 1][0], t0 = Math.max(history[0][0], t1 - 20);
  const dmax = Math.max(1, ...history.map((p) => p[1]));
  pctx.strokeStyle = "#444"; pctx.beginPath(); pctx.moveTo(0, h - 1); pctx.lineTo(w, h - 1); pctx.stroke();
  pctx.strokeStyle = "#3fa9f5"; pctx.beginPath();
  history.forEach(([t, d], i) => {
    const x = ((t - t0) / Math.max(1e-6, t1 - t0)) * (w - 4) + 2, y = h - 2 - (d / dmax) * (h - 8);
    i ? pctx.lineTo(x, y) : pctx.moveTo(x, y);
  });
  pctx.stroke();
  pctx.fillStyle = "#888"; pctx.fillText(`${dmax.toFixed(1)} mm`, 4, 10); pctx.fillText("0", 4, h - 4);
}

function draw() {
  if (lastBitmap) ctx.drawImage(lastBitmap, 0, 0, canvas.width, canvas.height);
  if (goal) marker(goal, "#30ff60", 8);
  if (waypoints.length) {
    ctx.strokeStyle = "#ffd400"; ctx.lineWidth = 1.5; ctx.beginPath();
    waypoints.forEach((p, i) => (i ? ctx.lineTo(p[0], p[1]) : ctx.moveTo(p[0], p[1])));
    ctx.stroke();
    waypoints.forEach((p, i) => { marker(p, "#ffd400", 6); ctx.fillStyle = "#ffd400"; ctx.fillText(String(i + 1), p[0] + 7, p[1] - 7); });
  }
}

function marker(p, color, r) {
  ctx.strokeStyle = color; ctx.lineWidth = 2;
  ctx.beginPath(); ctx.arc(p[0], p[1], r, 0, 2 * Math.PI); ctx.stroke();
  ctx.beginPath(); ctx.moveTo(p[0] - r - 4, p[1]); ctx.lineTo(p[0] + r + 4, p[1]);
  ctx.moveTo(p[0], p[1] - r - 4); ctx.lineTo(p[0], p[1] + r + 4); ctx.stroke();
}

function pixel(ev) {
  const r = canvas.getBoundingClientRect();
  return [((ev.clientX - r.left) * canvas.width) / r.width, ((ev.clientY - r.top) * canvas.height) / r.height];
}

function nearest(p) {
  let best = -1, bd = 12;
  waypoints.forEach((q, i) => { const d = Math.hypot(q[0] - p[0], q[1] - p[1]); if (d < bd) { bd = d; best = i; } });
  return best;
}

function send(msg) {
  if (!ws || ws.readyState !== WebSocket.OPEN) { message("not connected"); return false; }
  ws.send(JSON.stringify(msg));
  return true;
}

canvas.addEventListener("mousedown", (ev) => {
  if (ev.button !== 0) return;
  const p = pixel(ev);
  if (mode() === "navigate") {
    if (shownFrame === null) return;
    goal = p; draw();
    send({ type: "click", u: p[0], v: p[1], frame_id: shownFrame });
    return;
  }
  const i = nearest(p);
  if (i >= 0) { dragging = i; return; }
  waypoints.push(p); $("run-vessel").disabled = false; draw();
});
canvas.addEventListener("mousemove", (ev) => { if (dragging >= 0) { waypoints[dragging] = pixel(ev); draw(); } });
window.addEventListener("mouseup", () => { dragging = -1; });
canvas.addEventListener("contextmenu", (ev) => {
  ev.preventDefault();
  const i = nearest(pixel(ev));
  if (i >= 0) { waypoints.splice(i, 1); $("run-vessel").disabled = waypoints.length === 0; draw(); }
});

$("run-vessel").onclick = () => {
  if (!waypoints.length || shownFrame === null) return;
  send({ type: "vessel", waypoints, hover_mm: Number($("hover").value), frame_id: shownFrame });
};
$("clear-waypoints").onclick = () => { waypoints = []; $("run-vessel").disabled = true; draw(); };
$("localize").onclick = () => send({ type: "localize" });
// 4 mm along the inclined shaft lifts the tip ~1.6 mm, high enough for the network to judge a click
// beside the tip again (from a landing it can hardly see the depth)
const RETRACT_MM = 4;
$("retract").textContent = `Retract ${RETRACT_MM} mm`;
$("retract").title = `Back the needle out ${RETRACT_MM} mm along its shaft (no perception needed)`;
$("retract").onclick = () => send({ type: "retract", mm: RETRACT_MM });
function stopNow() {
  send({ type: "stop" });
  fetch("/api/v1/stop", { method: "POST" });  // a second path, in case the socket is down
  message("STOP sent");
}
$("stop").onclick = stopNow;
window.addEventListener("keydown", (ev) => { if (ev.key === "Escape") stopNow(); });
// Resets go over the socket: this page holds control through it (one controller at a time).
function startOver(body, note) {
  goal = null; waypoints = []; draw();
  if (!send({ type: "reset", distractor: $("forceps").checked, ...body })) return;
  forcepsAsked = { episode: state ? state.episode : -1, until: performance.now() + 5000 };
  message(note);
}
$("new-eye").onclick = () => {
  const eye = 3000 + Math.floor(Math.random() * 50);
  startOver({ eye_seed: eye, episode_seed: Math.floor(Math.random() * 1e6) }, `new eye ${eye}…`);
};
// the same eye and episode with the forceps in view or out, as the benchmark's distractor
$("forceps").onchange = () => {
  if (!state) { $("forceps").checked = !$("forceps").checked; return; }
  startOver({ eye_seed: state.eye_seed, episode_seed: state.episode_seed },
    `forceps ${$("forceps").checked ? "in view" : "out"}…`);
};
$("reset").onclick = () => { send({ type: "reset" }); message("reset…"); };

setInterval(() => { if (ws && ws.readyState === WebSocket.OPEN) ws.send(JSON.stringify({ type: "heartbeat" })); }, 250);
connect();
