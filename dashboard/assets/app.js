// The LAC dashboard page: a snapshot of every run's series from /api/series, then live updates
// from /api/events (server-sent events). On every (re)connection the snapshot is fetched again
// and replaces what the page holds, and only updates newer than it (by `seq`) are applied, so
// a reload or a server restart never duplicates a point. Every chart tells what it shows in its
// DOM: `data-points` (x positions plotted) and `data-series` (series labels).
"use strict";

const SMOOTH = 20;          // episodes in the moving mean and success rate
const CLIENT_CAP = 20000;   // points the page keeps per series at most
const COLORS = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#17becf", "#8c564b",
  "#e377c2", "#7f7f7f", "#bcbd22"];

let state = { seq: 0, runs: {} };
let live = false;           // a snapshot is loaded and updates apply directly
let pending = [];           // updates received while the snapshot is loading
let source = null;
let dirty = true;
let selected = new URLSearchParams(location.search).get("run");

// ---- formatting -------------------------------------------------------------------------------

function fmt(v) {
  if (v === null || v === undefined) return "–";
  if (typeof v !== "number") return String(v);
  if (Number.isInteger(v)) return String(v);
  return String(Number(v.toPrecision(4)));
}

function setField(name, value) {
  for (const el of document.querySelectorAll(`[data-field="${name}"]`)) {
    const text = fmt(value);
    if (el.textContent !== text) el.textContent = text;
  }
}

// ---- state ------------------------------------------------------------------------------------

function emptyRun() {
  return { episodes: {}, learner: [], eval: [], forces: [], events: [], fleet: {},
    learner_alive: null, bridge: [], bridge_latest: null, group: null };
}

function capped(list) {
  if (list.length > CLIENT_CAP) list.splice(0, list.length - CLIENT_CAP);
}

function fleetEntry(run, actor) {
  return run.fleet[actor] || (run.fleet[actor] =
    { alive: null, heartbeat: null, lag: null, env_steps: 0 });
}

function apply(update) {
  if (update.seq <= state.seq) return;
  state.seq = update.seq;
  const run = state.runs[update.run] || (state.runs[update.run] = emptyRun());
  const d = update.data;
  switch (update.kind) {
    case "episode": {
      const list = run.episodes[d.point.actor] || (run.episodes[d.point.actor] = []);
      list.push(d.point);
      capped(list);
      const f = fleetEntry(run, d.point.actor);
      f.env_steps = Math.max(f.env_steps, d.point.env_steps);
      if (d.event) { run.events.push(d.event); capped(run.events); }
      break;
    }
    case "forces": run.forces.push(...d); capped(run.forces); break;
    case "learner":
      run.learner.push(d); capped(run.learner);
      for (const a of d.actors) fleetEntry(run, a.actor).lag = a.lag;
      break;
    case "eval": run.eval.push(d); capped(run.eval); break;
    case "heartbeat": {
      const f = fleetEntry(run, d.actor);
      f.heartbeat = d;
      f.env_steps = Math.max(f.env_steps, d.env_steps);
      break;
    }
    case "bridge": run.bridge.push(d); capped(run.bridge); run.bridge_latest = d; break;
    case "presence":
      if (d.actor === null) run.learner_alive = d.alive;
      else fleetEntry(run, d.actor).alive = d.alive;
      break;
  }
  dirty = true;
}

async function loadSnapshot() {
  live = false;
  const response = await fetch("/api/series", { cache: "no-store" });
  if (!response.ok) throw new Error(`/api/series: ${response.status}`);
  const snapshot = await response.json();
  state = { seq: snapshot.seq, runs: {} };
  for (const [name, run] of Object.entries(snapshot.runs)) state.runs[name] = run;
  const waiting = pending;
  pending = [];
  for (const u of waiting) apply(u);
  live = true;
  dirty = true;
}

