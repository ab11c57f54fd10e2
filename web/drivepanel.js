// @ts-check
/**
 * The Drive tab and the emergency stop: keys, joystick, speed sliders; the E-STOP button and
 * Escape (which work wherever the focus is).
 * @module
 */

import { ApiError } from './api.js';
import { byId, fmt, isTextEntry, setText } from './dom.js';
import {
  DRIVE_KEYS, TeleopDriver, announceStop, attachJoystick, commandFromKeys, commandFromStick,
} from './teleop.js';

/** @typedef {import('./main.js').App} App */

/**
 * @param {App} app
 */
export function setupDrive(app) {
  const { api, state } = app;
  const speed = /** @type {HTMLInputElement} */ (byId('speed'));
  const turn = /** @type {HTMLInputElement} */ (byId('turn'));
  const speedOut = byId('speed-out'), turnOut = byId('turn-out');
  const cmdText = byId('drive-cmd');
  const drivePill = byId('drive-pill');
  /** @type {Set<string>} */
  const held = new Set();

  const driver = new TeleopDriver(api, {
    onCommand: (cmd) => {
      setText(cmdText, cmd ? `command: ${fmt(cmd.vx)} m/s, ${fmt(cmd.wz)} rad/s` : 'command: none');
      drivePill.hidden = !cmd;
      if (cmd) setText(drivePill, `teleop ${fmt(cmd.vx)} m/s ${fmt(cmd.wz)} rad/s`);
    },
    onError: (e) => {
      if (e instanceof ApiError && e.code === 'estop_engaged') app.toast('Release the emergency stop to drive', 'bad');
      else app.toast(`Teleop refused: ${e instanceof Error ? e.message : e}`, 'bad');
    },
  });

  const showLimits = () => {
    setText(speedOut, `${fmt(Number(speed.value))} m/s`);
    setText(turnOut, `${fmt(Number(turn.value), 1)} rad/s`);
  };
  const keysChanged = () => driver.set('keys', commandFromKeys(held, Number(speed.value), Number(turn.value)));
  speed.addEventListener('input', () => { showLimits(); if (held.size) keysChanged(); });
  turn.addEventListener('input', () => { showLimits(); if (held.size) keysChanged(); });
  showLimits();

  attachJoystick(byId('joystick'),
    (x, y) => driver.set('stick', commandFromStick(x, y, Number(speed.value), Number(turn.value))),
    () => driver.set('stick', null));
  byId('drive-stop').addEventListener('click', () => { held.clear(); driver.stop(); announceStop(); });

  // Escape and space work from anywhere; the drive keys only outside text fields.
  addEventListener('keydown', (e) => {
    if (e.key === 'Escape') {
      e.preventDefault();
      engage();
      return;
    }
    if (e.code === 'Space' && !isTextEntry(e.target)) {
      // Also keeps space from pressing a focused button (such as "Release e-stop").
      e.preventDefault();
      held.clear();
      driver.stop();
      announceStop();
      return;
    }
    if (!DRIVE_KEYS[e.code] || isTextEntry(e.target) || e.ctrlKey || e.metaKey || e.altKey) return;
    // Arrows move a focused slider or select, not the robot.
    if (e.code.startsWith('Arrow') && e.target instanceof HTMLInputElement) return;
    e.preventDefault();
    if (e.repeat && held.has(e.code)) return;
    held.add(e.code);
    keysChanged();
  }, { capture: true });
  addEventListener('keyup', (e) => {
    if (e.code === 'Space' && !isTextEntry(e.target)) e.preventDefault();
    if (held.delete(e.code)) keysChanged();
  }, { capture: true });
  // A key let go while the window had no focus never sends its keyup.
  addEventListener('blur', () => { if (held.size) { held.clear(); keysChanged(); } });

  // The emergency stop.
  const estopButton = byId('estop');
  const release = byId('estop-release');
  const banner = byId('estop-banner');
  async function engage() {
    held.clear();
    driver.reset();
    announceStop();
    try {
      await api.estop();
      app.toast('Emergency stop engaged', 'bad');
    } catch (e) {
      app.toast(`E-stop request failed: ${e instanceof Error ? e.message : e}`, 'bad');
    }
  }
  estopButton.addEventListener('click', engage);
  release.addEventListener('click', async () => {
    try {
      await api.releaseEstop();
      app.toast('Emergency stop released', '');
    } catch (e) {
      app.toast(`Release failed: ${e instanceof Error ? e.message : e}`, 'bad');
    }
  });
  state.on('status', (s) => {
    estopButton.setAttribute('aria-pressed', String(s.estop));
    setText(estopButton, s.estop ? 'E-STOP ON' : 'E-STOP');
    release.hidden = !s.estop;
    banner.hidden = !s.estop;
  });
}
