// The pilot's console: composes an end-effector twist from keyboard, on-screen sticks, hold buttons
// and a gamepad, streams it over /api/teleop/ws, and shows the state from /api/state/ws in the HUD.
// Plain JS, no build step, nothing fetched from outside this server.
"use strict";
(() => {
  const $ = (id) => document.getElementById(id);
  const SEND_HZ = 40; // steady re-send of an unchanged command: well above what the 300 ms deadman needs
  const MIN_GAP_MS = 1000 / 60; // a changed command goes out at once, at most this often
  const LAT_WINDOW_MS = 5000, LAT_WARN_MS = 100, LAT_ALARM_MS = 200; // the HUD's latency figures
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
    pending: new Map(), // seq -> {tInput, tSend, received, ...}: the legs of its latency
    inputAt: null, // performance.now() of the earliest input event not sent yet
    lastSend: -1e9, lastSent: null, gapTimer: null,
    clock: [], // recent {rtt, offset} from the acks: offset = server clock - this page's [ms]
    samples: [], // {at, total, up, loop, down} [ms], the last LAT_WINDOW_MS
    hud: [], // the telemetry fields the HUD shows (/api/state/fields)
  };
  // an input event: its time stamp (the event's own, when the browser created it) starts the latency
  function noteInput(t) {
    const at = Number.isFinite(t) && t > 0 ? t : performance.now();
    ui.inputAt = ui.inputAt === null ? at : Math.min(ui.inputAt, at);
  }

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
      throw Object.assign(new Error(text), { status: r.status, detail: Array.isArray(d) ? d : [] });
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
    if (KEYMAP[ev.code]) { ev.preventDefault(); if (!ev.repeat) noteInput(ev.timeStamp); ui.keys.add(ev.code); tick(); }
  });
  document.addEventListener("keyup", (ev) => {
    ui.fine = ev.shiftKey;
    if (ui.keys.delete(ev.code)) { noteInput(ev.timeStamp); tick(); } // zero goes out at once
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
      noteInput(ev.timeStamp);
      place(x, y);
      tick();
    };
    el.addEventListener("pointerdown", (ev) => { pid = ev.pointerId; el.setPointerCapture(pid); move(ev); });
    el.addEventListener("pointermove", (ev) => { if (ev.pointerId === pid) move(ev); });
    const up = (ev) => {
      if (ev.pointerId !== pid) return;
      pid = null;
      if ($("mode").value === "deadman") { noteInput(ev.timeStamp); place(0, 0); tick(); } // spring back to centre
    };
    el.addEventListener("pointerup", up);
    el.addEventListener("pointercancel", up);
    el.recentre = () => place(0, 0);
  }
  // hold buttons: up/down, roll
  function releaseHolds() { ui.holds = [0, 0, 0, 0, 0, 0]; }
  for (const b of document.querySelectorAll(".hold")) {
    const axis = +b.dataset.axis, sign = +b.dataset.sign;
    b.addEventListener("pointerdown", (ev) => { b.setPointerCapture(ev.pointerId); noteInput(ev.timeStamp); ui.holds[axis] = sign; tick(); });
    for (const t of ["pointerup", "pointercancel"]) b.addEventListener(t, (ev) => { noteInput(ev.timeStamp); ui.holds[axis] = 0; tick(); });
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
    const pad = [-ax(1), -ax(0), arm ? btn(5) - btn(4) : -ax(3), btn(7) - btn(6), arm ? -ax(3) : 0, -ax(2)];
    // the pad's own time stamp of that reading starts the latency (an injected pad has none: now)
    if (pad.some((x, i) => x !== ui.pad[i])) noteInput(typeof g.timestamp === "number" ? g.timestamp : NaN);
    ui.pad = pad;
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
    const now = performance.now();
    ui.seq += 1;
    ui.pending.set(ui.seq, { seq: ui.seq, tInput: ui.inputAt === null ? now : ui.inputAt, tSend: now });
    ui.inputAt = null;
    if (ui.pending.size > 200) ui.pending.delete(ui.pending.keys().next().value);
    // `sent`: the server ages the command from here, so one that sat queued past the deadman is dropped
    ws.send(JSON.stringify({ twist: tw, frame: $("frame").value, seq: ui.seq, sent: now / 1000 }));
    ui.lastSend = now; ui.lastSent = tw.join(",");
    return true;
  }
  // Called by the timer and by every input event. A changed command goes out at once (at most
  // every MIN_GAP_MS, the rest waits for the gap's end); an unchanged active one is re-sent at
  // SEND_HZ (the server zeroes it after the deadman time otherwise); going idle sends one zero at once.
  function tick(fromTimer) {
    const tw = twist();
    const active = tw.some((x) => x !== 0);
    if (active && !ui.sentZero) {
      const since = performance.now() - ui.lastSend, changed = tw.join(",") !== ui.lastSent;
      if (!changed && (!fromTimer || since < 1000 / SEND_HZ - 2)) return;
      if (changed && since < MIN_GAP_MS) {
        if (!ui.gapTimer) ui.gapTimer = setTimeout(() => { ui.gapTimer = null; tick(); }, MIN_GAP_MS - since);
        return;
      }
    }
    if (active && !ui.token) { say("Not holding control: press Claim control to drive.", "warn-text"); return; }
    if (active && ui.estop) { say("E-stop engaged: commands are ignored until it is released.", "bad-text"); return; }
    if (active && ui.diverged) say("The simulation diverged: commands have no effect until it is reset.", "bad-text");
    if (active) { if (send(tw)) ui.sentZero = false; }
    else if (!ui.sentZero) { if (send([0, 0, 0, 0, 0, 0]) || !ui.teleop) ui.sentZero = true; }
  }
  setInterval(() => { pollGamepad(); tick(true); }, 1000 / SEND_HZ / 2);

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
        const rec = ui.pending.get(m.seq);
        if (rec !== undefined && m.received !== undefined) clockSample(rec, performance.now(), m);
        ui.maxSpeed = m.max_ee_speed; ui.maxRate = m.max_ee_rate;
        if (m.estop && m.twist.some((x) => x !== 0)) say("E-stop engaged: command ignored.", "bad-text");
        else if (m.stale) say("Command dropped: it reached the server later than the deadman (a stalled link or server).", "warn-text");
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

  // -- end-to-end latency: input event -> the first rendered frame showing its effect ------------
  // Legs: up (browser -> server received it), loop (-> a published state used it: server clock,
  // exact), down (state -> this page's frame). The total is exact (this page's clock); up and
  // down need the two clocks related: from the ack with the least delay, NTP-style.
  function clockSample(rec, now, m) {
    const rtt = now - rec.tSend - 1000 * (m.answered - m.received);
    ui.clock.push({ rtt, offset: 1000 * m.received - (rec.tSend + rtt / 2) });
    if (ui.clock.length > 64) ui.clock.shift();
  }
  function clockOffset() {
    let best = null;
    for (const c of ui.clock) if (best === null || c.rtt < best.rtt) best = c;
    return best === null ? null : best.offset;
  }
  function stateSeen(s, now) { // called for each state message, before it is rendered
    const seq = s.command_seq;
    if (seq === null || s.command_wall === null) return null;
    for (const k of ui.pending.keys()) if (k < seq) ui.pending.delete(k); // superseded: never shown as such
    const rec = ui.pending.get(seq);
    if (!rec || rec.loop !== undefined) return null;
    rec.loop = 1000 * (s.wall - s.command_wall);
    rec.cmdWall = 1000 * s.command_wall;
    rec.tMsg = now;
    return rec;
  }
  function framed(rec, tFrame) {
    ui.pending.delete(rec.seq);
    const offset = clockOffset();
    if (offset === null) return;
    const total = tFrame - rec.tInput;
    const up = rec.cmdWall - offset - rec.tInput;
    ui.samples.push({ at: tFrame, total, up, loop: rec.loop, down: total - up - rec.loop });
  }
  const pct = (xs, q) => {
    if (!xs.length) return NaN;
    const a = xs.slice().sort((x, y) => x - y);
    return a[Math.min(a.length - 1, Math.floor(q * a.length))];
  };
  function latency() { // over the last LAT_WINDOW_MS: what the HUD shows (and the tests read)
    const now = performance.now();
    while (ui.samples.length && ui.samples[0].at < now - LAT_WINDOW_MS) ui.samples.shift();
    const S = ui.samples, col = (k) => S.map((x) => x[k]);
    return {
      n: S.length, p50: pct(col("total"), 0.5), p95: pct(col("total"), 0.95),
      up: pct(col("up"), 0.5), loop: pct(col("loop"), 0.5), down: pct(col("down"), 0.5),
      up95: pct(col("up"), 0.95), loop95: pct(col("loop"), 0.95), down95: pct(col("down"), 0.95),
    };
  }
  function showLatency() {
    const L = latency(), el = $("h-lat"), legs = $("h-legs");
    if (!L.n) {
      el.textContent = "–"; el.className = ""; legs.textContent = ui.token ? "(drive to measure)" : "";
      return;
    }
    el.textContent = `${fmt(L.p50, 0)} / ${fmt(L.p95, 0)} ms` + (L.p95 > LAT_ALARM_MS ? " ALARM" : L.p95 > LAT_WARN_MS ? " slow" : "");
    el.className = L.p95 > LAT_ALARM_MS ? "bad-text" : L.p95 > LAT_WARN_MS ? "warn-text" : "";
    legs.textContent = `up ${fmt(L.up, 0)} · sim ${fmt(L.loop, 0)} · down ${fmt(L.down, 0)}`;
    legs.title = `p95: up ${fmt(L.up95, 0)}, sim ${fmt(L.loop95, 0)}, down ${fmt(L.down95, 0)} ms (${L.n} commands)`;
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
  // as many cells as the model has entries (its joints, 6 + joints tau components, thrusters), made
  // from the first state that has them: the page serves any model the server flies
  function cells(box, n, html) {
    if (box.dataset.n === String(n)) return;
    box.replaceChildren();
    for (let i = 0; i < n; i++) box.insertAdjacentHTML("beforeend", html(i));
    box.dataset.n = String(n);
  }
  const jointCell = (i) => `<span>q${i + 1}</span><div class="bar"><div id="h-j${i}"></div><span id="h-jt${i}"></span></div>`;
  const tauCell = (i) => `<span id="h-t${i}" title="tau ${i + 1}"></span>`;
  // The telemetry the HUD shows is the list at /api/state/fields (the fields with a HUD label in
  // uvms/telemetry.py). A field drawn in its own way has its view here; any other gets a row of
  // its own (see addRows), so a field added to the registry shows without a change to this page.
  const VIEWS = {
    t: (s) => { $("h-t").textContent = fmt(s.t, 1) + " s"; },
    current: (s) => { $("h-current").textContent = vec(s.current) + " m/s"; },
    xi: (s) => {
      const [roll, pitch, yaw] = euler(s.xi.slice(3, 7));
      $("h-depth").textContent = fmt(-s.xi[2]) + " m";
      $("h-heading").textContent = fmt(((yaw * DEG) + 360) % 360, 1) + "°";
      $("h-roll").textContent = fmt(roll * DEG, 1) + "°";
      $("h-pitch").textContent = fmt(pitch * DEG, 1) + "°";
    },
    zeta: (s) => { $("h-speed").textContent = fmt(Math.hypot(...s.zeta.slice(0, 3))) + " m/s"; },
    inside_ws: (s) => {
      $("h-ws").textContent = s.inside_ws ? (s.in_wi ? "inside W_i" : "inside") : "OUTSIDE";
      $("h-ws").className = s.inside_ws ? "" : "bad-text";
    },
    ws_signed_distance: (s) => { $("h-wsd").textContent = fmt(s.ws_signed_distance, 3) + " m"; },
    linear_mode: (s) => { $("h-lin").textContent = s.linear_mode; $("h-lin").title = s.linear_reason; },
    angular_mode: (s) => { $("h-ang").textContent = s.angular_mode; $("h-ang").title = s.angular_reason; },
    psi_be: (s) => {
      const psi = Math.abs(s.psi_be * DEG);
      $("h-psi").textContent = `${fmt(psi, 1)}° (W_i ${ui.psiI}°, W_s ${ui.psiS}°)`;
      const pb = $("h-psi-bar");
      pb.style.width = Math.max(0, Math.min(100, (100 * psi) / ui.psiS)) + "%";
      pb.style.background = psi > ui.psiS ? "#e74c3c" : psi > ui.psiI ? "#f39c12" : "#2ecc71";
    },
    joint_limit_margin: (s) => {
      cells($("h-joints"), s.joint_limit_margin.length, jointCell);
      for (let i = 0; i < s.joint_limit_margin.length; i++) {
        const m = s.joint_limit_margin[i], bar = $("h-j" + i);
        bar.style.width = Math.max(0, Math.min(100, (100 * m) / Math.PI)) + "%";
        bar.style.background = m < ui.jointMargin ? "#e74c3c" : m < 3 * ui.jointMargin ? "#f39c12" : "#2ecc71";
        $("h-jt" + i).textContent = fmt(m * DEG, 0) + "°";
      }
    },
    tau_saturated: (s) => {
      cells($("h-tau"), s.tau_saturated.length, tauCell);
      for (let i = 0; i < s.tau_saturated.length; i++) $("h-t" + i).className = s.tau_saturated[i] ? "sat" : "";
    },
    task_scale: (s) => {
      $("h-scale").textContent = fmt(100 * s.task_scale, 0) + " %";
      $("h-scale").className = s.task_scale < 0.999 ? "warn-text" : "";
    },
    command: (s) => { $("h-cmd").textContent = vec(s.command) + (s.command_clipped ? " clipped" : ""); },
    command_limit: (s) => { $("h-limit").textContent = s.command_limit ? "limited: " + s.command_limit : ""; },
    thrust: (s) => { // one cell per thruster: its force, red when the allocation clamped it
      const cells = $("h-thrust"), u = s.thrust, sat = s.thrust_saturated;
      if (cells.childElementCount !== u.length) { // a model's thrusters are known from its first state
        cells.replaceChildren();
        for (let i = 0; i < u.length; i++) cells.insertAdjacentHTML("beforeend", `<span id="h-u${i}"></span>`);
        $("h-thrust-title").hidden = u.length === 0;
      }
      for (let i = 0; i < u.length; i++) {
        const el = $("h-u" + i);
        el.textContent = fmt(u[i], 0);
        el.className = sat[i] ? "sat" : "";
        el.title = `thruster ${i + 1}: ${fmt(u[i], 1)} N` + (sat[i] ? " (saturated)" : "");
      }
    },
  };
  // a field without a view of its own: label, value (a list item by item) and unit; its meaning on hover
  const rowId = (f) => "h-f-" + f.name;
  function addRows(fields) {
    const table = document.querySelector("#hud table");
    for (const f of fields) {
      if (VIEWS[f.name] || $(rowId(f))) continue;
      const tr = document.createElement("tr"), th = document.createElement("th"), td = document.createElement("td");
      th.textContent = f.hud; th.title = f.doc + (f.unit ? ` [${f.unit}]` : "");
      td.id = rowId(f); td.colSpan = 3; td.textContent = "–";
      tr.append(th, td);
      table.append(tr);
    }
  }
  function showField(s, f) {
    const one = (x) => (f.type === "number" ? fmt(x, 3) : f.type === "flag" ? (x ? "yes" : "no") : x || "–");
    const v = s[f.name];
    $(rowId(f)).textContent = v === undefined ? "–" : (Array.isArray(v) ? "[" + v.map(one).join(", ") + "]" : one(v)) + (f.unit && f.type === "number" ? " " + f.unit : "");
  }
  function render(s) {
    for (const f of ui.hud) if (VIEWS[f.name]) VIEWS[f.name](s); else showField(s, f);
    // the loop's own part of the state
    const L = s.loop;
    $("h-rate").textContent = `${fmt(L.rate, 0)}${L.target_rate ? "/" + fmt(L.target_rate, 0) : ""} Hz`;
    showLatency();
    if (s.estop !== ui.estop) showEstop(s.estop);
    ui.diverged = s.diverged;
    ui.hold = s.hold_reason;
    const st = $("h-status");
    const hold = s.hold_reason && !s.estop ? `HOLDING: ${s.hold_reason}. Move a stick to resume.` : "";
    st.textContent = s.diverged ? "DIVERGED: " + s.reason + " (reset to recover)" : s.estop ? "E-STOP engaged"
      : hold || (s.paused ? "paused" : "");
    st.className = "message " + (s.diverged || s.estop || hold ? "bad-text alarm" : "");
  }
  let stateWs = null, backoff = 250;
  function openState() {
    const ws = new WebSocket(`${location.origin.replace(/^http/, "ws")}/api/state/ws?rate=60`);
    stateWs = ws;
    const pill = $("link");
    ws.onopen = () => { pill.textContent = "state: live"; pill.className = "pill ok"; backoff = 250; };
    ws.onmessage = (ev) => {
      const now = performance.now();
      const s = JSON.parse(ev.data);
      window.uvmsLastState = s;
      const rec = stateSeen(s, now);
      render(s);
      // the frame that paints this state: the latency's end
      if (rec) requestAnimationFrame(() => framed(rec, performance.now()));
    };
    ws.onclose = () => { // reconnect by itself, backing off to 5 s while the server is away
      pill.textContent = "state: reconnecting"; pill.className = "pill bad";
      setTimeout(openState, backoff); backoff = Math.min(5000, backoff * 2);
    };
    ws.onerror = () => {}; // onclose follows and reconnects
  }

  // -- start-up --------------------------------------------------------------------------------
  // a first start compiles the kernels for a while: say so, with the server's own progress
  async function waitForServer() {
    for (;;) {
      let h = null;
      try { h = await api("GET", "/api/health"); } catch (_) { /* not up yet */ }
      if (h && h.status !== "starting") { $("starting").classList.add("hidden"); return h; }
      const box = $("starting");
      box.classList.remove("hidden");
      const p = h && h.startup;
      $("starting-text").textContent = !p ? "waiting for the server…" : `${p.phase}` +
        (p.kernels_compiled ? `: ${p.kernels_compiled} kernels compiled` : "") +
        (p.kernel ? ` (now ${p.kernel.replace(/^uvms\./, "")})` : "") + `, ${Math.round(p.elapsed)} s` +
        " (the first start after an install compiles them once, later starts take seconds)";
      await new Promise((r) => setTimeout(r, 500));
    }
  }
  async function start() {
    if (window.innerHeight < 700 || window.innerWidth < 980) document.querySelector("#controls details").open = false;
    const h0 = await waitForServer();
    if (h0.status === "failed") { say("The simulator failed to start: " + h0.startup.error, "bad-text"); }
    try {
      ui.hud = (await api("GET", "/api/state/fields")).fields.filter((f) => f.hud);
    } catch (_) { ui.hud = Object.keys(VIEWS).map((name) => ({ name })); } // unreachable list: what this page draws
    addRows(ui.hud);
    openState();
    try {
      const h = await api("GET", "/api/health");
      // ?scene=0 leaves the 3D scene out: software WebGL is heavy on a weak laptop (or in CI)
      const wanted = new URLSearchParams(location.search).get("scene") !== "0";
      if (h.viser_port && wanted) $("scene").src = `${location.protocol}//${location.hostname}:${h.viser_port}/`;
      else $("scene-off").classList.remove("hidden");
      // refused a higher priority, the loop waits behind a busy browser (server.priority): say so once
      if (h.priority && h.priority.includes("refused")) {
        say(`Scheduling: ${h.priority}. A busy machine can delay the loop (README: the priority setting).`, "warn-text");
      }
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
  // -- the water: the model of the ocean current (PUT /api/environment/current) -----------------
  const GM = [["speed", "speed", "m/s"], ["horizontal_angle", "horiz.", "deg, from x about z"],
    ["vertical_angle", "vert.", "deg, above the x-y plane"]];
  const GM_KEYS = ["mean", "min", "max", "mu", "sigma"];
  for (const [name, label, unit] of GM) {
    const tr = document.createElement("tr"), th = document.createElement("th");
    th.textContent = label; th.title = `${name.replace("_", " ")} [${unit}]`;
    tr.append(th);
    for (const key of GM_KEYS) {
      const td = document.createElement("td"), input = document.createElement("input");
      Object.assign(input, { type: "number", id: `w-${name}-${key}`, step: "any" });
      input.setAttribute("aria-label", `${name} ${key}`);
      td.append(input);
      tr.append(td);
    }
    $("w-gm-table").append(tr);
  }
  function showKind() {
    const k = $("w-kind").value;
    $("w-constant").hidden = k !== "constant"; $("w-gm").hidden = k !== "gauss_markov"; $("w-dp").hidden = k !== "depth_profile";
  }
  $("w-kind").addEventListener("change", showKind);
  function showWater(c) { // the setting as the server holds it
    $("w-kind").value = c.kind;
    ["w-vx", "w-vy", "w-vz"].forEach((id, i) => { $(id).value = c.velocity_inertial[i]; });
    $("w-seed").value = c.gauss_markov.seed;
    for (const [name] of GM) for (const key of GM_KEYS) $(`w-${name}-${key}`).value = c.gauss_markov[name][key];
    const p = c.depth_profile;
    $("w-profile").value = p.depth.map((d, i) => [d, ...p.velocity[i]].join(" ")).join("\n");
    showKind();
  }
  const num = (id) => Number.parseFloat($(id).value); // an empty field is NaN, sent as null: the server names it
  function waterRequest() {
    const kind = $("w-kind").value;
    if (kind === "constant") return { kind, velocity_inertial: ["w-vx", "w-vy", "w-vz"].map(num) };
    if (kind === "gauss_markov") {
      const gm = { seed: Number.parseInt($("w-seed").value, 10) };
      for (const [name] of GM) gm[name] = Object.fromEntries(GM_KEYS.map((k) => [k, num(`w-${name}-${k}`)]));
      return { kind, gauss_markov: gm };
    }
    const rows = $("w-profile").value.split("\n").map((l) => l.trim()).filter(Boolean)
      .map((l) => l.split(/[\s,]+/).map(Number));
    return { kind, depth_profile: { depth: rows.map((r) => r[0]), velocity: rows.map((r) => r.slice(1)) } };
  }
  $("w-apply").addEventListener("click", async () => {
    try {
      const r = await api("PUT", "/api/environment/current", waterRequest());
      showWater(r.setting);
      say(`Current set: ${$("w-kind").selectedOptions[0].textContent}.`);
    } catch (e) { // name the field: "gauss_markov.speed.mu: Input should be greater than or equal to 0"
      const where = (e.detail || []).map((d) => `${d.loc.slice(1).join(".")}: ${d.msg}`).join("; ");
      say("Current refused: " + (where || e.message), "bad-text");
    }
  });
  api("GET", "/api/environment/current").then((r) => showWater(r.setting)).catch(() => {});

  window.uvmsConsole = { ui, twist, tick, latency }; // for the tests and the devtools console
  start();
})();
