// @ts-check
/**
 * A driven trail: the last `capacity` positions at least `minStepM` apart, in a ring.
 * @module
 */

export class Trail {
  /**
   * @param {number} capacity points kept
   * @param {number} minStepM a point closer than this to the last one is not added
   */
  constructor(capacity, minStepM) {
    this.xy = new Float64Array(2 * capacity);
    this.capacity = capacity;
    this.minStepM = minStepM;
    this.start = 0;
    this.length = 0;
  }

  /**
   * @param {number} x m
   * @param {number} y m
   * @returns {boolean} whether the point was added
   */
  push(x, y) {
    if (!Number.isFinite(x) || !Number.isFinite(y)) return false;
    if (this.length > 0) {
      const last = this.at(this.length - 1);
      if (Math.hypot(x - last.x, y - last.y) < this.minStepM) return false;
    }
    const i = (this.start + this.length) % this.capacity;
    this.xy[2 * i] = x;
    this.xy[2 * i + 1] = y;
    if (this.length < this.capacity) this.length++;
    else this.start = (this.start + 1) % this.capacity;
    return true;
  }

  /**
   * The k-th point, oldest first.
   * @param {number} k
   */
  at(k) {
    const i = (this.start + k) % this.capacity;
    return { x: this.xy[2 * i], y: this.xy[2 * i + 1] };
  }

  /** The path length, m. */
  lengthM() {
    let sum = 0;
    for (let k = 1; k < this.length; k++) {
      const a = this.at(k - 1), b = this.at(k);
      sum += Math.hypot(b.x - a.x, b.y - a.y);
    }
    return sum;
  }

  clear() {
    this.start = 0;
    this.length = 0;
  }
}
