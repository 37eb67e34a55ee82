// swarm-gcs live map: draws what the ground station's websocket says (MAVLink health + Zenoh search
// state; never ground truth). No libraries, no build step: plain SVG, one file.
"use strict";
(() => {
  const NS = "http://www.w3.org/2000/svg";
  const token = new URLSearchParams(location.hash.slice(1)).get("token") || "";
  const svg = document.getElementById("map");
  const layer = (name) => document.getElementById("layer-" + name);
  const MODE_COLOR = { roaming: "#1e88e5", search: "#fb8c00", capture: "#8e24aa", done: "#43a047" };
  const FLIGHT_COLOR = { GUIDED: "#263238", BRAKE: "#fdd835", LAND: "#e53935" };
  const TARGET_COLORS = ["#d81b60", "#3949ab", "#00897b", "#f4511e", "#6d4c41", "#c0ca33", "#5e35b1", "#00acc1"];
  const ROBOT_PX = 7; // marker radius on screen, whatever the zoom

  let state = null;      // the last message, whole
  let tracks = {};       // robot id -> [[x, y], ...] (the server's tail, then extended here)
  let tailMax = 300;
  let view = null;       // {x, y, w, h} in svg units (x east, -y north: metres)
  let selected = null, hovered = null, pending = null, lastRefusal = null;
  const robotNodes = new Map();
  const debug = { updates: 0, full: 0, connects: 0 };
  window.swarmMap = debug; // read by tests and by the curious: how many messages arrived

  const $ = (id) => document.getElementById(id);
  function el(tag, attrs, parent) {
    const e = document.createElementNS(NS, tag);
    for (const k in attrs) e.setAttribute(k, attrs[k]);
    if (parent) parent.appendChild(e);
    return e;
  }
  const sx = (x) => x, sy = (y) => -y;
  const targetColor = (k) => TARGET_COLORS[((k % TARGET_COLORS.length) + TARGET_COLORS.length) % TARGET_COLORS.length];
  const mPerPx = () => (view ? view.w / Math.max(1, svg.clientWidth) : 1);
  const fmt = (v, nd = 0) => (v === null || v === undefined ? "–" : Number(v).toFixed(nd));
  const esc = (s) => String(s).replace(/[&<>"]/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;" }[c]));

  // ---------------------------------------------------------------- view: fit, pan, zoom
  function extent() {
    if (state && state.area_m) return { x0: 0, y0: 0, x1: state.area_m[0], y1: state.area_m[1] };
    const pts = state ? state.robots.filter((r) => r.position_m).map((r) => r.position_m) : [];
    if (!pts.length) return { x0: -100, y0: -100, x1: 100, y1: 100 };
    const xs = pts.map((p) => p[0]), ys = pts.map((p) => p[1]);
    return { x0: Math.min(...xs) - 50, y0: Math.min(...ys) - 50, x1: Math.max(...xs) + 50, y1: Math.max(...ys) + 50 };
  }
  function fit() {
    const e = extent(), pad = 0.04 * Math.max(e.x1 - e.x0, e.y1 - e.y0);
    let w = e.x1 - e.x0 + 2 * pad, h = e.y1 - e.y0 + 2 * pad;
    const aspect = Math.max(1, svg.clientWidth) / Math.max(1, svg.clientHeight);
    if (w / h < aspect) w = h * aspect; else h = w / aspect;
    const cx = (e.x0 + e.x1) / 2, cy = -(e.y0 + e.y1) / 2;
    view = { x: cx - w / 2, y: cy - h / 2, w, h };
    applyView();
  }
  function applyView() {
    svg.setAttribute("viewBox", `${view.x} ${view.y} ${view.w} ${view.h}`);
    draw();
  }
  function toSvg(evt) {
    const r = svg.getBoundingClientRect();
    return { x: view.x + ((evt.clientX - r.left) / r.width) * view.w, y: view.y + ((evt.clientY - r.top) / r.height) * view.h };
  }
  svg.addEventListener("wheel", (evt) => {
    if (!view) return;
    evt.preventDefault();
    const p = toSvg(evt), k = Math.exp(evt.deltaY * 0.0015);
    view = { x: p.x - (p.x - view.x) * k, y: p.y - (p.y - view.y) * k, w: view.w * k, h: view.h * k };
    applyView();
  }, { passive: false });
  let drag = null;
  svg.addEventListener("mousedown", (evt) => {
    if (!view || evt.button !== 0) return;
    drag = { x: evt.clientX, y: evt.clientY, view: { ...view }, moved: false };
    svg.classList.add("dragging");
  });
  window.addEventListener("mousemove", (evt) => {
    if (!drag) return;
    const r = svg.getBoundingClientRect(), dx = evt.clientX - drag.x, dy = evt.clientY - drag.y;
    if (Math.abs(dx) + Math.abs(dy) > 3) drag.moved = true;
    view = { ...drag.view, x: drag.view.x - (dx / r.width) * view.w, y: drag.view.y - (dy / r.height) * view.h };
    applyView();
  });
  window.addEventListener("mouseup", () => { svg.classList.remove("dragging"); setTimeout(() => (drag = null), 0); });
  svg.addEventListener("click", () => { if (!drag || !drag.moved) { selected = null; draw(); } });
  window.addEventListener("resize", () => { // keep the operator's centre and the metres across; new shape
    if (!view) return;
    const h = view.w * Math.max(1, svg.clientHeight) / Math.max(1, svg.clientWidth);
    view = { ...view, y: view.y + (view.h - h) / 2, h };
    applyView();
  });
  $("fit").addEventListener("click", fit);
  for (const id of ["show-tracks", "show-swept", "show-detect", "show-radio"]) $(id).addEventListener("change", () => draw());

  // ---------------------------------------------------------------- drawing
  function draw() {
    if (!state || !view) return;
    const u = mPerPx();
    drawSwept();
    drawFence(u);
    drawTracks(u);
    drawDiscs(u);
    drawAlliances(u);
    drawTargets(u);
    drawRobots(u);
    drawPanels();
  }

  function drawSwept() {
    const g = layer("swept");
    g.textContent = "";
    if (!$("show-swept").checked || !state.swept || !state.grid) return;
    const bits = atob(state.swept), { nx, ny, cell_m: c } = state.grid;
    let d = "";
    for (let i = 0; i < nx * ny; i++) {
      if ((bits.charCodeAt(i >> 3) >> (i & 7)) & 1) {
        const x = (i % nx) * c, y = Math.floor(i / nx) * c;
        d += `M${sx(x)} ${sy(y + c)}h${c}v${c}h${-c}z`;
      }
    }
    el("path", { d, class: "swept" }, g);
  }

  function drawFence(u) {
    const g = layer("fence");
    g.textContent = "";
    if (!state.area_m) return;
    const [w, h] = state.area_m;
    el("rect", { x: 0, y: -h, width: w, height: h, class: "fence", "stroke-width": 2 * u, "stroke-dasharray": `${8 * u} ${5 * u}` }, g);
    const t = el("text", { x: 4 * u, y: -h - 4 * u, "font-size": 11 * u, class: "label" }, g);
    t.textContent = `fence: the ${w} × ${h} m area`;
  }

  function drawTracks(u) {
    const g = layer("tracks");
    g.textContent = "";
    if (!$("show-tracks").checked) return;
    for (const id in tracks) {
      const pts = tracks[id];
      if (pts.length < 2) continue;
      el("polyline", { points: pts.map((p) => `${sx(p[0])},${sy(p[1])}`).join(" "), class: "track", "stroke-width": 1.2 * u }, g);
    }
  }

  function drawDiscs(u) {
    const g = layer("discs");
    g.textContent = "";
    const all = state.robots.filter((r) => r.position_m);
    for (const r of all) {
      const focus = r.robot_id === hovered || r.robot_id === selected;
      const [x, y] = r.position_m;
      if (state.comm_range_m > 0 && ($("show-radio").checked || focus))
        el("circle", { cx: sx(x), cy: sy(y), r: state.comm_range_m, class: "disc-radio", "stroke-width": u, "stroke-dasharray": `${4 * u} ${4 * u}` }, g);
      if (state.detect_range_m > 0 && ($("show-detect").checked || focus))
        el("circle", { cx: sx(x), cy: sy(y), r: state.detect_range_m, class: "disc-detect", "stroke-width": u }, g);
    }
  }

  function drawAlliances(u) {
    const g = layer("alliances");
    g.textContent = "";
    const pos = new Map(state.robots.filter((r) => r.position_m).map((r) => [r.robot_id, r.position_m]));
    for (const t of state.targets) {
      const members = t.alliance.filter((id) => pos.has(id));
      if (!members.length) continue;
      let hub = t.estimate_m;
      if (!hub) { // no estimate yet: join them at their centroid
        hub = [0, 0];
        for (const id of members) { hub[0] += pos.get(id)[0] / members.length; hub[1] += pos.get(id)[1] / members.length; }
      }
      for (const id of members) {
        const p = pos.get(id);
        el("line", { x1: sx(p[0]), y1: sy(p[1]), x2: sx(hub[0]), y2: sy(hub[1]), stroke: targetColor(t.frequency), "stroke-width": 1.5 * u, class: "alliance" }, g);
      }
    }
  }

  function drawTargets(u) {
    const g = layer("targets");
    g.textContent = "";
    for (const t of state.targets) {
      if (!t.estimate_m || t.found) continue;
      const [x, y] = t.estimate_m, s = 6 * u, c = targetColor(t.frequency);
      el("path", { d: `M${sx(x) - s} ${sy(y) - s}L${sx(x) + s} ${sy(y) + s}M${sx(x) - s} ${sy(y) + s}L${sx(x) + s} ${sy(y) - s}`, stroke: c, "stroke-width": 2.5 * u, class: "estimate", "data-target": t.frequency }, g);
      const lab = el("text", { x: sx(x) + 8 * u, y: sy(y) - 6 * u, "font-size": 11 * u, class: "label", fill: c }, g);
      lab.textContent = `f${t.frequency} estimate (${t.alliance.length} searching)`;
    }
    const seen = new Set();
    for (const c of state.captures) {
      if (seen.has(c.target)) continue;
      seen.add(c.target);
      const [x, y] = c.position_m, R = 9 * u, r = 4 * u;
      let d = "";
      for (let i = 0; i < 10; i++) {
        const a = (Math.PI / 5) * i - Math.PI / 2, rr = i % 2 ? r : R;
        d += (i ? "L" : "M") + (sx(x) + rr * Math.cos(a)) + " " + (sy(y) + rr * Math.sin(a));
      }
      el("path", { d: d + "z", fill: targetColor(c.target), stroke: "#000", "stroke-width": 0.8 * u, class: "capture", "data-target": c.target }, g);
      const lab = el("text", { x: sx(x) + 10 * u, y: sy(y) + 4 * u, "font-size": 11 * u, class: "label" }, g);
      lab.textContent = `f${c.target} captured by ${c.robot_id}`;
    }
  }

  function robotNode(id) {
    let n = robotNodes.get(id);
    if (n) return n;
    const g = el("g", { class: "robot", "data-robot": id }, layer("robots"));
    n = { g, body: el("circle", { class: "body" }, g), nose: el("line", { stroke: "#000" }, g), text: el("text", {}, g) };
    g.addEventListener("mouseenter", () => { hovered = id; draw(); });
    g.addEventListener("mouseleave", () => { hovered = null; draw(); });
    g.addEventListener("click", (evt) => { evt.stopPropagation(); selected = id; draw(); });
    robotNodes.set(id, n);
    return n;
  }

  function drawRobots(u) {
    const now = new Set();
    for (const r of state.robots) {
      if (!r.position_m) continue;
      now.add(r.robot_id);
      const n = robotNode(r.robot_id), [x, y] = r.position_m, R = ROBOT_PX * u;
      // LOST: its vehicle's heartbeats stopped (MAVLink), or its controller fell silent or left (Zenoh)
      const vehicleLost = r.link === "LOST", robotLost = r.robot_link === "LOST", lost = vehicleLost || robotLost;
      const silentFor = vehicleLost ? r.heartbeat_age_s : r.robot_heard_age_s;
      n.g.setAttribute("class", "robot" + (lost ? " lost" : "") + (r.robot_id === selected ? " selected" : ""));
      n.g.dataset.searchMode = r.search_mode || "";
      n.g.dataset.flightMode = r.flight_mode || "";
      n.g.dataset.link = lost ? "LOST" : r.link;
      Object.entries({ cx: sx(x), cy: sy(y), r: R, fill: MODE_COLOR[r.search_mode] || "#fff",
        stroke: FLIGHT_COLOR[r.flight_mode] || "#00acc1", "stroke-width": 2 * u }).forEach(([k, v]) => n.body.setAttribute(k, v));
      const h = r.heading_deg === null ? null : (r.heading_deg * Math.PI) / 180; // compass: 0 north, clockwise
      if (h === null || !(r.speed_mps > 0.2)) n.nose.setAttribute("visibility", "hidden");
      else {
        const L = 2.2 * R;
        Object.entries({ visibility: "visible", x1: sx(x), y1: sy(y), x2: sx(x + L * Math.sin(h)), y2: sy(y + L * Math.cos(h)), "stroke-width": 1.6 * u })
          .forEach(([k, v]) => n.nose.setAttribute(k, v));
      }
      Object.entries({ x: sx(x) + R * 1.3, y: sy(y) - R * 0.6, "font-size": 11 * u }).forEach(([k, v]) => n.text.setAttribute(k, v));
      const who = vehicleLost ? "vehicle" : r.alive === false ? "robot left," : "robot";
      n.text.textContent = lost ? `${r.robot_id} LOST (${who} silent ${silentFor === null ? "?" : fmt(silentFor) + " s"})` : String(r.robot_id);
    }
    for (const [id, n] of robotNodes) if (!now.has(id)) { n.g.remove(); robotNodes.delete(id); }
  }

  function drawPanels() {
    const s = state, robots = s.robots;
    const lost = robots.filter((r) => r.link === "LOST" || r.robot_link === "LOST").length;
    $("summary").textContent = `step ${s.mission_step} · captured ${s.captured}/${s.targets_total} · robots ${robots.length}` +
      (lost ? ` (${lost} LOST)` : "") + ` · MAVLink ${fmt(s.mavlink_msgs_per_s)}/s · Zenoh ${fmt(s.zenoh_msgs_per_s)}/s · ` +
      `browsers ${s.browsers} · ${s.signed ? "signed" : "unsigned"} commands`;
    const r = robots.find((q) => q.robot_id === selected);
    $("details").innerHTML = "<h2>Robot</h2>" + (!r ? '<p class="muted">click a robot</p>' : "<table>" + [
      ["robot", r.robot_id], ["system id", r.sysid], ["flight mode", r.flight_mode], ["armed", r.armed],
      ["search mode", r.search_mode], ["vehicle link", `${r.link} (heartbeat ${fmt(r.heartbeat_age_s, 1)} s ago)`],
      ["robot link", `${r.robot_link} (state ${fmt(r.robot_heard_age_s, 1)} s ago${r.alive === false ? ", left the swarm" : ""})`],
      ["position", r.position_m ? `(${fmt(r.position_m[0])}, ${fmt(r.position_m[1])}) m` : "–"], ["altitude", fmt(r.alt_m, 1) + " m"],
      ["speed", fmt(r.speed_mps, 1) + " m/s"], ["heading", fmt(r.heading_deg) + "°"], ["target", r.target ?? "–"],
      ["alliance", r.alliance ?? "–"], ["estimate", r.estimate_m ? `(${fmt(r.estimate_m[0])}, ${fmt(r.estimate_m[1])}) m` : "–"],
      ["failsafe", r.critical ? "CRITICAL" : "no"],
    ].map(([k, v]) => `<tr><td>${k}</td><td>${esc(v)}</td></tr>`).join("") + "</table>");
    $("targets").innerHTML = "<h2>Targets</h2><table>" + s.targets.map((t) =>
      `<tr><td style="color:${targetColor(t.frequency)}">f${esc(t.frequency)}</td><td>${t.found ? "FOUND" : "searching"}</td>` +
      `<td>${esc(t.alliance.join(", ") || "–")}</td><td>${t.estimate_m ? `(${fmt(t.estimate_m[0])}, ${fmt(t.estimate_m[1])})` : "–"}</td></tr>`).join("") + "</table>";
    const c = s.command;
    let html = "<h2>Operator</h2>";
    if (lastRefusal) html += `<p class="ack-other">${esc(lastRefusal)}</p>`;
    if (!c) html += '<p class="muted">no command sent</p>';
    else {
      html += `<p><b>${esc(c.action)}</b> from browser ${c.from_browser}: ${c.done ? (c.ok ? "every vehicle ACCEPTED" : "done, not all accepted") : "waiting for ACKs"}</p><table>`;
      for (const [sys, res] of Object.entries(c.vehicles))
        html += `<tr data-vehicle="${sys}"><td>vehicle ${sys}</td><td class="ack-${res === "ACCEPTED" || res === "pending" ? res : "other"}">${esc(res)}</td></tr>`;
      html += "</table>";
    }
    $("command").innerHTML = html;
    $("alerts").innerHTML = "<h2>Alerts</h2><ol>" + s.alerts.slice(-30).reverse().map((a) => `<li>${esc(a)}</li>`).join("") + "</ol>";
  }

  // ---------------------------------------------------------------- operator actions (two steps)
  for (const action of ["land-all", "hold-all"])
    $(action).addEventListener("click", () => send({ type: "request", action }));
  function askConfirm(msg) {
    pending = msg;
    const what = msg.action === "land-all" ? "LAND (MAV_CMD_NAV_LAND)" : "hold in BRAKE (MAV_CMD_DO_SET_MODE)";
    $("confirm-text").textContent = `${msg.action}: ${what} to ${msg.vehicles.length} vehicle(s): ` +
      `${msg.vehicles.join(", ")}, ${msg.signed ? "signed with the swarm's key" : "unsigned"}. Confirm within ${msg.expires_s} s.`;
    $("confirm-yes").textContent = msg.action === "land-all" ? "Land all" : "Hold all";
    $("confirm").hidden = false;
  }
  $("confirm-yes").addEventListener("click", () => { if (pending) send({ type: "confirm", id: pending.id }); pending = null; $("confirm").hidden = true; });
  $("confirm-no").addEventListener("click", () => { if (pending) send({ type: "cancel", id: pending.id }); pending = null; $("confirm").hidden = true; });

  // ---------------------------------------------------------------- the feed
  let ws = null;
  function send(obj) { if (ws && ws.readyState === WebSocket.OPEN) ws.send(JSON.stringify(obj)); }
  function feed(up, text) { const f = $("feed"); f.className = "feed " + (up ? "up" : "down"); f.textContent = text; }
  function extendTracks() {
    for (const r of state.robots) {
      if (!r.position_m) continue;
      const t = (tracks[r.robot_id] = tracks[r.robot_id] || []), last = t[t.length - 1];
      if (!last || Math.hypot(last[0] - r.position_m[0], last[1] - r.position_m[1]) > 1) t.push(r.position_m);
      if (t.length > tailMax) t.splice(0, t.length - tailMax);
    }
  }
  function onMessage(evt) {
    const msg = JSON.parse(evt.data);
    if (msg.type === "full" || msg.type === "state") {
      const first = !state;
      state = debug.state = msg;
      if (msg.type === "full") { // the whole picture: a new connection, or another launch
        tracks = msg.tracks || {}; tailMax = msg.track_tail_points || tailMax; debug.full++;
        if (pending) { pending = null; $("confirm").hidden = true; } // its request died with the old link
      }
      else extendTracks();
      debug.updates++;
      if (first || !view) fit(); else draw();
    } else if (msg.type === "confirm_needed") { lastRefusal = null; askConfirm(msg); }
    else if (msg.type === "refused") { lastRefusal = `${msg.action || "request"} refused: ${msg.reason}`; if (state) drawPanels(); }
    else if (msg.type === "started") { lastRefusal = null; }
  }
  function connect() {
    if (!token) { feed(false, "no token in the address: open the URL swarm-gcs printed"); return; }
    const scheme = location.protocol === "https:" ? "wss" : "ws";
    ws = new WebSocket(`${scheme}://${location.host}/ws?token=${encodeURIComponent(token)}`);
    ws.onopen = () => { debug.connects++; feed(true, "live"); };
    ws.onmessage = onMessage;
    ws.onclose = async () => {
      feed(false, "reconnecting…");
      // a browser does not tell the page why a handshake failed: ask whether our token is still good
      let refused = false;
      try {
        const r = await fetch(`/check?token=${encodeURIComponent(token)}`, { cache: "no-store", signal: AbortSignal.timeout(2000) });
        refused = r.status === 403;
      } catch (e) { /* down, or no answer in time: keep trying */ }
      if (refused) feed(false, "this page's token is not this ground station's: open the address swarm-gcs printed");
      else feed(false, "reconnecting…");
      setTimeout(connect, refused ? 5000 : 1000);
    };
  }
  connect();
})();
