// @ts-check
/**
 * The renderer's benchmark: synthetic frames, built in the page in the server's binary layout,
 * go through the same decode and render path as the live streams (`RobotState.handleText` and
 * `handleBinary`, then the map view) at the streams' full rates, while the page counts frames.
 * Live messages are set aside meanwhile, and a fresh keyframe is asked for afterwards.
 * Run it from the console or a test: `await botlab.benchmark({seconds: 5})`.
 * @module
 */

import { castScan, encodeDelta, encodeKeyframe, encodeParticles, encodeScan, syntheticMaze } from './synthetic.js';
import { STREAMS } from './protocol.js';

/** @typedef {import('./main.js').App} App */

/**
 * @typedef {object} BenchOptions
 * @property {number} [seconds]
 * @property {number} [width] map cells
 * @property {number} [height]
 * @property {number} [particles]
 * @property {number} [beams]
 * @property {{pose: number, scan: number, particles: number, map: number, telemetry: number, status: number}} [rates] messages per second
 * @property {boolean} [keep] leave the synthetic frames on screen until `resumeLive` (for a screenshot)
 */

/** Gives the page back to the live streams, after a benchmark that kept its frames. @type {(() => void) | null} */
let pendingResume = null;

/** Hands the page back to the live streams after `runBenchmark({keep: true})`. */
export function resumeLive() {
  pendingResume?.();
  pendingResume = null;
}

/** The rates at `--speed 5` (docs/api.md, "Rates"): pose 50 × 5, scans 8 × 5, the rest capped by the server. */
export const FULL_RATES = { pose: 250, scan: 40, particles: 10, map: 4, telemetry: 10, status: 10 };
const VARIANTS = 24;

/**
 * @param {ArrayLike<number>} values
 * @param {number} q 0…1
 */
function quantile(values, q) {
  const sorted = Array.from(values).sort((a, b) => a - b);
  return sorted.length ? sorted[Math.min(sorted.length - 1, Math.floor(q * sorted.length))] : NaN;
}

/**
 * A normal deviate (Box–Muller) from a seeded generator.
 * @param {() => number} rand
 */
function gaussian(rand) {
  return Math.sqrt(-2 * Math.log(1 - rand())) * Math.cos(2 * Math.PI * rand());
}

/** @param {number} seed */
function rng(seed) {
  let s = seed >>> 0;
  return () => {
    s = (s * 1664525 + 1013904223) >>> 0;
    return s / 4294967296;
  };
}

/**
 * @param {App} app
 * @param {BenchOptions} [options]
 */
