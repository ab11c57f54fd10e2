// @ts-check
/**
 * The Camera tab: the newest frame scaled to the panel's width with what perception found drawn
 * on it, the processing time and frame rates, a note when there is no camera; the landmarks
 * (confirmed ones bold, tentative ones grey) and the course's printout with a Copy button.
 * Frames are decoded only while the tab shows, and only as fast as the browser manages (see
 * `LatestFrameDecoder`).
 * @module
 */

import { ApiError } from './api.js';
import { byId, el, fmt, setFacts, setText } from './dom.js';
import { RateMeter } from './rates.js';
import { LatestFrameDecoder, coneColour, decodeJpeg, describeLandmark, drawDetections, CRATE_FILL, TENTATIVE_ALPHA } from './perception.js';

/** @typedef {import('./main.js').App} App */
/** @typedef {import('./robotstate.js').CameraShot} CameraShot */
/** @typedef {import('./protocol.js').Landmarks} Landmarks */

const INFO_INTERVAL_MS = 250;
/** No frame for this long: the note says so. */
const STALE_MS = 3000;
/** How often the server is asked why there is no frame. */
const PROBE_INTERVAL_MS = 5000;

/**
 * The facts under the frame.
 * @param {CameraShot | null} shot the newest frame received
 * @param {{shownFps: number, receivedFps: number, dropped: number, nowMs: number}} rates
 * @returns {Array<[string, string]>}
 */
export function cameraFacts(shot, rates) {
  if (!shot) return [];
  const i = shot.info;
  const placed = i ? i.tags.filter((t) => t.crate_centre).length : 0;
  return [
    ['camera', i ? `${i.camera}, ${i.width} × ${i.height}` : '–'],
    ['frame', `seq ${i?.seq ?? shot.seq}, ${fmt((rates.nowMs - shot.receivedMs) / 1000, 1)} s ago`],
    ['processing', i ? `${fmt(i.process_ms, 1)} ms` : '–'],
    ['rate', `${fmt(rates.shownFps, 1)} fps shown, ${fmt(rates.receivedFps, 1)} received${rates.dropped ? `, ${rates.dropped} dropped` : ''}`],
    ['found', i ? `${count(i.tags.length, 'tag')} (${placed} placing a crate), ${count(i.cones.length, 'cone')}, ${count(i.sightings, 'sighting')}` : 'frame without its detections'],
  ];
}

/**
 * @param {number} n
 * @param {string} word
 */
const count = (n, word) => `${n} ${word}${n === 1 ? '' : 's'}`;

/**
 * @param {App} app
 * @returns {{render: (nowMs: number) => void}}
 */
