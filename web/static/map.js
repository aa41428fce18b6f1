// mts-gcs panel map: Leaflet (vendored in /static/vendor/leaflet, no CDN) in the scenario's WGS84 lat/lon.
// The server sends positions in the planner's local metres plus a cubic local -> lat/lon fit
// (web/geo_view.py, worst error reported as geo.residual_m); toLatLng evaluates it. Without a tile URL
// (serve --tiles) the background is a plain lat/lon graticule, so the panel works offline.
"use strict";
window.MtsMap = (() => {
  const VEH = ["leader", "follower_1", "follower_2"];
  const COLORS = { leader: "#ff9f1c", follower_1: "#3fa7ff", follower_2: "#4cd97b" };
  const STOPS = [[13, 8, 135], [126, 3, 168], [204, 71, 120], [248, 149, 64], [240, 249, 33]];
  const M = {
    map: null, geo: null, scen: null, layers: {}, cells: [], vehicles: {}, tracks: {}, canvas: null,
    graticule: null, readout: null, noOrigin: false,
  };

  function colour(t) {
    t = Math.max(0, Math.min(1, t));
    const x = t * (STOPS.length - 1), i = Math.min(Math.floor(x), STOPS.length - 2), f = x - i;
    const c = STOPS[i].map((v, k) => Math.round(v + f * (STOPS[i + 1][k] - v)));
    return `rgb(${c[0]},${c[1]},${c[2]})`;
  }

  // local metres -> [lat, lon]
  function toLatLng(x, y) {
    const g = M.geo;
    if (!g) return [y / 111320, x / 111320]; // no origin: metres drawn at 0 deg, 0 deg (said on the map)
    const u = x / g.width_m, v = y / g.height_m;
    let lat = g.origin.lat_deg, lon = g.origin.lon_deg;
    for (let k = 0; k < g.terms.length; k++) {
      const b = Math.pow(u, g.terms[k][0]) * Math.pow(v, g.terms[k][1]);
      lat += g.lat[k] * b; lon += g.lon[k] * b;
    }
    return [lat, lon];
  }
  const ll = (pts) => pts.map((p) => toLatLng(p[0], p[1]));

  function create(divId, config) {
    const map = L.map(divId, { zoomSnap: 0.25, preferCanvas: false, attributionControl: !!config.tiles_url });
    M.map = map;
    M.canvas = L.canvas({ padding: 0.2 });
    M.tiles = !!config.tiles_url;
    if (config.tiles_url) {
      L.tileLayer(config.tiles_url, { maxZoom: 19, attribution: "tiles: " + new URL(config.tiles_url.replace(/[{}]/g, "")).host }).addTo(map);
    } else {
      map.on("moveend zoomend", drawGraticule);
    }
    L.control.scale({ metric: true, imperial: false, position: "bottomright" }).addTo(map);
    const Readout = L.Control.extend({
      onAdd() { const d = L.DomUtil.create("div", "latlon-readout"); d.id = "latlon-readout"; d.textContent = "–"; return d; },
    });
    new Readout({ position: "bottomleft" }).addTo(map);
    M.readout = document.getElementById("latlon-readout");
    map.on("mousemove", (e) => {
      const { lat, lng } = e.latlng;
      M.readout.textContent = M.noOrigin ? "no geo origin: local metres" :
        `${Math.abs(lat).toFixed(6)}° ${lat >= 0 ? "N" : "S"}  ${Math.abs(lng).toFixed(6)}° ${lng >= 0 ? "E" : "W"}`;
    });
    for (const k of ["belief", "fence", "obstacles", "grown", "tracks", "planned", "start", "vehicles", "target"]) {
      M.layers[k] = L.layerGroup().addTo(map);
    }
    map.setView([0, 0], 2);
    return map;
  }

  function drawGraticule() {
    const map = M.map;
    if (M.graticule) M.graticule.remove();
    const g = L.layerGroup();
    const b = map.getBounds(), span = Math.max(b.getNorth() - b.getSouth(), b.getEast() - b.getWest());
    const steps = [10, 5, 2, 1, 0.5, 0.2, 0.1, 0.05, 0.02, 0.01, 0.005, 0.002, 0.001, 0.0005];
    const step = steps.find((s) => span / s >= 4) || steps[steps.length - 1];
    const dec = Math.max(0, Math.ceil(-Math.log10(step)));
    const opts = { color: "#3a4450", weight: 1, interactive: false, className: "graticule" };
    for (let lat = Math.ceil(b.getSouth() / step) * step; lat <= b.getNorth(); lat += step) {
      L.polyline([[lat, b.getWest()], [lat, b.getEast()]], opts).addTo(g);
      L.marker([lat, b.getWest()], { interactive: false, icon: L.divIcon({ className: "grat-label", html: lat.toFixed(dec) + "°", iconSize: null }) }).addTo(g);
    }
    for (let lon = Math.ceil(b.getWest() / step) * step; lon <= b.getEast(); lon += step) {
      L.polyline([[b.getSouth(), lon], [b.getNorth(), lon]], opts).addTo(g);
      L.marker([b.getSouth() + 0.04 * (b.getNorth() - b.getSouth()), lon], { interactive: false, icon: L.divIcon({ className: "grat-label bottom", html: lon.toFixed(dec) + "°", iconSize: null }) }).addTo(g);
    }
    g.addTo(map);
    g.eachLayer((l) => l.bringToBack && l.bringToBack());
    M.graticule = g;
  }

  function setScenario(m) {
    M.scen = m; M.geo = m.geo; M.noOrigin = !m.geo;
    for (const k of ["belief", "fence", "obstacles", "grown", "start", "vehicles", "target", "planned", "tracks"]) M.layers[k].clearLayers();
    const W = m.width_m, H = m.height_m;
    L.polygon(ll(m.geofence_m), { color: "#e5484d", weight: 2, dashArray: "8 5", fill: false, className: "geofence", interactive: false }).addTo(M.layers.fence);
    for (const ob of m.obstacles) {
      L.polygon(ll(ob.polygon_m), { color: "#70777f", weight: 1, fillColor: "#4a4f57", fillOpacity: 0.9, className: "obstacle" })
        .bindTooltip(ob.name).addTo(M.layers.obstacles);
    }
    for (const g of m.grown_obstacles_m) {
      L.polygon(ll(g), { color: "#f0a04b", weight: 1.5, dashArray: "5 4", fillColor: "#f0a04b", fillOpacity: 0.12, className: "grown", interactive: false }).addTo(M.layers.grown);
    }
    const s = m.start, Lm = Math.max(W, H) / 40, h = (s.heading_deg * Math.PI) / 180;
    L.circleMarker(toLatLng(s.x_m, s.y_m), { radius: 5, color: "#fff", weight: 1.5, fill: false, className: "start" }).bindTooltip("start").addTo(M.layers.start);
    L.polyline([toLatLng(s.x_m, s.y_m), toLatLng(s.x_m + Lm * Math.cos(h), s.y_m + Lm * Math.sin(h))], { color: "#fff", weight: 1.5, interactive: false }).addTo(M.layers.start);
    // belief cells: one polygon each on a canvas (their corners follow the projection, not a lat/lon box)
    M.cells = [];
    const dx = W / m.nx, dy = H / m.ny;
    for (let j = 0; j < m.ny; j++) {
      for (let i = 0; i < m.nx; i++) {
        const x0 = i * dx, y0 = j * dy;
        const c = L.polygon(ll([[x0, y0], [x0 + dx, y0], [x0 + dx, y0 + dy], [x0, y0 + dy]]),
          { renderer: M.canvas, stroke: false, fillOpacity: 0.8, fillColor: "#000", interactive: false });
        c.addTo(M.layers.belief);
        M.cells.push(c);
      }
    }
    for (const name of VEH) {
      const icon = L.divIcon({
        className: "vehicle-icon", iconSize: [24, 24], iconAnchor: [12, 12],
        html: `<div class="vehicle" data-name="${name}" data-visible="0"><svg viewBox="-12 -12 24 24" width="24" height="24"><path d="M 10 0 L -7 6 L -3.5 0 L -7 -6 Z" fill="${COLORS[name]}" stroke="#000" stroke-width="1"/></svg></div>`,
      });
      M.vehicles[name] = {
        marker: L.marker([0, 0], { icon, keyboard: false, title: name }),
        disk: L.circle([0, 0], { radius: m.sensor_radius_m, color: COLORS[name], weight: 1, fillOpacity: 0.18, interactive: false }),
        shown: false,
      };
    }
    const bounds = L.latLngBounds(ll(m.geofence_m));
    M.map.fitBounds(bounds.pad(0.03));
    if (!M.tiles) drawGraticule();
  }

  function setBelief(b) {
    if (!M.scen || !M.cells.length) return;
    const scale = b.scale > 0 ? b.scale : 1;
    for (let j = 0; j < b.ny; j++) {
      const row = b.cells[j];
      for (let i = 0; i < b.nx; i++) {
        const v = Math.sqrt(Math.max(0, row[i]) / scale);
        const c = M.cells[j * b.nx + i];
        if (c) c.setStyle({ fillColor: colour(v), fillOpacity: v < 0.02 ? 0.25 : 0.8 });
      }
    }
  }

  function setTracks(trackPts) {
    for (const name of VEH) {
      const pts = ll(trackPts[name] || []);
      if (!M.tracks[name] || !M.layers.tracks.hasLayer(M.tracks[name])) {
        M.tracks[name] = L.polyline(pts, { color: COLORS[name], opacity: 0.6, weight: 2, className: `track track-${name}`, interactive: false }).addTo(M.layers.tracks);
      } else {
        M.tracks[name].setLatLngs(pts);
      }
    }
  }

  // lines: [{name, pts (local m), opacity, segment, preview}]
  function setPlanned(lines) {
    M.layers.planned.clearLayers();
    for (const l of lines) {
      L.polyline(ll(l.pts), { color: COLORS[l.name], opacity: l.opacity, weight: 2.2, dashArray: "6 5", interactive: false, className: l.preview ? "planned preview" : "planned" }).addTo(M.layers.planned);
    }
  }

  function setTarget(xy) {
    M.layers.target.clearLayers();
    if (!xy) return;
    const icon = L.divIcon({ className: "target-icon", iconSize: [26, 26], iconAnchor: [13, 13], html: '<div id="target-marker">★</div>' });
    L.marker(toLatLng(xy[0], xy[1]), { icon, title: "detection" }).addTo(M.layers.target);
  }

  function setVehicles(vehicles) {
    for (const v of vehicles) {
      const mk = M.vehicles[v.name];
      if (!mk) continue;
      if (v.x_m === null || v.y_m === null) {
        if (mk.shown) { mk.marker.remove(); mk.disk.remove(); mk.shown = false; }
        continue;
      }
      const p = toLatLng(v.x_m, v.y_m);
      mk.marker.setLatLng(p); mk.disk.setLatLng(p);
      if (!mk.shown) { mk.disk.addTo(M.layers.vehicles); mk.marker.addTo(M.layers.vehicles); mk.shown = true; }
      const el = mk.marker.getElement() && mk.marker.getElement().querySelector(".vehicle");
      if (!el) continue;
      el.classList.toggle("lost", v.link === "lost"); // last known position, greyed while the link is down
      el.querySelector("svg").style.transform = `rotate(${-(v.heading_deg || 0)}deg)`;
      el.dataset.visible = "1";
      el.dataset.lat = p[0].toFixed(9); el.dataset.lon = p[1].toFixed(9);
      el.dataset.x = v.x_m.toFixed(3); el.dataset.y = v.y_m.toFixed(3);
    }
  }

  return { M, create, setScenario, setBelief, setTracks, setPlanned, setTarget, setVehicles, toLatLng };
})();