export async function runBenchmark(app, options = {}) {
  const seconds = options.seconds ?? 5;
  const width = options.width ?? 800, height = options.height ?? 800;
  const particleCount = options.particles ?? 2000, beams = options.beams ?? 360;
  const rates = options.rates ?? FULL_RATES;
  const { state, mapView } = app;
  const rand = rng(7);

  // Build everything first, so the benchmark measures decoding and drawing, not generation.
  const map = syntheticMaze(width, height);
  const keyframe = encodeKeyframe(map);
  /** @type {Array<{pose: string, particles: ArrayBuffer, scan: ArrayBuffer}>} */
  const variants = [];
  const radiusM = Math.min(width, height) * map.resolutionM * 0.2;
  for (let i = 0; i < VARIANTS; i++) {
    const a = (2 * Math.PI * i) / VARIANTS;
    const pose = { x: radiusM * Math.cos(a), y: radiusM * Math.sin(a), theta: a + Math.PI / 2 };
    const data = new Float32Array(particleCount * 4);
    for (let k = 0; k < particleCount; k++) {
      data[4 * k] = pose.x + 0.15 * gaussian(rand);
      data[4 * k + 1] = pose.y + 0.15 * gaussian(rand);
      data[4 * k + 2] = pose.theta + 0.1 * gaussian(rand);
      data[4 * k + 3] = 1 / particleCount;
    }
    const scan = castScan(map, pose, beams, 12);
    variants.push({
      pose: JSON.stringify({ type: 'pose', pose: { pose, odometry: pose, truth: pose, time_us: i * 20000, published_us: Date.now() * 1000 } }),
      particles: encodeParticles(data),
      scan: encodeScan(pose, scan.anglesRad, scan.rangesM),
    });
  }
  /** @type {ArrayBuffer[]} */
  const deltas = [];
  for (let d = 0; d < 16; d++) {
    const tiles = [];
    for (let k = 0; k < 30; k++) {
      const x = 16 * Math.floor(rand() * (width / 16)), y = 16 * Math.floor(rand() * (height / 16));
      const w = Math.min(16, width - x), h = Math.min(16, height - y);
      const cells = new Int8Array(w * h);
      for (let c = 0; c < cells.length; c++) cells[c] = map.cells[(y + Math.floor(c / w)) * width + x + (c % w)] || -20;
      tiles.push({ x, y, w, h, cells });
    }
    deltas.push(encodeDelta(map.epoch, map.version + d + 1, tiles));
  }
  const telemetry = JSON.stringify({
    type: 'telemetry',
    samples: Array.from({ length: 110 }, (_, i) => ({
      cmd: [0.3, 0.2], measured: [0.29, 0.21], pwm: [0.4, 0.4], seq: i, t: i / 220,
      wheel_measured: [7.1, 7.4], wheel_target: [7.2, 7.3],
    })),
  });
  const status = state.status ? JSON.stringify({ type: 'status', status: state.status }) : null;

  // Take over the streams.
  app.live = false;
  const layersBefore = { ...mapView.layers };
  const modeBefore = mapView.mode;
  for (const layer of /** @type {const} */ (['particles', 'scan', 'robot', 'path', 'trailSlam', 'grid'])) mapView.setLayer(layer, true);
  mapView.setLayer('heat', false);
  state.telemetry.clear();
  state.clearTrails();
  let ingestMs = 0;
  const ingest = (/** @type {string | ArrayBuffer} */ m) => {
    const t0 = performance.now();
    if (typeof m === 'string') state.handleText(m);
    else state.handleBinary(m);
    ingestMs += performance.now() - t0;
  };
  ingest(keyframe);
  mapView.setMode('free');
  mapView.fitWhole();

  const sent = { pose: 0, scan: 0, particles: 0, map: 0, telemetry: 0, status: 0 };
  const startMs = performance.now();
  const pump = () => {
    const elapsedS = (performance.now() - startMs) / 1000;
    // The robot goes round a circle: pose, scan and particles all belong to the same place.
    const variant = variants[Math.floor(elapsedS * 4) % VARIANTS];
    const due = (/** @type {keyof typeof sent} */ k) => Math.floor(elapsedS * rates[k]) - sent[k];
    for (let n = due('pose'); n > 0; n--) { sent.pose++; ingest(variant.pose); }
    for (let n = due('scan'); n > 0; n--) { sent.scan++; ingest(variant.scan); }
    for (let n = due('particles'); n > 0; n--) { sent.particles++; ingest(variant.particles); }
    for (let n = due('map'); n > 0; n--) ingest(deltas[sent.map++ % deltas.length]);
    for (let n = due('telemetry'); n > 0; n--) { sent.telemetry++; ingest(telemetry); }
    for (let n = due('status'); n > 0; n--) { sent.status++; if (status) ingest(status); }
  };
  const timer = setInterval(pump, 4);

  // Count frames: one requestAnimationFrame callback per frame the page paints.
  /** @type {number[]} */
  const intervals = [];
  /** @type {number[]} */
  const renderMs = [];
  let framesRendered = mapView.frames;
  await new Promise((resolve) => {
    let last = -1;
    const tick = (/** @type {number} */ now) => {
      if (last >= 0) intervals.push(now - last);
      last = now;
      if (mapView.frames !== framesRendered) {
        framesRendered = mapView.frames;
        renderMs.push(mapView.renderMs[(mapView.frames - 1) % mapView.renderMs.length]);
      }
      if (now - startMs < seconds * 1000) requestAnimationFrame(tick);
      else resolve(undefined);
    };
    requestAnimationFrame(tick);
  });
  clearInterval(timer);
  pump();
  const durationS = (performance.now() - startMs) / 1000;

  pendingResume = () => {
    for (const [layer, on] of Object.entries(layersBefore)) mapView.setLayer(/** @type {any} */ (layer), on);
    state.map = null;
    state.telemetry.clear();
    state.clearTrails();
    app.live = true;
    // Subscribing to the map again brings a fresh keyframe.
    app.connection.subscribe(STREAMS);
    mapView.setMode(modeBefore === 'free' ? 'fit' : modeBefore);
  };
  if (!options.keep) resumeLive();

  const mean = (/** @type {number[]} */ v) => v.reduce((a, b) => a + b, 0) / Math.max(v.length, 1);
  return {
    map: `${width}×${height}`,
    particles: particleCount,
    beams,
    rates,
    canvas: { width: mapView.size.width, height: mapView.size.height, devicePixelRatio: mapView.dpr },
    seconds: durationS,
    frames: intervals.length + 1,
    renderedFrames: renderMs.length,
    fps: (intervals.length + 1) / durationS,
    frameMs: { mean: mean(intervals), p50: quantile(intervals, 0.5), p95: quantile(intervals, 0.95), max: Math.max(...intervals) },
    drawMs: { mean: mean(renderMs), p95: quantile(renderMs, 0.95), max: Math.max(...renderMs) },
    ingestMsPerS: ingestMs / durationS,
    sent,
  };
}
