// The page: chat with preview and confirm, the scene, the skills, the e-stop. Every action is one
// request to the server, which asks the bus; what happens meanwhile arrives on the event socket.

import { connectEvents, getJSON, postJSON } from "./api.js";
import { drawPreview } from "./plot.js";
import { setupTeach } from "./teach.js";

const $ = (id) => document.getElementById(id);
const session = "web-" + Math.random().toString(36).slice(2, 10);
const state = { mode: null, objects: [], skills: [], pending: null, busy: false };
let events = null; // the event socket (connectEvents)
// timings the page measured itself (the browser tests read them)
window.skillweave = {
  estopClickedAt: null,
  estopShownAt: null,
  session,
  objects: () => state.objects,
  pending: () => state.pending,
};

// -- the conversation -----------------------------------------------------------------------
function line(text, kind) {
  const div = document.createElement("div");
  div.className = "msg " + kind;
  div.textContent = text;
  $("log").appendChild(div);
  $("log").scrollTop = $("log").scrollHeight;
  return div;
}

function speak(text) {
  if (!$("speak").checked || !("speechSynthesis" in window)) return;
  window.speechSynthesis.speak(new SpeechSynthesisUtterance(text));
}

function answer(reply) {
  for (const m of reply.messages || []) {
    line(m, reply.ok ? "robot" : "robot error");
    speak(m);
  }
  if (!(reply.messages || []).length && reply.error) line(reply.error, "error");
}

async function say(text, dryRun, plan) {
  state.busy = true;
  try {
    const body = { text, session, dry_run: dryRun };
    if (plan) body.plan = plan;
    return await postJSON("/api/say", body);
  } finally {
    state.busy = false;
  }
}

function showPreview(text, records) {
  const rec = records.find((r) => r.preview);
  state.pending = { text, records };
  $("preview-title").textContent = records.map((r) => `${r.skill} with ${(r.frames || []).join(", ")}`).join("; ");
  $("preview-note").textContent =
    `${rec.preview.position.length} points of ${rec.predicted_points} predicted, ` +
    `${(rec.preview.t[rec.preview.t.length - 1] - rec.preview.t[0]).toFixed(1)} s; blue: gripper open, grey: closed`;
  $("preview").hidden = false;
  drawPreview($("preview-canvas"), rec.preview, state.objects);
}

function hidePreview() {
  $("preview").hidden = true;
  state.pending = null;
}

async function submit(text) {
  line(text, "user");
  hidePreview();
  const auto = $("auto-run").checked;
  try {
    const reply = await say(text, !auto);
    answer(reply);
    const previews = (reply.executed || []).filter((r) => r.preview);
    if (!auto && previews.length) showPreview(text, previews);
  } catch (err) {
    line(err.message, "error");
  }
}

async function run() {
  if (!state.pending) return;
  const { text, records } = state.pending;
  // the plan shown: the agent executes exactly its trajectories (or says why it went stale)
  const plan = (records.find((r) => r.plan_id) || {}).plan_id;
  hidePreview();
  line("Run: " + text + (plan ? "" : " (this preview has no plan id: the agent plans it again)"), "event");
  try {
    const reply = await say(text, false, plan);
    window.skillweave.lastRun = reply;
    answer(reply);
  } catch (err) {
    line(err.message, "error");
  }
}

// -- the robot ------------------------------------------------------------------------------
function setMode(mode) {
  if (mode === state.mode) return;
  state.mode = mode;
  $("mode").textContent = mode || "unknown";
  $("mode").dataset.mode = mode || "unknown";
  $("release").hidden = mode !== "estop";
  if (mode === "estop" && window.skillweave.estopClickedAt !== null && window.skillweave.estopShownAt === null) {
    window.skillweave.estopShownAt = performance.now();
  }
}

// The e-stop goes on the open event socket (one hop to a thread that only sends robot/estop);
// over HTTP only when the socket is down, or when the socket has not answered within 1 s.
let estopWaiting = null;
async function estopHTTP() {
  try {
    await postJSON("/api/estop", { reason: "e-stop button on the web page" });
  } catch (err) {
    line("E-stop request failed: " + err.message + " (use the robot's own stop)", "error");
  }
}