export function setupCamera(app) {
  const { api, state } = app;
  const section = byId('tab-camera');
  const canvas = /** @type {HTMLCanvasElement} */ (byId('camera-canvas'));
  const ctx = /** @type {CanvasRenderingContext2D} */ (canvas.getContext('2d'));
  const none = byId('camera-none');
  const info = byId('camera-info');
  const list = byId('landmark-list');
  const summary = byId('landmark-summary');
  const report = byId('landmark-report');
  const copyStatus = byId('report-status');
  const copyButton = /** @type {HTMLButtonElement} */ (byId('report-copy'));
  const shown = new RateMeter();
  let dirty = false;
  const decoder = new LatestFrameDecoder(
    /** @param {CameraShot} shot */ (shot) => decodeJpeg(shot),
    () => {
      shown.add(performance.now());
      canvas.dataset.frames = String(decoder.decoded);
      dirty = true;
    },
  );
  const visible = () => !section.hidden;
  state.on('camera', (shot) => { if (app.live && visible()) decoder.offer(shot); });
  new ResizeObserver(() => { dirty = true; }).observe(canvas);

  /** Why the server has no frame, from `GET /api/camera`; '' while frames come. */
  let noCamera = '';
  let lastProbeMs = -Infinity;
  function probe() {
    api.camera().then(() => { noCamera = ''; }, (e) => {
      if (!(e instanceof ApiError) || e.status === 0) return;
      noCamera = e.code === 'no_frame' ? `No camera: ${e.message.replace(/\.$/, '')}.`
        : e.code === 'not_found' ? 'This server has no camera (GET /api/camera is not found).'
          : `No camera frame (${e.code}: ${e.message}).`;
    });
    if (!state.landmarks) {
      api.landmarks().then((raw) => { if (!state.landmarks) state.setLandmarks(raw); }, () => {});
    }
  }

  function draw() {
    const current = decoder.current;
    const cssW = canvas.clientWidth;
    if (!current || !cssW) return;
    const { image, frame } = current;
    const w = frame.info?.width || image.width, h = frame.info?.height || image.height;
    const ratio = `${w} / ${h}`;
    if (canvas.style.aspectRatio !== ratio) canvas.style.aspectRatio = ratio;
    const cssH = (cssW * h) / w;
    const dpr = globalThis.devicePixelRatio || 1;
    const bw = Math.round(cssW * dpr), bh = Math.round(cssH * dpr);
    if (canvas.width !== bw || canvas.height !== bh) {
      canvas.width = bw;
      canvas.height = bh;
    }
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    ctx.drawImage(/** @type {ImageBitmap} */ (/** @type {unknown} */ (image)), 0, 0, cssW, cssH);
    if (frame.info) drawDetections(ctx, frame.info, cssW / w);
  }

  /** @type {Landmarks | null} */
  let listed = null;
  function renderLandmarks() {
    const l = state.landmarks;
    if (l === listed) return;
    listed = l;
    if (!l) return;
    const confirmed = l.landmarks.filter((m) => m.confirmed).length;
    setText(summary, `${confirmed} confirmed, ${l.landmarks.length - confirmed} tentative, from ${l.frames} frames`);
    const ordered = [...l.landmarks].sort((a, b) => Number(b.confirmed) - Number(a.confirmed) || a.id - b.id);
    // The rows are kept and updated in place (the landmarks come with every frame): text in
    // them stays selectable.
    if (list.children.length !== ordered.length) {
      list.replaceChildren(...ordered.map(() => el('li', {}, [el('span', {}), el('span', {})])));
    }
    ordered.forEach((m, i) => {
      const li = /** @type {HTMLElement} */ (list.children[i]);
      const [swatch, text] = /** @type {HTMLElement[]} */ ([...li.children]);
      li.dataset.confirmed = String(m.confirmed);
      li.dataset.kind = m.kind;
      li.dataset.id = String(m.id);
      swatch.className = `swatch ${m.kind}`;
      swatch.style.background = m.kind === 'crate' && !m.colour ? CRATE_FILL : coneColour(m.colour);
      swatch.style.opacity = m.confirmed ? '' : String(TENTATIVE_ALPHA + 0.2);
      setText(text, describeLandmark(m));
    });
    const text = l.report.join('\n');
    if (report.textContent !== text) report.textContent = text;
    report.dataset.lines = String(l.report.length);
    copyButton.disabled = l.report.length === 0;
  }

  copyButton.addEventListener('click', async () => {
    const text = state.landmarks?.report.join('\n') ?? '';
    const lines = state.landmarks?.report.length ?? 0;
    try {
      await navigator.clipboard.writeText(text);
    } catch {
      // No clipboard permission (or an insecure origin): select the text instead.
      const range = document.createRange();
      range.selectNodeContents(report);
      getSelection()?.removeAllRanges();
      getSelection()?.addRange(range);
      const copied = document.execCommand('copy');
      setText(copyStatus, copied ? `Copied ${count(lines, 'line')}` : 'Selected: press Ctrl+C to copy');
      return;
    }
    setText(copyStatus, `Copied ${count(lines, 'line')}`);
  });

  let lastInfoMs = -Infinity;
  /** @param {number} nowMs */
  function render(nowMs) {
    if (!visible() || !app.live) return;
    // The tab was just opened: start from the newest frame there is.
    if (state.camera && !decoder.current && !decoder.busy && !decoder.failed) decoder.offer(state.camera);
    if (dirty) {
      dirty = false;
      draw();
    }
    if (nowMs - lastInfoMs < INFO_INTERVAL_MS) return;
    lastInfoMs = nowMs;
    const shot = state.camera;
    const ageMs = shot ? performance.now() - shot.receivedMs : Infinity;
    const stale = ageMs > STALE_MS;
    if (stale && nowMs - lastProbeMs > PROBE_INTERVAL_MS) {
      lastProbeMs = nowMs;
      probe();
    }
    none.hidden = !stale;
    setText(none, noCamera || (shot ? `No camera frame for ${fmt(ageMs / 1000, 0)} s.` : 'No camera frame yet.'));
    canvas.dataset.received = String(state.cameraFrames);
    setFacts(info, cameraFacts(shot, {
      shownFps: shown.rate(nowMs), receivedFps: state.rates.camera.rate(nowMs), dropped: decoder.dropped, nowMs: performance.now(),
    }));
    renderLandmarks();
  }

  return { render };
}
