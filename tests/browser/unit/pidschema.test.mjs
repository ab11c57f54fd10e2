// @ts-check
// The controller settings' bounds, labels and validation, on the object docs/api.md shows.

import { describe, it } from 'node:test';
import assert from 'node:assert/strict';
import { checkNumber, displayNumber, labelFor, leaves, validate, valueAt, withValue } from '../../../web/pidschema.js';

const limits = { max_speed_mps: 0.5, max_turn_rate_radps: 2.5, max_accel_mps2: 1.0, max_angular_accel_radps2: 8.0, stop_decel_mps2: 0.5, turn_decel_radps2: 4.0 };
const approach = { goal_tolerance_m: 0.02, align_final_heading: true, heading_tolerance_rad: 0.05, corner_angle_rad: 0.5235987755982989, corner_tolerance_m: 0.03, turn_in_place_enter_rad: 0.7853981633974483, turn_in_place_exit_rad: 0.1 };
const SETTINGS = {
  firmware: { mode: 'feed-forward-pid', angular: { kp: 0.15000000596046448, ki: 0.0, kd: 0.001 }, wheel: { kp: 0.35, ki: 0.0, kd: 0.01 }, accel_mps2: 15.0, decel_mps2: 1.0, cmd_timeout_ms: 250 },
  motion: {
    kind: 'pure-pursuit',
    pure_pursuit: { lookahead_m: 1.0, forward_gain_per_s: 2.0, turn_gain_per_s: 4.0, limits, approach },
    pid: {
      distance_pid: { kp: 2.0, ki: 0.0, kd: 0.0, integral_limit: 0.0, derivative_filter_s: 0.0 },
      heading_pid: { kp: 4.0, ki: 0.0, kd: 0.1, integral_limit: 0.2, derivative_filter_s: 0.05 },
      waypoint_tolerance_m: 0.05, simplify_tolerance_m: 0.01, limits, approach,
    },
  },
};

describe('controller settings', () => {
  it('the shipped defaults are valid', () => {
    assert.deepEqual(validate(SETTINGS), []);
    assert.equal(leaves(SETTINGS).length, 52);
  });

  it('bounds follow docs/api.md', () => {
    assert.equal(checkNumber('firmware.wheel.kp', 10), null);
    assert.match(/** @type {string} */ (checkNumber('firmware.wheel.kp', 10.01)), /0 … 10/);
    assert.match(/** @type {string} */ (checkNumber('firmware.accel_mps2', 0)), /> 0 … 100/);
    assert.match(/** @type {string} */ (checkNumber('firmware.cmd_timeout_ms', 250.5)), /whole/);
    assert.match(/** @type {string} */ (checkNumber('firmware.cmd_timeout_ms', 5)), /10 … 10000/);
    assert.match(/** @type {string} */ (checkNumber('motion.pid.limits.max_speed_mps', 1.6)), /1\.5/);
    assert.match(/** @type {string} */ (checkNumber('motion.pure_pursuit.lookahead_m', 6)), /5/);
    assert.match(/** @type {string} */ (checkNumber('motion.pid.heading_pid.kd', NaN)), /finite/);
  });

  it('finds every problem, and an unknown mode', () => {
    const bad = withValue(withValue(SETTINGS, 'firmware.wheel.ki', -1), 'firmware.mode', 'bang-bang');
    assert.deepEqual(validate(bad).map((p) => p.path), ['firmware.mode', 'firmware.wheel.ki']);
    assert.equal(valueAt(SETTINGS, 'firmware.wheel.ki'), 0, 'withValue copies');
  });

  it('labels carry the unit of the name', () => {
    assert.deepEqual(labelFor('max_angular_accel_radps2'), { label: 'max angular accel', unit: 'rad/s²' });
    assert.deepEqual(labelFor('forward_gain_per_s'), { label: 'forward gain', unit: '1/s' });
    assert.deepEqual(labelFor('kp'), { label: 'kp', unit: '' });
  });

  it('shows the firmware\'s f32 echo as the number typed', () => {
    assert.equal(displayNumber(0.15000000596046448), '0.15');
    assert.equal(displayNumber(0.41999998688697815), '0.42');
    assert.equal(displayNumber(250), '250');
  });
});