function connect() {
  if (source) source.close();
  source = new EventSource("/api/events");
  setStatus("connecting", "connecting");
  source.addEventListener("open", () => {
    pending = [];
    loadSnapshot()
      .then(() => setStatus("live", "live"))
      .catch((e) => setStatus("error", String(e)));
  });
  source.addEventListener("update", (e) => {
    let update;
    try { update = JSON.parse(e.data); } catch (err) { return; }
    if (live) apply(update); else pending.push(update);
  });
  source.addEventListener("resync", () => {
    pending = [];
    loadSnapshot().catch((e) => setStatus("error", String(e)));
  });
  source.addEventListener("error", () => {
    live = false;
    setStatus("reconnecting", "reconnecting");
    // The browser retries by itself unless the stream failed for good.
    if (source.readyState === EventSource.CLOSED) setTimeout(connect, 1000);
  });
}

function setStatus(kind, text) {
  const el = document.getElementById("status");
  el.dataset.state = kind;
  el.textContent = text;
}

async function pollStats() {
  try {
    const r = await fetch("/api/stats", { cache: "no-store" });
    if (!r.ok) return;
    const s = await r.json();
    setField("stats.received", s.received);
    setField("stats.accepted", Object.values(s.accepted).reduce((a, b) => a + b, 0));
    setField("stats.dropped_total", s.dropped_total);
    const reasons = Object.entries(s.dropped).map(([k, n]) => `${k} ${n}`).join(", ");
    setField("stats.dropped", reasons ? `(${reasons})` : "");
    setField("stats.zenoh", s.zenoh_connected ? "connected" : "connecting");
  } catch (e) { /* the server is away; the event stream reports it */ }
}

// ---- charts -----------------------------------------------------------------------------------

// A uPlot chart rebuilt when its series change and fed with setData otherwise. Options: `time`
// (x is seconds since the Unix epoch, shown as clock time), `y2Label` (a second y axis on the
// right, for the series marked `right`).
class Chart {
  constructor(id, title, xLabel, yLabel, { time = false, y2Label = null } = {}) {
    this.el = document.getElementById(id);
    this.title = title; this.xLabel = xLabel; this.yLabel = yLabel;
    this.time = time; this.y2Label = y2Label;
    this.plot = null; this.key = "";
    this.el.dataset.points = "0";
    this.el.dataset.series = "";
  }

  // series: [{label, color, points?, dash?, right?}], data: [xs, ys...]; bands: [[hi, lo, fill]]
  set(series, data, bands = []) {
    const key = JSON.stringify([series.map((s) => [s.label, s.color, !!s.points, !!s.right]), bands]);
    if (key !== this.key || !this.plot) {
      if (this.plot) this.plot.destroy();
      this.el.textContent = "";
      this.key = key;
      this.plot = new uPlot({
        title: this.title,
        width: Math.max(360, this.el.clientWidth || 420),
        height: 220,
        scales: { x: { time: this.time } },
        axes: [{ label: this.xLabel }, { label: this.yLabel, size: 60 }].concat(this.y2Label
          ? [{ label: this.y2Label, scale: "y2", side: 1, size: 60, grid: { show: false } }] : []),
        series: [{ label: this.xLabel }].concat(series.map((s) => ({
          label: s.label, stroke: s.color, width: 1.5, spanGaps: true, scale: s.right ? "y2" : "y",
          paths: s.points ? () => null : undefined,
          dash: s.dash, points: { show: !!s.points, size: 4, fill: s.color },
        }))),
        bands: bands.map(([hi, lo, fill]) => ({ series: [hi, lo], fill })),
        legend: { show: true, live: false },
      }, data, this.el);
    } else {
      this.plot.setData(data);
    }
    this.el.dataset.points = String(data[0].length);
    this.el.dataset.series = series.map((s) => s.label).join("|");
  }
}

// Aligns [xs, ys] tables on the union of their sorted x values (null where a table has none).
function join(tables) {
  const xs = Array.from(new Set(tables.flatMap(([x]) => x))).sort((a, b) => a - b);
  const index = new Map(xs.map((x, i) => [x, i]));
  const out = [xs];
  for (const [tx, ty] of tables) {
    const ys = new Array(xs.length).fill(null);
    for (let i = 0; i < tx.length; i++) ys[index.get(tx[i])] = ty[i];
    out.push(ys);
  }
  return out;
}

