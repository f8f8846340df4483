// aerohaptix pointing page: a sphere of directions around a body figure (Canvas 2D, no
// network but the local WebSocket).  Body frame FLU: x forward, y left, z up; theta from
// +z, phi from +x towards +y.  Protocol: docs/collect.md.
(function () {
  "use strict";

  const canvas = document.getElementById("sphere");
  const ctx = canvas.getContext("2d");
  const el = (id) => document.getElementById(id);
  const ui = { trial: el("trial"), state: el("state"), aim: el("aim"), confirm: el("confirm"),
               cont: el("continue"), feedback: el("feedback"), conn: el("conn") };

  // ---- view: orthographic camera on a unit sphere --------------------------------------
  const view = { az: Math.PI + 0.45, el: 0.35 };   // behind the figure, a little right and above
  let aim = null;                                   // [x, y, z] unit vector or null
  let status = { state: "idle", index: 0, total: 0, completed: 0 };
  let lastAck = null, lastError = null, breakEnd = null;

  const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
  const norm = (a) => { const n = Math.hypot(a[0], a[1], a[2]); return [a[0] / n, a[1] / n, a[2] / n]; };
  const cross = (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];

  function basis() {
    const c = [Math.cos(view.el) * Math.cos(view.az), Math.cos(view.el) * Math.sin(view.az), Math.sin(view.el)];
    const f = [-c[0], -c[1], -c[2]];
    const r = norm(cross(f, [0, 0, 1]));
    const u = cross(r, f);
    return { c, r, u };
  }

  function geometry() {
    const rect = canvas.getBoundingClientRect();
    const w = rect.width, h = rect.height;
    return { w, h, cx: w / 2, cy: h / 2, s: 0.42 * Math.min(w, h) };
  }

  // direction -> CSS pixel coordinates in the canvas (plus depth > 0 when facing the viewer)
  function project(p, g, b) {
    g = g || geometry(); b = b || basis();
    return { x: g.cx + g.s * dot(p, b.r), y: g.cy - g.s * dot(p, b.u), depth: dot(p, b.c) };
  }

  // canvas pixel -> direction on the visible (front) half of the sphere; outside: the rim
  function directionAt(px, py) {
    const g = geometry(), b = basis();
    let a = (px - g.cx) / g.s, v = (g.cy - py) / g.s;
    let q = a * a + v * v;
    if (q > 1) { const n = Math.sqrt(q); a /= n; v /= n; q = 1; }
    const d = Math.sqrt(Math.max(0, 1 - q));
    return norm([a * b.r[0] + v * b.u[0] + d * b.c[0],
                 a * b.r[1] + v * b.u[1] + d * b.c[1],
                 a * b.r[2] + v * b.u[2] + d * b.c[2]]);
  }

  function angles(p) {
    const theta = Math.acos(Math.max(-1, Math.min(1, p[2])));
    let phi = Math.atan2(p[1], p[0]);
    if (phi <= -Math.PI) phi = Math.PI;
    return { theta, phi };
  }

  function fromAngles(theta, phi) {
    return [Math.sin(theta) * Math.cos(phi), Math.sin(theta) * Math.sin(phi), Math.cos(theta)];
  }

  // ---- drawing ----------------------------------------------------------------------------
  function resize() {
    const dpr = window.devicePixelRatio || 1;
    const rect = canvas.getBoundingClientRect();
    canvas.width = Math.max(1, Math.round(rect.width * dpr));
    canvas.height = Math.max(1, Math.round(rect.height * dpr));
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    draw();
  }

  function polyline(points, g, b, front, back) {
    // draws each segment bright when in front of the sphere's centre plane, faint behind
    for (let i = 0; i + 1 < points.length; i++) {
      const p = project(points[i], g, b), q = project(points[i + 1], g, b);
      ctx.strokeStyle = (p.depth + q.depth) / 2 >= 0 ? front : back;
      ctx.beginPath(); ctx.moveTo(p.x, p.y); ctx.lineTo(q.x, q.y); ctx.stroke();
    }
  }

  function drawGrid(g, b) {
    ctx.lineWidth = 1;
    for (let t = 30; t <= 150; t += 30) {
      const th = t * Math.PI / 180, pts = [];
      for (let k = 0; k <= 72; k++) pts.push(fromAngles(th, k * Math.PI / 36));
      ctx.lineWidth = t === 90 ? 2 : 1;
      polyline(pts, g, b, t === 90 ? "rgba(255,255,255,0.55)" : "rgba(170,190,215,0.35)",
               "rgba(170,190,215,0.10)");
    }
    ctx.lineWidth = 1;
    for (let k = 0; k < 12; k++) {
      const ph = k * Math.PI / 6, pts = [];
      for (let j = 0; j <= 36; j++) pts.push(fromAngles(j * Math.PI / 36, ph));
      polyline(pts, g, b, k === 0 ? "rgba(255,179,71,0.6)" : "rgba(170,190,215,0.30)",
               "rgba(170,190,215,0.08)");
    }
    // silhouette
    ctx.strokeStyle = "rgba(200,215,235,0.45)"; ctx.lineWidth = 1.5;
    ctx.beginPath(); ctx.arc(g.cx, g.cy, g.s, 0, 2 * Math.PI); ctx.stroke();
  }

  function drawLabels(g, b, front) {
    const labels = [[[1, 0, 0], "Front"], [[-1, 0, 0], "Back"], [[0, 1, 0], "Left"],
                    [[0, -1, 0], "Right"], [[0, 0, 1], "Up"], [[0, 0, -1], "Down"]];
    ctx.font = "600 15px system-ui, sans-serif"; ctx.textAlign = "center"; ctx.textBaseline = "middle";
    for (const [p, text] of labels) {
      const q = project([p[0] * 1.1, p[1] * 1.1, p[2] * 1.1], g, b);
      if ((q.depth >= 0) !== front) continue;
      ctx.fillStyle = q.depth >= 0 ? "rgba(255,255,255,0.9)" : "rgba(200,210,225,0.35)";
      ctx.fillText(text, q.x, q.y);
    }
  }

  // a simple figure: torso box, shoulders, head with a nose pointing forward (+x)
  function drawBody(g, b) {
    const X = 0.11, Y = 0.19, Z0 = -0.42, Z1 = 0.2;
    const v = (x, y, z) => [x, y, z];
    const faces = [
      { pts: [v(X, -Y, Z0), v(X, Y, Z0), v(X, Y, Z1), v(X, -Y, Z1)], fill: "#3f7fb0", label: "front" },
      { pts: [v(-X, -Y, Z0), v(-X, Y, Z0), v(-X, Y, Z1), v(-X, -Y, Z1)], fill: "#4b5563" },
      { pts: [v(-X, Y, Z0), v(X, Y, Z0), v(X, Y, Z1), v(-X, Y, Z1)], fill: "#5b6b7d" },
      { pts: [v(-X, -Y, Z0), v(X, -Y, Z0), v(X, -Y, Z1), v(-X, -Y, Z1)], fill: "#5b6b7d" },
      { pts: [v(-X, -Y, Z1), v(X, -Y, Z1), v(X, Y, Z1), v(-X, Y, Z1)], fill: "#6b7b8d" },
      { pts: [v(-X, -Y, Z0), v(X, -Y, Z0), v(X, Y, Z0), v(-X, Y, Z0)], fill: "#39424e" },
    ];
    const c = b.c;
    const visible = faces.filter((f) => {
      const n = norm(cross([f.pts[1][0] - f.pts[0][0], f.pts[1][1] - f.pts[0][1], f.pts[1][2] - f.pts[0][2]],
                           [f.pts[2][0] - f.pts[1][0], f.pts[2][1] - f.pts[1][1], f.pts[2][2] - f.pts[1][2]]));
      const centre = f.pts.reduce((a, p) => [a[0] + p[0] / 4, a[1] + p[1] / 4, a[2] + p[2] / 4], [0, 0, 0]);
      const sign = dot(n, centre) >= 0 ? 1 : -1;   // outward normal
      return sign * dot(n, c) > 0;
    });
    ctx.lineWidth = 1.5; ctx.strokeStyle = "rgba(20,24,31,0.9)";
    for (const f of visible) {
      ctx.fillStyle = f.fill; ctx.beginPath();
      f.pts.forEach((p, i) => { const q = project(p, g, b); if (i) ctx.lineTo(q.x, q.y); else ctx.moveTo(q.x, q.y); });
      ctx.closePath(); ctx.fill(); ctx.stroke();
    }
    // head and nose (nose drawn first when it points away)
    const head = [0, 0, 0.33], hr = 0.11;
    const hq = project(head, g, b);
    const nose = project([0.12, 0, 0.33], g, b);
    const drawNose = () => { ctx.fillStyle = "#ffb347"; ctx.beginPath(); ctx.arc(nose.x, nose.y, 0.025 * g.s, 0, 2 * Math.PI); ctx.fill(); };
    if (nose.depth < hq.depth) drawNose();
    ctx.fillStyle = "#8a9bb0"; ctx.beginPath(); ctx.arc(hq.x, hq.y, hr * g.s, 0, 2 * Math.PI); ctx.fill(); ctx.stroke();
    if (nose.depth >= hq.depth) drawNose();
  }

  function drawAim(g, b) {
    if (!aim) return;
    const p = project(aim, g, b), o = project([0, 0, 0], g, b);
    ctx.strokeStyle = "#ffb347"; ctx.lineWidth = 3; ctx.setLineDash(p.depth >= 0 ? [] : [6, 6]);
    ctx.beginPath(); ctx.moveTo(o.x, o.y); ctx.lineTo(p.x, p.y); ctx.stroke(); ctx.setLineDash([]);
    ctx.fillStyle = "#ffb347"; ctx.beginPath(); ctx.arc(p.x, p.y, 9, 0, 2 * Math.PI); ctx.fill();
    ctx.strokeStyle = "#1a1a1a"; ctx.lineWidth = 2; ctx.stroke();
  }

  function draw() {
    const g = geometry(), b = basis();
    ctx.clearRect(0, 0, g.w, g.h);
    const grad = ctx.createRadialGradient(g.cx - 0.3 * g.s, g.cy - 0.3 * g.s, 0.1 * g.s, g.cx, g.cy, g.s);
    grad.addColorStop(0, "#263241"); grad.addColorStop(1, "#18202b");
    ctx.fillStyle = grad; ctx.beginPath(); ctx.arc(g.cx, g.cy, g.s, 0, 2 * Math.PI); ctx.fill();
    drawLabels(g, b, false);
    drawGrid(g, b);
    if (aim && project(aim, g, b).depth < 0) { drawAim(g, b); drawBody(g, b); }
    else { drawBody(g, b); drawAim(g, b); }
    drawLabels(g, b, true);
  }

  // ---- state and panel -----------------------------------------------------------------
  const STATE_TEXT = {
    idle: "Waiting for the study to start\u2026",
    vibrating: "Feel the vibration\u2026",
    waiting: "Point to the direction you felt, then Confirm.",
    break: "Break: rest for a moment.",
    done: "All trials are done. Thank you!",
  };

  function deg(r) { return (r * 180 / Math.PI).toFixed(0) + "\u00b0"; }

  function render() {
    const st = status.state || "idle";
    if (st === "done") ui.trial.textContent = `Done: ${status.completed} of ${status.total}`;
    else if (status.total) ui.trial.textContent = `Trial ${Math.min(status.completed + 1, status.total)} of ${status.total}`;
    else ui.trial.textContent = "Trial \u2013";
    let text = STATE_TEXT[st] || st;
    if (st === "break" && breakEnd) {
      const left = Math.max(0, Math.ceil((breakEnd - Date.now()) / 1000));
      text += ` Continuing in ${left} s.`;
    }
    ui.state.textContent = text;
    ui.state.className = st;
    if (aim) {
      const a = angles(aim);
      ui.aim.textContent = `Chosen: \u03b8 ${deg(a.theta)} from up, \u03c6 ${deg(a.phi)} from front`;
    } else ui.aim.textContent = "No direction chosen";
    ui.confirm.disabled = !(st === "waiting" && aim && socket && socket.readyState === 1);
    ui.cont.classList.toggle("hidden", st !== "break");
    draw();
  }

  function feedback(text, kind) {
    ui.feedback.textContent = text;
    ui.feedback.className = kind || "";
  }

  // ---- WebSocket ---------------------------------------------------------------------------
  let socket = null, retry = 500;
  function connect() {
    const url = (location.protocol === "https:" ? "wss://" : "ws://") + location.host + "/ws";
    socket = new WebSocket(url);
    socket.onopen = () => { retry = 500; ui.conn.textContent = "connected"; ui.conn.className = "up";
                            socket.send(JSON.stringify({ type: "hello", role: "page" })); render(); };
    socket.onclose = () => { ui.conn.textContent = "disconnected: retrying\u2026"; ui.conn.className = "";
                             render(); setTimeout(connect, retry); retry = Math.min(5000, retry * 2); };
    socket.onmessage = (ev) => {
      let msg; try { msg = JSON.parse(ev.data); } catch (e) { return; }
      if (msg.type === "trial") {
        const newTrial = msg.index !== status.index || msg.state === "vibrating" && status.state !== "vibrating";
        if (newTrial && msg.state !== "waiting") { aim = null; }
        if (msg.state === "vibrating" && status.state !== "vibrating") feedback("");
        breakEnd = msg.state === "break" && typeof msg.remaining_s === "number" ? Date.now() + 1000 * msg.remaining_s : null;
        status = msg;
      } else if (msg.type === "ack") {
        lastAck = msg; aim = null; feedback("Recorded.", "ok");
      } else if (msg.type === "error") {
        lastError = msg; feedback(msg.reason, "error");
      }
      render();
    };
  }

  function send(obj) { if (socket && socket.readyState === 1) socket.send(JSON.stringify(obj)); }

  function confirmAim() {
    if (ui.confirm.disabled) return;
    send({ type: "point", direction: aim, trial: status.index, confirm: true });
  }

  // ---- input -----------------------------------------------------------------------------
  let drag = null;
  canvas.addEventListener("pointerdown", (e) => {
    drag = { x: e.clientX, y: e.clientY, az: view.az, el: view.el, moved: false };
    canvas.setPointerCapture && canvas.setPointerCapture(e.pointerId);
  });
  canvas.addEventListener("pointermove", (e) => {
    if (!drag) return;
    const dx = e.clientX - drag.x, dy = e.clientY - drag.y;
    if (!drag.moved && Math.hypot(dx, dy) < 5) return;
    drag.moved = true; canvas.style.cursor = "grabbing";
    const g = geometry();
    view.az = drag.az - dx / g.s * 1.5;
    view.el = Math.max(-1.45, Math.min(1.45, drag.el + dy / g.s * 1.5));
    draw();
  });
  canvas.addEventListener("pointerup", (e) => {
    if (drag && !drag.moved) {
      const rect = canvas.getBoundingClientRect();
      aim = directionAt(e.clientX - rect.left, e.clientY - rect.top);
      if (status.state === "waiting" || status.state === "vibrating") send({ type: "point", direction: aim, trial: status.index });
      feedback("");
      render();
    }
    drag = null; canvas.style.cursor = "crosshair";
  });
  canvas.addEventListener("pointercancel", () => { drag = null; canvas.style.cursor = "crosshair"; });
  ui.confirm.addEventListener("click", confirmAim);
  ui.cont.addEventListener("click", () => send({ type: "continue" }));
  window.addEventListener("keydown", (e) => {
    if (e.key === "Enter") { e.preventDefault(); confirmAim(); return; }
    const step = 0.12;
    if (e.key === "ArrowLeft") view.az += step;
    else if (e.key === "ArrowRight") view.az -= step;
    else if (e.key === "ArrowUp") view.el = Math.min(1.45, view.el + step);
    else if (e.key === "ArrowDown") view.el = Math.max(-1.45, view.el - step);
    else return;
    e.preventDefault(); draw();
  });
  window.addEventListener("resize", resize);
  setInterval(() => { if (status.state === "break") render(); }, 500);

  // for tests and for tools that drive the page
  window.aeroPointing = {
    project: (p) => { const rect = canvas.getBoundingClientRect(); const q = project(norm(p));
                      return { x: rect.left + q.x, y: rect.top + q.y, depth: q.depth }; },
    directionAt: (x, y) => { const rect = canvas.getBoundingClientRect(); return directionAt(x - rect.left, y - rect.top); },
    get aim() { return aim; }, get status() { return status; },
    get lastAck() { return lastAck; }, get lastError() { return lastError; },
    get connected() { return !!socket && socket.readyState === 1; },
    view,
  };

  resize();
  render();
  connect();
})();