function estop() {
  window.skillweave.estopClickedAt = performance.now();
  window.skillweave.estopShownAt = null;
  stopJog();
  if (events && events.send({ type: "estop" })) {
    window.skillweave.estopVia = "socket";
    clearTimeout(estopWaiting);
    estopWaiting = setTimeout(() => {
      estopWaiting = null;
      window.skillweave.estopVia = "http (no answer on the socket)";
      estopHTTP();
    }, 1000);
    return;
  }
  window.skillweave.estopVia = "http";
  estopHTTP();
}

function estopAnswered(f) {
  if (estopWaiting === null) return;
  clearTimeout(estopWaiting);
  estopWaiting = null;
  window.skillweave.estopServerMs = f.ms;
  if (!f.ok) {
    line("E-stop over the socket failed: " + f.error + "; trying HTTP", "error");
    estopHTTP();
  }
}

async function release() {
  try {
    await postJSON("/api/mode", { mode: "hold" });
    line("The robot released the e-stop and holds.", "event");
  } catch (err) {
    line("The robot did not release the e-stop: " + err.message, "error");
  }
}

// -- live events ----------------------------------------------------------------------------
function onFrame(f) {
  const p = f.payload || {};
  switch (f.type) {
    case "Hello":
      if (f.mode) setMode(f.mode);
      break;
    case "RobotState":
      setMode(p.mode);
      teachState(p);
      break;
    case "EStopSent":
      estopAnswered(f);
      break;
    case "GuideRefused":
      $("jog-status").textContent = "the robot refused the push: " + f.error;
      $("jog-status").dataset.refused = "1";
      break;
    case "GuideTaken":
      $("jog-status").textContent = `guiding (${f.pushes} pushes${f.limited ? ", cut to a person's limits" : ""})`;
      $("jog-status").dataset.refused = "";
      break;
    case "DemonstrationRecorded":
    case "EpisodeStopped":
      loadDemos();
      break;
    case "ToolCallMade": {
      const args = Object.entries(p.call.arguments || {}).map(([k, v]) => `${k}=${JSON.stringify(v)}`);
      line(`→ ${p.call.name}(${args.join(", ")})${p.valid ? "" : "  ✗ " + (p.error || "invalid")}`, "tool");
      break;
    }
    case "ExecutionStarted":
      line(`robot: started ${p.skill || "a motion"} (${p.duration.toFixed(1)} s)`, "event");
      break;
    case "ExecutionFinished":
      line(`robot: finished, tracking error rms ${p.rms_error_mm.toFixed(1)} mm`, "event");
      break;
    case "ExecutionAborted":
      line(`robot: aborted: ${p.reason}`, "error");
      break;
    case "ExecutionRejected":
      line(`robot: refused: ${(p.reasons || []).join("; ")}`, "error");
      break;
    case "EStopTriggered":
      line(`E-STOP by ${p.source}${p.reason ? ": " + p.reason : ""}`, "error");
      break;
    case "GroundTruthScene":
      if (f.verdict) {
        const v = f.verdict;
        const div = line(
          `Judged by physics (${v.task}): ${v.ok ? "success" : "not achieved"}: ${v.detail}`,
          v.ok ? "success" : "failure",
        );
        div.dataset.verdict = v.ok ? "success" : "failure";
        speak(v.ok ? "Success." : "That did not work.");
      }
      break;
    case "AgentMessage":
      if (p.session !== session && p.role === "robot") line(`[${p.session}] ${p.text}`, "event");
      break;
    case "StreamError":
      line(`not shown: ${f.error}`, "event");
      break;
    default:
      break;
  }
}

