// @ts-check
/**
 * Driving by hand: the keys (as in the course's web app: W/S forward and back, Q/E turn; the
 * MBot Classic cannot strafe, so A/D turn as well), an on-screen joystick, and the loop that
 * repeats the command inside the server's 0.5 s deadman. Space stops.
 * @module
 */

/** @typedef {import('./api.js').Api} Api */
/** @typedef {{vx: number, wz: number}} Twist m/s, rad/s */

/** Key code → [forward, counter-clockwise] unit contributions. */
export const DRIVE_KEYS = /** @type {Readonly<Record<string, readonly [number, number]>>} */ ({
  KeyW: [1, 0], ArrowUp: [1, 0],
  KeyS: [-1, 0], ArrowDown: [-1, 0],
  KeyQ: [0, 1], KeyA: [0, 1], ArrowLeft: [0, 1],
  KeyE: [0, -1], KeyD: [0, -1], ArrowRight: [0, -1],
});

/** The server's limits (docs/api.md, POST /api/teleop). */
export const MAX_VX_MPS = 0.8;
export const MAX_WZ_RADPS = 4;
const REPEAT_MS = 100;

/**
 * The command for the keys held. Opposite keys cancel; each axis is at most full speed.
 * @param {Iterable<string>} held key codes
 * @param {number} speedMps
 * @param {number} turnRadps
 * @returns {Twist | null} null when no drive key is held
 */
export function commandFromKeys(held, speedMps, turnRadps) {
  let forward = 0, turn = 0, any = false;
  /** @type {Set<string>} */
  const seen = new Set();
  for (const code of held) {
    const k = DRIVE_KEYS[code];
    if (!k || seen.has(code)) continue;
    seen.add(code);
    any = true;
    forward += k[0];
    turn += k[1];
  }
  if (!any) return null;
  const clamp = (/** @type {number} */ v) => Math.max(-1, Math.min(1, v));
  return { vx: clamp(forward) * speedMps, wz: clamp(turn) * turnRadps };
}

/**
 * The command for a joystick deflection: up is forward, left turns counter-clockwise.
 * @param {number} x right, −1…1
 * @param {number} y down, −1…1
 * @param {number} speedMps
 * @param {number} turnRadps
 * @returns {Twist}
 */
export function commandFromStick(x, y, speedMps, turnRadps) {
  const r = Math.hypot(x, y);
  const k = r > 1 ? 1 / r : 1;
  return { vx: -y * k * speedMps, wz: -x * k * turnRadps };
}

/**
 * Sends the active command now and every 100 ms while it lasts; a zero command once when it
 * ends. The keys win over the joystick.
 */
export class TeleopDriver {
  /**
   * @param {Api} api
   * @param {{onCommand: (cmd: Twist | null) => void, onError: (e: unknown) => void}} handlers
   */
  constructor(api, handlers) {
    this.api = api;
    this.handlers = handlers;
    /** @type {Record<'keys' | 'stick', Twist | null>} */
    this.sources = { keys: null, stick: null };
    /** @type {ReturnType<typeof setInterval> | null} */
    this.timer = null;
    this.inFlight = false;
    this.pending = false;
    /** @type {Twist | null} */
    this.lastSent = null;
  }

  /** @returns {Twist | null} */
  active() {
    return this.sources.keys ?? this.sources.stick;
  }

  /**
   * @param {'keys' | 'stick'} source
   * @param {Twist | null} cmd
   */
  set(source, cmd) {
    const before = this.active();
    this.sources[source] = cmd;
    const now = this.active();
    if (sameTwist(before, now)) return;
    this.handlers.onCommand(now);
    if (now) {
      this.#send();
      if (!this.timer) this.timer = setInterval(() => this.#send(), REPEAT_MS);
    } else {
      this.#endRepeat();
      this.#send({ vx: 0, wz: 0 });
    }
  }

  /** Space: every source let go, a zero command now. */
  stop() {
    this.sources = { keys: null, stick: null };
    this.#endRepeat();
    this.handlers.onCommand(null);
    this.#send({ vx: 0, wz: 0 });
  }

  /** Forgets every source without sending anything: the emergency stop takes over. */
  reset() {
    this.sources = { keys: null, stick: null };
    this.#endRepeat();
    this.handlers.onCommand(null);
  }

  #endRepeat() {
    if (this.timer) clearInterval(this.timer);
    this.timer = null;
  }

