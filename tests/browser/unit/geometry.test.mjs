// @ts-check
// Poses: composition, inverse, the odometry anchor, drag headings.

import { describe, it } from 'node:test';
import assert from 'node:assert/strict';
import { compose, dragHeading, inverse, mapFromOdom, wrapAngle } from '../../../web/geometry.js';

const close = (/** @type {number} */ a, /** @type {number} */ b) => assert.ok(Math.abs(a - b) < 1e-9, `${a} vs ${b}`);

describe('poses', () => {
  it('wraps angles into (−π, π]', () => {
    close(wrapAngle(3 * Math.PI), Math.PI);
    close(wrapAngle(-Math.PI), Math.PI);
    close(wrapAngle(-3.5 * Math.PI), 0.5 * Math.PI);
    close(wrapAngle(0.3), 0.3);
  });

  it('a pose composed with its inverse is the identity', () => {
    const p = { x: 1.2, y: -0.7, theta: 2.1 };
    const id = compose(p, inverse(p));
    close(id.x, 0);
    close(id.y, 0);
    close(id.theta, 0);
  });

  it('composes as map_from_robot · point', () => {
    const p = compose({ x: 1, y: 2, theta: Math.PI / 2 }, { x: 1, y: 0, theta: 0 });
    close(p.x, 1);
    close(p.y, 3);
    close(p.theta, Math.PI / 2);
  });

  it('anchors odometry in the map where both were known', () => {
    const poseInMap = { x: 0.305, y: 0.305, theta: 0.2 };
    const odom0 = { x: 0, y: 0, theta: 0 };
    const T = mapFromOdom(poseInMap, odom0);
    const at0 = compose(T, odom0);
    close(at0.x, 0.305);
    close(at0.y, 0.305);
    // One metre forward in odometry is one metre along the robot's heading in the map.
    const at1 = compose(T, { x: 1, y: 0, theta: 0 });
    close(at1.x, 0.305 + Math.cos(0.2));
    close(at1.y, 0.305 + Math.sin(0.2));
  });

  it('gives a drag its heading, or none when it is too short', () => {
    close(/** @type {number} */ (dragHeading(0, 0, 0, -1, 0.1)), -Math.PI / 2);
    assert.equal(dragHeading(0, 0, 0.05, 0, 0.1), null);
  });
});
