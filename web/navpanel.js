// @ts-check
/**
 * The Navigate tab: goals from the map (and what became of them: following, reached, failed
 * with the planner's reason), the initial pose, global localization, the pose readout.
 * @module
 */

import { ApiError } from './api.js';
import { byId, fmt, fmtPose, setFacts, setText } from './dom.js';
import { distance, wrapAngle } from './geometry.js';

/** @typedef {import('./main.js').App} App */
/** @typedef {import('./types.js').Navigation} Navigation */

/**
 * @param {Navigation} nav
 * @returns {{text: string, tone: 'ok' | 'bad' | 'busy' | ''}}
 */
export function describeNavigation(nav) {
  switch (nav.state) {
    case 'idle': return { text: 'idle', tone: '' };
    case 'following': return { text: `following, ${fmt(nav.remaining_m)} m to go`, tone: 'busy' };
    case 'reached': return { text: `reached (within ${fmt((nav.error_m ?? NaN) * 100, 1)} cm)`, tone: 'ok' };
    case 'failed': return { text: `failed: ${nav.reason ?? nav.code ?? ''}`, tone: 'bad' };
    case 'blocked': return { text: `blocked: ${nav.reason ?? ''}`, tone: 'bad' };
    case 'cancelled': return { text: `cancelled by ${nav.by ?? '?'}`, tone: '' };
    default: return { text: String(/** @type {any} */ (nav).state), tone: '' };
  }
}

/**
 * @param {App} app
 */
export function setupNavigation(app) {
  const { api, state, mapView } = app;
  const info = byId('nav-info');
  const error = byId('nav-error');
  const poseInfo = byId('pose-info');
  const pill = byId('nav-pill');

  /** @param {string | null} text */
  const showError = (text) => {
    error.hidden = !text;
    setText(error, text ?? '');
  };

  /**
   * POST /api/goal; the marker shows at once, the path as soon as the planner answers.
   * @param {number} x
   * @param {number} y
   * @param {number | null} theta
   */
  async function sendGoal(x, y, theta) {
    mapView.showMarker({ x, y, theta }, false);
    showError(null);
    try {
      const streamed = state.pathRevision;
      const { path } = await api.goal(x, y, theta);
      // A path streamed meanwhile (a cancel, an e-stop, a re-plan) is newer than this answer.
      if (state.pathRevision === streamed) state.setPath(path);
    } catch (e) {
      mapView.showMarker({ x, y, theta }, true);
      const text = e instanceof ApiError ? `Goal refused (${e.code}): ${e.message}` : String(e);
      showError(text);
      app.toast(text, 'bad');
    }
  }

  /**
   * POST /api/localization with a pose.
   * @param {number} x
   * @param {number} y
   * @param {number | null} theta
   */
  async function setPose(x, y, theta) {
    try {
      await api.setPose({ x, y, theta: theta ?? state.pose?.theta ?? 0 });
      state.clearTrails();
      app.toast(`Pose set to ${fmt(x)}, ${fmt(y)} m`, '');
    } catch (e) {
      app.toast(`Set pose refused: ${e instanceof Error ? e.message : e}`, 'bad');
    }
  }

  const globalLocalization = async () => {
    try {
      await api.globalLocalization();
      state.clearTrails();
      app.toast('Global localization: the particles spread over the free space', '');
    } catch (e) {
      app.toast(`Global localization refused: ${e instanceof Error ? e.message : e}`, 'bad');
    }
  };
  byId('global-loc').addEventListener('click', globalLocalization);
  byId('global-loc-slam').addEventListener('click', globalLocalization);
  byId('cancel-goal').addEventListener('click', () => {
    api.cancelGoal().catch((e) => app.toast(String(e.message ?? e), 'bad'));
  });
  byId('clear-trails').addEventListener('click', () => state.clearTrails());

  let lastState = '';
  state.on('status', (s) => {
    const nav = s.navigation;
    const d = describeNavigation(nav);
    setText(pill, `navigation: ${d.text}`);
    pill.dataset.tone = d.tone;
    /** @type {Array<[string, string]>} */
    const rows = [['state', nav.state]];
    if (nav.goal) rows.push(['goal', fmtPose(nav.goal)]);
    if (nav.state === 'following') rows.push(['to go', `${fmt(nav.remaining_m)} m`]);
    if (nav.state === 'reached') rows.push(['arrived within', `${fmt((nav.error_m ?? NaN) * 100, 1)} cm`]);
    if (nav.code) rows.push(['code', nav.code]);
    if (nav.reason) rows.push(['reason', nav.reason]);
    if (nav.by) rows.push(['by', nav.by]);
    rows.push(['path', `${state.path.length} poses`]);
    setFacts(info, rows);
    info.dataset.state = nav.state;
    if (nav.state !== lastState && (nav.state === 'failed' || nav.state === 'blocked')) {
      showError(`Navigation ${nav.state}: ${nav.reason ?? nav.code}`);
    }
    lastState = nav.state;

    const truth = s.truth;
    /** @type {Array<[string, string]>} */
    const poseRows = [['estimate', fmtPose(s.pose)]];
    if (truth) {
      poseRows.push(['truth (sim)', fmtPose(truth)]);
      poseRows.push(['error', `${fmt(distance(s.pose, truth) * 100, 1)} cm · ${fmt((Math.abs(wrapAngle(s.pose.theta - truth.theta)) * 180) / Math.PI, 1)}°`]);
    }
    poseRows.push(['trail', `${fmt(state.trails.slam.lengthM())} m driven`]);
    if (s.contacts !== null) poseRows.push(['wall contacts', String(s.contacts)]);
    setFacts(poseInfo, poseRows);
  });

  return { sendGoal, setPose };
}
