// stereofx study kit: the participant's page. jsPsych (npm) bundled offline by build.mjs.
//
// Flow: fetch the study config, start or resume a session, run the remaining trials as
// side-by-side 2AFC choices, save every answer as it happens through a persistent retry
// queue (localStorage), and show the accumulated results at the end. A reload resumes
// where the participant was: the session id and the unsent answers survive in localStorage.
import { initJsPsych } from "jspsych";
import htmlButtonResponse from "@jspsych/plugin-html-button-response";
import preload from "@jspsych/plugin-preload";
import instructions from "@jspsych/plugin-instructions";
import "jspsych/css/jspsych.css";
import "./style.css";

const root = document.getElementById("sfx-root");
const statusEl = document.getElementById("sfx-status");
const params = new URLSearchParams(window.location.search);
const token = params.get("token");
const prolificPid = params.get("PROLIFIC_PID") || params.get("prolific_pid");

function escapeHtml(s) {
  return String(s).replace(/[&<>"']/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" })[c]);
}

function message(text) {
  root.replaceChildren();
  const p = document.createElement("p");
  p.className = "sfx-message";
  p.textContent = text;
  root.appendChild(p);
  return p;
}

const sleep = (ms) => new Promise((r) => setTimeout(r, ms));

// --- viewing conditions, sent with the session start (the study may exclude small screens or
// touch devices). Only the browser's family and major version, never the user-agent string.
function browserName() {
  const clean = (s) => s.replace(/[^A-Za-z0-9 ._-]/g, "").slice(0, 40) || "unknown";
  const d = navigator.userAgentData;
  if (d && Array.isArray(d.brands) && d.brands.length) {
    const real = d.brands.filter((b) => !/not.?a.?brand/i.test(b.brand));
    const b = real.find((x) => x.brand !== "Chromium") || real[0];
    if (b) return clean(`${b.brand} ${b.version}`);
  }
  const ua = navigator.userAgent || "";
  for (const [re, name] of [[/Edg\/(\d+)/, "Edge"], [/Firefox\/(\d+)/, "Firefox"], [/Chrome\/(\d+)/, "Chrome"],
    [/Version\/(\d+).*Safari/, "Safari"]]) {
    const m = ua.match(re);
    if (m) return `${name} ${m[1]}`;
  }
  return "unknown";
}

function viewingConditions() {
  const mq = (q) => window.matchMedia && window.matchMedia(q).matches;
  let input = "unknown";
  if (mq("(pointer: coarse)")) input = "touch";
  else if (mq("(pointer: fine)")) input = "mouse";
  else if ((navigator.maxTouchPoints || 0) > 0) input = "touch";
  const px = (v) => Math.max(0, Math.min(100000, Math.round(Number(v) || 0)));
  const dpr = Number(window.devicePixelRatio) || 1;
  return {
    screen_width_px: px(window.screen && window.screen.width),
    screen_height_px: px(window.screen && window.screen.height),
    device_pixel_ratio: Math.min(16, Math.max(0.01, Math.round(dpr * 1000) / 1000)),
    viewport_width_px: px(window.innerWidth),
    viewport_height_px: px(window.innerHeight),
    input,
    browser: browserName(),
  };
}

// --- persistent storage (falls back to memory when localStorage is unavailable) ---------
const memory = {};
const store = {
  get(k) { try { return JSON.parse(window.localStorage.getItem(k)); } catch (e) { return memory[k] ?? null; } },
  set(k, v) { try { window.localStorage.setItem(k, JSON.stringify(v)); } catch (e) { memory[k] = v; } },
  del(k) { try { window.localStorage.removeItem(k); } catch (e) { delete memory[k]; } },
};

