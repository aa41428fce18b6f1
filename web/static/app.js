// mts-gcs operator panel: REST for commands, the /live WebSocket for state. Leaflet (vendored) for the map, works offline.
"use strict";
(() => {
  const VEH = ["leader", "follower_1", "follower_2"];
  const COLORS = { leader: "#ff9f1c", follower_1: "#3fa7ff", follower_2: "#4cd97b" };
  const ACTIVE = ["starting", "connecting", "planning", "uploading", "flying", "paused", "writing"];
  const SVGNS = "http://www.w3.org/2000/svg"; // the charts; the map is Leaflet (map.js)
  const $ = (id) => document.getElementById(id);

  const state = {
    config: null, scenarios: [], mapFor: null, map: null, run: null, planned: null, planId: null,
    planStatus: null, plans: [], massHist: [], beliefScale: 1, frames: 0, lastSeq: 0, dropped: 0,
    trackPts: {}, detectionShown: false, uploadJob: null, previewFor: null, logRunId: null,
  };
  window.mtsPanel = state; // inspected by the browser test and handy in the console

  // ------------------------------------------------------------------ helpers
  function svgEl(tag, attrs, parent) {
    const e = document.createElementNS(SVGNS, tag);
    for (const [k, v] of Object.entries(attrs || {})) e.setAttribute(k, v);
    if (parent) parent.appendChild(e);
    return e;
  }
  function clear(node) { while (node.firstChild) node.removeChild(node.firstChild); }
  function ptsAttr(arr) { return arr.map((p) => p[0].toFixed(1) + "," + p[1].toFixed(1)).join(" "); }
  function fmt(x, d = 1) { return x === null || x === undefined || Number.isNaN(x) ? "–" : Number(x).toFixed(d); }
  function isActive(phase) { return ACTIVE.includes(phase); }
  // the one time base a person reads: mission time, the leader's seconds since every vehicle was in AUTO
  function missionText(t) { return t === null || t === undefined ? "T –" : `T+${fmt(t, 1)} s`; }
  function utcClock(iso) { return iso ? iso.slice(11, 19) + "Z" : ""; }

  class ApiError extends Error {
    constructor(status, message) { super(message); this.status = status; }
  }
  function formatDetail(d) {
    if (!d) return "";
    if (typeof d.detail === "string") return d.detail;
    if (Array.isArray(d.detail)) return d.detail.map((e) => `${(e.loc || []).join(".")}: ${e.msg}`).join("; ");
    return JSON.stringify(d);
  }
  async function api(method, path, body) {
    const headers = {};
    if (body !== undefined) headers["Content-Type"] = "application/json";
    const token = $("token").value.trim();
    if (token) headers["Authorization"] = "Bearer " + token; // GETs too: plans, run, map reveal paths and the target
    let res;
    try {
      res = await fetch(path, { method, headers, body: body === undefined ? undefined : JSON.stringify(body) });
    } catch (err) {
      throw new ApiError(0, `${method} ${path}: server unreachable (${err.message})`);
    }
    let data = null;
    try { data = await res.json(); } catch (_) { data = null; }
    if (!res.ok) throw new ApiError(res.status, `${method} ${path} refused (${res.status}): ${formatDetail(data) || res.statusText}`);
    return data;
  }
  function showError(msg) {
    $("error-text").textContent = msg;
    $("error").classList.remove("hidden");
  }
  function hideError() { $("error").classList.add("hidden"); }
  async function guarded(fn) {
    try { hideError(); await fn(); } catch (err) { showError(err.message || String(err)); }
  }

  // ------------------------------------------------------------------ map (Leaflet, web/static/map.js)
  function drawHeat(b) {
    if (!b || !state.map) return;
    state.beliefScale = b.scale > 0 ? b.scale : 1;
    MtsMap.setBelief(b);
    $("mass-now").textContent = `mass ${fmt(b.mass, 3)}`;
  }

  async function loadMap(id) {
    if (!id || state.mapFor === id) return;
    state.mapFor = id;
    const m = await api("GET", `/scenarios/${encodeURIComponent(id)}/map`);
    state.map = m;
    MtsMap.setScenario(m);
    if (!state.run || !isActive(state.run.phase) || state.run.scenario_id !== id) drawHeat(m.prior);
    const W = m.width_m, H = m.height_m;
    const where = m.geo ? `origin ${m.geo.origin.lat_deg.toFixed(5)}, ${m.geo.origin.lon_deg.toFixed(5)}` : "no geo origin (local metres)";
    $("map-info").textContent = `${m.name}: ${(W / 1000).toFixed(1)} × ${(H / 1000).toFixed(1)} km, ${m.nx}×${m.ny} cells, Rs ${m.sensor_radius_m} m, ${where}`;
    redrawTracks();
    drawPlanned();
    drawTarget();
  }

  function redrawTracks() { MtsMap.setTracks(state.trackPts); }
  function addTracks(t) {
    if (t.reset) { state.trackPts = {}; }
    let changed = t.reset;
    for (const name of VEH) {
      const add = (t.points || {})[name] || [];
      if (!state.trackPts[name]) state.trackPts[name] = [];
      if (add.length) { state.trackPts[name].push(...add); changed = true; }
    }
    if (changed) redrawTracks();
  }

  function drawPlanned() {
    const lines = [];
    const runSegs = state.planned && state.planned.segments && state.planned.segments.length ? state.planned.segments : null;
    if (runSegs) {
      const cur = state.run && state.run.current_segment !== null ? state.run.current_segment : -1;
      for (const seg of runSegs) {
        for (const name of VEH) {
          const p = seg.paths[name];
          if (p && p.length) lines.push({ name, pts: p, opacity: seg.index >= cur ? 1.0 : 0.3, segment: seg.index });
        }
      }
    } else if (state.preview && state.preview.scenario_id === state.mapFor) {
      for (const name of VEH) {
        const p = state.preview.paths[name];
        if (p && p.length) lines.push({ name, pts: p, opacity: 0.7, preview: true });
      }
    }
    MtsMap.setPlanned(lines);
  }

  function drawTarget() {
    const det = state.run && state.run.detection;
    MtsMap.setTarget(det && state.map && state.run.scenario_id === state.mapFor ? det.position_m : null);
  }

  function updateMarkers(vehicles) { MtsMap.setVehicles(vehicles); }

  // ------------------------------------------------------------------ vehicle table
  function bar(frac, cls) {
    const f = frac === null || frac === undefined ? 0 : Math.max(0, Math.min(1, frac));
    return `<span class="bar ${cls || ""}"><span data-width="${(100 * f).toFixed(0)}%"></span></span>`;
  }
  // the CSP has no 'unsafe-inline' for styles: widths and colours are set through CSSOM, never as style attributes
  function applyWidths(el) {
    for (const s of el.querySelectorAll("[data-width]")) s.style.width = s.dataset.width;
    return el;
  }
  function updateTable(vehicles) {
    const tb = document.querySelector("#vehicle-table tbody");
    if (tb.children.length !== VEH.length) {
      clear(tb);
      for (const name of VEH) {
        const tr = document.createElement("tr");
        tr.dataset.name = name;
        tr.innerHTML = `<td class="name"><b></b>${name}</td><td class="link"></td><td class="mode"></td><td class="armed"></td><td class="mission"></td><td class="alt"></td><td class="speed"></td><td class="hb"></td><td class="upload"></td>`;
        tr.querySelector("td.name b").style.background = COLORS[name];
        tb.appendChild(tr);
      }
    }
    for (const v of vehicles) {
      const tr = tb.querySelector(`tr[data-name="${v.name}"]`);
      if (!tr) continue;
      const c = (k) => tr.querySelector("td." + k);
      c("link").textContent = v.link; c("link").className = "link " + v.link;
      c("mode").textContent = v.mode || "–"; c("mode").className = "mode " + (v.mode || "");
      c("armed").textContent = v.armed === null ? "–" : v.armed ? "armed" : "disarmed";
      const seq = v.mission_seq, total = v.mission_total, pct = v.mission_pct;
      c("mission").innerHTML = pct === null || pct === undefined ? `<span class="mtext">–</span>`
        : `${bar(pct / 100)}<span class="mtext">${Math.round(pct)}%</span>`;
      c("mission").title = seq === null || seq === undefined ? "" : `mission item ${seq} of ${total}`;
      applyWidths(c("mission"));
      tr.classList.toggle("lost", v.link === "lost");
      c("alt").textContent = v.alt_m === null || v.alt_m === undefined ? "–" : `${fmt(v.alt_m, 0)} m`;
      c("speed").textContent = v.speed_m_s === null ? "–" : `${fmt(v.speed_m_s)} m/s`;
      c("hb").textContent = v.heartbeat_age_s === null ? "–" : `${fmt(v.heartbeat_age_s)} s`;
      c("upload").innerHTML = v.upload_progress === null ? "–" : `${bar(v.upload_progress, "up")}${Math.round(100 * v.upload_progress)}%`;
      applyWidths(c("upload"));
    }
  }

  // ------------------------------------------------------------------ planner / mass charts
  function sparkline(svg, values, w, h) {
    clear(svg);
    const pts = values.map((v, i) => [i, v]).filter((p) => p[1] !== null && Number.isFinite(p[1]));
    if (pts.length < 2) { $("spark-label").textContent = ""; return; }
    const lo = Math.min(...pts.map((p) => p[1])), hi = Math.max(...pts.map((p) => p[1]));
    const n = values.length - 1 || 1, span = hi - lo || 1;
    const xy = pts.map((p) => [(p[0] / n) * (w - 4) + 2, h - 4 - ((p[1] - lo) / span) * (h - 8)]);
    svgEl("polyline", { points: ptsAttr(xy), fill: "none", stroke: "#ff9f1c", "stroke-width": 1.5, "vector-effect": "non-scaling-stroke" }, svg);
    $("spark-label").textContent = `best J ${fmt(hi, 1)} → ${fmt(lo, 1)} over ${values.length} iterations`;
  }
  function showPlanner(summary, source) {
    $("planner-source").textContent = source || "";
    if (!summary) return;
    $("st-segment").textContent = summary.index;
    $("st-iteration").textContent = `${summary.iterations_used} (conv. ${summary.converged_iteration})`;
    $("st-J").textContent = fmt(summary.J, 1);
    $("st-ET").textContent = fmt(summary.ET, 1);
    $("st-CB").textContent = fmt(summary.CB, 2);
    sparkline($("sparkline"), summary.best_J_per_iteration || [], 300, 60);
  }
  function drawMass() {
    const svg = $("mass-chart");
    clear(svg);
    const h = state.massHist;
    if (h.length < 1) return;
    const w = 300, H = 80, tmax = Math.max(...h.map((p) => p[0]), 1), m0 = Math.max(...h.map((p) => p[1]), 1e-9);
    const xy = h.map((p) => [2 + (p[0] / tmax) * (w - 4), H - 4 - (p[1] / m0) * (H - 16)]);
    svgEl("polyline", { points: ptsAttr(xy), fill: "none", stroke: "#3fa7ff", "stroke-width": 1.5, "vector-effect": "non-scaling-stroke" }, svg);
    $("mass-label").textContent = `${fmt(h[h.length - 1][1], 3)} at ${missionText(h[h.length - 1][0])}`;
  }

  // ------------------------------------------------------------------ events
  function addEvents(evs) {
    const ol = $("event-log");
    const atBottom = ol.scrollTop + ol.clientHeight >= ol.scrollHeight - 20;
    for (const e of evs) {
      // a new run starts a new log: the previous run's events and its highlighted detection go
      if (e.kind === "run" && e.data && e.data.run_id && e.data.run_id !== state.logRunId) {
        state.logRunId = e.data.run_id;
        clear(ol);
      }
      const li = document.createElement("li");
      li.className = e.kind;
      li.innerHTML = `<span class="t"></span><span class="u"></span><span class="k"></span><span class="m"></span>`;
      li.querySelector(".t").textContent = missionText(e.mission_s).padStart(10, " ");
      li.querySelector(".u").textContent = utcClock(e.utc);
      li.querySelector(".k").textContent = e.kind;
      li.querySelector(".m").textContent = e.message;
      ol.appendChild(li);
      if (e.kind === "plan_done" && e.data && e.data.plan_id === state.planId) fetchPreview(state.planId);
    }
    while (ol.children.length > 500) ol.removeChild(ol.firstChild);
    if (atBottom && evs.length) ol.scrollTop = ol.scrollHeight;
  }

  // ------------------------------------------------------------------ plans
  async function fetchPreview(id) {
    try {
      const plan = await api("GET", `/plans/${id}/result`);
      const paths = {};
      for (const name of VEH) paths[name] = (plan.trajectories[name] || []).filter((_, i) => i % 3 === 0).map((r) => [r[1], r[2]]);
      state.preview = { scenario_id: state.planScenario, paths };
      drawPlanned();
    } catch (err) { showError(err.message); }
  }
  function showPlans(plans) {
    state.plans = plans;
    const job = plans.find((p) => p.id === state.planId) || plans[plans.length - 1];
    if (!job) return;
    state.planStatus = job.id === state.planId ? job.status : state.planStatus;
    const p = job.progress;
    if (runPlanShown()) { updateButtons(); return; } // a run's own plan is what the line tells
    $("plan-status").textContent = `plan ${job.id} (${job.scenario_id}, ${job.optimizer}, seed ${job.seed}): ${job.status}` +
      (p.segments_done ? `, ${p.segments_done} segments, mass ${fmt(p.remaining_mass, 3)}` : "") +
      (job.stop_reason ? ` — ${job.stop_reason}` : "") + (job.error ? ` — ${job.error}` : "");
    const runHasSegments = state.planned && state.planned.summaries && state.planned.summaries.length;
    if (!runHasSegments && job.segments && job.segments.length) showPlanner(job.segments[job.segments.length - 1], `plan ${job.id}`);
    updateButtons();
  }

  // the planner line during (and after) a run tells that run's segments, not an offline plan
  function runPlanShown() {
    const segs = state.planned && state.planned.segments ? state.planned.segments.length : 0;
    if (!state.run || !state.run.id || !segs) return false;
    if (state.offlinePlanAsked && !isActive(state.run.phase)) return false; // a plan asked for after the run
    const cur = state.run.current_segment;
    $("plan-status").textContent = `run ${state.run.id} (${state.run.optimizer}, seed ${state.run.seed}): ` +
      `${segs} segment${segs === 1 ? "" : "s"} planned` + (cur === null || cur === undefined ? "" : `, flying segment ${cur}`) +
      (isActive(state.run.phase) ? "" : ` — ${state.run.phase}`);
    return true;
  }

  // ------------------------------------------------------------------ buttons
  function updateButtons() {
    const phase = state.run ? state.run.phase : "idle";
    const active = isActive(phase);
    const uploading = state.uploadJob && state.uploadJob.status === "running";
    $("btn-start").disabled = active || uploading;
    $("btn-start").title = active ? `a run is ${phase}: abort it or wait for its end` : uploading ? "a mission upload is running"
      : "start the closed-loop search (POST /run)";
    $("btn-pause").disabled = phase !== "flying";
    $("btn-resume").disabled = phase !== "paused";
    $("btn-abort").disabled = !active || phase === "writing";
    $("btn-upload").disabled = active || uploading || !(state.planId && state.planStatus === "done");
    const pill = $("phase");
    pill.textContent = phase + (state.run && state.run.found ? " · found" : "");
    pill.className = "pill " + phase;
    const run = state.run;
    const auto = run && run.auto_utc ? ` · AUTO ${utcClock(run.auto_utc)} UTC` : "";
    $("mission-clock").textContent = (run && run.id ? missionText(run.mission_time_s) : "T –") + auto;
  }

  // ------------------------------------------------------------------ live frames
  function handleFrame(f) {
    state.frames += 1;
    if (state.lastSeq && f.seq !== state.lastSeq + 1) state.dropped += f.seq - state.lastSeq - 1;
    state.lastSeq = f.seq;
    const prevRun = state.run;
    state.run = f.run;
    if (f.run && f.run.id && (!prevRun || prevRun.id !== f.run.id)) newRunShown(prevRun);
    if (f.run && f.run.id && isActive(f.run.phase) && f.run.scenario_id !== state.mapFor) {
      loadMap(f.run.scenario_id).catch((e) => showError(e.message));
    }
    if (f.planned) {
      state.planned = f.planned;
      drawPlanned();
      const s = f.planned.summaries;
      if (s && s.length) showPlanner(s[s.length - 1], `run ${f.run.id}`);
      runPlanShown();
    } else if (prevRun && f.run && prevRun.current_segment !== f.run.current_segment) {
      drawPlanned();
    }
    updateMarkers(f.vehicles);
    updateTable(f.vehicles);
    if (f.tracks) addTracks(f.tracks);
    if (f.belief && f.belief.scenario_id === state.mapFor) drawHeat(f.belief);
    if (f.mass_history) {
      if (f.mass_history.reset) state.massHist = [];
      state.massHist.push(...f.mass_history.points);
      drawMass();
    }
    if (f.events && f.events.length) addEvents(f.events);
    if (f.plans) showPlans(f.plans);
    runPlanShown();
    state.uploadJob = f.upload;
    const detected = !!(f.run && f.run.detection);
    if (detected !== state.detectionShown) { state.detectionShown = detected; drawTarget(); }
    updateButtons();
  }

  // another run than the one shown (started here or by another client): nothing of the last one stays
  function newRunShown(prevRun) {
    state.offlinePlanAsked = false;
    if (prevRun && prevRun.id) {
      if (!(state.planned && state.planned.run_id === state.run.id)) { state.planned = null; drawPlanned(); }
      state.detectionShown = false;
    }
    drawTarget();
  }

  // the token goes in a subprotocol: a browser cannot set headers on a WebSocket (see web/routes/live.py)
  function b64url(text) {
    let bin = "";
    for (const b of new TextEncoder().encode(text)) bin += String.fromCharCode(b);
    return btoa(bin).replace(/\+/g, "-").replace(/\//g, "_").replace(/=+$/, "");
  }
  let live = null, retry = null;
  function connect() {
    clearTimeout(retry);
    const proto = location.protocol === "https:" ? "wss:" : "ws:";
    const token = $("token").value.trim();
    const protocols = ["mts-gcs.live"];
    if (token) protocols.push("mts-gcs.bearer." + b64url(token));
    const ws = new WebSocket(`${proto}//${location.host}/live`, protocols);
    live = ws;
    ws.onopen = () => { $("conn").textContent = "live"; $("conn").className = "pill on"; $("conn").title = "live WebSocket"; state.lastSeq = 0; };
    ws.onmessage = (ev) => {
      try { handleFrame(JSON.parse(ev.data)); } catch (err) { console.error(err); }
    };
    ws.onclose = (ev) => {
      if (live !== ws) return; // replaced by a new connection (token changed)
      state.liveClose = ev.code;
      if (ev.code === 1008) {
        $("conn").textContent = "live: token?"; $("conn").className = "pill off refused";
        $("conn").title = "the server refused the live connection: enter the token";
        retry = setTimeout(connect, 5000);
      } else {
        $("conn").textContent = "offline"; $("conn").className = "pill off";
        retry = setTimeout(connect, 1000);
      }
    };
  }
  function reconnect() {
    const old = live;
    live = null;
    if (old) old.close();
    connect();
  }

  // ------------------------------------------------------------------ controls
  function selected() { return $("scenario").value; }
  function bindControls() {
    $("error-close").onclick = hideError;
    $("scenario").onchange = () => guarded(async () => {
      if (!(state.run && isActive(state.run.phase))) { state.mapFor = null; await loadMap(selected()); }
    });
    $("token").onchange = () => {
      localStorage.setItem("mts-gcs-token", $("token").value);
      reconnect();
      state.mapFor = null;
      guarded(() => loadMap(selected())); // the map (and the target) needs the token too
    };
    $("btn-plan").onclick = () => guarded(async () => {
      const job = await api("POST", "/plans", { scenario_id: selected(), optimizer: $("optimizer").value, seed: Number($("seed").value) });
      state.planId = job.id; state.planStatus = job.status; state.planScenario = job.scenario_id;
      state.offlinePlanAsked = true;
      showPlans([...state.plans, job]);
    });
    $("btn-upload").onclick = () => guarded(async () => {
      state.uploadJob = await api("POST", "/missions", { plan_id: state.planId, fence: true });
      updateButtons();
    });
    $("btn-start").onclick = () => guarded(async () => {
      const opt = $("optimizer").value;
      state.planned = null; state.preview = null; state.massHist = []; state.detectionShown = false;
      state.run = await api("POST", "/run", { scenario_id: selected(), optimizer: opt, seed: Number($("seed").value) });
      drawTarget(); drawPlanned(); drawMass();
      state.mapFor = null;
      await loadMap(selected());
      updateButtons();
    });
    $("btn-pause").onclick = () => guarded(async () => { state.run = (await api("POST", "/run/pause")).run; updateButtons(); });
    $("btn-resume").onclick = () => guarded(async () => { state.run = (await api("POST", "/run/resume")).run; updateButtons(); });
    $("btn-abort").onclick = () => { $("confirm-abort").showModal(); };
    $("confirm-abort").addEventListener("close", () => {
      if ($("confirm-abort").returnValue !== "abort") return;
      guarded(async () => { state.run = (await api("POST", "/run/abort")).run; updateButtons(); });
    });
  }

  async function init() {
    bindControls();
    updateTable(VEH.map((name) => ({ name, link: "none", mode: null, armed: null, mission_seq: null, mission_total: null, alt_m: null, speed_m_s: null, heartbeat_age_s: null, upload_progress: null, x_m: null, y_m: null })));
    await guarded(async () => {
      state.config = await api("GET", "/config");
      MtsMap.create("map", state.config);
      if (state.config.auth_required) {
        $("token-box").classList.remove("hidden");
        $("token").value = localStorage.getItem("mts-gcs-token") || "";
      }
      const sc = await api("GET", "/scenarios");
      state.scenarios = sc.scenarios;
      const sel = $("scenario");
      for (const s of sc.scenarios) {
        const o = document.createElement("option");
        o.value = s.id; o.textContent = `${s.name}${s.source === "uploaded" ? " (uploaded)" : ""}`;
        sel.appendChild(o);
      }
      const pref = sc.scenarios.find((s) => s.id === "scenario-2") || sc.scenarios[0];
      if (pref) { sel.value = pref.id; await loadMap(pref.id); }
    });
    connect();
  }
  document.addEventListener("DOMContentLoaded", init);
})();
