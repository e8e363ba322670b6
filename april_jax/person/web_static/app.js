// The april web page: two behaviours animated side by side, four answers.
// Everything it shows comes from GET /api/state; every answer names its query.
"use strict";
const TOKEN = document.querySelector('meta[name="april-token"]').content;
const $ = (id) => document.getElementById(id);
const COLOURS = { best: "#1f77b4", new: "#d62728" };
let state = null, queryId = null, busy = false, events = null;
let t = 0, playing = true, last = null;

function api(path, body) {
  const opts = { headers: { "X-April-Token": TOKEN }, cache: "no-store" };
  if (body !== undefined) {
    opts.method = "POST";
    opts.headers["Content-Type"] = "application/json";
    opts.body = JSON.stringify(body);
  }
  return fetch(path, opts).then(async (r) => {
    const text = await r.text();
    try { return { status: r.status, body: JSON.parse(text) }; }
    catch (err) { return { status: r.status, body: { error: text } }; }
  });
}

function fmt(v) {
  if (v === null || v === undefined) return "–";
  if (typeof v === "boolean") return v ? "yes" : "no";
  if (Number.isInteger(v)) return String(v);
  return Number(v).toPrecision(4);
}

// ----- drawing ------------------------------------------------------------

function frames() {
  const q = state && state.query;
  return q ? Math.max(q.new.view.frames, q.best.view.frames) : 1;
}

function clear(ctx) {
  ctx.clearRect(0, 0, ctx.canvas.width, ctx.canvas.height);
  ctx.fillStyle = "#fff";
  ctx.fillRect(0, 0, ctx.canvas.width, ctx.canvas.height);
}

function drawHill(ctx, v, i, colour) {
  const W = ctx.canvas.width, H = ctx.canvas.height, h = v.hill;
  const X = (x) => 20 + (x - h.min) / (h.goal - h.min) * (W - 40);
  const Y = (y) => H - 25 - (y + 1) / 2 * (H - 60);
  ctx.strokeStyle = "#555"; ctx.lineWidth = 2; ctx.beginPath();
  h.x.forEach((x, k) => (k ? ctx.lineTo(X(x), Y(h.y[k])) : ctx.moveTo(X(x), Y(h.y[k]))));
  ctx.stroke();
  const gx = X(h.goal), gy = Y(Math.sin(3 * h.goal));
  ctx.strokeStyle = "#2a2"; ctx.beginPath(); ctx.moveTo(gx, gy); ctx.lineTo(gx, gy - 28); ctx.stroke();
  ctx.fillStyle = "#2a2"; ctx.fillRect(gx, gy - 28, 14, 9);
  const pos = v.series[0].values[i];
  ctx.fillStyle = colour; ctx.beginPath();
  ctx.arc(X(pos), Y(Math.sin(3 * pos)) - 8, 8, 0, 2 * Math.PI); ctx.fill();
  ctx.fillStyle = "#333"; ctx.font = "12px sans-serif";
  ctx.fillText(`position ${fmt(pos)}   velocity ${fmt(v.series[1].values[i])}`, 8, 16);
  ctx.fillText(`height sin(3x); goal at x = ${h.goal}`, 8, H - 6);
}

