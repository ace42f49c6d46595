// The inspector page: frames and answers over a WebSocket per session, controls over REST.
// One session per page, or with ?compare=a,b[,c] (agent names; bare ?compare takes the first ones) a compare
// group: 2 or 3 agents in the same room, side by side, answering the one question typed in the shared box.
// Each view shows the agent's camera at display resolution (or its own 48x36 input), the map with what the probe
// knows of each object (knowledge.js), the answers beside the probe's measured accuracy, and the top answer's
// timeline; episodes roll on to a new room by themselves, and chips offer questions the room at hand answers.
"use strict";

const EGO_TAG = 1, MAP_TAG = 2, EGO_HD_TAG = 3;
const $ = (id) => document.getElementById(id);
const state = {
  session: null, ws: null, views: [], vocab: new Set(), sendTimer: null, compare: false, tokens: {},
  hd: true, agents: {}, suggestionsEpisode: null, actions: new Set(), driving: false, acting: false,
};

function showError(text) {
  const el = $("error-banner");
  el.textContent = text || "";
  el.hidden = !text;
}

// Each session's token (from its creation) goes with every request about it as the X-Session-Token header, never
// in a URL (URLs reach logs). Where a header cannot be sent the page asks for a single-use ticket (the WebSocket),
// or fetches with the header and shows a blob URL (the frames of a rewound step).
function sessionToken(path) {
  const m = path.match(/^\/api\/sessions\/([^/?#]+)/);
  return m ? state.tokens[m[1]] : undefined;
}

async function ticketFor(id, purpose) {
  return (await api("POST", `/api/sessions/${id}/ticket`, { purpose })).ticket;
}

async function frameBlobUrl(path, id) {
  const r = await fetch(path, { headers: { "X-Session-Token": state.tokens[id] || "" } });
  if (!r.ok) throw new Error(`${path}: HTTP ${r.status}`);
  return URL.createObjectURL(await r.blob());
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
    const listed = Array.isArray(d) ? d.map((e) => `${(e.loc || []).slice(1).join(".")}: ${e.msg}`).join("; ") : null;
    const error = new Error(typeof d === "string" ? d : listed || (d && d.message) || `HTTP ${r.status}`);
    error.status = r.status;
    error.retryAfter = Number(r.headers.get("Retry-After")) || null;
    throw error;
  }
  return data;
}

// What each level's questions are called in the accuracy line beside the bars.
const LEVEL_WORDS = {
  color: "colour questions", shape: "shape questions", count_shape: "questions counting a shape",
  count_color: "questions counting a colour", existence_shape: "\"is there a ...?\" questions",
  compare_n_color: "questions comparing two colours' counts", compare_n_shape: "questions comparing two shapes' counts",
  near_color: "colour-near-object questions", near_shape: "shape-near-object questions",
};

function formatCounters(u) {
  const status = u.done ? (u.next_episode_in !== null && u.next_episode_in !== undefined
    ? `done: next room in ${Math.ceil(u.next_episode_in)} s` : "done") : u.playing ? "playing" : "paused";
  return `episode ${u.episode} (seed ${u.seed}) | step ${u.step}/${u.episode_steps} | return ${u.episode_return.toFixed(2)}` +
    ` | visits ${u.visits} | ${status}` + (u.dropped ? ` | dropped ${u.dropped}` : "");
}

function percent(p) { return `${Math.round(p * 100)}%`; }

// "This probe answers colour questions right 26% of the time ...; guessing from the question alone, 10%."
function accuracyText(agent, level, probe) {
  if (!agent || !level) return "";
  const figures = probe === "posthoc" && agent.posthoc ? agent.posthoc : {
    probe_accuracy: agent.probe_accuracy, question_only: agent.question_only, n: agent.accuracy_n,
    source: agent.accuracy_source,
  };
  const words = LEVEL_WORDS[level] || `${level} questions`;
  const guess = figures.question_only && figures.question_only[level];
  const guessText = guess === undefined ? "" : `; guessing from the question alone, ${percent(guess)}`;
  const measured = figures.probe_accuracy && figures.probe_accuracy[level];
  if (measured === undefined || measured === null) {
    return `This ${probe === "posthoc" ? "post-hoc " : ""}probe's accuracy on ${words}: not measured${guessText}.`;
  }
  const n = figures.n && figures.n[level] ? ` (${figures.n[level]} held-out rooms)` : "";
  return `This ${probe === "posthoc" ? "post-hoc " : ""}probe answers ${words} right ${percent(measured)} of the time` +
    `${n}${guessText}.`;
}

// One streamed session and the elements that show it:
// {ego, map, rings, objects, counters, answers, truth, timeline, caption, accuracy, noAnswer}.
class SessionView {
  constructor(els, agent) {
    this.els = els;
    this.agent = agent;
    this.id = null;
    this.ws = null;
    this.urls = {};
    this.lastTruth = undefined;
    this.last = null;
    this.timeline = [];
    this.generation = null;
    this.knowledgeHistory = [];
    this.knowledgeEpisode = null;
    this.followed = null;  // index of the object the timeline follows, or null: the question's top answer
    this.rewound = null;  // {step, update, knowledge} of a kept step shown instead of the live one, or null
  }

  // Show kept step t (GET .../steps/{t}) instead of the live one: its frames, the answers to the question asked
  // now on its state, and the knowledge then; the stream goes on underneath (live() returns).
  async rewind(t) {
    const base = `/api/sessions/${this.id}/steps/${t}`;
    try {
      const step = await api("GET", base);
      const asked = this.last && this.last.question;
      const update = asked ? await api("POST", `/api/sessions/${this.id}/answer`, { question: asked, step: t })
        : step.answer;
      this.rewound = { step: t, update: { ...this.last, ...update, episode_steps: this.last.episode_steps }, knowledge: step.knowledge };
      const ego = state.hd && step.frames.ego_hd ? step.frames.ego_hd : step.frames.ego;
      const [egoUrl, mapUrl] = await Promise.all([frameBlobUrl(ego, this.id), frameBlobUrl(step.frames.map, this.id)]);
      for (const url of this.rewoundUrls || []) URL.revokeObjectURL(url);
      this.rewoundUrls = [egoUrl, mapUrl];
      this.els.ego.src = egoUrl;
      this.els.map.src = mapUrl;
      if (this === state.views[0]) {
        $("live").hidden = false;
        $("rewound").textContent = `Rewound to step ${t} (action ${step.action || "none"}` +
          `${step.driver ? `, by the ${step.driver === "human" ? "person" : "agent"}` : ""})`;
      }
      this.render();
    } catch (e) { showError(e.message); }
  }

  live() {
    this.rewound = null;
    if (this.urls.map) this.els.map.src = this.urls.map;
    this.showEgo();
    if (this === state.views[0]) { $("live").hidden = true; $("rewound").textContent = ""; }
    this.render();
  }

  async connect(id) {
    this.id = id;
    const proto = location.protocol === "https:" ? "wss" : "ws";
    let ticket;
    try { ticket = await ticketFor(id, "stream"); } catch (e) { showError(e.message); return; }
    const ws = new WebSocket(`${proto}://${location.host}/api/sessions/${id}/stream?ticket=${encodeURIComponent(ticket)}`);
    ws.binaryType = "blob";
    ws.onmessage = (ev) => (typeof ev.data === "string" ? this.onUpdate(JSON.parse(ev.data)) : this.onBinary(ev.data));
    ws.onopen = () => {
      showError("");
      ws.send(JSON.stringify({ hd: state.hd, knowledge: true }));
      onQuestionInput();
    };
    ws.onclose = () => showError("The stream closed: reload the page to start a new session.");
    this.ws = ws;
    if (this === state.views[0]) state.ws = ws;
  }

  async onBinary(blob) {
    const tag = new Uint8Array(await blob.slice(0, 1).arrayBuffer())[0];
    const key = tag === EGO_TAG ? "ego" : tag === EGO_HD_TAG ? "ego_hd" : "map";
    if (this.urls[key]) URL.revokeObjectURL(this.urls[key]);  // one live object URL per kind of frame
    this.urls[key] = URL.createObjectURL(blob.slice(1, blob.size, "image/jpeg"));
    if (this.rewound) return;  // a kept step is shown: the live frames wait for live()
    if (key === "map") this.els.map.src = this.urls.map;
    else if ((key === "ego_hd") === state.hd) this.els.ego.src = this.urls[key];
  }

  showEgo() {
    this.els.ego.classList.toggle("agent-input", !state.hd);
    const url = state.hd ? this.urls.ego_hd : this.urls.ego;
    if (url && !this.rewound) this.els.ego.src = url;
  }

  onUpdate(u) {
    if (u.type && u.type !== "update") return;
    if (this.rewound && this.last && u.episode !== this.last.episode) this.live();  // its steps are gone
    this.last = u;
    if (this.els.counters) this.els.counters.textContent = formatCounters(u);
    this.lastTruth = u.question ? u.ground_truth : undefined;
    if (!u.question) mergeTimeline(this, null);
    else if (u.timeline) mergeTimeline(this, u.timeline);  // none yet for a new question: keep what is drawn
    recordKnowledge(this, u);
    this.render();
    sharedUpdate(this, u);
  }

  follow(index) {
    this.followed = index;
    this.render();
  }

  render() {
    const u = (this.rewound && this.rewound.update) || this.last || { answers: [] };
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
    this.els.accuracy.textContent = u.question ? accuracyText(this.agent, u.level, u.probe) : "";
    this.els.noAnswer.hidden = !(u.question && u.no_answer);
    this.els.noAnswer.textContent = u.no_answer ? `No answer in this room: ${u.no_answer}.` : "";
    const truth = this.els.truth;
    truth.hidden = !showTruth || this.lastTruth === undefined;
    truth.textContent = this.lastTruth === null ? "Ground truth: none here (the question has no answer in this room)"
      : `Ground truth: ${this.lastTruth}`;
    const knowledge = this.rewound ? this.rewound.knowledge
      : this.knowledgeHistory[this.knowledgeHistory.length - 1] || null;
    drawKnowledgeRings(this.els.rings, this.els.map, knowledge, this.followed);
    if (this.els.objects) renderObjectList(this.els.objects, knowledge, this.followed, (i) => this.follow(i));
    this.renderTimeline();
    if (typeof insightRender === "function" && !state.compare) insightRender(this, knowledge);  // insight.js
    if (window.trust) window.trust.render(this, u);  // the reliability diagram, memory plot, failures (trust.js)
  }

  renderTimeline() {
    const u = this.last;
    const canvas = this.els.timeline;
    const knowledge = this.knowledgeHistory[this.knowledgeHistory.length - 1];
    if (this.followed !== null && knowledge && knowledge.objects[this.followed]) {
      const o = knowledge.objects[this.followed];
      canvas.hidden = false;
      drawObjectTimeline(canvas, this.knowledgeHistory, this.followed, u.episode_steps);
      if (this.rewound) markStep(canvas, this.rewound.step, u.episode_steps);
      const fmt = (p) => (p === null ? "n/a" : percent(p));
      this.els.caption.textContent = `Following the ${o.color} ${o.shape} (${o.seen ? "seen" : "not seen yet"}): ` +
        `right colour ${fmt(o.p_color)}, right shape ${fmt(o.p_shape)} at step ${knowledge.step}; ticks: in view`;
      return;
    }
    const asked = u && u.question;
    canvas.hidden = !asked;
    if (!asked) { this.els.caption.textContent = ""; return; }
    const truth = $("show-truth").checked ? this.lastTruth : undefined;
    drawTimeline(canvas, this.timeline, u.episode_steps, truth);
    if (typeof shadeAttribution === "function") shadeAttribution(this, canvas);  // insight.js
    if (this.rewound) markStep(canvas, this.rewound.step, u.episode_steps);
    const lastPoint = this.timeline[this.timeline.length - 1];
    this.els.caption.textContent = lastPoint
      ? `Top answer over the episode: now "${lastPoint[1]}" at ${(lastPoint[2] * 100).toFixed(0)}% (step ${lastPoint[0]})`
      : "Top answer over the episode: waiting for the next step";
  }

  clearAnswers() {
    if (this.last) this.last = { ...this.last, answers: [], question: null, timeline: null, no_answer: null };
    this.lastTruth = undefined;
    mergeTimeline(this, null);
    this.render();
  }
}

// What every update changes outside its own view: the counters, banners, the suggested question and chips.
function sharedUpdate(view, u) {
  if (view !== state.views[0]) return;
  if (!state.compare) $("counters").textContent = formatCounters(u);
  else {
    const roll = u.done && u.next_episode_in !== null && u.next_episode_in !== undefined
      ? ` | next room in ${Math.ceil(u.next_episode_in)} s` : "";
    $("counters").textContent = `compare: ${state.views.length} agents in room seed ${u.seed} | ` +
      `step ${u.step}/${u.episode_steps}${roll}`;
  }
  $("untrained-banner").hidden = !state.views.some((v) => v.last && v.last.untrained);
  if ($("question").dataset.suggested !== u.suggested_question) {
    $("question").placeholder = u.suggested_question;
    $("question").dataset.suggested = u.suggested_question;
  }
  if (u.question_error) $("question-hint").textContent = u.question_error.message;
  if (!state.speedSet) { $("speed").value = u.speed; $("speed-value").textContent = u.speed; state.speedSet = true; }
  if (state.suggestionsEpisode !== u.episode) loadSuggestions(view, u.episode);
}

// Chips of questions this room answers, fetched afresh for every episode (a new room has other objects).
async function loadSuggestions(view, episode) {
  state.suggestionsEpisode = episode;
  let s;
  try { s = await api("GET", `/api/sessions/${view.id}/suggestions`); } catch (e) { return; }
  const box = $("suggestions");
  box.replaceChildren();
  s.questions.forEach((q, i) => {
    const chip = document.createElement("button");
    chip.type = "button"; chip.className = "chip"; chip.textContent = q; chip.dataset.level = s.levels[i];
    chip.addEventListener("click", () => { $("question").value = q; onQuestionInput(); });
    box.appendChild(chip);
  });
  $("suggestions-box").hidden = !s.questions.length;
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

async function control(action, extra) {
  try {
    const body = action ? { action, speed: Number($("speed").value) } : {};
    await Promise.all(state.views.map((v) => api("POST", `/api/sessions/${v.id}/control`, { ...body, ...extra })));
  } catch (e) { showError(e.message); }
}

// Driving by hand: keys -> action names of GET /api/vocabulary's "actions"; Shift adds GRAB to a move or look.
const KEY_ACTIONS = {
  w: "MOVE_FORWARD", s: "MOVE_BACKWARD", a: "MOVE_LEFT", d: "MOVE_RIGHT",
  ArrowLeft: "LOOK_LEFT", ArrowRight: "LOOK_RIGHT", ArrowUp: "LOOK_UP", ArrowDown: "LOOK_DOWN",
  " ": "NOOP", g: "GRAB",
};

function keyAction(event) {
  const key = event.key.length === 1 ? event.key.toLowerCase() : event.key;
  const name = KEY_ACTIONS[key];
  if (!name) return null;
  const held = event.shiftKey && name !== "GRAB" ? (name === "NOOP" ? "GRAB" : `GRAB+${name}`) : name;
  return state.actions.has(held) ? held : null;
}

async function setDriving(on) {
  try {
    await Promise.all(state.views.map((v) => api("POST", `/api/sessions/${v.id}/control`, { driver: on ? "human" : "agent" })));
    state.driving = on;
    showError("");
  } catch (e) { showError(e.message); $("drive").checked = state.driving; }
  $("keymap").hidden = !state.driving;
  $("play").disabled = $("step").disabled = state.driving;
  if (state.driving) $("drive").blur();  // the keys go to the room, not to the checkbox
}

async function onKey(event) {
  if (!state.driving || event.ctrlKey || event.metaKey || event.altKey) return;
  const typing = 'input[type="text"], input:not([type]), textarea, select';
  if (event.target.closest && event.target.closest(typing)) return;  // typing a question
  const action = keyAction(event);
  if (!action) return;
  event.preventDefault();  // arrows and space would scroll the page
  if (state.acting) return;  // one action at a time: a held key steps as fast as the room answers
  state.acting = true;
  try {
    await Promise.all(state.views.map((v) => api("POST", `/api/sessions/${v.id}/act`, { action })));
    showError("");
  } catch (e) { showError(e.message); } finally { state.acting = false; }
}

// The timeline is a scrubber: a click or a drag on it shows that step (the canvas's x axis: timeline.js).
function stepAt(canvas, event, episodeSteps) {
  const rect = canvas.getBoundingClientRect();
  const left = 28, right = 6;  // probabilityAxes' padding
  const f = (event.clientX - rect.left - left) / Math.max(1, rect.width - left - right);
  return Math.round(Math.min(1, Math.max(0, f)) * episodeSteps);
}

function setupScrubber(view) {
  const canvas = view.els.timeline;
  let dragging = false, shown = null;
  const show = (event) => {
    if (!view.last) return;
    const last = view.timeline.length ? view.timeline[view.timeline.length - 1][0] : view.last.step;
    const t = Math.min(stepAt(canvas, event, view.last.episode_steps), last);
    if (t !== shown) { shown = t; view.rewind(t); }
  };
  canvas.addEventListener("pointerdown", (e) => { dragging = true; shown = null; canvas.setPointerCapture(e.pointerId); show(e); });
  canvas.addEventListener("pointermove", (e) => { if (dragging) show(e); });
  canvas.addEventListener("pointerup", () => { dragging = false; });
}

function setHd(on) {
  state.hd = on;
  for (const view of state.views) {
    if (view.ws && view.ws.readyState === WebSocket.OPEN) view.ws.send(JSON.stringify({ hd: on }));
    view.showEgo();
  }
  $("ego-caption").textContent = on ? "The agent's camera at display resolution"
    : "The agent's own input (what the network sees), upscaled";
}

async function loadVocabulary() {
  const v = await api("GET", "/api/vocabulary");
  state.vocab = new Set(v.words);
  state.actions = new Set(v.actions);
  const list = $("examples");
  for (const examples of Object.values(v.examples)) {
    for (const q of examples) { const o = document.createElement("option"); o.value = q; list.appendChild(o); }
  }
}

function singleView(agent) {
  return new SessionView({
    ego: $("ego"), map: $("map"), rings: $("map-rings"), objects: $("objects"), counters: null,
    answers: $("answers"), truth: $("truth"), timeline: $("timeline"), caption: $("timeline-caption"),
    accuracy: $("accuracy"), noAnswer: $("no-answer"),
  }, agent);
}

function compareColumn(agent) {
  const node = $("compare-column").content.firstElementChild.cloneNode(true);
  const q = (sel) => node.querySelector(sel);
  q(".agent-name").textContent = agent.name;
  q(".agent-source").textContent = `${agent.kind}, ${agent.trained ? "trained" : "untrained"}` +
    `${agent.trained && !agent.probe_trained ? ", untrained probe" : ""}`;
  $("compare").appendChild(node);
  return new SessionView({
    ego: q(".ego"), map: q(".map"), rings: q(".rings"), objects: null, counters: q(".counters"),
    answers: q(".answers"), truth: q(".truth"), timeline: q(".timeline"), caption: q(".timeline-caption"),
    accuracy: q(".accuracy"), noAnswer: q(".no-answer"),
  }, agent);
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
  setupProbeChoice(state.views.map((v) => v.agent));
}

// The probe that answers: online (trained beside the agent) or post hoc, where every agent shown has one.
function setupProbeChoice(agents) {
  const posthoc = agents.length && agents.every((a) => a && (a.probes || []).includes("posthoc"));
  $("probe-choice").hidden = !posthoc;
  $("probe").value = posthoc ? "posthoc" : "online";  // as the server starts a session: post hoc where shipped
}

// The viser 3D view, relayed through this page's own port under /viser/: link to it and embed it. Each opening
// presents a single-use ticket of this page's session (POST /api/viser/ticket), so viser shows that session only.
async function setupViser(sessionId) {
  const token = state.tokens[sessionId];
  let v;
  try { v = await api("GET", "/api/viser", undefined, token); } catch (e) { return; }
  if (!v.enabled) return;
  const follow = () => api("POST", "/api/viser/follow", { session: sessionId }, token).catch((e) => showError(e.message));
  const ticketedUrl = async () => (await api("POST", "/api/viser/ticket", undefined, token)).url;
  $("viser-link").href = v.url;
  $("viser-link").addEventListener("click", async (event) => {
    event.preventDefault();
    const tab = window.open("about:blank", "_blank");  // opened within the click, so no pop-up blocker stops it
    try { if (tab) { tab.opener = null; tab.location = await ticketedUrl(); } } catch (e) { showError(e.message); }
  });
  $("viser").hidden = false;
  $("viser-panel").addEventListener("toggle", async () => {
    if (!$("viser-panel").open) return;
    follow();
    if ($("viser-frame").getAttribute("src")) return;  // WebGL starts only once opened
    try { $("viser-frame").src = await ticketedUrl(); } catch (e) { showError(e.message); }
  });
}

// Every session slot taken (503): say so, and try again when the server's Retry-After says.
async function createSession(body) {
  for (;;) {
    try { return await api("POST", "/api/sessions", body); } catch (e) {
      if (e.status !== 503) throw e;
      const wait = e.retryAfter || 10;
      showError(`The server is full: ${e.message}. This page tries again in ${wait} s.`);
      await new Promise((resolve) => setTimeout(resolve, wait * 1000));
    }
  }
}

async function start() {
  const params = new URLSearchParams(location.search);
  const body = {};
  if (params.has("seed")) body.seed = Number(params.get("seed"));
  if (params.has("level")) body.level = params.get("level");
  state.compare = params.has("compare");
  if (params.has("hd")) { $("hd").checked = params.get("hd") !== "0"; state.hd = $("hd").checked; }
  try {
    const health = await api("GET", "/api/health");
    $("untrained-banner").hidden = !health.agent.untrained;
    await loadVocabulary();
    const listed = await api("GET", "/api/agents");
    state.agents = Object.fromEntries(listed.agents.map((a) => [a.name, a]));
    if (state.compare) {
      await startCompare(params, body, listed);
    } else {
      if (params.has("agent")) body.agent = params.get("agent");
      Object.assign(body, momentBody(params));  // a moment link's episode (moments.js)
      const s = await createSession(body);
      remember([s]);
      const agent = listed.agents.find((a) => a.name === s.agent) || health.agent;
      $("agent-info").textContent = `${agent.name} agent (${agent.kind}), ${agent.source}` +
        `${agent.trained && !agent.probe_trained ? ", untrained probe" : ""}`;
      state.views = [singleView(agent)];
      state.views[0].connect(s.id);
      setupScrubber(state.views[0]);
      setupProbeChoice([agent]);
      setupViser(s.id);
      setupRecordings(s.id);
      setupMoments(s, params);
    }
    state.session = state.views[0].id;
    state.ws = state.views[0].ws;
    setHd(state.hd);
  } catch (e) { showError(`Could not start ${state.compare ? "compare mode" : "a session"}: ${e.message}`); }
}

for (const [id, action] of [["play", "play"], ["pause", "pause"], ["step", "step"], ["restart", "restart"], ["new-room", "new_room"]]) {
  $(id).addEventListener("click", () => control(action));
}
$("speed").addEventListener("input", () => { $("speed-value").textContent = $("speed").value; });
$("speed").addEventListener("change", () => control("play"));
$("auto-next").addEventListener("change", () => control(null, { auto_next: $("auto-next").checked }));
$("probe").addEventListener("change", () => control(null, { probe: $("probe").value }));
$("hd").addEventListener("change", () => setHd($("hd").checked));
$("drive").addEventListener("change", () => setDriving($("drive").checked));
$("live").addEventListener("click", () => state.views.forEach((v) => v.live()));
document.addEventListener("keydown", onKey);
// A focused button or checkbox would also take Space (on keyup): while driving, a key drives and does nothing else.
document.addEventListener("keyup", (event) => { if (state.driving && keyAction(event)) event.preventDefault(); });
$("question").addEventListener("input", onQuestionInput);
$("show-truth").addEventListener("change", () => state.views.forEach((v) => v.render()));
window.addEventListener("resize", () => state.views.forEach((v) => v.render()));
// A session outlives its stream (the server reaps it once idle): the closing tab deletes its own at once.
window.addEventListener("pagehide", () => state.views.forEach((v) => {
  if (v.ws) v.ws.close();
  if (v.id && state.tokens[v.id]) {
    fetch(`/api/sessions/${v.id}`, { method: "DELETE", keepalive: true, headers: { "X-Session-Token": state.tokens[v.id] } });
  }
}));
start();