function movingMean(values) {
  const out = []; let sum = 0;
  for (let i = 0; i < values.length; i++) {
    sum += values[i];
    if (i >= SMOOTH) sum -= values[i - SMOOTH];
    out.push(sum / Math.min(i + 1, SMOOTH));
  }
  return out;
}

const charts = {
  ret: new Chart("chart-return", "Episode return", "environment steps (run total)", "return"),
  success: new Chart("chart-success", `Success rate (last ${SMOOTH} episodes) and evaluation`,
    "environment steps (run total)", "success (%)"),
  compare: new Chart("chart-compare", "Return by config: mean ± std over runs",
    "environment steps (run total)", "return (moving mean)"),
  updates: new Chart("chart-updates", "Learner updates per second", "environment steps (inserted)", "updates/s"),
  loss: new Chart("chart-loss", "Losses", "environment steps (inserted)", "loss"),
  alpha: new Chart("chart-alpha", "Temperature α and entropy", "environment steps (inserted)", "α · entropy (nats)"),
  q: new Chart("chart-q", "Mean Q value", "environment steps (inserted)", "Q"),
  replay: new Chart("chart-replay", "Replay buffer", "environment steps (inserted)", "transitions"),
  spi: new Chart("chart-spi", "Samples per insert", "environment steps (inserted)", "samples / insert"),
  fenv: new Chart("chart-fenv", "Contact force F_env", "time in episode (s)", "force (N)"),
  wrist: new Chart("chart-wrist", "Wrist forces", "time in episode (s)", "force (N)"),
  depth: new Chart("chart-depth", "Insertion depth", "time in episode (s)", "depth (mm)"),
  k: new Chart("chart-k", "Outer stiffness K", "time in episode (s)", "K (N/m)"),
  b: new Chart("chart-b", "Outer damping B", "time in episode (s)", "B (N·s/m)"),
  bridge: new Chart("chart-bridge", "Robot bridge: contact force and depth", "time",
    "|F_env| (N)", { time: true, y2Label: "depth (mm)" }),
};

function color(i) { return COLORS[i % COLORS.length]; }

function allEpisodes(run) {
  return Object.values(run.episodes).flat().sort((a, b) => a.run_env_steps - b.run_env_steps);
}

function renderEpisodes(run) {
  const actors = Object.keys(run.episodes).map(Number).sort((a, b) => a - b);
  const all = allEpisodes(run);
  const meanX = all.map((e) => e.run_env_steps);
  const retTables = actors.map((a) => {
    const list = run.episodes[a];
    return [list.map((e) => e.run_env_steps), list.map((e) => e.return)];
  });
  retTables.push([meanX, movingMean(all.map((e) => e.return))]);
  charts.ret.set(
    actors.map((a, i) => ({ label: `actor ${a}`, color: color(i), points: true }))
      .concat([{ label: `mean (last ${SMOOTH})`, color: "#000" }]),
    join(retTables));

  const sTables = actors.map((a) => {
    const list = run.episodes[a];
    return [list.map((e) => e.run_env_steps), movingMean(list.map((e) => (e.success ? 100 : 0)))];
  });
  sTables.push([meanX, movingMean(all.map((e) => (e.success ? 100 : 0)))]);
  sTables.push([run.eval.map((e) => e.env_steps), run.eval.map((e) => 100 * e.success_rate)]);
  charts.success.set(
    actors.map((a, i) => ({ label: `actor ${a}`, color: color(i) }))
      .concat([{ label: "all actors", color: "#000" },
        { label: "evaluation", color: "#e377c2", points: true }]),
    join(sTables));

  const last = all.length ? all.reduce((a, b) => (b.wall_time_s >= a.wall_time_s ? b : a)) : null;
  setField("episode.count", all.length);
  setField("episode.return", last && last.return);
  setField("episode.outcome", last && last.outcome);
  setField("episode.run_env_steps", last && last.run_env_steps);
  const recent = all.slice(-SMOOTH);
  setField("episode.success_rate", recent.length
    ? `${fmt(100 * recent.filter((e) => e.success).length / recent.length)} %` : null);
  const ev = run.eval[run.eval.length - 1];
  setField("eval.success_rate", ev ? `${fmt(100 * ev.success_rate)} %` : null);
  setField("eval.mean_return", ev && ev.mean_return);
}

