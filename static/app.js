// The inspector page: frames and answers over a WebSocket per session, controls over REST.
// One session per page, or with ?compare=a,b[,c] (agent names; bare ?compare takes the first ones) a compare
// group: 2 or 3 agents in the same room, side by side, answering the one question typed in the shared box.
"use strict";

const EGO_TAG = 1, MAP_TAG = 2;
const $ = (id) => document.getElementById(id);
const state = { session: null, ws: null, views: [], vocab: new Set(), sendTimer: null, compare: false, tokens: {} };

function showError(text) {
  const el = $("error-banner");
  el.textContent = text || "";
  el.hidden = !text;
}

// Each session's token (from its creation) goes with every request about it: as the X-Session-Token header, and as
// the `token` query parameter where a browser cannot send a header (the WebSocket, image URLs).
function sessionToken(path) {
  const m = path.match(/^\/api\/sessions\/([^/?#]+)/);
  return m ? state.tokens[m[1]] : undefined;
}

function withToken(url, id) {
  return `${url}${url.includes("?") ? "&" : "?"}token=${encodeURIComponent(state.tokens[id] || "")}`;
}

function remember(sessions) {
  for (const s of sessions) state.tokens[s.id] = s.token;
}

async function api(method, path, body, token) {
  const opts = { method, headers: {} };
  if (body !== undefined) { opts.body = JSON.stringify(body); opts.headers["Content-Type"] = "application/json"; }
  const t = token || sessionToken(path);
  if (t) opts.headers["X-Session-Token"] = t;
  const r = await fetch(path, opts);
  const data = r.status === 204 ? null : await r.json();
  if (!r.ok) {
    const d = data && data.detail;
    throw new Error(typeof d === "string" ? d : (d && d.message) || `HTTP ${r.status}`);
  }
  return data;
}

function formatCounters(u) {
  return `episode ${u.episode} (seed ${u.seed}) | step ${u.step}/${u.episode_steps} | return ${u.episode_return.toFixed(2)}` +
    ` | visits ${u.visits} | ${u.done ? "done" : u.playing ? "playing" : "paused"}` + (u.dropped ? ` | dropped ${u.dropped}` : "");
}

// One streamed session and the elements that show it: {ego, map, counters, answers, truth, timeline, caption}.
class SessionView {
  constructor(els) {
    this.els = els;
    this.id = null;
    this.ws = null;
    this.urls = {};
    this.lastTruth = undefined;
    this.last = null;
    this.timeline = [];
    this.generation = null;
  }

  connect(id) {
    this.id = id;
    const proto = location.protocol === "https:" ? "wss" : "ws";
    const ws = new WebSocket(withToken(`${proto}://${location.host}/api/sessions/${id}/stream`, id));
    ws.binaryType = "blob";
    ws.onmessage = (ev) => (typeof ev.data === "string" ? this.onUpdate(JSON.parse(ev.data)) : this.onBinary(ev.data));
    ws.onopen = () => { showError(""); onQuestionInput(); };
    ws.onclose = () => showError("The stream closed: reload the page to start a new session.");
    this.ws = ws;
  }

  async onBinary(blob) {
    const tag = new Uint8Array(await blob.slice(0, 1).arrayBuffer())[0];
    const key = tag === EGO_TAG ? "ego" : "map";
    if (this.urls[key]) URL.revokeObjectURL(this.urls[key]);  // one live object URL per view
    this.urls[key] = URL.createObjectURL(blob.slice(1, blob.size, "image/jpeg"));
    this.els[key].src = this.urls[key];
  }

  onUpdate(u) {
    this.last = u;
    if (this.els.counters) this.els.counters.textContent = formatCounters(u);
    this.lastTruth = u.question ? u.ground_truth : undefined;
    if (!u.question) mergeTimeline(this, null);
    else if (u.timeline) mergeTimeline(this, u.timeline);  // none yet for a new question: keep what is drawn
    this.render();
    sharedUpdate(this, u);
  }

  render() {
    const u = this.last || { answers: [] };
    const showTruth = $("show-truth").checked;
    const list = this.els.answers;
    list.replaceChildren();
    for (const a of u.answers || []) {
      const li = document.createElement("li");
      if (showTruth && a.answer === u.ground_truth) li.className = "correct";
      const label = document.createElement("span"); label.className = "label"; label.textContent = a.answer;
      const track = document.createElement("span");
      const bar = document.createElement("div"); bar.className = "bar";
      bar.style.width = `${Math.max(1, Math.round(a.probability * 100))}%`;
      track.appendChild(bar);
      const pct = document.createElement("span"); pct.textContent = `${(a.probability * 100).toFixed(1)}%`;
      li.append(label, track, pct);
      list.appendChild(li);
    }
    const truth = this.els.truth;
    truth.hidden = !showTruth || this.lastTruth === undefined;
    truth.textContent = this.lastTruth === null ? "Ground truth: none (not a valid question in this room)"
      : `Ground truth: ${this.lastTruth}`;
    this.renderTimeline();
  }

  renderTimeline() {
    const u = this.last;
    const asked = u && u.question;
    this.els.timeline.hidden = !asked;
    if (!asked) { this.els.caption.textContent = ""; return; }
    const truth = $("show-truth").checked ? this.lastTruth : undefined;
    drawTimeline(this.els.timeline, this.timeline, u.episode_steps, truth);
    const lastPoint = this.timeline[this.timeline.length - 1];
    this.els.caption.textContent = lastPoint
      ? `Top answer over the episode: now "${lastPoint[1]}" at ${(lastPoint[2] * 100).toFixed(0)}% (step ${lastPoint[0]})`
      : "Top answer over the episode: waiting for the next step";
  }

  clearAnswers() {
    if (this.last) this.last = { ...this.last, answers: [], question: null, timeline: null };
    this.lastTruth = undefined;
    mergeTimeline(this, null);
    this.render();
  }
}

// What every update changes outside its own view: the untrained banner, the suggested question, question errors.
function sharedUpdate(view, u) {
  if (view !== state.views[0]) return;
  if (!state.compare) $("counters").textContent = formatCounters(u);
  else $("counters").textContent = `compare: ${state.views.length} agents in room seed ${u.seed} | step ${u.step}/${u.episode_steps}`;
  $("untrained-banner").hidden = !state.views.some((v) => v.last && v.last.untrained);
  if ($("question").dataset.suggested !== u.suggested_question) {
    $("question").placeholder = u.suggested_question;
    $("question").dataset.suggested = u.suggested_question;
  }
  if (u.question_error) $("question-hint").textContent = u.question_error.message;
}

function markWords(text) {
  const marks = $("question-marks");
  marks.replaceChildren();
  const words = text.toLowerCase().match(/[a-z0-9]+/g) || [];
  const unknown = [];
  words.forEach((w, i) => {
    const span = document.createElement("span");
    const last = i === words.length - 1 && /[a-z0-9]$/i.test(text);
    const partial = last && [...state.vocab].some((v) => v.startsWith(w));
    const known = state.vocab.has(w);
    span.className = known || partial ? "ok" : "unknown";
    if (!known && !partial) unknown.push(w);
    span.textContent = w + " ";
    marks.appendChild(span);
  });
  return { words, unknown };
}

function suggest(text) {
  const m = text.toLowerCase().match(/([a-z0-9]+)$/);
  if (!m) return [];
  return [...state.vocab].filter((v) => v.startsWith(m[1]) && v !== m[1]).slice(0, 6);
}

function onQuestionInput() {
  const text = $("question").value;
  const { words, unknown } = markWords(text);
  const completions = suggest(text);
  $("question-hint").textContent = unknown.length ? `Unknown words: ${unknown.join(", ")}`
    : completions.length ? `Completions: ${completions.join(", ")}` : "";
  clearTimeout(state.sendTimer);
  state.sendTimer = setTimeout(() => {
    const valid = words.length > 0 && unknown.length === 0 && words.every((w) => state.vocab.has(w));
    for (const view of state.views) {  // the same question to every session (one in single mode)
      if (!view.ws || view.ws.readyState !== WebSocket.OPEN) continue;
      view.ws.send(JSON.stringify({ question: valid ? text : null }));
      if (!valid) view.clearAnswers();
    }
  }, 80);
}

async function control(action) {
  try {
    const speed = Number($("speed").value);
    await Promise.all(state.views.map((v) => api("POST", `/api/sessions/${v.id}/control`, { action, speed })));
  } catch (e) { showError(e.message); }
}

async function loadVocabulary() {
  const v = await api("GET", "/api/vocabulary");
  state.vocab = new Set(v.words);
  const list = $("examples");
  for (const examples of Object.values(v.examples)) {
    for (const q of examples) { const o = document.createElement("option"); o.value = q; list.appendChild(o); }
  }
}

function singleView() {
  return new SessionView({
    ego: $("ego"), map: $("map"), counters: null, answers: $("answers"), truth: $("truth"),
    timeline: $("timeline"), caption: $("timeline-caption"),
  });
}

function compareColumn(agent) {
  const node = $("compare-column").content.firstElementChild.cloneNode(true);
  const q = (sel) => node.querySelector(sel);
  q(".agent-name").textContent = agent.name;
  q(".agent-source").textContent = `${agent.kind}, ${agent.trained ? "trained" : "untrained"}` +
    `${agent.trained && !agent.probe_trained ? ", untrained probe" : ""}`;
  $("compare").appendChild(node);
  return new SessionView({
    ego: q(".ego"), map: q(".map"), counters: q(".counters"), answers: q(".answers"), truth: q(".truth"),
    timeline: q(".timeline"), caption: q(".timeline-caption"),
  });
}

async function startCompare(params, body, listed) {
  const byName = Object.fromEntries(listed.agents.map((a) => [a.name, a]));
  const asked = (params.get("compare") || "").split(",").map((s) => s.trim()).filter(Boolean);
  // Bare ?compare: the first agents that act in the default agent's room (compare mode needs one room).
  const home = (byName[listed.default] || listed.agents[0] || {}).room;
  const names = asked.length ? asked : listed.agents.filter((a) => a.room === home).slice(0, 3).map((a) => a.name);
  if (names.length < 2) throw new Error("only one agent is loaded: start the server with --compare KIND_OR_CHECKPOINT ...");
  const group = await api("POST", "/api/compare", { ...body, agents: names });
  remember(group.sessions);
  document.body.classList.add("compare-mode");
  $("compare").hidden = false;
  $("agent-info").textContent = `compare: ${names.join(" vs ")} (room seed ${group.seed})`;
  state.views = group.sessions.map((s) => compareColumn(byName[s.agent] || { name: s.agent, kind: "?" }));
  group.sessions.forEach((s, i) => state.views[i].connect(s.id));
}

// The viser 3D view runs on a port of its own: link to it and embed it, following this page's session.
async function setupViser(sessionId) {
  let v;
  try { v = await api("GET", "/api/viser"); } catch (e) { return; }
  if (!v.enabled) return;
  const follow = () => api("POST", "/api/viser/follow", { session: sessionId }, state.tokens[sessionId])
    .catch((e) => showError(e.message));
  $("viser-link").href = v.url;
  $("viser-link").addEventListener("click", follow);
  $("viser").hidden = false;
  $("viser-panel").addEventListener("toggle", () => {
    if (!$("viser-panel").open) return;
    follow();
    if (!$("viser-frame").getAttribute("src")) $("viser-frame").src = v.url;  // WebGL starts only once opened
  });
}

async function start() {
  const params = new URLSearchParams(location.search);
  const body = {};
  if (params.has("seed")) body.seed = Number(params.get("seed"));
  if (params.has("level")) body.level = params.get("level");
  state.compare = params.has("compare");
  try {
    const health = await api("GET", "/api/health");
    $("untrained-banner").hidden = !health.agent.untrained;
    await loadVocabulary();
    const listed = await api("GET", "/api/agents");
    if (state.compare) {
      await startCompare(params, body, listed);
    } else {
      if (params.has("agent")) body.agent = params.get("agent");
      const s = await api("POST", "/api/sessions", body);
      remember([s]);
      const agent = listed.agents.find((a) => a.name === s.agent) || health.agent;
      $("agent-info").textContent = `${agent.name} agent (${agent.kind}), ${agent.source}` +
        `${agent.trained && !agent.probe_trained ? ", untrained probe" : ""}`;
      state.views = [singleView()];
      state.views[0].connect(s.id);
      setupViser(s.id);
      setupRecordings(s.id);
    }
    state.session = state.views[0].id;
    state.ws = state.views[0].ws;
  } catch (e) { showError(`Could not start ${state.compare ? "compare mode" : "a session"}: ${e.message}`); }
}

for (const [id, action] of [["play", "play"], ["pause", "pause"], ["step", "step"], ["restart", "restart"], ["new-room", "new_room"]]) {
  $(id).addEventListener("click", () => control(action));
}
$("speed").addEventListener("input", () => { $("speed-value").textContent = $("speed").value; });
$("speed").addEventListener("change", () => control("play"));
$("question").addEventListener("input", onQuestionInput);
$("show-truth").addEventListener("change", () => state.views.forEach((v) => v.render()));
window.addEventListener("beforeunload", () => state.views.forEach((v) => v.ws && v.ws.close()));
start();
