// The teach panel: a jog pad (buttons, keys, a gamepad) streaming robot/guide twists on the event
// socket, the demonstration verbs of robot/teach, the count of a task's demonstrations, and Train.
//
// The dead-man rule: pushes go out every 50 ms only while an input is held; on release or the
// page losing focus, zero twists for 0.25 s (the hand at rest: the arm stops) and then nothing;
// the robot lets go by itself 0.1 s after the last push (services/robot/guiding.py), and at once
// when the socket drops (nothing more can reach it).

const $ = (id) => document.getElementById(id);
const PERIOD_MS = 50;
const BRAKE_MS = 250;
// key -> [axis, sign]; axes 0-2: x, y, z (m/s), 5: yaw about z (rad/s); base frame
const KEYS = {
  w: [0, 1], s: [0, -1], a: [1, 1], d: [1, -1], r: [2, 1], f: [2, -1], q: [5, 1], e: [5, -1],
  ArrowUp: [0, 1], ArrowDown: [0, -1], ArrowLeft: [1, 1], ArrowRight: [1, -1], PageUp: [2, 1], PageDown: [2, -1],
};
const DEADZONE = 0.15;

export function setupTeach({ send, line, getJSON, postJSON, loadSkills }) {
  const held = new Map(); // input id -> [axis, sign]
  let pad = [0, 0, 0, 0, 0, 0]; // the gamepad's twist (already scaled)
  let timer = null;
  let gripperClosed = false;
  const stats = { pushes: 0, lastPushAt: null, releasedAt: null, zeroSent: 0 };
  window.skillweave.jog = stats;

  const speed = () => parseFloat($("jog-speed").value);
  function twist() {
    const v = [0, 0, 0, 0, 0, 0];
    for (const [axis, sign] of held.values()) v[axis] += sign * (axis < 3 ? speed() : 0.5);
    for (let i = 0; i < 6; i++) v[i] += pad[i];
    return v;
  }
  const active = () => held.size > 0 || pad.some((x) => x !== 0);

  function tick() {
    if (!active()) return stop();
    if (send({ type: "guide", twist: twist() })) {
      stats.pushes += 1;
      stats.lastPushAt = performance.now();
    }
  }
  function begin() {
    if (timer !== null) return;
    tick();
    timer = setInterval(tick, PERIOD_MS);
  }
  // released: the hand at rest (zero twists) for BRAKE_MS, which stops the floating arm, then
  // nothing: the robot lets go 0.1 s after the last (a floating arm let go while moving coasts on)
  let brake = null;
  function stop() {
    if (timer === null) return;
    clearInterval(timer);
    timer = null;
    stats.releasedAt = performance.now();
    clearInterval(brake);
    const until = performance.now() + BRAKE_MS;
    const rest = () => {
      if (active() || performance.now() > until) return clearInterval(brake);
      if (send({ type: "guide", twist: [0, 0, 0, 0, 0, 0] })) stats.zeroSent += 1;
      stats.lastPushAt = performance.now();
    };
    rest();
    brake = setInterval(rest, PERIOD_MS);
  }
  function stopJog() {
    held.clear();
    pad = [0, 0, 0, 0, 0, 0];
    for (const b of document.querySelectorAll("#jog button.held")) b.classList.remove("held");
    stop();
  }

  // buttons: held while the pointer is down on them
  for (const b of document.querySelectorAll("#jog button[data-axis]")) {
    const id = "btn:" + b.dataset.axis + b.dataset.sign;
    const axis = parseInt(b.dataset.axis, 10);
    const sign = parseFloat(b.dataset.sign);
    b.addEventListener("pointerdown", (ev) => {
      ev.preventDefault();
      b.setPointerCapture(ev.pointerId);
      held.set(id, [axis, sign]);
      b.classList.add("held");
      begin();
    });
    for (const kind of ["pointerup", "pointercancel", "lostpointercapture"])
      b.addEventListener(kind, () => {
        held.delete(id);
        b.classList.remove("held");
        if (!active()) stop();
      });
  }
  const typing = (el) => el && (el.tagName === "INPUT" || el.tagName === "TEXTAREA" || el.tagName === "SELECT");
  document.addEventListener("keydown", (ev) => {
    if (typing(ev.target) || ev.ctrlKey || ev.metaKey || ev.altKey) return;
    const k = ev.key.length === 1 ? ev.key.toLowerCase() : ev.key;
    if (k === "g" && !ev.repeat) {
      gripper(!gripperClosed);
      return;
    }
    if (!(k in KEYS)) return;
    ev.preventDefault();
    held.set("key:" + k, KEYS[k]);
    begin();
  });
  document.addEventListener("keyup", (ev) => {
    const k = ev.key.length === 1 ? ev.key.toLowerCase() : ev.key;
    if (!held.delete("key:" + k)) return;
    if (!active()) stop();
  });
  window.addEventListener("blur", stopJog);
  document.addEventListener("visibilitychange", () => document.hidden && stopJog());

  // the gamepad (browser Gamepad API): left stick x/y, right stick vertical z, horizontal yaw;
  // A closes the gripper, B opens it
  let padPoll = null;
  let padButtons = [];
  function readPad() {
    const gp = [...(navigator.getGamepads ? navigator.getGamepads() : [])].find((g) => g && g.connected);
    if (!gp) {
      pad = [0, 0, 0, 0, 0, 0];
      return;
    }
    const ax = (i) => (Math.abs(gp.axes[i] || 0) < DEADZONE ? 0 : gp.axes[i]);
    const s = speed();
    pad = [-ax(1) * s, -ax(0) * s, -ax(3) * s, 0, 0, -ax(2) * 0.5];
    const pressed = gp.buttons.map((b) => b.pressed);
    if (pressed[0] && !padButtons[0]) gripper(true);
    if (pressed[1] && !padButtons[1]) gripper(false);
    padButtons = pressed;
    if (active()) begin();
  }
  window.addEventListener("gamepadconnected", (ev) => {
    $("jog-pad-status").textContent = `gamepad: ${ev.gamepad.id}`;
    if (padPoll === null) padPoll = setInterval(readPad, PERIOD_MS);
  });
  window.addEventListener("gamepaddisconnected", () => {
    $("jog-pad-status").textContent = "no gamepad";
    pad = [0, 0, 0, 0, 0, 0];
  });

  // the demonstration verbs
  const task = () => $("teach-task").value;
  async function verb(v) {
    try {
      await postJSON("/api/teach", { verb: v, task: task() });
      $("teach-status").textContent = `${v}: done`;
      if (v === "stop" || v === "cancel") setTimeout(loadDemos, 800);
    } catch (err) {
      $("teach-status").textContent = `${v}: ${err.message}`;
    }
  }
  async function gripper(close) {
    gripperClosed = close;
    await verb(close ? "gripper_close" : "gripper_open");
  }
  for (const v of ["start", "pause", "resume", "stop", "cancel"]) $("teach-" + v).addEventListener("click", () => verb(v));
  $("grip-open").addEventListener("click", () => gripper(false));
  $("grip-close").addEventListener("click", () => gripper(true));
  $("teach-float").addEventListener("click", async () => {
    try {
      await postJSON("/api/mode", { mode: "zero_gravity" });
    } catch (err) {
      $("teach-status").textContent = err.message;
    }
  });

  async function loadTasks() {
    try {
      const reply = await getJSON("/api/tasks");
      const sel = $("teach-task");
      const keep = sel.value;
      sel.replaceChildren(
        ...reply.tasks.map((t) => Object.assign(document.createElement("option"), { value: t.name, textContent: `${t.name} (${t.skill})` })),
      );
      if (keep) sel.value = keep;
      await loadDemos();
    } catch (err) {
      $("teach-status").textContent = err.message;
    }
  }
  async function loadDemos() {
    if (!task()) return;
    try {
      const reply = await getJSON("/api/demonstrations?task=" + encodeURIComponent(task()));
      $("demo-count").textContent = String(reply.count);
      $("demo-count").dataset.count = String(reply.count);
    } catch (err) {
      $("demo-count").textContent = "?";
    }
  }
  $("teach-task").addEventListener("change", loadDemos);
  $("train").addEventListener("click", async () => {
    $("train").disabled = true;
    $("train-result").textContent = "training…";
    try {
      const reply = await postJSON("/api/train", { task: task(), overwrite: $("train-overwrite").checked });
      $("train-result").textContent = `trained ${reply.skill} from ${reply.demonstrations} demonstrations`;
      $("train-result").dataset.skill = reply.skill;
      line(`Trained ${reply.skill} from ${reply.demonstrations} demonstrations of ${task()}.`, "event");
      await loadSkills();
    } catch (err) {
      $("train-result").textContent = "not trained: " + err.message;
    } finally {
      $("train").disabled = false;
    }
  });

  function robotState(p) {
    const pos = (p.ee_pose || []).slice(0, 3).map((v) => (v * 1000).toFixed(0)).join(", ");
    $("jog-pose").textContent = `hand at (${pos}) mm, gripper ${(p.gripper * 100).toFixed(0)} % open, ${p.mode}`;
  }

  return { stopJog, robotState, loadDemos, loadTasks };
}
