// @ts-check
/**
 * Planar poses: metres and radians, counter-clockwise, 0 along +x (docs/api.md).
 * `compose(a_from_b, b_from_c)` is `a_from_c`.
 * @module
 */

/** @typedef {import('./protocol.js').Pose} Pose */

/**
 * The angle in (−π, π].
 * @param {number} angleRad
 */
export function wrapAngle(angleRad) {
  const twoPi = 2 * Math.PI;
  let a = angleRad % twoPi;
  if (a <= -Math.PI) a += twoPi;
  else if (a > Math.PI) a -= twoPi;
  return a;
}

/**
 * @param {Pose} aFromB
 * @param {Pose} bFromC
 * @returns {Pose} aFromC
 */
export function compose(aFromB, bFromC) {
  const c = Math.cos(aFromB.theta), s = Math.sin(aFromB.theta);
  return {
    x: aFromB.x + c * bFromC.x - s * bFromC.y,
    y: aFromB.y + s * bFromC.x + c * bFromC.y,
    theta: wrapAngle(aFromB.theta + bFromC.theta),
  };
}

/**
 * @param {Pose} aFromB
 * @returns {Pose} bFromA
 */
export function inverse(aFromB) {
  const c = Math.cos(aFromB.theta), s = Math.sin(aFromB.theta);
  return {
    x: -(c * aFromB.x + s * aFromB.y),
    y: -(-s * aFromB.x + c * aFromB.y),
    theta: wrapAngle(-aFromB.theta),
  };
}

/**
 * The transform that carries odometry into the map frame, anchored where both were known at
 * once: `map_from_odom = pose_in_map · odom_pose⁻¹`. The firmware's dead reckoning starts at
 * (0, 0, 0) in its own frame, so its trail is drawn through this.
 * @param {Pose} poseInMap
 * @param {Pose} poseInOdom
 * @returns {Pose}
 */
export function mapFromOdom(poseInMap, poseInOdom) {
  return compose(poseInMap, inverse(poseInOdom));
}

/**
 * The heading of a drag from (x0, y0) to (x1, y1) in world coordinates, or null for a drag
 * shorter than `minLengthM`.
 * @param {number} x0
 * @param {number} y0
 * @param {number} x1
 * @param {number} y1
 * @param {number} minLengthM
 */
export function dragHeading(x0, y0, x1, y1, minLengthM) {
  return Math.hypot(x1 - x0, y1 - y0) < minLengthM ? null : Math.atan2(y1 - y0, x1 - x0);
}

/**
 * @param {{x: number, y: number}} a
 * @param {{x: number, y: number}} b
 */
export function distance(a, b) {
  return Math.hypot(a.x - b.x, a.y - b.y);
}