function drawSwarm(ctx, v, i, colour) {
  const W = ctx.canvas.width, H = ctx.canvas.height, e = v.extent, s = (H - 20) / (2 * e);
  const X = (x) => W / 2 + x * s, Y = (y) => H / 2 - y * s;
  ctx.strokeStyle = "#eee"; ctx.strokeRect(X(-e), Y(e), 2 * e * s, 2 * e * s);
  const n = v.robots[0].length;
  for (let r = 0; r < n; r++) {
    ctx.strokeStyle = `hsla(${(r * 360) / n},60%,45%,.6)`; ctx.lineWidth = 1; ctx.beginPath();
    for (let k = 0; k <= i; k++) {
      const [x, y] = v.robots[k][r];
      k ? ctx.lineTo(X(x), Y(y)) : ctx.moveTo(X(x), Y(y));
    }
    ctx.stroke();
    const [x, y] = v.robots[i][r];
    ctx.fillStyle = `hsl(${(r * 360) / n},60%,45%)`; ctx.beginPath();
    ctx.arc(X(x), Y(y), Math.max(2, v.radius * s), 0, 2 * Math.PI); ctx.fill();
  }
  ctx.fillStyle = colour; ctx.font = "12px sans-serif";
  ctx.fillText(`t = ${fmt(v.time.values[i])} s   spread ${fmt(v.series[0].values[i])}`, 8, 16);
}

function drawPatient(ctx, v, i, colour) {
  const W = ctx.canvas.width, H = ctx.canvas.height;
  const dead = v.death !== null && i >= v.death;
  ctx.font = "13px sans-serif"; ctx.fillStyle = "#333";
  ctx.fillText(`month ${i}` + (dead ? `: died in month ${v.death}` : ""), 10, 20);
  v.series.forEach((s, k) => {
    const val = s.values[Math.min(i, s.values.length - 1)];
    const y = 45 + k * 55, w = val === null ? 0 : (val - s.lo) / (s.hi - s.lo) * (W - 190);
    ctx.fillStyle = "#333"; ctx.fillText(s.name, 10, y + 18);
    ctx.fillStyle = dead ? "#999" : colour; ctx.fillRect(120, y, Math.max(0, w), 26);
    ctx.strokeStyle = "#ccc"; ctx.strokeRect(120, y, W - 190, 26);
    ctx.fillStyle = "#333"; ctx.fillText(fmt(val), W - 62, y + 18);
  });
}

function drawPlots(ctx, v, i, colour, series, total) {
  const W = ctx.canvas.width, H = ctx.canvas.height, rows = series.length;
  const rh = (H - 18) / rows, L = 60, R = W - 10;
  const X = (k) => L + (k / Math.max(total - 1, 1)) * (R - L);
  ctx.font = "11px sans-serif";
  series.forEach((s, r) => {
    const top = r * rh + 4, bot = top + rh - 10;
    const Y = (y) => bot - (y - s.lo) / (s.hi - s.lo) * (bot - top);
    ctx.strokeStyle = "#ddd"; ctx.strokeRect(L, top, R - L, bot - top);
    ctx.fillStyle = "#333"; ctx.fillText(s.name + (s.unit ? ` (${s.unit})` : ""), 4, top + 10);
    ctx.fillStyle = "#888"; ctx.fillText(fmt(s.hi), 4, top + 22); ctx.fillText(fmt(s.lo), 4, bot);
    ctx.strokeStyle = colour; ctx.lineWidth = 1.5; ctx.beginPath();
    let pen = false;
    s.values.forEach((y, k) => {
      if (y === null) { pen = false; return; }
      pen ? ctx.lineTo(X(k), Y(y)) : ctx.moveTo(X(k), Y(y)); pen = true;
    });
    ctx.stroke();
  });
  if (v.death !== undefined && v.death !== null) {
    ctx.strokeStyle = "#000"; ctx.setLineDash([4, 3]); ctx.beginPath();
    ctx.moveTo(X(v.death), 0); ctx.lineTo(X(v.death), H - 18); ctx.stroke(); ctx.setLineDash([]);
    ctx.fillStyle = "#000"; ctx.fillText("† death", X(v.death) + 3, H - 22);
  }
  ctx.strokeStyle = "#000"; ctx.lineWidth = 1; ctx.beginPath();
  ctx.moveTo(X(i), 0); ctx.lineTo(X(i), H - 18); ctx.stroke();
  ctx.fillStyle = "#555";
  const unit = v.time.unit ? ` (${v.time.unit})` : "";
  ctx.fillText(`${v.time.label}${unit} →  ${fmt(v.time.values[Math.min(i, v.time.values.length - 1)])}`, L, H - 4);
}

