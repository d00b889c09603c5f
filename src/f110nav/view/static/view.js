// f110nav view: the page. Items arrive over one websocket (see f110nav/view/timeline.py for
// their fields); the page keeps every goal as history and redraws at most once per frame, so a
// fast stream never queues up behind the screen. window.f110view exposes the state for tests.
"use strict";

const $ = (id) => document.getElementById(id);
const fmt = (v, digits = 3, unit = "") => (v === null || v === undefined || Number.isNaN(v) ? "–" : `${v.toFixed(digits)}${unit}`);

function newGoal(item) {
  return {
    g: item.g, d: item.d, c: item.c, T: item.T, arc: item.arc, profile: item.profile || null,
    cmd: { t: [], v: [] },
    odom: { t: [], v: [], x: [], y: [] },
    tru: { t: [], p: [], v: [], x: [], y: [] },
    st: { t: [], meas: [], odo: [], pred: [], predv: [] },
    status: null, done: false, doneAt: null, lastTrue: null,
  };
}

function emptyState() {
  return { goals: [], byIndex: new Map(), status: null, limits: null, events: [], ended: null, lastTrue: null, lastOdom: null };
}

const view = {
  hello: null,
  items: [],          // replay: every item, for the slider
  keyT: [],           // replay: running maximum of item times (monotone, for the slider)
  state: emptyState(),
  selected: null,     // goal index shown (null: the newest)
  latency: [],        // odometry stamp -> drawn [ms], live items only
  received: [],       // odometry reached the view -> drawn [ms]
  pendingLatency: [],
  live: false,        // the next items batch is live (the first one after hello is the history)
  dirty: true,
  frames: 0,
  playing: false,
};
window.f110view = view;

// ---------------------------------------------------------------------------------------------
// State

function apply(state, item, measure) {
  const goal = item.g !== undefined && item.g >= 0 ? state.byIndex.get(item.g) : undefined;
  switch (item.k) {
    case "goal": {
      const g = newGoal(item);
      state.goals.push(g);
      state.byIndex.set(item.g, g);
      break;
    }
    case "profile":
      if (goal) goal.profile = item;
      break;
    case "limits":
      state.limits = item;
      break;
    case "odom":
      if (!goal) break;
      goal.odom.t.push(item.t); goal.odom.v.push(item.v); goal.odom.x.push(item.x); goal.odom.y.push(item.y);
      state.lastOdom = item;
      if (measure && item.w !== null && item.w !== undefined) view.pendingLatency.push([item.w, item.r]);
      break;
    case "true":
      if (!goal) break;
      goal.tru.t.push(item.t); goal.tru.p.push(item.p); goal.tru.v.push(item.v); goal.tru.x.push(item.x); goal.tru.y.push(item.y);
      goal.lastTrue = item;
      state.lastTrue = item;
      break;
    case "cmd":
      if (!goal) break;
      goal.cmd.t.push(item.t); goal.cmd.v.push(item.v);
      break;
    case "status":
      state.status = item;
      if (!goal) break;
      goal.status = item;
      goal.st.t.push(item.t); goal.st.meas.push(item.measured_position); goal.st.odo.push(item.odometry_position);
      goal.st.pred.push(item.predicted_position); goal.st.predv.push(item.predicted_speed);
      if (item.done && !goal.done) goal.doneAt = item.t;
      goal.done = item.done;
      break;
    case "event":
      state.events.push(item);
      break;
    case "end":
      state.ended = item;
      break;
  }
}

// ---------------------------------------------------------------------------------------------
// Plots (uPlot, shipped in the package)

const colors = { cmd: "#6a1b9a", odom: "#1565c0", pred: "#ef6c00", tru: "#2e7d32", opt: "#9e9e9e", goal: "#c62828", meas: "#00838f" };

function plotWidth() {
  return Math.max(320, $("plots").clientWidth - 10);
}

function line(label, stroke, extra = {}) {
  return { label, stroke, width: 1.5, spanGaps: true, points: { show: false }, ...extra };
}

