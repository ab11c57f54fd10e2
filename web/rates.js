// @ts-check
/**
 * Update rates for the status bar: events per second over a sliding window.
 * @module
 */

/**
 * Events per second over a sliding window, from fixed buckets.
 */
export class RateMeter {
  /**
   * @param {number} [windowMs]
   * @param {number} [buckets]
   */
  constructor(windowMs = 2000, buckets = 8) {
    this.bucketMs = windowMs / buckets;
    this.counts = new Float64Array(buckets);
    this.currentBucket = -1;
  }

  /**
   * @param {number} nowMs
   * @param {number} [n]
   */
  add(nowMs, n = 1) {
    this.#advance(nowMs);
    this.counts[this.currentBucket % this.counts.length] += n;
  }

  /** @param {number} nowMs */
  rate(nowMs) {
    this.#advance(nowMs);
    let sum = 0;
    for (const c of this.counts) sum += c;
    // The current bucket has only just begun: count the time it has run, not its full length.
    const spanMs = (this.counts.length - 1) * this.bucketMs + (nowMs - this.currentBucket * this.bucketMs);
    return sum / (Math.max(spanMs, this.bucketMs) / 1000);
  }

  /** @param {number} nowMs */
  #advance(nowMs) {
    const bucket = Math.floor(nowMs / this.bucketMs);
    if (this.currentBucket < 0 || bucket - this.currentBucket >= this.counts.length) {
      this.counts.fill(0);
    } else {
      for (let b = this.currentBucket + 1; b <= bucket; b++) this.counts[b % this.counts.length] = 0;
    }
    if (bucket > this.currentBucket) this.currentBucket = bucket;
  }
}
