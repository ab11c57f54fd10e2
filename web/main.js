// @ts-check
/**
 * The botlab dashboard: wires the API client, the WebSocket, the robot's state, the map view
 * and the panels, and runs the drawing loop. Everything it uses is in docs/api.md.
 * @module
 */

import { Api, ApiError } from './api.js';
import { initialToken, promptForToken } from './auth.js';
import { Connection } from './connection.js';
import { byId } from './dom.js';
import { MapView } from './mapview.js';
import { RobotState } from './robotstate.js';
import { setupNavigation } from './navpanel.js';
import { setupDrive } from './drivepanel.js';
import { setupTuning } from './tunepanel.js';
import { setupSlam } from './slampanel.js';
import { setupExploration } from './explorepanel.js';
import { setupStatusBar } from './statusbar.js';
import { setupCamera } from './camerapanel.js';
import { resumeLive, runBenchmark } from './bench.js';
import { STREAMS } from './protocol.js';

/** @typedef {import('./mapview.js').Layer} Layer */
/** @typedef {import('./mapview.js').ViewMode} ViewMode */

/**
 * What the panels share.
 * @typedef {object} App
 * @property {Api} api
 * @property {RobotState} state
 * @property {Connection} connection
 * @property {MapView} mapView
 * @property {boolean} live false while the benchmark feeds the page its own frames
 * @property {(text: string, tone: '' | 'bad') => void} toast
 */

const api = new Api(location.origin, initialToken());
const state = new RobotState();

const toastEl = byId('toast');
/** @type {ReturnType<typeof setTimeout> | null} */
let toastTimer = null;
/** @type {App['toast']} */
function toast(text, tone) {
  toastEl.textContent = text;
  toastEl.dataset.tone = tone;
  toastEl.hidden = false;
  if (toastTimer) clearTimeout(toastTimer);
  toastTimer = setTimeout(() => { toastEl.hidden = true; }, tone === 'bad' ? 5000 : 2500);
}

/** @type {ReturnType<typeof setupNavigation> | null} */
let navigation = null;
const readout = byId('readout');
const mapView = new MapView(/** @type {HTMLCanvasElement} */ (byId('map')), state, {
  onGoal: (x, y, theta) => { navigation?.sendGoal(x, y, theta); },
  onSetPose: (x, y, theta) => { navigation?.setPose(x, y, theta); },
  onCursor: (info) => {
    if (!info) { readout.textContent = 'move the pointer over the map'; return; }
    readout.dataset.x = String(info.x);
    readout.dataset.y = String(info.y);
    const cell = info.cell ? ` · cell ${info.cell.cx}, ${info.cell.cy} · ${info.cell.state} (${info.cell.logOdds})` : ' · outside the map';
    readout.textContent = `x ${info.x.toFixed(3)} m, y ${info.y.toFixed(3)} m${cell}`;
  },
  onViewMode: (mode) => {
    for (const b of document.querySelectorAll('[data-view]')) {
      b.setAttribute('aria-pressed', String(/** @type {HTMLElement} */ (b).dataset.view === mode));
    }
  },
  fetchDistanceField: () => api.obstacleDistance(),
});

/**
 * Before every connection: is the token right? A 401 asks for it (the WebSocket itself cannot
 * tell a refused token from a dead server).
 */
async function authorize() {
  authorizing = true;
  try {
    for (;;) {
      try {
        await api.status();
        return true;
      } catch (e) {
        if (!(e instanceof ApiError) || e.code !== 'unauthorized') return true; // Unreachable: the socket retries.
        api.token = await promptForToken(api.token ? 'The server refused that token.' : '');
      }
    }
  } finally {
    authorizing = false;
  }
}
let authorizing = false;

const connection = new Connection(() => api.wsUrl(), {
  onText: (text) => { if (app.live) state.handleText(text); },
  onBinary: (data) => { if (app.live) state.handleBinary(data); },
  beforeConnect: authorize,
  streams: STREAMS,
});

