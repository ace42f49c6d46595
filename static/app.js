// The inspector page: one session per page, frames and answers over a WebSocket, controls over REST.
"use strict";

const EGO_TAG = 1, MAP_TAG = 2;
const $ = (id) => document.getElementById(id);
const state = { session: null, ws: null, vocab: new Set(), urls: {}, lastTruth: null, sendTimer: null };

function showError(text) {
  const el = $("error-banner");
  el.textContent = text || "";
  el.hidden = !text;
}

async function api(method, path, body) {
  const opts = { method, headers: {} };
  if (body !== undefined) { opts.body = JSON.stringify(body); opts.headers["Content-Type"] = "application/json"; }
  const r = await fetch(path, opts);
  const data = r.status === 204 ? null : await r.json();
  if (!r.ok) {
    const d = data && data.detail;
    throw new Error(typeof d === "string" ? d : (d && d.message) || `HTTP ${r.status}`);
  }
  return data;
}

function showFrame(tag, blob) {
  const id = tag === EGO_TAG ? "ego" : "map";
  if (state.urls[id]) URL.revokeObjectURL(state.urls[id]);  // one live object URL per view
  state.urls[id] = URL.createObjectURL(blob);
  $(id).src = state.urls[id];
}

async function onBinary(blob) {
  const tag = new Uint8Array(await blob.slice(0, 1).arrayBuffer())[0];
  showFrame(tag, blob.slice(1, blob.size, "image/jpeg"));
}

function renderAnswers(update) {
  const list = $("answers");
  list.replaceChildren();
  for (const a of update.answers || []) {
    const li = document.createElement("li");
    if ($("show-truth").checked && a.answer === update.ground_truth) li.className = "correct";
    const label = document.createElement("span"); label.className = "label"; label.textContent = a.answer;
    const track = document.createElement("span");
    const bar = document.createElement("div"); bar.className = "bar";
    bar.style.width = `${Math.max(1, Math.round(a.probability * 100))}%`;
    track.appendChild(bar);
    const pct = document.createElement("span"); pct.textContent = `${(a.probability * 100).toFixed(1)}%`;
    li.append(label, track, pct);
    list.appendChild(li);
  }
  state.lastTruth = update.question ? update.ground_truth : undefined;
  renderTruth();
}

function renderTruth() {
  const el = $("truth");
  el.hidden = !$("show-truth").checked || state.lastTruth === undefined;
  el.textContent = state.lastTruth === null ? "Ground truth: none (not a valid question in this room)"
    : `Ground truth: ${state.lastTruth}`;
}

function onUpdate(u) {
  $("counters").textContent =
    `episode ${u.episode} (seed ${u.seed}) | step ${u.step}/${u.episode_steps} | return ${u.episode_return.toFixed(2)}` +
    ` | visits ${u.visits} | ${u.done ? "done" : u.playing ? "playing" : "paused"}` + (u.dropped ? ` | dropped ${u.dropped}` : "");
  $("untrained-banner").hidden = !u.untrained;
  if (!$("question").placeholder || $("question").dataset.suggested !== u.suggested_question) {
    $("question").placeholder = u.suggested_question;
    $("question").dataset.suggested = u.suggested_question;
  }
  $("question-hint").textContent = u.question_error ? u.question_error.message : "";
  renderAnswers(u);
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
    if (!state.ws || state.ws.readyState !== WebSocket.OPEN) return;
    const valid = words.length > 0 && unknown.length === 0 && words.every((w) => state.vocab.has(w));
    state.ws.send(JSON.stringify({ question: valid ? text : null }));
    if (!valid) renderAnswers({ answers: [] });
  }, 80);
}

function connect(id) {
  const proto = location.protocol === "https:" ? "wss" : "ws";
  const ws = new WebSocket(`${proto}://${location.host}/api/sessions/${id}/stream`);
  ws.binaryType = "blob";
  ws.onmessage = (ev) => (typeof ev.data === "string" ? onUpdate(JSON.parse(ev.data)) : onBinary(ev.data));
  ws.onopen = () => { showError(""); onQuestionInput(); };
  ws.onclose = () => showError("The stream closed: reload the page to start a new session.");
  state.ws = ws;
}

async function control(action) {
  try {
    await api("POST", `/api/sessions/${state.session}/control`, { action, speed: Number($("speed").value) });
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

async function start() {
  const params = new URLSearchParams(location.search);
  const body = {};
  if (params.has("seed")) body.seed = Number(params.get("seed"));
  if (params.has("level")) body.level = params.get("level");
  try {
    const health = await api("GET", "/api/health");
    $("agent-info").textContent = `${health.agent.kind} agent, ${health.agent.source}`;
    $("untrained-banner").hidden = !health.agent.untrained;
    await loadVocabulary();
    const s = await api("POST", "/api/sessions", body);
    state.session = s.id;
    connect(s.id);
  } catch (e) { showError(`Could not start a session: ${e.message}`); }
}

for (const [id, action] of [["play", "play"], ["pause", "pause"], ["step", "step"], ["restart", "restart"], ["new-room", "new_room"]]) {
  $(id).addEventListener("click", () => control(action));
}
$("speed").addEventListener("input", () => { $("speed-value").textContent = $("speed").value; });
$("speed").addEventListener("change", () => control("play"));
$("question").addEventListener("input", onQuestionInput);
$("show-truth").addEventListener("change", renderTruth);
window.addEventListener("beforeunload", () => { if (state.ws) state.ws.close(); });
start();