function makePlots() {
  const w = plotWidth();
  const path = new uPlot({
    mode: 2, width: w, height: 230, cursor: { show: false }, legend: { live: false },
    scales: { x: { time: false }, y: { range: (u, min, max) => padRange(min, max, 0.1) } },
    axes: [{ label: "x [m]" }, { label: "y [m]" }],
    series: [
      {},
      { label: "planned arc", stroke: colors.opt, dash: [6, 4], width: 1.5, paths: uPlot.paths.linear(), points: { show: false } },
      { label: "goal", stroke: colors.goal, fill: colors.goal, paths: () => null, points: { show: true, size: 10 } },
      { label: "odometry", stroke: colors.odom, width: 1.5, paths: uPlot.paths.linear(), points: { show: false } },
      { label: "true", stroke: colors.tru, width: 2, paths: uPlot.paths.linear(), points: { show: false } },
    ],
  }, [null, [[0], [0]], [[0], [0]], [[], []], [[], []]], $("path-plot"));
  const speed = new uPlot({
    width: w, height: 230, scales: { x: { time: false } },
    axes: [{ label: "t [s]" }, { label: "m/s" }],
    series: [
      { label: "t [s]" },
      line("command", colors.cmd, { paths: uPlot.paths.stepped({ align: 1 }) }),
      line("odometry", colors.odom),
      line("predicted (at effect)", colors.pred),
      line("true", colors.tru),
      line("T* profile", colors.opt, { dash: [6, 4] }),
    ],
  }, [[], [], [], [], [], []], $("speed-plot"));
  const position = new uPlot({
    width: w, height: 230, scales: { x: { time: false } },
    axes: [{ label: "t [s]" }, { label: "m" }],
    series: [
      { label: "t [s]" },
      line("goal", colors.goal, { dash: [2, 3] }),
      line("estimated", colors.meas),
      line("raw odometry", colors.odom),
      line("predicted", colors.pred),
      line("true", colors.tru, { width: 2 }),
      line("T* profile", colors.opt, { dash: [6, 4] }),
    ],
  }, [[], [], [], [], [], [], []], $("position-plot"));
  return { path, speed, position };
}

function padRange(min, max, least) {
  if (min === null || max === null) return [-least, least];
  const mid = (min + max) / 2, half = Math.max((max - min) / 2 * 1.1, least);
  return [mid - half, mid + half];
}

function table(t, ...ys) {
  return [t, ...ys];
}

function drawPlots(plots, goal) {
  if (!goal) return;
  const gx = goal.arc ? goal.arc.x : [0], gy = goal.arc ? goal.arc.y : [0];
  plots.path.setData([null, [gx, gy], [[gx[gx.length - 1]], [gy[gy.length - 1]]], [goal.odom.x, goal.odom.y], [goal.tru.x, goal.tru.y]]);
  const prof = goal.profile;
  const end = Math.max(lastOf(goal.st.t), lastOf(goal.odom.t), lastOf(goal.cmd.t), 0);
  const pt = prof ? [...prof.t, Math.max(end, lastOf(prof.t))] : [];
  const pv = prof ? [...prof.v, 0] : [];
  const pp = prof ? [...prof.p, prof.p[prof.p.length - 1]] : [];
  plots.speed.setData(uPlot.join([
    table(goal.cmd.t, goal.cmd.v), table(goal.odom.t, goal.odom.v), table(goal.st.t, goal.st.predv),
    table(goal.tru.t, goal.tru.v), table(pt, pv),
  ]));
  const goalLine = [[0, Math.max(end, lastOf(pt), 0.1)], [goal.d, goal.d]];
  plots.position.setData(uPlot.join([
    goalLine, table(goal.st.t, goal.st.meas), table(goal.st.t, goal.st.odo), table(goal.st.t, goal.st.pred),
    table(goal.tru.t, goal.tru.p), table(pt, pp),
  ]));
}

function lastOf(a) {
  return a.length ? a[a.length - 1] : -Infinity;
}

// ---------------------------------------------------------------------------------------------
// Text

function shownGoal(state) {
  if (view.selected !== null && state.byIndex.has(view.selected)) return state.byIndex.get(view.selected);
  return state.goals.length ? state.goals[state.goals.length - 1] : null;
}

// A text written only when it changed: writing the same text still costs a style and layout
// pass of the whole page, each frame.
function setText(id, text) {
  const element = $(id);
  if (element.textContent !== text) element.textContent = text;
}

