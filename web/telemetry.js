// @ts-check
/**
 * The wheel-speed loop's samples (the `telemetry` stream), kept by sequence number in columns
 * of a ring for the plots: one minute at the firmware's 220 Hz.
 * @module
 */

/** @typedef {import('./types.js').TelemetrySample} TelemetrySample */

/** The columns, each one number per sample. */
export const COLUMNS = /** @type {const} */ ([
  't', 'cmdVx', 'cmdWz', 'measVx', 'measWz',
  'targetLeft', 'targetRight', 'measLeft', 'measRight', 'pwmLeft', 'pwmRight',
]);
/** @typedef {typeof COLUMNS[number]} Column */

export const DEFAULT_CAPACITY = 16384;
/** The server keeps its last 500 samples and sends them all to a client that connects. */
const SERVER_BUFFER_SAMPLES = 500;

export class TelemetryBuffer {
  /** @param {number} [capacity] */
  constructor(capacity = DEFAULT_CAPACITY) {
    this.capacity = capacity;
    /** @type {Record<Column, Float64Array>} */
    this.columns = /** @type {any} */ (Object.fromEntries(COLUMNS.map((c) => [c, new Float64Array(capacity)])));
    this.seq = new Float64Array(capacity);
    this.start = 0;
    this.length = 0;
    /** @type {number | null} */
    this.lastSeq = null;
    /** Samples missing between consecutive ones (a jump in `seq`). */
    this.missed = 0;
    /** Samples received since the page loaded. */
    this.received = 0;
    /** Times the stream started again (the server restarted, or robot time went back). */
    this.restarts = 0;
  }

  /**
   * Appends the samples of one `telemetry` message. Samples already held are skipped; a
   * sequence number or time going backwards starts the buffer again.
   * @param {TelemetrySample[]} samples
   * @returns {number} samples added
   */
  push(samples) {
    let added = 0;
    for (const s of samples) {
      if (this.lastSeq !== null) {
        const lastT = this.length ? this.get('t', this.length - 1) : -Infinity;
        if (s.seq <= this.lastSeq) {
          // After a reconnect the server replays its buffer: skip what we have. A jump further
          // back than that buffer is a new stream (the server started again).
          if (this.lastSeq - s.seq <= SERVER_BUFFER_SAMPLES && s.t <= lastT) continue;
          this.clear();
          this.restarts++;
        } else if (s.t < lastT) {
          this.clear();
          this.restarts++;
        } else if (s.seq > this.lastSeq + 1) {
          this.missed += s.seq - this.lastSeq - 1;
        }
      }
      this.#append(s);
      added++;
    }
    this.received += added;
    return added;
  }

  /**
   * The value of `column` for the k-th sample held, oldest first.
   * @param {Column} column
   * @param {number} k
   */
  get(column, k) {
    return this.columns[column][(this.start + k) % this.capacity];
  }

  /** @param {number} k */
  seqAt(k) {
    return this.seq[(this.start + k) % this.capacity];
  }

  /** The robot time of the newest sample, s, or null. */
  latestTime() {
    return this.length ? this.get('t', this.length - 1) : null;
  }

  /**
   * The index of the first sample at or after robot time `tS` (binary search; times rise).
   * @param {number} tS
   */
  firstIndexAtOrAfter(tS) {
    let lo = 0, hi = this.length;
    while (lo < hi) {
      const mid = (lo + hi) >> 1;
      if (this.get('t', mid) < tS) lo = mid + 1;
      else hi = mid;
    }
    return lo;
  }

  /**
   * The samples from robot time `fromS` on, as plain arrays per column.
   * @param {number} fromS
   * @returns {Record<Column, number[]>}
   */
  slice(fromS) {
    const first = this.firstIndexAtOrAfter(fromS);
    /** @type {Record<string, number[]>} */
    const out = {};
    for (const c of COLUMNS) {
      const col = [];
      for (let k = first; k < this.length; k++) col.push(this.get(c, k));
      out[c] = col;
    }
    return /** @type {Record<Column, number[]>} */ (out);
  }

  clear() {
    this.start = 0;
    this.length = 0;
    this.lastSeq = null;
  }

  /** @param {TelemetrySample} s */
  #append(s) {
    const i = (this.start + this.length) % this.capacity;
    const c = this.columns;
    c.t[i] = s.t;
    c.cmdVx[i] = s.cmd[0];
    c.cmdWz[i] = s.cmd[1];
    c.measVx[i] = s.measured[0];
    c.measWz[i] = s.measured[1];
    c.targetLeft[i] = s.wheel_target[0];
    c.targetRight[i] = s.wheel_target[1];
    c.measLeft[i] = s.wheel_measured[0];
    c.measRight[i] = s.wheel_measured[1];
    c.pwmLeft[i] = s.pwm[0];
    c.pwmRight[i] = s.pwm[1];
    this.seq[i] = s.seq;
    if (this.length < this.capacity) this.length++;
    else this.start = (this.start + 1) % this.capacity;
    this.lastSeq = s.seq;
  }
}