// -- the scene ------------------------------------------------------------------------------
async function loadScene() {
  const ul = $("objects");
  try {
    const scene = await getJSON("/api/scene");
    state.objects = scene.objects;
    ul.replaceChildren(
      ...scene.objects.map((o) => {
        const li = document.createElement("li");
        li.dataset.name = o.name;
        const p = o.pose.slice(0, 3).map((v) => v.toFixed(3)).join(", ");
        li.innerHTML = "";
        li.append(o.name + " ");
        const code = document.createElement("code");
        code.textContent = `${o.object_class} at (${p}) m, ${(o.confidence * 100).toFixed(0)}%`;
        li.append(code);
        return li;
      }),
    );
    if (!scene.objects.length) ul.innerHTML = '<li class="muted">perception sees no objects</li>';
  } catch (err) {
    ul.replaceChildren(Object.assign(document.createElement("li"), { className: "muted", textContent: err.message }));
  }
}

// -- skills ---------------------------------------------------------------------------------
function fieldsOf(skill) {
  return skill.schema.object_order || Object.keys(skill.schema.possible_fields || {}).map((f) => "self." + f);
}

async function loadSkills() {
  const box = $("skills");
  try {
    const reply = await getJSON("/api/skills");
    state.skills = reply.skills;
    box.replaceChildren(
      ...reply.skills.map((s) => {
        const d = document.createElement("details");
        d.dataset.name = s.name;
        const sum = document.createElement("summary");
        const combined = s.combined_from && s.combined_from.length ? `, from ${s.combined_from.join(" + ")}` : "";
        sum.textContent = `${s.name}: ${fieldsOf(s).join(", ")} (${s.n_frames} frames${combined})`;
        const pre = document.createElement("pre");
        pre.textContent = JSON.stringify(s.schema, null, 2);
        d.append(sum, pre);
        return d;
      }),
      ...reply.broken.map((b) =>
        Object.assign(document.createElement("p"), { className: "muted", textContent: `${b.name}: ${b.error}` }),
      ),
    );
    if (!reply.skills.length) box.innerHTML = '<p class="muted">the library is empty</p>';
    if (!$("sources").children.length) {
      addSource();
      addSource();
    } else {
      for (const sel of $("sources").querySelectorAll("select")) fillSelect(sel);
    }
  } catch (err) {
    box.replaceChildren(Object.assign(document.createElement("p"), { className: "muted", textContent: err.message }));
  }
}

function fillSelect(sel) {
  const keep = sel.value;
  sel.replaceChildren(
    ...state.skills.flatMap((s) =>
      fieldsOf(s).map((f) => {
        const opt = document.createElement("option");
        opt.value = JSON.stringify([s.name, f]);
        opt.textContent = `${s.name} · ${f}`;
        return opt;
      }),
    ),
  );
  if (keep) sel.value = keep;
}

function addSource() {
  const row = document.createElement("div");
  row.className = "row";
  const sel = document.createElement("select");
  fillSelect(sel);
  sel.addEventListener("change", () => ($("combine").disabled = true));
  row.append(sel);
  $("sources").append(row);
  $("combine").disabled = true;
}

function sources() {
  return [...$("sources").querySelectorAll("select")].filter((s) => s.value).map((s) => JSON.parse(s.value));
}

function showReport(report, error) {
  const box = $("compat-report");
  box.hidden = false;
  box.replaceChildren();
  if (error) box.append(Object.assign(document.createElement("p"), { textContent: error }));
  if (!report) return;
  const v = Object.assign(document.createElement("div"), { className: "verdict " + report.verdict, textContent: report.verdict });
  v.dataset.verdict = report.verdict;
  const ul = document.createElement("ul");
  for (const r of report.reasons || []) ul.append(Object.assign(document.createElement("li"), { textContent: r }));
  for (const p of report.pairs || [])
    ul.append(Object.assign(document.createElement("li"), { textContent: `${p.first} / ${p.second}: ${p.status} (${p.reason})` }));
  const figures = document.createElement("p");
  figures.textContent =
    `unowned ${(100 * report.unowned_fraction).toFixed(0)} %, conflicting ${(100 * report.conflict_fraction).toFixed(0)} % of the motion` +
    (report.gripper_note ? `; ${report.gripper_note}` : "");
  box.append(v, ul, figures);
}