function drawText(state, goal) {
  const s = goal && view.selected !== null ? goal.status : state.status;
  const phase = $("phase");
  const name = s ? s.phase : "waiting";
  setText("phase", name.replace("_", " "));
  if (phase.className !== `phase ${name}`) phase.className = `phase ${name}`;
  setText("reason", s ? s.reason : "");
  setText("verdict", goal && goal.done ? `goal reached in ${fmt(goal.doneAt, 2)} s` : "");
  setText("goal", goal ? `${fmt(goal.d, 3, " m")}${goal.c ? ` on curvature ${fmt(goal.c, 3, " 1/m")}` : ""}` : "–");
  setText("to-go", s ? fmt(s.distance_to_go * 1000, 1, " mm") : "–");
  setText("command", s ? fmt(s.command_velocity, 3, " m/s") : "–");
  const odom = goal && goal.odom.v.length ? goal.odom.v[goal.odom.v.length - 1] : null;
  setText("speed", fmt(odom, 3, " m/s"));
  setText("predicted", s ? `${fmt(s.predicted_position, 3, " m")}, ${fmt(s.predicted_speed, 3, " m/s")}` : "–");
  setText("odometry", s ? fmt(s.odometry_position, 4, " m") : "–");
  const t = goal ? goal.lastTrue : state.lastTrue;
  setText("true-pose", t
    ? `x ${t.X.toFixed(4)} m, y ${t.Y.toFixed(4)} m, ${(t.th * 180 / Math.PI).toFixed(2)}°; along the arc ${t.p.toFixed(4)} m`
    : "–");
  setText("rejected", s ? String(s.rejected_odometry) : "0");
  setText("jumps", s ? String(s.jumps) : "0");
  setText("learned", s && s.learned ? s.learned : "–");
  const l = state.limits || (goal && goal.profile);
  setText("limits", l ? `${fmt(l.max_speed, 2, " m/s")}, ${fmt(l.max_accel, 2)} / ${fmt(l.max_decel, 2, " m/s²")}` : "unknown (no T* profile)");
  const events = $("events");
  if (events.dataset.count !== String(state.events.length)) { // the last 200 shown: a count, not the children
    events.dataset.count = String(state.events.length);
    events.textContent = "";
    for (const e of state.events.slice(-200)) {
      const li = document.createElement("li");
      li.className = e.level;
      li.textContent = `${e.g >= 0 ? `#${e.g + 1} ` : ""}${fmt(e.t, 2, " s")}: ${e.text}`;
      events.appendChild(li);
    }
    events.scrollTop = events.scrollHeight;
  }
  drawHistory(state, goal);
  setText("notes", state.ended ? state.ended.text : (view.hello && view.hello.notes) || "");
}

function drawHistory(state, shown) {
  const body = $("history").tBodies[0];
  const rows = state.goals.map((g) => {
    const phase = g.done ? "done" : g.status ? g.status.phase : "";
    const time = g.done ? fmt(g.doneAt, 2, " s") : g.status ? fmt(g.status.t, 1, " s") : "";
    return [g.g, `${g.g + 1}`, fmt(g.d, 3, " m"), phase, time];
  });
  const key = JSON.stringify(rows) + (shown ? shown.g : "");
  if (body.dataset.key === key) return;
  body.dataset.key = key;
  body.textContent = "";
  for (const [g, ...cells] of rows) {
    const tr = document.createElement("tr");
    tr.dataset.goal = String(g);
    if (shown && shown.g === g) tr.className = "selected";
    for (const c of cells) {
      const td = document.createElement("td");
      td.textContent = c;
      tr.appendChild(td);
    }
    tr.addEventListener("click", () => {
      view.selected = g;
      $("follow").checked = false;
      view.dirty = true;
    });
    body.appendChild(tr);
  }
}

// ---------------------------------------------------------------------------------------------
// Drawing, once per frame

let plots = null;

// At most one redraw per odometry period of a 40 Hz car: a faster stream (1 kHz) is shown as
// it stands then, and the page spends no more CPU than that next to the nodes it watches.
const MIN_FRAME_MS = 25;
let lastDraw = -Infinity;
// The latency figure sorts up to 5000 values: twice a second is enough for a reader.
const LATENCY_SHOWN_MS = 500;
let lastLatencyShown = -Infinity;

function frame(now) {
  if (view.dirty && now - lastDraw >= MIN_FRAME_MS - 2) {
    lastDraw = now;
    view.dirty = false;
    const goal = shownGoal(view.state);
    drawPlots(plots, goal);
    drawText(view.state, goal);
    view.frames += 1;
    const drawn = Date.now();
    for (const [w, r] of view.pendingLatency) {
      view.latency.push(drawn - w);
      if (r !== null && r !== undefined) view.received.push(drawn - r);
    }
    view.pendingLatency = [];
    if (view.latency.length > 5000) view.latency = view.latency.slice(-5000);
    if (view.received.length > 5000) view.received = view.received.slice(-5000);
  }
  if (lastLatencyShown < lastDraw && now - lastLatencyShown >= LATENCY_SHOWN_MS) {
    lastLatencyShown = now; // the newest draws are in it within half a second, also after the last
    showLatency();
  }
  requestAnimationFrame(frame);
}