function newAttemptId() {
  const b = new Uint8Array(24);
  window.crypto.getRandomValues(b);
  return btoa(String.fromCharCode(...b)).replace(/\+/g, "-").replace(/\//g, "_").replace(/=+$/, "");
}

async function api(method, url, body) {
  const res = await fetch(url, {
    method,
    headers: body === undefined ? {} : { "content-type": "application/json" },
    body: body === undefined ? undefined : JSON.stringify(body),
    cache: "no-store",
    credentials: "same-origin",
  });
  let data = null;
  try { data = await res.json(); } catch (e) { data = null; }
  return { status: res.status, data };
}

// Retries on network errors and on 5xx/408/429 with capped exponential backoff, forever:
// an answer is only dropped on a definite 4xx refusal (which would never succeed).
async function retrying(fn, onWait) {
  let delay = 300;
  for (;;) {
    try {
      const r = await fn();
      if (r.status < 500 && r.status !== 408 && r.status !== 429) return r;
    } catch (e) { /* network error: retry */ }
    if (onWait) onWait(delay);
    await sleep(delay);
    delay = Math.min(delay * 2, 8000);
  }
}

// --- the save queue: every answer is stored locally first, then sent in order ------------
class SaveQueue {
  constructor(key, session) {
    this.key = key;
    this.session = session;
    this.items = store.get(key) || [];
    this.busy = false;
    this.waiters = [];
    this.sent = 0;
    this.dropped = [];
    window.addEventListener("online", () => this.pump());
  }
  push(item) {
    this.items.push(item);
    store.set(this.key, this.items);
    this.pump();
  }
  lastIndex() { return this.items.length ? this.items[this.items.length - 1].index : -1; }
  async pump() {
    if (this.busy) return;
    this.busy = true;
    try {
      while (this.items.length) {
        const item = this.items[0];
        const r = await retrying(
          () => api("POST", `/api/sessions/${this.session}/responses`, item),
          () => { statusEl.textContent = "connection problem: your answers are kept and will be sent"; });
        if (r.status >= 400) this.dropped.push({ item, status: r.status, error: r.data && r.data.error });
        else this.sent += 1;
        this.items.shift();
        store.set(this.key, this.items);
        statusEl.textContent = this.items.length ? `saving… (${this.items.length})` : "all answers saved";
      }
    } finally {
      this.busy = false;
    }
    const w = this.waiters; this.waiters = [];
    w.forEach((f) => f());
  }
  drain() {
    if (!this.items.length && !this.busy) return Promise.resolve();
    const p = new Promise((r) => this.waiters.push(r));
    this.pump();
    return p;
  }
}

function renderResults(res) {
  root.replaceChildren();
  const box = document.createElement("div");
  box.className = "sfx-results";
  const h = document.createElement("h1");
  h.textContent = "Thank you! Results so far";
  box.appendChild(h);
  const n = document.createElement("p");
  n.textContent = `${res.participants} participant(s) have completed the study.`;
  box.appendChild(n);
  for (const part of res.parts) {
    const h2 = document.createElement("h2");
    h2.textContent = `Part: ${part.name}`;
    box.appendChild(h2);
    const conds = Object.entries(part.conditions);
    const total = conds.reduce((a, [, v]) => a + v, 0) || 1;
    conds.sort((a, b) => b[1] - a[1]);
    for (const [cond, votes] of conds) {
      const row = document.createElement("div");
      row.className = "sfx-bar";
      const label = document.createElement("span");
      label.className = "sfx-label";
      label.textContent = cond;
      const fill = document.createElement("span");
      fill.className = "sfx-fill";
      fill.style.width = `${(20 * votes) / total}rem`;
      const value = document.createElement("span");
      value.className = "sfx-value";
      value.textContent = `${votes} votes (${Math.round((100 * votes) / total)} %)`;
      row.append(label, fill, value);
      box.appendChild(row);
    }
  }
  root.appendChild(box);
}

async function finish(cfg, state, queue) {
  message("Saving your answers…");
  await queue.drain();
  window.__stereofx.finished = true;
  if (cfg.completion_url) {
    const a = document.createElement("a");
    a.href = cfg.completion_url;
    a.rel = "noreferrer";
    a.textContent = "Return to the study platform";
    root.appendChild(a);
  }
  if (!cfg.show_results) {
    message("Thank you! Your answers are saved.");
    return;
  }
  const r = await retrying(() => api("GET", `/api/sessions/${state.session}/results`));
  if (r.status === 200) renderResults(r.data);
  else message("Thank you! Your answers are saved.");
  window.__stereofx.results = r.data;
}

async function main() {
  window.__stereofx = { finished: false };
  const c = await retrying(() => api("GET", "/api/study"), () => message("Connecting…"));
  const cfg = c.data;
  document.title = cfg.title;
  const who = token || prolificPid || "open";
  const sessionKey = `stereofx:${cfg.key}:${who}:session`;
  let session = store.get(sessionKey);
  let r;
  if (session) {
    r = await retrying(() => api("POST", "/api/sessions", { resume: session }), () => message("Connecting…"));
    if (r.status === 404) { store.del(sessionKey); session = null; }
  }
  if (!session) {
    const body = { viewing: viewingConditions() };
    window.__stereofx.viewing = body.viewing;
    if (token) body.token = token;
    if (prolificPid) body.prolific_pid = prolificPid;
    // One attempt id per browser and link, kept before the first try: if the server stores the
    // start but its reply is lost, the retry (or a reload) resumes that session instead of a 409.
    const attemptKey = `stereofx:${cfg.key}:${who}:attempt`;
    body.attempt = store.get(attemptKey) || newAttemptId();
    store.set(attemptKey, body.attempt);
    r = await retrying(() => api("POST", "/api/sessions", body), () => message("Connecting…"));
    if (r.status !== 201 && r.status !== 200) {
      message(r.status === 409 ? "You have already taken part in this study. Thank you!"
        : r.status === 403 && r.data && r.data.error ? r.data.error.charAt(0).toUpperCase() + r.data.error.slice(1)
          : `This study cannot start: ${(r.data && r.data.error) || r.status}`);
      window.__stereofx.refused = r.status;
      return;
    }
    session = r.data.session;
    store.set(sessionKey, session);
  }
  const state = r.data;
  const queue = new SaveQueue(`stereofx:${cfg.key}:${session}:queue`, session);
  window.__stereofx.queue = queue;
  window.__stereofx.state = state;
  const start = Math.max(state.next_index, queue.lastIndex() + 1);
  window.__stereofx.resumedAt = start;
  if (start >= state.n_trials) { await finish(cfg, state, queue); return; }
  queue.pump();

  // no going back: the browser's back button stays on this page
  history.pushState(null, "", window.location.href);
  window.addEventListener("popstate", () => history.pushState(null, "", window.location.href));
  window.addEventListener("beforeunload", (e) => { if (queue.items.length) { e.preventDefault(); e.returnValue = ""; } });

  root.replaceChildren();
  let declined = false;
  const jsPsych = initJsPsych({
    display_element: root,
    show_progress_bar: true,
    auto_update_progress_bar: false,
    message_progress_bar: "Progress",
    on_finish: () => { if (!declined) finish(cfg, state, queue); },
  });
  const timeline = [];
  if (start === 0 && cfg.consent) {
    timeline.push({
      type: htmlButtonResponse,
      stimulus: cfg.consent,
      choices: ["I agree", "I do not agree"],
      on_finish: (d) => {
        if (d.response !== 0) { declined = true; window.__stereofx.declined = true; }
        if (declined) {
          // the server counts this participation as returned, not as incomplete
          retrying(() => api("POST", `/api/sessions/${session}/return`, { reason: "declined-consent" }))
            .then((res) => { window.__stereofx.returned = res.status; });
          jsPsych.abortExperiment("You did not agree, so the study ends here. Thank you.");
        }
      },
    });
  }
  if (start === 0 && cfg.instructions && cfg.instructions.length) {
    timeline.push({ type: instructions, pages: cfg.instructions, show_clickable_nav: true, allow_backward: true });
  }
  const remaining = state.trials.slice(start);
  const batch = cfg.preload_batch || 4;
  const question = `<p class="sfx-question">${escapeHtml(cfg.question)}</p>`;
  let lastPart = start > 0 ? state.trials[start - 1].part : null;
  for (let b = 0; b < remaining.length; b += batch) {
    const group = remaining.slice(b, b + batch);
    const upcoming = remaining.slice(b + batch, b + 2 * batch);
    timeline.push({
      type: preload,
      images: group.flatMap((t) => [t.left, t.right]),
      show_progress_bar: false,
      continue_after_error: true,
      max_load_time: 60000,
      on_finish: () => upcoming.forEach((t) => { new Image().src = t.left; new Image().src = t.right; }),
    });
    for (const t of group) {
      if (t.part !== lastPart) {
        const k = cfg.parts.indexOf(t.part) + 1;
        timeline.push({
          type: htmlButtonResponse,
          stimulus: `<p class="sfx-message">Part ${k} of ${cfg.parts.length}</p>`,
          choices: ["Continue"],
        });
        lastPart = t.part;
      }
      timeline.push({
        type: htmlButtonResponse,
        stimulus: question,
        choices: [t.left, t.right],
        button_layout: "flex",
        button_html: (choice, i) =>
          `<button type="button" class="sfx-choice" data-side="${i === 0 ? "left" : "right"}">` +
          `<img src="${escapeHtml(choice)}" alt="photo ${i === 0 ? "A" : "B"}"></button>`,
        data: { sfx_index: t.index },
        on_start: () => {
          jsPsych.progressBar.progress = t.index / state.n_trials;
          window.__stereofx.current = t.index;
        },
        on_finish: (d) => {
          queue.push({ index: t.index, side: d.response === 0 ? "left" : "right", rt_ms: d.rt });
          jsPsych.progressBar.progress = Math.min(1, (t.index + 1) / state.n_trials);
        },
      });
    }
  }
  await jsPsych.run(timeline);
}

main().catch((e) => {
  message(`Something went wrong: ${e && e.message ? e.message : e}`);
});
