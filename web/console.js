// The pilot's console: composes an end-effector twist from keyboard, on-screen sticks, hold buttons
// and a gamepad, streams it over /api/teleop/ws, and shows the state from /api/state/ws in the HUD.
// Plain JS, no build step, nothing fetched from outside this server.
"use strict";
(() => {
  const $ = (id) => document.getElementById(id);
  const SEND_HZ = 40; // steady stream while active: well above what the 300 ms deadman needs
  const FINE = 0.25; // Shift
  const LEASE_POLL_MS = 2000; // how often the lease is looked at (expiry, takeover)
  // per tab: a reload gets its own lease back; another tab is another pilot
  const store = {
    get: (k) => { try { return sessionStorage.getItem(k); } catch (_) { return null; } },
    set: (k, v) => { try { if (v) sessionStorage.setItem(k, v); else sessionStorage.removeItem(k); } catch (_) { /* private mode */ } },
  };
  const DEG = 180 / Math.PI;

  // -- state of the console ------------------------------------------------------------------
  const ui = {
    token: null, teleop: null, seq: 0, sentZero: true, estop: false, diverged: false,
    maxSpeed: 0.2, maxRate: 0.5, psiI: 10, psiS: 50, jointMargin: 0.1,
    keys: new Set(), fine: false,
    sticks: { lin: [0, 0], ang: [0, 0] }, // normalised [-1, 1], screen right / up
    holds: [0, 0, 0, 0, 0, 0],
    pad: [0, 0, 0, 0, 0, 0],
    pending: new Map(), // seq -> send time, for the latency shown in the HUD
    latency: null,
  };

  function say(text, cls) {
    const m = $("message");
    m.textContent = text || "";
    m.className = "message " + (cls || "");
  }

  // credentials travel as "Authorization: Bearer": the lease token, or the API key where asked for
  async function api(method, path, body, credential) {
    const headers = body ? { "Content-Type": "application/json" } : {};
    const cred = credential === undefined ? ui.token : credential;
    if (cred) headers.Authorization = "Bearer " + cred;
    const r = await fetch(path, {
      method, headers, body: body ? JSON.stringify(body) : undefined, keepalive: method === "POST",
    });
    let data = null;
    try { data = await r.json(); } catch (_) { /* empty body */ }
    if (!r.ok) {
      const d = data && data.detail;
      const text = Array.isArray(d) ? d.map((e) => e.msg).join("; ") : d || r.statusText;
      throw Object.assign(new Error(text), { status: r.status });
    }
    return data;
  }

  // -- keyboard --------------------------------------------------------------------------------
  // key -> [axis, sign]; axes [vx, vy, vz, wx, wy, wz] in the selected frame
  const KEYMAP = {
    KeyW: [0, 1], KeyS: [0, -1], KeyA: [1, 1], KeyD: [1, -1], KeyR: [2, 1], KeyF: [2, -1],
    KeyQ: [5, 1], KeyE: [5, -1], ArrowUp: [4, 1], ArrowDown: [4, -1], ArrowLeft: [3, -1], ArrowRight: [3, 1],
  };
  const typing = () => {
    const a = document.activeElement;
    return a && (a.tagName === "INPUT" && a.type !== "checkbox" || a.tagName === "TEXTAREA" || a.isContentEditable);
  };
  document.addEventListener("keydown", (ev) => {
    ui.fine = ev.shiftKey;
    if (typing()) return;
    if (ev.code === "Space") { ev.preventDefault(); if (!ev.repeat) setEstop(true); return; }
    if (KEYMAP[ev.code]) { ev.preventDefault(); ui.keys.add(ev.code); tick(); }
  });
  document.addEventListener("keyup", (ev) => {
    ui.fine = ev.shiftKey;
    if (ui.keys.delete(ev.code)) tick(); // zero goes out at once, not at the next period
  });
  // a key held while the window loses focus never gets its keyup: drop everything held
  window.addEventListener("blur", () => { ui.keys.clear(); releaseHolds(); tick(); });
  document.addEventListener("visibilitychange", () => { if (document.hidden) { ui.keys.clear(); tick(); } });

  // -- on-screen joysticks (pointer events cover mouse, pen and touch) ---------------------------
  for (const el of document.querySelectorAll(".stick")) {
    const knob = el.querySelector(".knob");
    const kind = el.dataset.kind;
    let pid = null;
    const place = (x, y) => {
      const r = el.clientWidth / 2;
      knob.style.transform = `translate(${x * r}px, ${-y * r}px)`;
      ui.sticks[kind] = [x, y];
    };
    const move = (ev) => {
      const b = el.getBoundingClientRect(), r = b.width / 2;
      let x = (ev.clientX - b.left - r) / r, y = -(ev.clientY - b.top - r) / r;
      const n = Math.hypot(x, y);
      if (n > 1) { x /= n; y /= n; }
      place(x, y);
      tick();
    };
    el.addEventListener("pointerdown", (ev) => { pid = ev.pointerId; el.setPointerCapture(pid); move(ev); });
    el.addEventListener("pointermove", (ev) => { if (ev.pointerId === pid) move(ev); });
    const up = (ev) => {
      if (ev.pointerId !== pid) return;
      pid = null;
      if ($("mode").value === "deadman") { place(0, 0); tick(); } // spring back to centre
    };
    el.addEventListener("pointerup", up);
    el.addEventListener("pointercancel", up);
    el.recentre = () => place(0, 0);
  }
  // hold buttons: up/down, roll
  function releaseHolds() { ui.holds = [0, 0, 0, 0, 0, 0]; }
  for (const b of document.querySelectorAll(".hold")) {
    const axis = +b.dataset.axis, sign = +b.dataset.sign;
    b.addEventListener("pointerdown", (ev) => { b.setPointerCapture(ev.pointerId); ui.holds[axis] = sign; tick(); });
    for (const t of ["pointerup", "pointercancel"]) b.addEventListener(t, () => { ui.holds[axis] = 0; tick(); });
  }
  function zeroAll() {
    ui.keys.clear(); releaseHolds();
    for (const el of document.querySelectorAll(".stick")) el.recentre();
    tick();
  }
  $("stop").addEventListener("click", zeroAll);
  $("mode").addEventListener("change", () => { if ($("mode").value === "deadman") zeroAll(); });

  // -- gamepad: an adapter whose source tests (or other devices) can replace ----------------------
  const defaultSource = () =>
    (navigator.getGamepads ? Array.from(navigator.getGamepads()).find((g) => g) : null) || null;
  const gamepad = {
    source: defaultSource, // () -> a Gamepad-like {id, connected, axes[], buttons[]} or null
    inject(pad) { this.source = typeof pad === "function" ? pad : () => pad; },
    reset() { this.source = defaultSource; },
    read() { try { return this.source(); } catch (_) { return null; } },
    prevButtons: [],
  };
  window.uvmsGamepad = gamepad;

  function shape(v) { // deadband, then expo: fine control near centre, full range at the stop
    const db = Math.min(0.9, Math.max(0, +$("deadband").value || 0));
    const expo = Math.min(1, Math.max(0, +$("expo").value || 0));
    const a = Math.abs(v);
    if (a <= db) return 0;
    const x = (a - db) / (1 - db);
    return Math.sign(v) * ((1 - expo) * x + expo * x * x * x);
  }
  function pollGamepad() {
    const g = gamepad.read();
    const pill = $("pad");
    if (!g || g.connected === false) {
      pill.textContent = "gamepad: none"; pill.className = "pill";
      ui.pad = [0, 0, 0, 0, 0, 0]; return;
    }
    pill.textContent = "gamepad: " + String(g.id || "connected").slice(0, 24); pill.className = "pill ok";
    const ax = (i) => shape((g.axes && g.axes[i]) || 0);
    const btn = (i) => { const b = g.buttons && g.buttons[i]; return b ? (typeof b === "object" ? +b.value || (b.pressed ? 1 : 0) : +b) : 0; };
    // standard mapping: stick y is +down; triggers 6/7 are analogue; D-pad 12-15
    const arm = $("armmode").checked;
    ui.pad = [-ax(1), -ax(0), arm ? btn(5) - btn(4) : -ax(3), btn(7) - btn(6), arm ? -ax(3) : 0, -ax(2)];
    // D-pad up/down steps the gain, on the press only
    const gains = $("gain");
    for (const [i, step] of [[12, 1], [13, -1]]) {
      const on = btn(i) > 0.5;
      if (on && !gamepad.prevButtons[i]) {
        gains.selectedIndex = Math.max(0, Math.min(gains.options.length - 1, gains.selectedIndex + step));
      }
      gamepad.prevButtons[i] = on;
    }
  }

  // -- composing and sending the twist ---------------------------------------------------------
  function composite() {
    const v = [0, 0, 0, 0, 0, 0];
    for (const k of ui.keys) { const [a, s] = KEYMAP[k]; v[a] += s; }
    const [lx, ly] = ui.sticks.lin, [ax, ay] = ui.sticks.ang;
    v[0] += ly; v[1] -= lx; v[5] -= ax; v[4] -= ay;
    for (let i = 0; i < 6; i++) v[i] = Math.max(-1, Math.min(1, v[i] + ui.holds[i] + ui.pad[i]));
    return v;
  }
  function twist() {
    const g = +$("gain").value * (ui.fine ? FINE : 1);
    return composite().map((x, i) => x * g * (i < 3 ? ui.maxSpeed : ui.maxRate));
  }
  function send(tw) {
    const ws = ui.teleop;
    if (!ws || ws.readyState !== WebSocket.OPEN) return false;
    ui.seq += 1;
    ui.pending.set(ui.seq, performance.now());
    if (ui.pending.size > 200) ui.pending.delete(ui.pending.keys().next().value);
    ws.send(JSON.stringify({ twist: tw, frame: $("frame").value, seq: ui.seq }));
    return true;
  }
  // Called by the timer and by every input event: an active command is re-sent each period
  // (the server zeroes it after the deadman time otherwise); going idle sends one zero at once.
  function tick(fromTimer) {
    const tw = twist();
    const active = tw.some((x) => x !== 0);
    // while streaming, input events leave the sending to the timer: the rate stays steady however
    // fast the pointer moves; starting and stopping go out at once
    if (active && !fromTimer && !ui.sentZero) return;
    if (active && !ui.token) { say("Not holding control: press Claim control to drive.", "warn-text"); return; }
    if (active && ui.estop) { say("E-stop engaged: commands are ignored until it is released.", "bad-text"); return; }
    if (active && ui.diverged) say("The simulation diverged: commands have no effect until it is reset.", "bad-text");
    if (active) { if (send(tw)) ui.sentZero = false; }
    else if (!ui.sentZero) { if (send([0, 0, 0, 0, 0, 0]) || !ui.teleop) ui.sentZero = true; }
  }
  setInterval(() => { pollGamepad(); tick(true); }, 1000 / SEND_HZ);

  // -- control lease ---------------------------------------------------------------------------
  function setLease(text, cls) { $("lease").textContent = "control: " + text; $("lease").className = "pill " + cls; }
  $("claim").addEventListener("click", () => claim(false));
  $("release").addEventListener("click", release);
  async function claim(force) {
    try {
      const r = await api("POST", "/api/teleop/claim", { pilot: "web console", force }, store.get("uvms-api-key"));
      holdLease(r.token);
      say(r.took_over_from ? `Took control over from ${r.took_over_from}.` : "You hold control.");
    } catch (e) {
      if (e.status === 409) {
        if (confirm("Someone else holds control. Take it over? (needs the server's API key)")) return claim(true);
        say("Control is held by another pilot: it frees itself once idle, or take it over with the API key.", "warn-text");
      } else if (e.status === 401 || e.status === 403) {
        const key = window.prompt("This needs the server's API key (uvms serve --api-key):");
        if (key) { store.set("uvms-api-key", key.trim()); return claim(force); }
        say("Claim refused: " + e.message, "bad-text");
      } else say("Claim refused: " + e.message, "bad-text");
    }
  }
  function holdLease(token) {
    ui.token = token;
    store.set("uvms-lease-token", token);
    openTeleop();
    setLease("you", "ok");
    $("claim").disabled = true; $("release").disabled = false;
  }
  async function release() {
    zeroAll();
    const token = ui.token;
    dropLease();
    if (ui.teleop) ui.teleop.close(); // the server zeroes the command when the socket closes
    ui.teleop = null;
    try { await api("POST", "/api/teleop/release", null, token); say("Control released."); }
    catch (e) { say("Release: " + e.message, "warn-text"); }
  }
  function dropLease() {
    ui.token = null; ui.sentZero = true;
    store.set("uvms-lease-token", null);
    $("claim").disabled = false; $("release").disabled = true;
    setLease("free", "");
    $("teleop-link").textContent = "teleop: off"; $("teleop-link").className = "pill";
  }
  function openTeleop() {
    const token = ui.token;
    const ws = new WebSocket(`${location.origin.replace(/^http/, "ws")}/api/teleop/ws?token=${encodeURIComponent(token)}`);
    ui.teleop = ws;
    const pill = $("teleop-link");
    pill.textContent = "teleop: connecting"; pill.className = "pill warn";
    ws.onopen = () => { pill.textContent = "teleop: open"; pill.className = "pill ok"; };
    ws.onmessage = (ev) => {
      const m = JSON.parse(ev.data);
      if (m.type === "ack") {
        const t0 = ui.pending.get(m.seq);
        if (t0 !== undefined) { ui.latency = performance.now() - t0; ui.pending.delete(m.seq); }
        ui.maxSpeed = m.max_ee_speed; ui.maxRate = m.max_ee_rate;
        if (m.estop && m.twist.some((x) => x !== 0)) say("E-stop engaged: command ignored.", "bad-text");
        else if (m.clipped) say("Command clipped to the speed limits.", "warn-text");
      } else if (m.type === "error") {
        say("Command refused: " + m.detail.map((d) => d.msg).join("; "), "bad-text");
      } else if (m.type === "revoked") {
        say("Control taken over: " + m.reason, "bad-text");
      }
    };
    ws.onclose = (ev) => {
      if (ui.teleop !== ws) return; // closed on purpose (release)
      ui.teleop = null;
      if (ev.code === 4409 || ev.code === 4403 || ev.code === 4401) {
        dropLease(); zeroAll();
        say(ev.code === 4409 ? "Control taken over by another pilot." : "Control lost: " + (ev.reason || "lease lost"), "bad-text");
      } else if (ui.token) { // a network blip: reconnect with the same lease
        pill.textContent = "teleop: reconnecting"; pill.className = "pill bad";
        setTimeout(() => { if (ui.token && !ui.teleop) openTeleop(); }, 500);
      }
    };
  }
  // No release on pagehide: a reload must keep the lease (the token is in sessionStorage). A closed
  // tab's socket closes, which zeroes the command at once; the idle lease then expires by itself.

  // The lease, looked at every LEASE_POLL_MS: who holds it, when an idle one frees itself, and
  // whether ours ended (expired, taken over) while this console was not told over its socket.
  async function pollLease() {
    let l;
    try { l = await api("GET", "/api/teleop/lease"); } catch (_) { return; }
    if (ui.token && l.yours === false) {
      dropLease(); zeroAll();
      if (ui.teleop) { const ws = ui.teleop; ui.teleop = null; ws.close(); }
      say("Control lost: " + (l.revoked || "another pilot holds it") + ".", "bad-text");
    }
    if (ui.token) return;
    if (!l.held) { setLease("free", ""); return; }
    const expiry = l.expires_in === null ? "" : `, free in ${Math.ceil(l.expires_in)} s`;
    setLease(`${l.pilot} (other${expiry})`, "warn");
  }
  setInterval(pollLease, LEASE_POLL_MS);

  // -- e-stop ----------------------------------------------------------------------------------
  $("estop").addEventListener("click", () => setEstop(!ui.estop));
  async function setEstop(engaged) {
    if (engaged) zeroAll();
    try { showEstop((await api("POST", "/api/teleop/estop", { engaged })).engaged); }
    catch (e) {
      if (!engaged && (e.status === 401 || e.status === 403)) say("Only the pilot may release the e-stop: claim control first.", "bad-text");
      else say("E-stop request failed: " + e.message, "bad-text");
    }
  }
  function showEstop(on) {
    ui.estop = on;
    const b = $("estop");
    b.classList.toggle("engaged", on);
    b.textContent = on ? "E-STOP ENGAGED: click to release" : "E-STOP (Space)";
  }

  // -- HUD from /api/state/ws ------------------------------------------------------------------
  const fmt = (x, d = 2) => (Number.isFinite(x) ? x.toFixed(d) : "–");
  const vec = (v, d = 2) => "[" + v.map((x) => fmt(x, d)).join(", ") + "]";
  function euler([w, x, y, z]) { // ZYX: roll, pitch, yaw of F_b in F_0
    return [
      Math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y)),
      Math.asin(Math.max(-1, Math.min(1, 2 * (w * y - z * x)))),
      Math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)),
    ];
  }
  const joints = $("h-joints"), taus = $("h-tau");
  for (let i = 0; i < 6; i++) joints.insertAdjacentHTML("beforeend", `<span>q${i + 1}</span><div class="bar"><div id="h-j${i}"></div><span id="h-jt${i}"></span></div>`);
  for (let i = 0; i < 12; i++) taus.insertAdjacentHTML("beforeend", `<span id="h-t${i}" title="tau ${i + 1}"></span>`);
  function render(s) {
    const [roll, pitch, yaw] = euler(s.xi.slice(3, 7));
    $("h-depth").textContent = fmt(-s.xi[2]) + " m";
    $("h-heading").textContent = fmt(((yaw * DEG) + 360) % 360, 1) + "°";
    $("h-roll").textContent = fmt(roll * DEG, 1) + "°";
    $("h-pitch").textContent = fmt(pitch * DEG, 1) + "°";
    $("h-speed").textContent = fmt(Math.hypot(...s.zeta.slice(0, 3))) + " m/s";
    $("h-t").textContent = fmt(s.t, 1) + " s";
    $("h-ws").textContent = s.inside_ws ? (s.in_wi ? "inside W_i" : "inside") : "OUTSIDE";
    $("h-ws").className = s.inside_ws ? "" : "bad-text";
    $("h-wsd").textContent = fmt(s.ws_signed_distance, 3) + " m";
    $("h-lin").textContent = s.linear_mode; $("h-lin").title = s.linear_reason;
    $("h-ang").textContent = s.angular_mode; $("h-ang").title = s.angular_reason;
    const psi = Math.abs(s.psi_be * DEG);
    $("h-psi").textContent = `${fmt(psi, 1)}° (W_i ${ui.psiI}°, W_s ${ui.psiS}°)`;
    const pb = $("h-psi-bar");
    pb.style.width = Math.max(0, Math.min(100, (100 * psi) / ui.psiS)) + "%";
    pb.style.background = psi > ui.psiS ? "#e74c3c" : psi > ui.psiI ? "#f39c12" : "#2ecc71";
    for (let i = 0; i < 6; i++) {
      const m = s.joint_limit_margin[i], bar = $("h-j" + i);
      bar.style.width = Math.max(0, Math.min(100, (100 * m) / Math.PI)) + "%";
      bar.style.background = m < ui.jointMargin ? "#e74c3c" : m < 3 * ui.jointMargin ? "#f39c12" : "#2ecc71";
      $("h-jt" + i).textContent = fmt(m * DEG, 0) + "°";
    }
    for (let i = 0; i < 12; i++) $("h-t" + i).className = s.tau_saturated[i] ? "sat" : "";
    const L = s.loop;
    $("h-rate").textContent = `${fmt(L.rate, 0)}${L.target_rate ? "/" + fmt(L.target_rate, 0) : ""} Hz`;
    $("h-lat").textContent = ui.latency === null ? "–" : fmt(ui.latency, 0) + " ms";
    $("h-current").textContent = vec(s.current) + " m/s";
    $("h-cmd").textContent = vec(s.command) + (s.command_clipped ? " clipped" : "");
    if (s.estop !== ui.estop) showEstop(s.estop);
    ui.diverged = s.diverged;
    const st = $("h-status");
    st.textContent = s.diverged ? "DIVERGED: " + s.reason : s.estop ? "E-STOP engaged" : s.paused ? "paused" : "";
    st.className = "message " + (s.diverged || s.estop ? "bad-text" : "");
  }
  let stateWs = null, backoff = 250;
  function openState() {
    const ws = new WebSocket(`${location.origin.replace(/^http/, "ws")}/api/state/ws?rate=30`);
    stateWs = ws;
    const pill = $("link");
    ws.onopen = () => { pill.textContent = "state: live"; pill.className = "pill ok"; backoff = 250; };
    ws.onmessage = (ev) => { window.uvmsLastState = JSON.parse(ev.data); render(window.uvmsLastState); };
    ws.onclose = () => { // reconnect by itself, backing off to 5 s while the server is away
      pill.textContent = "state: reconnecting"; pill.className = "pill bad";
      setTimeout(openState, backoff); backoff = Math.min(5000, backoff * 2);
    };
    ws.onerror = () => {}; // onclose follows and reconnects
  }

  // -- start-up --------------------------------------------------------------------------------
  async function start() {
    openState();
    try {
      const h = await api("GET", "/api/health");
      // ?scene=0 leaves the 3D scene out: software WebGL is heavy on a weak laptop (or in CI)
      const wanted = new URLSearchParams(location.search).get("scene") !== "0";
      if (h.viser_port && wanted) $("scene").src = `${location.protocol}//${location.hostname}:${h.viser_port}/`;
      else $("scene-off").classList.remove("hidden");
    } catch (_) { $("scene-off").classList.remove("hidden"); }
    try {
      const c = await api("GET", "/api/control/settings");
      ui.maxSpeed = c.kinematic.max_ee_speed; ui.maxRate = c.kinematic.max_ee_rate;
      ui.psiI = c.vehicle_events.psi_i_deg; ui.psiS = c.vehicle_events.psi_s_deg;
      ui.jointMargin = c.kinematic.joint_margin;
    } catch (_) { /* keep the defaults */ }
    const saved = store.get("uvms-lease-token");
    if (saved) { // a reload: take our own lease back if it is still ours
      try {
        const l = await api("GET", "/api/teleop/lease", null, saved);
        if (l.yours) { holdLease(saved); say("You hold control (resumed after the reload)."); }
        else { store.set("uvms-lease-token", null); say("Your control ended: " + (l.revoked || "the lease is gone") + ".", "warn-text"); }
      } catch (_) { /* shown on claim */ }
    }
    pollLease();
  }
  window.uvmsConsole = { ui, twist, tick }; // for debugging from the devtools console
  start();
})();
