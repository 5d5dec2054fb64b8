// Runs the interactive view of an index.html on a recording canvas (no browser): prints the
// drawing operations of the first frame and of the frame after a drag, as JSON.
const fs = require("fs");
const page = fs.readFileSync(process.argv[2], "utf8");
const data = page.match(/<script type='application\/json' id='rig-data'>([\s\S]*?)<\/script>/)[1];
const code = page.match(/<script>([\s\S]*?)<\/script>/)[1];
let ops = [];
const frames = [];
const ctx = {
  clearRect() { if (ops.length) frames.push(ops); ops = []; },
  beginPath() { ops.push(["begin"]); }, closePath() {}, setLineDash() {},
  moveTo(x, y) { ops.push(["M", x, y]); }, lineTo(x, y) { ops.push(["L", x, y]); },
  stroke() { ops.push(["stroke", this.strokeStyle, this.lineWidth]); }, fill() { ops.push(["fill", this.fillStyle]); },
  arc(x, y) { ops.push(["arc", x, y]); }, fillText(t, x, y) { ops.push(["text", t, x, y]); },
};
const listeners = {};
const canvas = { width: 900, height: 640, getContext() { return ctx; }, addEventListener(n, f) { listeners[n] = f; } };
const angles = { textContent: "" };
const seen = [];
global.document = {
  getElementById(id) { return id === "rig-data" ? { textContent: data } : id === "rig-view" ? canvas : angles; },
  querySelectorAll() { return []; },
};
global.window = { addEventListener(n, f) { listeners["window." + n] = f; } };
new Function(code)();
seen.push(angles.textContent);
listeners.mousedown({ clientX: 100, clientY: 100 });
listeners["window.mousemove"]({ clientX: 160, clientY: 130 });
listeners["window.mouseup"]({});
seen.push(angles.textContent);
frames.push(ops);
process.stdout.write(JSON.stringify({ frames: frames, angles: seen }));
