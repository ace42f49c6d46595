// Recordings with rerun (issue 5): record this page's session to an .rrd file, follow it live in rerun's web viewer
// (served by this app under /rerun/, no internet needed), and list, download, open, publish or delete the recordings.
// A recording belongs to the session that made it: the list shows this session's and the published ones; the
// download and viewer links of one's own are signed links the server gives. Uses api(), $(), state and showError()
// of app.js.
"use strict";

const recording = { session: null, active: false, live: false, poll: null };

function formatSize(bytes) {
  return bytes >= 1e6 ? `${(bytes / 1e6).toFixed(1)} MB` : `${Math.max(1, Math.round(bytes / 1e3))} kB`;
}

function link(text, href, download) {
  const a = document.createElement("a");
  a.textContent = text;
  a.href = href;
  if (download) a.download = ""; else { a.target = "_blank"; a.rel = "noopener"; }
  return a;
}

async function refreshRecordings() {
  let listed;
  const token = state.tokens[recording.session];
  try { listed = await api("GET", "/api/recordings", undefined, token); } catch (e) { showError(e.message); return; }
  $("follow-live").hidden = !listed.viewer.enabled;
  const body = $("recordings-list").querySelector("tbody");
  body.replaceChildren();
  for (const r of listed.recordings) {
    const tr = document.createElement("tr");
    const whose = r.owned ? (r.published ? "yours, published" : "yours") : "published";
    const cells = [r.name, r.steps === null ? "?" : String(r.steps), formatSize(r.size), r.created.replace("T", " "),
      whose];
    for (const text of cells) { const td = document.createElement("td"); td.textContent = text; tr.appendChild(td); }
    const actions = document.createElement("td");
    if (r.recording) {
      actions.textContent = "recording...";
    } else {
      actions.append(link("download", r.url, true), " ");
      if (listed.viewer.enabled) actions.append(link("open in viewer", r.viewer, false), " ");
      if (r.owned && !r.published) {
        const pub = document.createElement("button");
        pub.textContent = "publish";
        pub.title = "make it readable by anyone with its link (it cannot then be deleted by others)";
        pub.addEventListener("click", async () => {
          try { await api("POST", `/api/recordings/${r.name}/publish`, {}, token); } catch (e) { showError(e.message); }
          refreshRecordings();
        });
        actions.append(pub, " ");
      }
      if (r.owned) {
        const del = document.createElement("button");
        del.textContent = "delete";
        del.addEventListener("click", async () => {
          try { await api("DELETE", `/api/recordings/${r.name}.rrd`, undefined, token); } catch (e) { showError(e.message); }
          refreshRecordings();
        });
        actions.append(del);
      }
    }
    tr.appendChild(actions);
    body.appendChild(tr);
  }
  $("recordings-empty").hidden = listed.recordings.length > 0;
}

function showRecordingStatus(s) {
  recording.active = s.recording !== null;
  recording.live = s.live;
  $("record").textContent = recording.active ? "Stop recording" : "Record";
  $("recording-status").textContent = recording.active ? `recording ${s.recording.name}: ${s.recording.steps} steps` : "";
  $("follow-live").textContent = recording.live ? "Stop following live" : "Follow live in rerun";
  $("live-link").hidden = !recording.live;
  if (s.live_viewer) $("live-link").href = s.live_viewer;
  clearInterval(recording.poll);
  if (recording.active) recording.poll = setInterval(pollRecording, 1000);
}

async function pollRecording() {
  try { showRecordingStatus(await api("GET", `/api/sessions/${recording.session}/recording`)); }
  catch (e) { clearInterval(recording.poll); refreshRecordings(); }  // the session ended: its recording finished
}

async function toggleRecording() {
  const url = `/api/sessions/${recording.session}/recording`;
  try {
    if (recording.active) {
      await api("DELETE", url);
      showRecordingStatus(await api("GET", url));
    } else {
      const name = $("recording-name").value.trim();
      showRecordingStatus(await api("POST", url, name ? { name } : {}));
    }
    showError("");
  } catch (e) { showError(`Recording: ${e.message}`); }
  refreshRecordings();
}

async function toggleLive() {
  const url = `/api/sessions/${recording.session}/live`;
  try {
    if (recording.live) {
      await api("DELETE", url);
    } else {
      const s = await api("POST", url, {});
      window.open(s.live_viewer, "_blank", "noopener");
    }
    showRecordingStatus(await api("GET", `/api/sessions/${recording.session}/recording`));
  } catch (e) { showError(`Live view: ${e.message}`); }
}

function setupRecordings(sessionId) {
  recording.session = sessionId;
  $("recordings").hidden = false;
  $("record").addEventListener("click", toggleRecording);
  $("follow-live").addEventListener("click", toggleLive);
  $("recordings-refresh").addEventListener("click", refreshRecordings);
  refreshRecordings();
}
