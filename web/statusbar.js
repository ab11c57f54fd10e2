// @ts-check
/**
 * The status bar and the connection pill: connection state (with the reconnect countdown),
 * link health, SLAM, the update rates the page receives, the renderer's frame time.
 * @module
 */

import { byId, fmt, setText } from './dom.js';

/** @typedef {import('./main.js').App} App */
/** @typedef {import('./connection.js').ConnectionState} ConnectionState */

const INTERVAL_MS = 250;
/** Open, but no status for this long: the server or the link has stalled. */
const STALE_MS = 2000;

/**
 * The words for a connection state.
 * @param {ConnectionState} c
 * @param {number} nowMs
 * @param {number} statusAgeMs
 * @returns {{text: string, state: string}}
 */
export function describeConnection(c, nowMs, statusAgeMs) {
  switch (c.phase) {
    case 'open':
      return statusAgeMs > STALE_MS
        ? { text: `connected, no status for ${fmt(statusAgeMs / 1000, 0)} s`, state: 'stale' }
        : { text: 'connected', state: 'open' };
    case 'connecting': return { text: c.attempt ? `reconnecting (attempt ${c.attempt + 1})…` : 'connecting…', state: 'connecting' };
    case 'waiting': {
      const s = Math.max(0, Math.ceil((c.retryAtMs - nowMs) / 1000));
      return { text: `disconnected${c.detail ? ` (${c.detail})` : ''}, retrying in ${s} s`, state: 'waiting' };
    }
    default: return { text: 'stopped', state: 'stopped' };
  }
}

/**
 * The words for the link's health: which devices are up, their rates, what was dropped, and
 * why the autonomy waits.
 * @param {import('./types.js').LinkStatus} l
 * @param {number} controlHz
 * @param {string | null | undefined} paused
 * @returns {{text: string, bad: boolean}}
 */
export function describeLink(l, controlHz, paused) {
  const devices = l.kind === 'serial'
    ? `pico ${l.connected ? 'up' : 'DOWN'}${l.firmware ? ` (${l.firmware} firmware)` : ''}, lidar ${l.lidar_connected ? 'up' : 'DOWN'}`
    : `link ${l.connected ? 'up' : 'DOWN'}`;
  const damage = [
    l.dropped_frames ? `${l.dropped_frames} bad frames` : '',
    l.garbage_bytes ? `${l.garbage_bytes} garbage bytes` : '',
  ].filter(Boolean).join(', ');
  const text = `${l.kind} ${devices}: telemetry ${fmt(l.telemetry_hz, 0)} Hz, scans ${fmt(l.scan_hz, 0)} Hz, control ${fmt(controlHz, 0)} Hz` +
    (damage ? ` · ${damage}` : '') + (paused ? ` · PAUSED, ${paused}` : l.last_error ? ` · ${l.last_error}` : '');
  return { text, bad: !l.connected || !l.lidar_connected || !!paused || !!l.last_error };
}

/**
 * @param {App} app
 * @returns {{render: (nowMs: number) => void}}
 */
export function setupStatusBar(app) {
  const { state } = app;
  const conn = byId('sb-conn'), link = byId('sb-link'), slam = byId('sb-slam');
  const rates = byId('sb-rates'), renderEl = byId('sb-render'), time = byId('sb-time');
  const pill = byId('conn-pill');
  let lastMs = -Infinity;
  let statusAtMs = -Infinity;
  /** Rendered frames per second, from the map view's frame counter. */
  let framesAt = { ms: 0, frames: 0 };
  let fps = 0;
  state.on('status', () => { statusAtMs = performance.now(); });

  /** @param {number} nowMs */
  function render(nowMs) {
    if (nowMs - lastMs < INTERVAL_MS) return;
    const dt = nowMs - framesAt.ms;
    if (dt >= 1000) {
      fps = ((app.mapView.frames - framesAt.frames) * 1000) / dt;
      framesAt = { ms: nowMs, frames: app.mapView.frames };
    }
    lastMs = nowMs;
    const c = describeConnection(app.connection.state, nowMs, nowMs - statusAtMs);
    pill.dataset.state = c.state;
    // The map dims while what it shows may be out of date.
    document.body.dataset.connection = c.state;
    setText(pill, c.text);
    setText(conn, `● ${c.text}`);
    conn.classList.toggle('bad', c.state !== 'open');
    const s = state.status;
    if (s) {
      const l = describeLink(s.link, s.control_hz, s.paused);
      setText(link, l.text);
      link.classList.toggle('bad', l.bad);
      setText(slam, `SLAM ${s.slam.mode}, N_eff ${fmt(s.slam.n_eff, 0)}/${s.slam.particles}, ${fmt(s.slam.update_ms, 1)} ms`);
      setText(time, `t ${fmt(s.time_s, 1)} s`);
    }
    const r = state.rates;
    setText(rates, `per s: pose ${fmt(r.pose.rate(nowMs), 0)}, scan ${fmt(r.scan.rate(nowMs), 0)}, map ${fmt(r.map.rate(nowMs), 1)}, particles ${fmt(r.particles.rate(nowMs), 0)}` +
      (state.cameraFrames ? `, camera ${fmt(r.camera.rate(nowMs), 0)}` : '') +
      (state.badFrames ? ` · ${state.badFrames} bad frames` : ''));
    const rs = app.mapView.renderStats();
    setText(renderEl, `${fmt(fps, 0)} fps, draw ${fmt(rs.meanMs, 1)} ms`);
  }

  return { render };
}