async function checkCompat() {
  $("combine").disabled = true;
  try {
    const reply = await postJSON("/api/skills/check-compat", { sources: sources() });
    showReport(reply.report);
    $("combine").disabled = reply.report.verdict === "incompatible";
  } catch (err) {
    showReport(err.body && err.body.report, err.message);
  }
}

async function combine() {
  $("combine").disabled = true;
  try {
    const reply = await postJSON("/api/skills/combine", { sources: sources(), name: $("combine-name").value });
    showReport(reply.report, `Created ${reply.name}${reply.manipulated ? " (covariance manipulation applied)" : ""}.`);
    await loadSkills();
  } catch (err) {
    showReport(err.body && err.body.report, err.message);
  }
}

// -- recordings and health ------------------------------------------------------------------
async function loadEpisodes() {
  const ul = $("episodes");
  try {
    const reply = await getJSON("/api/episodes");
    const items = reply.episodes.slice(-20).reverse();
    ul.replaceChildren(
      ...items.map((e) =>
        Object.assign(document.createElement("li"), {
          textContent: `${e.kind}${e.task ? " " + e.task : ""}: ${e.episode_id.slice(0, 8)} (${e.messages} messages${e.complete ? "" : ", incomplete"})`,
        }),
      ),
    );
    if (!items.length) ul.innerHTML = '<li class="muted">no recordings yet</li>';
  } catch (err) {
    ul.replaceChildren(Object.assign(document.createElement("li"), { className: "muted", textContent: err.message }));
  }
}

async function loadHealth() {
  try {
    const reply = await getJSON("/api/health");
    $("health").replaceChildren(
      ...Object.entries(reply.services).map(([name, h]) =>
        Object.assign(document.createElement("span"), {
          className: h.ready && h.healthy ? "ok" : "down",
          textContent: name,
          title: h.error || (h.healthy ? "ready" : "not ready"),
        }),
      ),
    );
  } catch (err) {
    $("health").textContent = err.message;
  }
}

// -- teaching (teach.js: the jog pad, the gamepad, the demonstration verbs) ------------------
let teach = null;
function wireTeach() {
  teach = setupTeach({ send: (obj) => events && events.send(obj), line, getJSON, postJSON, loadSkills });
}
const stopJog = () => teach && teach.stopJog();
const teachState = (p) => teach && teach.robotState(p);
const loadDemos = () => teach && teach.loadDemos();
const loadTasks = () => teach && teach.loadTasks();

// -- wiring ---------------------------------------------------------------------------------
async function start() {
  $("estop").addEventListener("click", estop);
  document.addEventListener("keydown", (ev) => {
    if (ev.key === "Escape") {
      ev.preventDefault();
      estop();
    }
  });
  $("release").addEventListener("click", release);
  $("say-form").addEventListener("submit", (ev) => {
    ev.preventDefault();
    const text = $("say-text").value.trim();
    if (!text) return;
    $("say-text").value = "";
    submit(text);
  });
  $("run").addEventListener("click", run);
  $("cancel").addEventListener("click", () => {
    hidePreview();
    line("Cancelled: nothing moved.", "event");
  });
  $("scene-refresh").addEventListener("click", loadScene);
  $("skills-refresh").addEventListener("click", loadSkills);
  $("episodes-refresh").addEventListener("click", loadEpisodes);
  $("add-source").addEventListener("click", addSource);
  $("check-compat").addEventListener("click", checkCompat);
  $("combine").addEventListener("click", combine);
  events = connectEvents(onFrame, (up) => {
    $("mode").classList.toggle("stale", !up);
    if (!up) stopJog(); // no socket, no pushes: the robot lets go by itself within its lease
  });
  wireTeach();
  try {
    const conf = await getJSON("/api/config");
    $("robot-id").textContent = conf.robot_id;
    if (conf.mode) setMode(conf.mode);
  } catch (err) {
    line(err.message, "error");
  }
  await Promise.all([loadScene(), loadSkills(), loadEpisodes(), loadHealth(), loadTasks()]);
  setInterval(loadHealth, 5000);
  document.body.dataset.ready = "1";
}

start();
