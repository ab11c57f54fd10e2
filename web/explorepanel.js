// @ts-check
/**
 * The Explore tab: start and stop, and the state machine's state, frontier count, mapped area,
 * coverage (on the simulator), elapsed time and transitions; and the frontier layer, which comes alive when the server
 * streams frontiers. A server without exploration (`status.exploration.available` false, the
 * endpoints answering 501 `not_available`) gets disabled buttons that say why.
 * @module
 */

import { ApiError } from './api.js';
import { byId, el, fmt, fmtPose, setFacts, setText } from './dom.js';

/** @typedef {import('./main.js').App} App */
/** @typedef {import('./types.js').ExplorationStatus} ExplorationStatus */

export const NOT_AVAILABLE = 'Exploration is not available: this server has no exploration state machine (its endpoints answer 501 not_available).';
const STATUS_WORDS = ['in progress', 'complete', 'failed'];
const SHOWN_TRANSITIONS = 6;

/**
 * The facts shown for an exploration status.
 * @param {ExplorationStatus} x
 * @returns {Array<[string, string]>}
 */
export function explorationFacts(x) {
  if (!x.available) return [['state', 'not available']];
  /** @type {Array<[string, string]>} */
  const rows = [
    ['state', x.state ? `${x.state}${x.active ? '' : ' (stopped)'}` : 'not started'],
    ['status', typeof x.status_code === 'number' ? STATUS_WORDS[x.status_code] ?? String(x.status_code) : '–'],
    ['frontiers', x.frontiers === undefined ? '–' : String(x.frontiers)],
    ['mapped', x.mapped_m2 === undefined ? '–' : `${fmt(x.mapped_m2, 1)} m² free`],
    ...(typeof x.coverage === 'number' ? [/** @type {[string, string]} */ (['coverage', `${fmt(100 * x.coverage, 1)} % of the reachable world`])] : []),
    ['elapsed', x.elapsed_s === undefined ? '–' : `${fmt(x.elapsed_s, 1)} s`],
  ];
  if (x.home) rows.push(['home', fmtPose(x.home)]);
  if (x.blacklist?.length) rows.push(['given up', `${x.blacklist.length} frontier goals`]);
  if (x.frontier_ms) rows.push(['detection', `${fmt(x.frontier_ms.mean, 1)} ms (max ${fmt(x.frontier_ms.max, 1)})`]);
  if (x.reason) rows.push(['reason', x.reason]);
  return rows;
}

/**
 * @param {App} app
 */
export function setupExploration(app) {
  const { api, state } = app;
  const start = /** @type {HTMLButtonElement} */ (byId('explore-start'));
  const stop = /** @type {HTMLButtonElement} */ (byId('explore-stop'));
  const reason = byId('explore-reason');
  const info = byId('explore-info');
  const transitions = byId('explore-transitions');

  /** @param {() => Promise<unknown>} call */
  const run = async (call) => {
    try {
      await call();
    } catch (e) {
      app.toast(e instanceof ApiError ? `Exploration: ${e.message} (${e.code})` : String(e), 'bad');
    }
  };
  start.addEventListener('click', () => run(() => api.startExploration()));
  stop.addEventListener('click', () => run(() => api.stopExploration()));

  // The frontier layer: disabled until the server shows it has exploration.
  const frontierLabel = byId('frontier-layer');
  const frontierBox = /** @type {HTMLInputElement} */ (frontierLabel.querySelector('input'));
  const enableFrontiers = () => {
    if (!frontierBox.disabled) return;
    frontierBox.disabled = false;
    frontierBox.checked = app.mapView.layers.frontiers;
    frontierLabel.classList.remove('disabled');
    frontierLabel.title = 'The frontiers exploration found';
    frontierLabel.querySelector('small')?.remove();
  };
  state.on('frontiers', enableFrontiers);

  state.on('status', (s) => {
    const x = s.exploration;
    const active = !!x.active;
    start.disabled = !x.available || active || s.estop;
    stop.disabled = !x.available || !active;
    const title = x.available ? (s.estop ? 'Release the emergency stop first' : '') : NOT_AVAILABLE;
    start.title = title;
    stop.title = x.available ? '' : NOT_AVAILABLE;
    reason.hidden = x.available;
    setText(reason, NOT_AVAILABLE);
    if (x.available) enableFrontiers();
    setFacts(info, explorationFacts(x));
    info.dataset.state = x.state ?? '';
    info.dataset.active = String(active);
    const recent = (x.transitions ?? []).slice(-SHOWN_TRANSITIONS).reverse();
    if (transitions.dataset.count !== String(x.transitions?.length ?? 0)) {
      transitions.dataset.count = String(x.transitions?.length ?? 0);
      transitions.replaceChildren(...recent.map((t) => el('li', { text: `${fmt(t.time_s, 1)} s: ${t.from} → ${t.to}: ${t.reason}` })));
    }
  });
}