// Mean ± std, over the runs of each group, of each run's moving-mean return on a shared grid.
function renderCompare() {
  const groups = {};
  for (const [name, run] of Object.entries(state.runs)) {
    const all = allEpisodes(run);
    if (!all.length) continue;
    const g = run.group || name;
    (groups[g] || (groups[g] = [])).push({ xs: all.map((e) => e.run_env_steps),
      ys: movingMean(all.map((e) => e.return)) });
  }
  const runCount = Object.values(groups).reduce((n, g) => n + g.length, 0);
  charts.compare.el.hidden = runCount < 2;
  if (runCount < 2) return;
  const maxX = Math.max(...Object.values(groups).flatMap((g) => g.map((r) => r.xs[r.xs.length - 1])));
  const grid = Array.from({ length: 60 }, (_, i) => Math.round((maxX * (i + 1)) / 60));
  const series = []; const data = [grid]; const bands = [];
  Object.entries(groups).sort().forEach(([g, runs], i) => {
    const mean = [], hi = [], lo = [];
    for (const x of grid) {
      const vals = [];
      for (const r of runs) {
        if (x < r.xs[0] || x > r.xs[r.xs.length - 1]) continue;
        let j = 0;
        while (j + 1 < r.xs.length && r.xs[j + 1] <= x) j++;
        vals.push(r.ys[j]);
      }
      if (!vals.length) { mean.push(null); hi.push(null); lo.push(null); continue; }
      const m = vals.reduce((a, b) => a + b, 0) / vals.length;
      const sd = Math.sqrt(vals.reduce((a, b) => a + (b - m) * (b - m), 0) / vals.length);
      mean.push(m); hi.push(m + sd); lo.push(m - sd);
    }
    const c = color(i);
    const base = data.length;
    series.push({ label: `${g} (${runs.length} run${runs.length > 1 ? "s" : ""})`, color: c },
      { label: `${g} +std`, color: c, dash: [4, 4] }, { label: `${g} −std`, color: c, dash: [4, 4] });
    data.push(mean, hi, lo);
    bands.push([base + 1, base + 2, c + "33"]);
  });
  charts.compare.set(series, data, bands);
  charts.compare.el.dataset.groups = Object.keys(groups).sort().join("|");
}

function renderLearner(run) {
  const L = run.learner;
  const xs = L.map((s) => s.env_steps);
  const col = (f) => L.map((s) => (s[f] === undefined ? null : s[f]));
  charts.updates.set([{ label: "updates/s", color: color(0) }], [xs, col("updates_per_s")]);
  charts.loss.set([{ label: "critic loss", color: color(0) }, { label: "actor loss", color: color(1) }],
    [xs, col("critic_loss"), col("actor_loss")]);
  charts.alpha.set([{ label: "α", color: color(0) }, { label: "entropy (nats)", color: color(2) }],
    [xs, col("alpha"), col("entropy")]);
  charts.q.set([{ label: "Q mean", color: color(3) }], [xs, col("q_mean")]);
  charts.replay.set([{ label: "replay length", color: color(4) }], [xs, col("replay_len")]);
  charts.spi.set([{ label: "achieved", color: color(0) },
    { label: "target", color: color(1), dash: [4, 4] }],
  [xs, col("samples_per_insert"), col("target_samples_per_insert")]);
  const last = L[L.length - 1] || {};
  for (const f of ["updates", "updates_per_s", "critic_loss", "actor_loss", "alpha", "entropy",
    "q_mean", "replay_len", "samples_per_insert", "weights_version"]) {
    setField(`learner.${f}`, last[f]);
  }
  setField("learner.dropped", last.dropped
    ? Object.values(last.dropped).reduce((a, b) => a + b, 0) : null);
  setField("learner.alive", run.learner_alive === null ? "–"
    : (run.learner_alive ? "alive" : "gone"));
}