/** @type {App} */
const app = { api, state, connection, mapView, live: true, toast };

api.onUnauthorized = () => {
  if (authorizing) return;
  // The server started again with another token: ask, then connect again.
  promptForToken('The server asks for its token again.').then((t) => {
    api.token = t;
    connection.restart();
  });
};

navigation = setupNavigation(app);
// A delta that does not fit the map held: subscribing to the map again brings a keyframe.
state.on('desync', () => { if (app.live) connection.subscribe(STREAMS); });
setupDrive(app);
setupExploration(app);
const tuning = setupTuning(app);
const slam = setupSlam(app);
const camera = setupCamera(app);
const statusBar = setupStatusBar(app);
setupMapControls();
setupTabs();

function setupMapControls() {
  for (const b of document.querySelectorAll('[data-view]')) {
    b.addEventListener('click', () => mapView.setMode(/** @type {ViewMode} */ (/** @type {HTMLElement} */ (b).dataset.view)));
  }
  for (const b of document.querySelectorAll('[data-tool]')) {
    b.addEventListener('click', () => {
      mapView.tool = /** @type {'goal' | 'pose'} */ (/** @type {HTMLElement} */ (b).dataset.tool);
      for (const o of document.querySelectorAll('[data-tool]')) o.setAttribute('aria-pressed', String(o === b));
    });
  }
  byId('fit').addEventListener('click', () => { if (mapView.mode === 'follow') mapView.setMode('free'); mapView.fit(); });
  byId('fit-whole').addEventListener('click', () => { mapView.setMode('free'); mapView.fitWhole(); });
  byId('zoom-in').addEventListener('click', () => mapView.zoomBy(1.25));
  byId('zoom-out').addEventListener('click', () => mapView.zoomBy(0.8));
  for (const box of /** @type {NodeListOf<HTMLInputElement>} */ (document.querySelectorAll('input[data-layer]'))) {
    const layer = /** @type {Layer} */ (box.dataset.layer);
    box.checked = mapView.layers[layer] && !box.disabled;
    box.addEventListener('change', () => mapView.setLayer(layer, box.checked));
  }
  const scanStyle = /** @type {HTMLSelectElement} */ (byId('scan-style'));
  scanStyle.addEventListener('change', () => {
    mapView.scanStyle = scanStyle.value === 'points' ? 'points' : 'rays';
    mapView.needsRender = true;
  });
}

function setupTabs() {
  const tabs = /** @type {NodeListOf<HTMLElement>} */ (document.querySelectorAll('[data-tab]'));
  /** @param {string} name */
  const select = (name) => {
    for (const t of tabs) {
      const on = t.dataset.tab === name;
      t.setAttribute('aria-selected', String(on));
      byId(`tab-${t.dataset.tab}`).hidden = !on;
    }
    sessionStorage.setItem('botlab-tab', name);
  };
  for (const t of tabs) t.addEventListener('click', () => select(/** @type {string} */ (t.dataset.tab)));
  const saved = sessionStorage.getItem('botlab-tab');
  if (saved && [...tabs].some((t) => t.dataset.tab === saved)) select(saved);
}

/** @param {number} nowMs */
function frame(nowMs) {
  mapView.render(nowMs);
  tuning.render(nowMs);
  slam.render(nowMs);
  camera.render(nowMs);
  statusBar.render(nowMs);
  requestAnimationFrame(frame);
}
requestAnimationFrame(frame);
connection.start();

/**
 * The page's handle for the console and the browser tests: the renderer's benchmark, which
 * feeds synthetic frames through the same decode and render path as the live streams.
 */
Object.assign(globalThis, {
  botlab: {
    /** @param {import('./bench.js').BenchOptions} [options] */
    benchmark: (options) => runBenchmark(app, options),
    resume: resumeLive,
  },
});