function percentile(values, q) {
  if (!values.length) return null;
  const sorted = [...values].sort((a, b) => a - b);
  return sorted[Math.min(sorted.length - 1, Math.floor(q * sorted.length))];
}

function showLatency() {
  const p95 = percentile(view.latency, 0.95);
  $("latency").textContent = p95 === null ? "" : `odometry → screen p95 ${p95.toFixed(0)} ms (${view.latency.length} messages)`;
}

// ---------------------------------------------------------------------------------------------
// Replay: a time slider over the whole log

function showUpTo(fraction) {
  const n = view.items.length;
  if (!n) return;
  const t0 = view.keyT[0], t1 = view.keyT[n - 1];
  const target = t0 + fraction * (t1 - t0);
  let lo = 0, hi = n; // first index whose time is past the target
  while (lo < hi) {
    const mid = (lo + hi) >> 1;
    if (view.keyT[mid] <= target) lo = mid + 1; else hi = mid;
  }
  const state = emptyState();
  for (let i = 0; i < lo; i++) apply(state, view.items[i], false);
  view.state = state;
  $("cursor").textContent = `${(target - t0).toFixed(2)} s of ${(t1 - t0).toFixed(2)} s`;
  view.dirty = true;
}

function setupReplay() {
  $("replay").hidden = false;
  const slider = $("slider");
  slider.addEventListener("input", () => {
    view.playing = false;
    $("play").textContent = "play";
    showUpTo(slider.value / 1000);
  });
  $("play").addEventListener("click", () => {
    view.playing = !view.playing;
    $("play").textContent = view.playing ? "pause" : "play";
    if (view.playing && Number(slider.value) >= 1000) slider.value = "0";
    let last = performance.now();
    const step = (now) => {
      if (!view.playing) return;
      const span = view.keyT[view.keyT.length - 1] - view.keyT[0];
      const next = Math.min(1000, Number(slider.value) + ((now - last) / 1000 / Math.max(span, 1e-3)) * 1000);
      last = now;
      slider.value = String(next);
      showUpTo(next / 1000);
      if (next >= 1000) { view.playing = false; $("play").textContent = "play"; return; }
      requestAnimationFrame(step);
    };
    requestAnimationFrame(step);
  });
}

// ---------------------------------------------------------------------------------------------
// The connection

function receive(message) {
  if (message.type === "hello") {
    view.hello = message;
    view.state = emptyState();
    view.items = [];
    view.keyT = [];
    view.live = false;
    $("source").textContent = `${message.source || ""}${message.settings ? ` · ${message.settings}` : ""}`;
    if (message.mode === "replay") setupReplay();
  } else if (message.type === "items") {
    const measure = view.live && view.hello && view.hello.mode === "live";
    for (const item of message.items) {
      if (view.hello && view.hello.mode === "replay") {
        view.items.push(item);
        const T = item.T === null || item.T === undefined ? -Infinity : item.T;
        view.keyT.push(Math.max(T, view.keyT.length ? view.keyT[view.keyT.length - 1] : -Infinity));
      }
      apply(view.state, item, measure);
    }
    view.live = true;
    if (view.hello && view.hello.mode === "replay") $("cursor").textContent = "the whole log";
    view.dirty = true;
  }
}

function connect() {
  const ws = new WebSocket(`ws://${location.host}/ws`);
  const pill = $("connection");
  ws.onopen = () => { pill.textContent = "live"; pill.className = "pill open"; };
  ws.onmessage = (event) => receive(JSON.parse(event.data));
  ws.onclose = () => {
    const replay = view.hello && view.hello.mode === "replay";
    pill.textContent = replay ? "log loaded" : "disconnected (the last drive stays shown)";
    pill.className = replay ? "pill open" : "pill closed";
    if (!replay) setTimeout(connect, 2000);
  };
  view.socket = ws;
}

window.addEventListener("load", () => {
  plots = makePlots();
  view.plots = plots;
  $("follow").addEventListener("change", (e) => {
    view.selected = e.target.checked ? null : (shownGoal(view.state) || { g: null }).g;
    view.dirty = true;
  });
  window.addEventListener("resize", () => {
    const w = plotWidth();
    for (const p of Object.values(plots)) p.setSize({ width: w, height: 230 });
  });
  connect();
  requestAnimationFrame(frame);
});