function renderFleet(run) {
  const body = document.querySelector("#fleet tbody");
  const now = Date.now() / 1000;
  const ids = Object.keys(run.fleet).map(Number).sort((a, b) => a - b);
  const rows = ids.map((id) => {
    const f = run.fleet[id]; const h = f.heartbeat;
    return [id, [
      ["actor", id],
      ["alive", f.alive === null ? "–" : f.alive, f.alive],
      ["heartbeat_age", h ? `${fmt(Math.max(0, now - h.wall_time_s))} s ago` : "–"],
      ["steps_per_s", h ? h.steps_per_s : null],
      ["env_steps", f.env_steps],
      ["episodes", h ? h.episodes : null],
      ["policy_version", h ? h.policy_version : null],
      ["lag", f.lag],
      ["paused", h ? h.paused : null],
    ]];
  });
  const html = rows.map(([id, cells]) => `<tr data-actor="${id}">` + cells.map(([c, v, raw]) =>
    `<td data-col="${c}"${raw !== undefined ? ` data-value="${raw}"` : ""}>${fmt(v)}</td>`)
    .join("") + "</tr>").join("");
  if (body.innerHTML !== html) body.innerHTML = html;
}

function renderForces(run) {
  const F = run.forces;
  const last = F[F.length - 1];
  if (!last) {
    setField("forces.count", 0);
    for (const c of ["fenv", "wrist", "depth", "k", "b"]) charts[c].set([{ label: "–", color: "#000" }], [[], []]);
    return;
  }
  const shown = F.filter((s) => s.actor === last.actor && s.episode === last.episode);
  const t = shown.map((s) => s.t_s);
  const axis = ["x", "y", "z"];
  const v3 = (f, k) => shown.map((s) => s[f][k]);
  charts.fenv.set(axis.map((a, i) => ({ label: `F_env ${a}`, color: color(i) })),
    [t, v3("f_env_n", 0), v3("f_env_n", 1), v3("f_env_n", 2)]);
  const wrist = [];
  const wristSeries = [];
  for (const arm of [0, 1]) {
    for (let k = 0; k < 3; k++) {
      wrist.push(shown.map((s) => s.wrist_force_n[arm][k]));
      wristSeries.push({ label: `arm ${arm} ${axis[k]}`, color: color(3 * arm + k), dash: arm ? [4, 3] : undefined });
    }
  }
  charts.wrist.set(wristSeries, [t, ...wrist]);
  charts.depth.set([{ label: "depth", color: color(2) }], [t, shown.map((s) => 1000 * s.depth_m)]);
  charts.k.set(axis.map((a, i) => ({ label: `K ${a}`, color: color(i) })),
    [t, v3("stiffness_n_per_m", 0), v3("stiffness_n_per_m", 1), v3("stiffness_n_per_m", 2)]);
  charts.b.set(axis.map((a, i) => ({ label: `B ${a}`, color: color(i) })),
    [t, v3("damping_ns_per_m", 0), v3("damping_ns_per_m", 1), v3("damping_ns_per_m", 2)]);
  setField("forces.source", `actor ${last.actor}, episode ${last.episode}, step ${last.step}`);
  setField("forces.count", shown.length);
  setField("forces.f_env_norm", Math.hypot(...last.f_env_n));
  setField("forces.f_env_z", last.f_env_n[2]);
  setField("forces.depth_mm", 1000 * last.depth_m);
  setField("forces.k_z", last.stiffness_n_per_m[2]);
  setField("forces.b_z", last.damping_ns_per_m[2]);
}