function drawSide(which) {
  const side = $("side-" + which), shown = state.query[which], v = shown.view;
  const i = Math.min(Math.floor(t), v.frames - 1), colour = COLOURS[which], total = frames();
  const scene = side.querySelector(".scene").getContext("2d");
  clear(scene);
  if (v.kind === "hill") drawHill(scene, v, i, colour);
  else if (v.kind === "plane") drawSwarm(scene, v, i, colour);
  else if (v.kind === "patient") drawPatient(scene, v, i, colour);
  else drawPlots(scene, v, i, colour, v.series.slice(0, 2), total);
  const plots = side.querySelector(".plots").getContext("2d");
  clear(plots);
  drawPlots(plots, v, i, colour, v.series, total);
  const sm = side.querySelector(".sm");
  sm.hidden = !$("learner").checked;
  if (!sm.hidden) {
    const c = sm.getContext("2d"); clear(c);
    drawPlots(c, { time: { label: "step", unit: "", values: v.learner[0].values.map((_, k) => k) } },
              Math.min(i, v.learner[0].values.length - 1), colour, v.learner, total);
  }
}

function drawThumb(canvas, lines) {
  const ctx = canvas.getContext("2d"), W = canvas.width, H = canvas.height;
  clear(ctx); ctx.strokeStyle = "#555"; ctx.lineWidth = 1;
  for (const line of lines) {
    ctx.beginPath();
    line.forEach(([x, y], k) => (k ? ctx.lineTo(2 + x * (W - 4), H - 2 - y * (H - 4))
                                   : ctx.moveTo(2 + x * (W - 4), H - 2 - y * (H - 4))));
    ctx.stroke();
  }
}

// ----- state ----------------------------------------------------------------

function numbersTable(table, shown) {
  table.hidden = !$("numbers").checked;
  table.innerHTML = "";
  for (const [k, v] of Object.entries(shown.outcome)) {
    const row = table.insertRow();
    row.insertCell().textContent = k;
    row.insertCell().textContent = fmt(v);
  }
}

function render() {
  const s = state, q = s.query, training = s.status === "training";
  $("env").textContent = `${s.env} · seed ${s.seed} · log ${s.log}`;
  $("count").textContent = `${s.answers} of ${s.iterations} answers`;
  $("training").hidden = !training;
  $("bar").max = s.progress.total; $("bar").value = s.progress.done;
  $("training-text").textContent = `self-training: ${s.progress.done} of ${s.progress.total} ` +
    "evaluations of the search";
  const open = s.status === "query" && !busy;
  document.querySelectorAll("button.answer").forEach((b) => (b.disabled = !open));
  $("stop").disabled = s.status === "done" || s.status === "stopped";
  $("pair").style.visibility = q ? "visible" : "hidden";
  if (q) {
    if (q.id !== queryId) { queryId = q.id; t = 0; playing = true; }
    $("best-title").textContent = `(iteration ${q.best.iteration}, candidate ${q.best.candidate})`;
    $("new-title").textContent = `(query ${q.iteration} of ${q.total}, candidate ${q.new.candidate})`;
    numbersTable(document.querySelector("#side-best .numbers"), q.best);
    numbersTable(document.querySelector("#side-new .numbers"), q.new);
    $("scrub").max = frames() - 1;
  }
  if (s.status === "done") $("message").textContent = "Session complete: every answer is in the log.";
  if (s.status === "stopped") $("message").textContent = `Stopped: ${s.answers} answers saved; run the same command to resume.`;
  if (s.status === "error") $("message").textContent = s.error;
  $("summary").hidden = !s.summary; $("summary").textContent = s.summary || "";
  $("metric").hidden = !$("numbers").checked; $("metric").textContent = `(numbers: ${s.metric})`;
  const strip = $("history"); strip.innerHTML = "";
  for (const h of s.history) {
    const div = document.createElement("div"); div.className = "thumb";
    const c = document.createElement("canvas"); c.width = 72; c.height = 40; div.appendChild(c);
    const label = { y: "new better", n: "best better", e: "equal", s: "can't tell" }[h.answer];
    div.insertAdjacentHTML("beforeend", `<br>#${h.iteration} <b class="${h.answer}">${label}</b>`);
    if ($("numbers").checked && h.value !== null) div.insertAdjacentHTML("beforeend", `<br>${fmt(h.value)}`);
    strip.appendChild(div); drawThumb(c, h.thumb);
  }
  if (training) listen();
  if (q) { $("scrub").value = Math.floor(t); drawSide("best"); drawSide("new"); }
}

