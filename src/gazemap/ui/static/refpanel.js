// The reference panel: the reference image (or undistorted keyframe) with zoom and pan,
// its AOIs drawn, clicked and dragged, the mapped gaze of the frame on screen, and the
// fixation being corrected (a click on the image places it).
const $ = (id) => document.getElementById(id);

export class RefPanel {
  constructor(host) {
    this.host = host;
    this.canvas = $("ref-canvas");
    this.ctx = this.canvas.getContext("2d");
    this.img = new Image();
    this.img.onload = () => { this.fit(); this.draw(); };
    this.rid = null; this.rec = null; this.name = null; this.aois = [];
    this.pending = null; this.overlay = null; this.fixation = null; this.result = null;
    this.view = { scale: 1, ox: 0, oy: 0 };
    this.wire();
  }

  setRecording(rid, rec, select) {
    this.rid = rid; this.rec = rec;
    const names = rec.references.map((r) => r.name);
    $("refs").replaceChildren(...names.map((n) => { const o = document.createElement("option"); o.textContent = n; return o; }));
    this.show(select && names.includes(select) ? select : names[0] || null);
  }

  show(name) {
    this.name = name; this.pending = null;
    $("refs").value = name || "";
    this.aois = name ? structuredClone(this.rec.aois[name] || []) : [];
    this.listAois();
    if (name) this.img.src = `/api/recordings/${this.rid}/references/${encodeURIComponent(name)}.png`;
    else { this.img.removeAttribute("src"); this.draw(); }
    this.showHeatmap();
  }

  setResult(result) { this.result = result; this.showHeatmap(); }
  setOverlay(overlay) { this.overlay = overlay; this.draw(); }
  setFixation(f) { this.fixation = f; this.draw(); }

  showHeatmap() {
    for (const kind of ["heatmap", "scanpath"]) {
      const img = $(kind);
      if (this.result && this.name && this.result.references.includes(this.name)) {
        img.src = `/api/recordings/${this.rid}/${kind}/${encodeURIComponent(this.name)}.png?v=${Date.now()}`;
      } else img.removeAttribute("src");
    }
  }

  fit() {
    const w = this.img.naturalWidth, h = this.img.naturalHeight;
    const scale = Math.min(this.canvas.width / w, this.canvas.height / h);
    this.view = { scale, ox: (this.canvas.width - w * scale) / 2, oy: (this.canvas.height - h * scale) / 2 };
  }

  toScreen([x, y]) { const v = this.view; return [v.ox + (x + 0.5) * v.scale, v.oy + (y + 0.5) * v.scale]; }
  toImage(sx, sy) { const v = this.view; return [(sx - v.ox) / v.scale - 0.5, (sy - v.oy) / v.scale - 0.5]; }

  draw() {
    const ctx = this.ctx, c = this.canvas;
    ctx.clearRect(0, 0, c.width, c.height);
    if (!this.name || !this.img.complete || !this.img.naturalWidth) return;
    const v = this.view;
    ctx.drawImage(this.img, v.ox, v.oy, this.img.naturalWidth * v.scale, this.img.naturalHeight * v.scale);
    const poly = (pts, colour, close = true) => {
      ctx.strokeStyle = colour; ctx.lineWidth = 2; ctx.beginPath();
      pts.forEach((p, i) => { const [x, y] = this.toScreen(p); i ? ctx.lineTo(x, y) : ctx.moveTo(x, y); });
      if (close) ctx.closePath();
      ctx.stroke();
      for (const p of pts) { const [x, y] = this.toScreen(p); ctx.fillStyle = colour; ctx.fillRect(x - 3, y - 3, 6, 6); }
    };
    for (const a of this.aois) {
      poly(a.corners, "#ffd92f");
      const [x, y] = this.toScreen(a.corners[0]);
      ctx.fillStyle = "#000"; ctx.font = "12px sans-serif"; ctx.fillText(a.name, x + 4, y + 14);
    }
    if (this.pending) poly(this.pending, "#00e5ff", false);
    for (const s of (this.overlay ? this.overlay.gaze : [])) {
      if (s.reference !== this.name || s.ref_x === null) continue;
      const [x, y] = this.toScreen([s.ref_x, s.ref_y]);
      ctx.fillStyle = s.status === "mapped" ? "#2ca02c" : "#ff7f0e";
      ctx.beginPath(); ctx.arc(x, y, 5, 0, 2 * Math.PI); ctx.fill();
    }
    const f = this.fixation;
    if (f) {
      const c2 = f.correction;
      const placed = Boolean(c2 && c2.reference);
      const at = placed ? (c2.reference === this.name ? [c2.x, c2.y] : null)
        : !(c2 && c2.off_reference) && f.reference === this.name && f.ref_x !== null ? [f.ref_x, f.ref_y] : null;
      if (at) {
        const [x, y] = this.toScreen(at);
        ctx.strokeStyle = placed ? "#d62728" : "#1f77b4"; ctx.lineWidth = 3;
        ctx.beginPath(); ctx.moveTo(x - 10, y); ctx.lineTo(x + 10, y); ctx.moveTo(x, y - 10); ctx.lineTo(x, y + 10); ctx.stroke();
      }
    }
  }