// The robot bridge's latest state and its |F_env| and depth over time; the trip reason stands
// out while the supervisor holds or stops.
function renderBridge(run) {
  const last = run.bridge_latest;
  document.getElementById("bridge-details").hidden = !last;
  const mode = document.getElementById("bridge-mode");
  if (!last) {
    setField("bridge.status", "no robot bridge running");
    mode.dataset.mode = "";
    charts.bridge.set([{ label: "–", color: "#000" }], [[], []]);
    return;
  }
  const B = run.bridge.slice().sort((a, b) => a.wall_time_s - b.wall_time_s);
  charts.bridge.set([{ label: "|F_env| (N)", color: color(1) },
    { label: "depth (mm)", color: color(2), right: true }],
  [B.map((s) => s.wall_time_s), B.map((s) => Math.hypot(...s.f_env_n)),
    B.map((s) => 1000 * s.depth_m)]);
  const age = Math.max(0, Date.now() / 1000 - last.wall_time_s);
  setField("bridge.status", `last report ${fmt(age)} s ago`);
  mode.dataset.mode = last.mode;
  const tripped = last.mode === "held" || last.mode === "stopped";
  const reason = document.getElementById("bridge-reason");
  reason.hidden = !last.reason;
  reason.dataset.alert = String(tripped && !!last.reason);
  setField("bridge.reason_label", tripped ? `${last.mode}:` : "last reason:");
  setField("bridge.reason", last.reason);
  setField("bridge.mode", last.mode);
  setField("bridge.dry_run", last.dry_run ? "yes (commanding nothing)" : "no");
  setField("bridge.episode", last.episode);
  setField("bridge.step", last.step);
  setField("bridge.outcome", last.outcome === null ? "in progress" : last.outcome);
  setField("bridge.policy_version", last.policy_version);
  setField("bridge.swaps", last.swaps);
  setField("bridge.rejected_weights", last.rejected_weights);
  setField("bridge.depth_mm", `${fmt(1000 * last.depth_m)} mm`);
  setField("bridge.f_env_norm", `${fmt(Math.hypot(...last.f_env_n))} N`);
  setField("bridge.max_force", `${fmt(last.max_force_n)} N`);
  setField("bridge.jitter_p99", `${fmt(last.period_jitter_us_p99)} µs`);
  setField("bridge.cycles", last.cycles);
}

function renderEvents(run) {
  const list = document.getElementById("events");
  const html = run.events.slice(-100).reverse().map((e) =>
    `<li data-outcome="${e.outcome}">${new Date(1000 * e.wall_time_s).toLocaleTimeString()} · actor ${e.actor} episode ${e.episode}: <b>${e.outcome}</b> at ${fmt(e.run_env_steps)} steps, max |F_env| ${fmt(e.max_force_n)} N</li>`).join("");
  if (list.innerHTML !== html) list.innerHTML = html;
  list.dataset.count = String(run.events.length);
}

function renderRunPicker() {
  const select = document.getElementById("run");
  const names = Object.keys(state.runs).sort();
  if (!selected || !state.runs[selected]) selected = names[0] || null;
  const html = names.map((n) => `<option value="${n}"${n === selected ? " selected" : ""}>${n}</option>`).join("");
  if (select.dataset.names !== names.join("|")) { select.innerHTML = html; select.dataset.names = names.join("|"); }
  select.value = selected || "";
}

function render() {
  renderRunPicker();
  const run = (selected && state.runs[selected]) || emptyRun();
  renderEpisodes(run);
  renderCompare();
  renderLearner(run);
  renderFleet(run);
  renderForces(run);
  renderBridge(run);
  renderEvents(run);
  document.body.dataset.seq = String(state.seq);
  document.body.dataset.run = selected || "";
}

document.getElementById("run").addEventListener("change", (e) => {
  selected = e.target.value; dirty = true;
});

function frame() {
  if (dirty) {
    dirty = false;
    try { render(); } catch (e) { console.error(e); }
  }
  setTimeout(frame, 250);
}

setInterval(() => { dirty = true; pollStats(); }, 1000);
pollStats();
connect();
frame();
