// @ts-check
/**
 * The SLAM tab: the mode, reset, global localization, the map's files (download .map, PNG,
 * ROS pgm + yaml; load a .map), and what the map holds.
 * @module
 */

import { ApiError } from './api.js';
import { byId, fmt, setFacts, setText } from './dom.js';
import { countCells } from './grid.js';

/** @typedef {import('./main.js').App} App */
/** @typedef {import('./types.js').SlamMode} SlamMode */

const MAP_INFO_INTERVAL_MS = 500;

/**
 * @param {App} app
 * @returns {{render: (nowMs: number) => void}}
 */
export function setupSlam(app) {
  const { api, state } = app;
  const mode = /** @type {HTMLSelectElement} */ (byId('slam-mode'));
  const status = byId('slam-status');
  const slamInfo = byId('slam-info');
  const mapInfo = byId('map-info');
  const pill = byId('slam-pill');
  const links = /** @type {Array<[string, string]>} */ ([
    ['dl-map', '/api/map.map'], ['dl-png', '/api/map.png'], ['dl-pgm', '/api/map.pgm'], ['dl-yaml', '/api/map.yaml'],
  ]);

  /** @param {string} text @param {boolean} bad */
  const say = (text, bad) => {
    setText(status, text);
    status.classList.toggle('error', bad);
  };
  /** @param {unknown} e */
  const why = (e) => (e instanceof ApiError ? `${e.code}: ${e.message}` : String(e));

  mode.addEventListener('change', async () => {
    try {
      const r = await api.setSlamMode(/** @type {SlamMode} */ (mode.value));
      say(`SLAM mode: ${r.mode}`, false);
    } catch (e) {
      say(`Mode refused (${why(e)})`, true);
      if (state.status) mode.value = state.status.slam.mode;
    }
  });
  byId('slam-reset').addEventListener('click', async () => {
    try {
      await api.resetSlam();
      state.clearTrails();
      say('The map starts again, empty, at the current pose', false);
    } catch (e) {
      say(`Reset refused (${why(e)})`, true);
    }
  });

  const fileInput = /** @type {HTMLInputElement} */ (byId('map-file'));
  const loadStatus = byId('map-load-status');
  fileInput.addEventListener('change', async () => {
    const file = fileInput.files?.[0];
    if (!file) return;
    try {
      const r = await api.putMap(await file.text());
      setText(loadStatus, `Loaded ${file.name}: ${r.width} × ${r.height} cells; SLAM is now ${r.slam_mode}`);
      loadStatus.classList.remove('error');
    } catch (e) {
      setText(loadStatus, `${file.name} refused (${why(e)})`);
      loadStatus.classList.add('error');
    }
    fileInput.value = '';
  });

  state.on('status', (s) => {
    const slam = s.slam;
    if (document.activeElement !== mode && mode.value !== slam.mode) mode.value = slam.mode;
    setText(pill, `SLAM: ${slam.mode}${slam.global ? ' (global localization)' : ''}`);
    setFacts(slamInfo, [
      ['N_eff', `${fmt(slam.n_eff, 0)} of ${slam.particles} particles`],
      ['scans', `${slam.scans} processed, ${slam.scans_dropped} dropped`],
      ['update', `${fmt(slam.update_ms, 2)} ms per scan`],
      ['global', slam.global ? 'converging' : 'no'],
    ]);
    for (const [id, path] of links) {
      const a = /** @type {HTMLAnchorElement} */ (byId(id));
      const href = api.url(path);
      if (a.href !== href) a.href = href;
    }
  });

  let lastMapInfoMs = -Infinity;
  let shownVersion = -1;
  /** @param {number} nowMs */
  function render(nowMs) {
    const map = state.map;
    if (!map || nowMs - lastMapInfoMs < MAP_INFO_INTERVAL_MS || map.version === shownVersion) return;
    lastMapInfoMs = nowMs;
    shownVersion = map.version;
    const c = countCells(map);
    const known = c.free + c.occupied;
    const cellArea = map.resolutionM * map.resolutionM;
    mapInfo.dataset.known = String(known);
    mapInfo.dataset.width = String(map.width);
    mapInfo.dataset.height = String(map.height);
    setFacts(mapInfo, [
      ['size', `${map.width} × ${map.height} cells, ${fmt(map.resolutionM, 3)} m each`],
      ['origin', `${fmt(map.originXM, 3)}, ${fmt(map.originYM, 3)} m`],
      ['known', `${known} cells (${fmt(known * cellArea, 1)} m²)`],
      ['free · occupied', `${c.free} · ${c.occupied}`],
      ['epoch · version', `${map.epoch} · ${map.version}`],
    ]);
  }

  return { render };
}