async function refresh() {
  const r = await api("api/state");
  if (r.status !== 200) { $("message").textContent = r.body.error || `error ${r.status}`; return; }
  state = r.body; render();
}

function listen() {
  if (events) return;
  events = new EventSource(`api/events?token=${encodeURIComponent(TOKEN)}`);
  events.onmessage = (e) => {
    const p = JSON.parse(e.data);
    $("bar").max = p.progress.total; $("bar").value = p.progress.done;
    $("training-text").textContent = `self-training: ${p.progress.done} of ${p.progress.total} ` +
      "evaluations of the search";
    if (p.status !== "training") { events.close(); events = null; refresh(); }
  };
  events.onerror = () => { events.close(); events = null; setTimeout(refresh, 1000); };
}

async function answer(a) {
  if (!state || state.status !== "query" || busy) return;
  busy = true; render();
  const r = await api("api/answer", { id: state.query.id, answer: a });
  busy = false;
  $("message").textContent = r.status === 200 ? (r.body.duplicate ?
    `query ${r.body.iteration} was answered already (${r.body.answer}); nothing new was saved` : "")
    : (r.body.error || `error ${r.status}`);
  await refresh();
}

async function stop() {
  const r = await api("api/stop", {});
  $("message").textContent = `Stopped: ${r.body.answers} answers saved; run the same command to resume.`;
  if (state) { state.status = "stopped"; render(); }
}

// ----- controls ---------------------------------------------------------------

function tick(now) {
  if (state && state.query && playing && last !== null) {
    const n = frames(), speed = Number($("speed").value);
    t = Math.min(t + ((now - last) / 1000) * (n / 8) * speed, n - 1);  // 8 s per episode at 1×
    if (t >= n - 1) playing = false;
    $("play").textContent = playing ? "pause" : "play";
    $("scrub").value = Math.floor(t); drawSide("best"); drawSide("new");
  }
  last = now;
  requestAnimationFrame(tick);
}

$("play").onclick = () => {
  if (!playing && t >= frames() - 1) t = 0;
  playing = !playing; $("play").textContent = playing ? "pause" : "play";
};
$("scrub").oninput = () => {
  t = Number($("scrub").value); playing = false; $("play").textContent = "play"; render();
};
$("scrub").onchange = () => $("scrub").blur();  // the arrow keys answer again
$("numbers").onchange = $("learner").onchange = () => state && render();
document.querySelectorAll("button.answer").forEach((b) => (b.onclick = () => answer(b.dataset.answer)));
$("stop").onclick = stop;
document.addEventListener("keydown", (e) => {
  if (e.ctrlKey || e.metaKey || e.altKey || e.target.tagName === "INPUT" && e.target.type !== "checkbox") return;
  const a = { y: "y", ArrowRight: "y", n: "n", ArrowLeft: "n", e: "e", s: "s" }[e.key];
  if (a) { e.preventDefault(); answer(a); }
  else if (e.key === "q") stop();
  else if (e.key === " ") { e.preventDefault(); $("play").click(); }
});
refresh();
requestAnimationFrame(tick);
