// A gaze table beside a scene video (the command line's --gaze ... --video ...): opened
// with how to read it, and its clock lined up by eye. The offset is set, nudged by a
// frame or 10 ms, or taken from the suggestion where the clocks do not meet; the server
// reads the table again with it, so the frame's gaze dots move at once, before any mapping.
const $ = (id) => document.getElementById(id);

export class TablePanel {
  constructor(host) {
    this.host = host; // { api, say, opened(rec), changed() }
    this.rid = null; this.info = null;
    this.pending = null; // the offset being sent, so that the box's change and its button send it once
    this.wire();
  }

  wire() {
    $("table-add").onclick = () => this.open();
    $("offset-set").onclick = () => this.set(+$("offset").value);
    $("offset").onchange = () => this.set(+$("offset").value);
    const frame = () => 1 / (this.info ? this.info.frame_rate : 30);
    $("offset-frame-back").onclick = () => this.set(this.info.offset - frame());
    $("offset-frame-on").onclick = () => this.set(this.info.offset + frame());
    $("offset-ms-back").onclick = () => this.set(this.info.offset - 0.01);
    $("offset-ms-on").onclick = () => this.set(this.info.offset + 0.01);
    $("offset-suggested").onclick = () => this.set(this.info.suggested_offset);
  }

  async open() {
    const json = { gaze: $("table-gaze").value, video: $("table-video").value,
      camera: $("table-camera").value || null, columns: $("table-columns").value,
      time_unit: $("table-unit").value, coords: $("table-coords").value, origin: $("table-origin").value };
    try {
      const rec = await this.host.api("/api/recordings", { method: "POST", json });
      this.host.say(`opened ${rec.name}`, true);
      await this.host.opened(rec);
    } catch (e) { this.host.say(e.message); }
  }

  show(rid, info) {
    this.rid = rid; this.info = info;
    $("clock-box").hidden = info.offset === null;
    if (info.offset === null) return;
    $("offset").value = +info.offset.toFixed(6);
    const button = $("offset-suggested");
    button.hidden = info.suggested_offset === null;
    if (info.suggested_offset !== null) {
      button.textContent = `line up the starts: ${info.suggested_offset.toFixed(3)} s`;
    }
  }

  async set(offset) {
    if (!Number.isFinite(offset)) return this.host.say("the offset is a number of seconds");
    offset = Math.round(offset * 1e6) / 1e6;
    if (offset === (this.pending ?? this.info?.offset)) return;
    this.pending = offset;
    try {
      await this.host.api(`/api/recordings/${this.rid}/settings`, { method: "PUT", json: { offset } });
      await this.host.changed();
      this.host.say(`gaze clock offset ${offset.toFixed(3)} s`, true);
    } catch (e) { this.host.say(e.message); } finally { this.pending = null; }
  }
}