  listAois() {
    $("aoi-list").replaceChildren(...this.aois.map((a, i) => {
      const li = document.createElement("li");
      li.textContent = a.name;
      const x = document.createElement("span");
      x.textContent = "remove"; x.title = "remove this AOI";
      x.onclick = () => { this.aois.splice(i, 1); this.save(); };
      li.append(x);
      return li;
    }));
  }

  async save() {
    try {
      await this.host.api(`/api/recordings/${this.rid}/aois/${encodeURIComponent(this.name)}`,
        { method: "PUT", json: { aois: this.aois } });
      this.rec = await this.host.reload();
      this.listAois(); this.draw();
      this.host.say(`AOIs of ${this.name} saved`, true);
    } catch (e) { this.host.say(e.message); }
  }

  cornerAt(sx, sy) {
    for (const a of this.aois) for (let k = 0; k < 4; k++) {
      const [x, y] = this.toScreen(a.corners[k]);
      if (Math.hypot(x - sx, y - sy) < 8) return [a, k];
    }
    return null;
  }

  click(sx, sy) {
    const p = this.toImage(sx, sy);
    if (this.pending) {
      this.pending.push(p);
      if (this.pending.length === 4) {
        const field = $("aoi-name");
        const name = field.value.trim() || `aoi${this.aois.length + 1}`;
        this.aois = this.aois.filter((a) => a.name !== name).concat([{ name, corners: this.pending }]);
        this.pending = null;
        field.value = `aoi${this.aois.length + 1}`;
        this.save();
      }
      this.draw();
    } else if (this.fixation) {
      this.host.correct({ reference: this.name, x: p[0], y: p[1] });
    }
  }

  wire() {
    const c = this.canvas;
    let drag = null;
    c.addEventListener("wheel", (e) => {
      e.preventDefault();
      const k = e.deltaY < 0 ? 1.25 : 0.8, v = this.view;
      v.ox = e.offsetX - (e.offsetX - v.ox) * k; v.oy = e.offsetY - (e.offsetY - v.oy) * k; v.scale *= k;
      this.draw();
    });
    c.addEventListener("mousedown", (e) => {
      const corner = this.pending ? null : this.cornerAt(e.offsetX, e.offsetY);
      drag = { x: e.offsetX, y: e.offsetY, moved: false, corner, ox: this.view.ox, oy: this.view.oy };
    });
    c.addEventListener("mousemove", (e) => {
      if (!drag) return;
      if (Math.hypot(e.offsetX - drag.x, e.offsetY - drag.y) > 3) drag.moved = true;
      if (!drag.moved) return;
      if (drag.corner) drag.corner[0].corners[drag.corner[1]] = this.toImage(e.offsetX, e.offsetY);
      else { this.view.ox = drag.ox + e.offsetX - drag.x; this.view.oy = drag.oy + e.offsetY - drag.y; }
      this.draw();
    });
    c.addEventListener("mouseup", (e) => {
      const d = drag; drag = null;
      if (!d) return;
      if (d.moved && d.corner) this.save();
      else if (!d.moved) this.click(e.offsetX, e.offsetY);
    });
    $("refs").onchange = () => this.show($("refs").value);
    $("new-aoi").onclick = () => { this.pending = []; this.host.say("click the AOI's four corners on the reference", true); };
    $("add-ref").onclick = () => this.add({ method: "POST", json: { path: $("add-ref-path").value } });
    $("upload").onchange = () => {
      const file = $("upload").files[0];
      if (file) this.add({ method: "POST", body: file, headers: { "Content-Type": "application/octet-stream" } }, file.name);
    };
    $("remove-ref").onclick = async () => {
      if (!this.name) return;
      await this.host.api(`/api/recordings/${this.rid}/references/${encodeURIComponent(this.name)}`, { method: "DELETE" });
      this.setRecording(this.rid, await this.host.reload());
    };
    $("copy-aois").onclick = async () => {
      try {
        const r = await this.host.api(`/api/recordings/${this.rid}/aois/${encodeURIComponent(this.name)}/copy`,
          { method: "POST", json: { to: this.host.others() } });
        this.host.say(`AOIs copied to ${r.copied.length} recording(s)`, true);
      } catch (e) { this.host.say(e.message); }
    };
  }

  async add(options, filename = "") {
    if (!this.rid) return this.host.say("open a recording first");
    try {
      const q = filename ? `?filename=${encodeURIComponent(filename)}` : "";
      const ref = await this.host.api(`/api/recordings/${this.rid}/references${q}`, options);
      this.setRecording(this.rid, await this.host.reload(), ref.name);
      this.host.say(`reference ${ref.name} added`, true);
    } catch (e) { this.host.say(e.message); }
  }
}
