// @ts-check
// The step response's measurements, on responses whose answers are known in closed form.

import { describe, it } from 'node:test';
import assert from 'node:assert/strict';
import { analyzeStep, roomNeededM, stepBlocker } from '../../../web/stepresponse.js';
import { syntheticMaze } from '../../../web/synthetic.js';

const DT = 1 / 220;
/**
 * A step of `target` from t = 0.1 s to 2.1 s through `response(tSinceStep)`, then zero.
 * @param {number} target
 * @param {(t: number) => number} response
 */
function record(target, response) {
  const t = [], cmd = [], measured = [];
  for (let i = 0; i < 2.6 / DT; i++) {
    const ti = i * DT;
    const on = ti >= 0.1 && ti < 2.1;
    t.push(ti);
    cmd.push(on ? target : 0);
    measured.push(ti < 0.1 ? 0 : on ? target * response(ti - 0.1) : 0);
  }
  return { t, cmd, measured };
}

describe('step analysis', () => {
  it('a first-order response rises 10→90 % in τ·ln 9 without overshoot', () => {
    const tau = 0.05;
    const r = record(0.3, (t) => 1 - Math.exp(-t / tau));
    const out = analyzeStep(r.t, r.cmd, r.measured, 0.3);
    assert.ok(out.ok);
    const m = out.metrics;
    assert.ok(Math.abs(m.riseTimeS - tau * Math.log(9)) < 2 * DT, `rise ${m.riseTimeS}`);
    assert.ok(m.overshootPct < 1e-6);
    assert.ok(Math.abs(m.finalMps - 0.3) < 1e-6);
    assert.ok(m.settlingTimeS !== null && Math.abs(m.settlingTimeS - tau * Math.log(20)) < 2 * DT);
    assert.ok(Math.abs(m.onsetS - 0.1) < DT);
  });

  it('an underdamped response overshoots by exp(−ζπ/√(1−ζ²))', () => {
    const zeta = 0.3, wn = 30, wd = wn * Math.sqrt(1 - zeta * zeta);
    const r = record(0.3, (t) => 1 - Math.exp(-zeta * wn * t) * (Math.cos(wd * t) + (zeta / Math.sqrt(1 - zeta * zeta)) * Math.sin(wd * t)));
    const out = analyzeStep(r.t, r.cmd, r.measured, 0.3);
    assert.ok(out.ok);
    const expected = 100 * Math.exp((-zeta * Math.PI) / Math.sqrt(1 - zeta * zeta));
    assert.ok(Math.abs(out.metrics.overshootPct - expected) < 1, `${out.metrics.overshootPct} vs ${expected}`);
  });

  it('says why when there is nothing to measure', () => {
    const flat = record(0.3, () => 0);
    assert.deepEqual(analyzeStep(flat.t, flat.cmd.map(() => 0), flat.measured, 0.3), { ok: false, reason: 'the recording has no step in the command' });
    const out = analyzeStep(flat.t, flat.cmd, flat.measured, 0.3);
    assert.equal(out.ok, false);
  });
});

describe('the step runs only when it is safe', () => {
  const map = syntheticMaze(200, 200);
  // In the synthetic maze, rooms are 0.6 m: no room for the step's ~0.8 m anywhere.
  const pose = { x: 0.2, y: 0.2, theta: 0 };
  const at = { linkKind: 'sim', estop: false, map, pose, decelMps2: 1 };
  it('needs the simulator, no e-stop and room ahead', () => {
    assert.ok(roomNeededM(1) > 0.6 + 0.045);
    assert.match(/** @type {string} */ (stepBlocker({ ...at, linkKind: 'serial' })), /simulated robot/);
    assert.match(/** @type {string} */ (stepBlocker({ ...at, estop: true })), /emergency stop/);
    assert.match(/** @type {string} */ (stepBlocker(at)), /free space/);
    const open = { ...map, cells: new Int8Array(map.cells.length).fill(-50) };
    assert.equal(stepBlocker({ ...at, map: open }), null);
  });
});