  /** @param {Twist | null} [fixed] */
  async #send(fixed = null) {
    if (this.inFlight) {
      // One request at a time; the newest command goes out when the current one returns.
      this.pending = true;
      return;
    }
    const cmd = limited(fixed ?? this.active() ?? { vx: 0, wz: 0 });
    this.inFlight = true;
    try {
      await this.api.teleop(cmd.vx, cmd.wz);
      this.lastSent = cmd;
    } catch (e) {
      this.handlers.onError(e);
    } finally {
      this.inFlight = false;
    }
    if (this.pending) {
      this.pending = false;
      this.#send(this.active() ? null : { vx: 0, wz: 0 });
    }
  }
}

/**
 * The command within the server's limits, which refuses anything faster.
 * @param {Twist} cmd
 * @returns {Twist}
 */
export function limited(cmd) {
  const clamp = (/** @type {number} */ v, /** @type {number} */ max) => Math.max(-max, Math.min(max, v));
  return { vx: clamp(cmd.vx, MAX_VX_MPS), wz: clamp(cmd.wz, MAX_WZ_RADPS) };
}

/**
 * @param {Twist | null} a
 * @param {Twist | null} b
 */
function sameTwist(a, b) {
  return a === b || (!!a && !!b && a.vx === b.vx && a.wz === b.wz);
}

/** The page-wide stop: Space, the Stop button and the e-stop announce it; whatever else drives
 * the robot from the page (the step response) listens and stops too. */
export const MOTION_STOP = 'botlab-motion-stop';

/** Announces the page-wide stop. */
export function announceStop() {
  dispatchEvent(new Event(MOTION_STOP));
}

/**
 * The on-screen joystick: drag the knob; it springs back when let go.
 * @param {HTMLElement} pad an element holding one child, the knob
 * @param {(x: number, y: number) => void} onMove deflection, −1…1 each, y down
 * @param {() => void} onRelease
 */
export function attachJoystick(pad, onMove, onRelease) {
  const knob = /** @type {HTMLElement} */ (pad.firstElementChild);
  /** @type {number | null} */
  let pointer = null;
  const place = (/** @type {number} */ x, /** @type {number} */ y) => {
    knob.style.transform = `translate(${x * (pad.clientWidth / 2 - knob.clientWidth / 2)}px, ${y * (pad.clientHeight / 2 - knob.clientHeight / 2)}px)`;
  };
  const deflection = (/** @type {PointerEvent} */ e) => {
    const r = pad.getBoundingClientRect();
    let x = (e.clientX - (r.left + r.width / 2)) / (r.width / 2);
    let y = (e.clientY - (r.top + r.height / 2)) / (r.height / 2);
    const len = Math.hypot(x, y);
    if (len > 1) { x /= len; y /= len; }
    return { x, y };
  };
  pad.addEventListener('pointerdown', (e) => {
    pointer = e.pointerId;
    pad.setPointerCapture(e.pointerId);
    const { x, y } = deflection(e);
    place(x, y);
    onMove(x, y);
  });
  pad.addEventListener('pointermove', (e) => {
    if (e.pointerId !== pointer) return;
    const { x, y } = deflection(e);
    place(x, y);
    onMove(x, y);
  });
  const end = (/** @type {PointerEvent} */ e) => {
    if (e.pointerId !== pointer) return;
    pointer = null;
    place(0, 0);
    onRelease();
  };
  pad.addEventListener('pointerup', end);
  pad.addEventListener('pointercancel', end);
  // The capture lost (the panel hidden mid-drag), or the window left: the stick springs back.
  pad.addEventListener('lostpointercapture', end);
  const letGo = () => {
    if (pointer === null) return;
    pointer = null;
    place(0, 0);
    onRelease();
  };
  addEventListener('blur', letGo);
  document.addEventListener('visibilitychange', () => { if (document.hidden) letGo(); });
}
