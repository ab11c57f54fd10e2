// @ts-check
// The telemetry history: samples by sequence number, gaps, the replay after a reconnect, a
// restarted server, the ring.

import { describe, it } from 'node:test';
import assert from 'node:assert/strict';
import { TelemetryBuffer } from '../../../web/telemetry.js';

/**
 * @param {number} seq
 * @param {number} [t]
 * @returns {import('../../../web/types.js').TelemetrySample}
 */
const sample = (seq, t = seq / 220) => ({
  seq, t, cmd: [0.3, 0.1], measured: [seq / 1000, 0], wheel_target: [1, 2], wheel_measured: [3, 4], pwm: [0.5, 0.6],
});
const range = (/** @type {number} */ a, /** @type {number} */ b) => Array.from({ length: b - a }, (_, i) => a + i);

describe('telemetry buffer', () => {
  it('keeps samples in order, by column', () => {
    const b = new TelemetryBuffer(100);
    assert.equal(b.push(range(10, 20).map((s) => sample(s))), 10);
    assert.equal(b.length, 10);
    assert.equal(b.get('measVx', 0), 0.01);
    assert.equal(b.get('targetRight', 9), 2);
    assert.equal(b.get('pwmRight', 9), 0.6);
    assert.equal(b.latestTime(), 19 / 220);
  });

  it('counts the samples a jump in seq skipped', () => {
    const b = new TelemetryBuffer(100);
    b.push([sample(1), sample(2), sample(6)]);
    assert.equal(b.missed, 3);
  });

  it('skips the server buffer replayed after a reconnect', () => {
    const b = new TelemetryBuffer(1000);
    b.push(range(0, 600).map((s) => sample(s)));
    const added = b.push(range(100, 650).map((s) => sample(s)));
    assert.equal(added, 50);
    assert.equal(b.length, 650);
    assert.equal(b.missed, 0);
    assert.equal(b.restarts, 0);
  });

  it('starts again when the server did (seq and time from zero)', () => {
    const b = new TelemetryBuffer(5000);
    b.push(range(0, 3000).map((s) => sample(s)));
    b.push(range(0, 10).map((s) => sample(s)));
    assert.equal(b.restarts, 1);
    assert.equal(b.length, 10);
  });

  it('wraps: the oldest samples go first', () => {
    const b = new TelemetryBuffer(8);
    b.push(range(0, 20).map((s) => sample(s)));
    assert.equal(b.length, 8);
    assert.equal(b.seqAt(0), 12);
    assert.equal(b.seqAt(7), 19);
    assert.equal(b.firstIndexAtOrAfter(15 / 220), 3);
    assert.equal(b.firstIndexAtOrAfter(0), 0);
    assert.equal(b.firstIndexAtOrAfter(1e9), 8);
    assert.deepEqual(b.slice(18 / 220).cmdVx, [0.3, 0.3]);
  });
});
