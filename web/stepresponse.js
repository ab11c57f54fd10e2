// @ts-check
/**
 * The step response of the forward speed, run from the page: the dashboard teleops a step
 * (0.3 m/s for 2 s of robot time) and records the telemetry stream meanwhile; the server
 * measures the recording (`POST /api/step-response`, the analysis `botlab step-response` uses).
 * @module
 */

import { freeDistanceAheadM } from './grid.js';

/** @typedef {import('./api.js').Api} Api */
/** @typedef {import('./telemetry.js').TelemetryBuffer} TelemetryBuffer */
/** @typedef {import('./protocol.js').GridMap} GridMap */
/** @typedef {import('./protocol.js').Pose} Pose */

export const STEP_SPEED_MPS = 0.3;
export const STEP_DURATION_S = 2;
/** Recorded after the step, to see the robot stop. */
const TAIL_S = 0.6;
/** Teleop is repeated well inside the server's 0.5 s deadman. */
const REPEAT_MS = 100;
/** The robot's radius and a margin, beyond the distance the step drives. */
const CLEARANCE_M = 0.15;

/**
 * How much straight, known-free room the step needs: its distance, the stop at the firmware's
 * deceleration, and the robot's radius.
 * @param {number} decelMps2
 */
export function roomNeededM(decelMps2) {
  const v = STEP_SPEED_MPS;
  return v * STEP_DURATION_S + (v * v) / (2 * Math.max(decelMps2, 0.1)) + CLEARANCE_M;
}

/**
 * Why the step cannot run now, or null when it can.
 * @param {{linkKind: string | null, estop: boolean, map: GridMap | null, pose: Pose | null, decelMps2: number}} at
 */
export function stepBlocker(at) {
  if (at.linkKind !== 'sim') return 'the step response runs on the simulated robot only';
  if (at.estop) return 'release the emergency stop first';
  if (!at.map || !at.pose) return 'waiting for the map and the pose';
  const need = roomNeededM(at.decelMps2);
  const room = freeDistanceAheadM(at.map, at.pose, need);
  if (room < need) {
    return `needs ${need.toFixed(2)} m of known free space straight ahead (has ${room.toFixed(2)} m): turn the robot first`;
  }
  return null;
}

/**
 * @typedef {object} StepRecording
 * @property {number[]} t
 * @property {number[]} cmd
 * @property {number[]} measured
 */

/**
 * Drives the step and records it: teleop at `STEP_SPEED_MPS` until the telemetry shows
 * `STEP_DURATION_S` of robot time, then zero, then `TAIL_S` more.
 * @param {Api} api
 * @param {TelemetryBuffer} telemetry filled by the live stream meanwhile
 * @param {{signal?: AbortSignal, timeoutMs?: number}} [options]
 * @returns {Promise<StepRecording>}
 */
export async function recordStep(api, telemetry, options = {}) {
  const timeoutMs = options.timeoutMs ?? 15000;
  const startedMs = performance.now();
  const waitFor = async (/** @type {() => boolean} */ done) => {
    while (!done()) {
      if (options.signal?.aborted) throw new Error('stopped');
      if (performance.now() - startedMs > timeoutMs) throw new Error('the telemetry stream stalled');
      await new Promise((r) => setTimeout(r, 20));
    }
  };
  const t0 = telemetry.latestTime();
  if (t0 === null) throw new Error('no telemetry yet');
  await api.cancelGoal();
  await api.teleop(0, 0);
  const fromS = t0;
  let stepStartS = /** @type {number | null} */ (null);
  const repeat = async () => { await api.teleop(STEP_SPEED_MPS, 0); };
  await repeat();
  const timer = setInterval(() => { repeat().catch(() => {}); }, REPEAT_MS);
  try {
    await waitFor(() => {
      const latest = telemetry.latestTime();
      if (stepStartS === null && latest !== null && latest > fromS) {
        const k = telemetry.firstIndexAtOrAfter(fromS);
        for (let i = k; i < telemetry.length; i++) {
          if (telemetry.get('cmdVx', i) > 0) { stepStartS = telemetry.get('t', i); break; }
        }
      }
      return stepStartS !== null && latest !== null && latest >= stepStartS + STEP_DURATION_S;
    });
  } finally {
    clearInterval(timer);
    await api.teleop(0, 0).catch(() => {});
  }
  const stopS = /** @type {number} */ (telemetry.latestTime());
  await waitFor(() => (telemetry.latestTime() ?? 0) >= stopS + TAIL_S);
  const s = telemetry.slice(fromS);
  return { t: s.t, cmd: s.cmdVx, measured: s.measVx };
}
