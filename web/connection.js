// @ts-check
/**
 * The one WebSocket, `/ws`: connects, reconnects with back-off, and hands text and binary
 * messages on.
 * @module
 */

/** The first retry after a lost connection, then doubling up to the most. */
const FIRST_RETRY_MS = 500;
const MAX_RETRY_MS = 5000;
/** An open socket that brings nothing for this long is dead (the status alone comes at 10 Hz):
 * after a Wi-Fi change or a laptop's sleep it can stay "open" for minutes. */
const SILENT_MS = 4000;

/**
 * @typedef {object} ConnectionState
 * @property {'connecting' | 'open' | 'waiting' | 'stopped'} phase
 * @property {number} attempt failed attempts since the last open connection
 * @property {number} retryAtMs when the next attempt starts (phase `waiting`), performance.now()
 * @property {string} detail
 */

/**
 * @typedef {object} ConnectionHandlers
 * @property {(text: string) => void} onText
 * @property {(data: ArrayBuffer) => void} onBinary
 * @property {(state: ConnectionState) => void} [onState]
 * @property {() => Promise<boolean>} [beforeConnect] false: do not connect now (e.g. no token yet)
 * @property {readonly string[]} [streams] asked for on every open (the server's default leaves
 *   out `camera`, whose frames only a page that shows them should cost the robot)
 */

export class Connection {
  /**
   * @param {() => string} url the WebSocket URL, asked again on every attempt (the token may change)
   * @param {ConnectionHandlers} handlers
   */
  constructor(url, handlers) {
    this.url = url;
    this.handlers = handlers;
    /** @type {WebSocket | null} */
    this.socket = null;
    /** @type {ConnectionState} */
    this.state = { phase: 'stopped', attempt: 0, retryAtMs: 0, detail: '' };
    /** @type {ReturnType<typeof setTimeout> | null} */
    this.timer = null;
    /** @type {ReturnType<typeof setInterval> | null} */
    this.watchdog = null;
    this.bytesReceived = 0;
    this.lastMessageMs = 0;
  }

  /** Increases with every start and stop: an attempt that finds it changed is stale. */
  #generation = 0;

  start() {
    if (this.state.phase !== 'stopped') return;
    this.#generation += 1;
    this.#connect(this.#generation);
  }

  stop() {
    this.#generation += 1;
    this.#setState({ phase: 'stopped', attempt: 0, retryAtMs: 0, detail: '' });
    if (this.timer) clearTimeout(this.timer);
    this.timer = null;
    this.#drop();
  }

  /** Closes the socket and its watchdog. */
  #drop() {
    if (this.watchdog) clearInterval(this.watchdog);
    this.watchdog = null;
    this.socket?.close();
    this.socket = null;
  }

  /** Closes the socket and connects again at once (after a new token, for example). */
  restart() {
    this.stop();
    this.start();
  }

  /**
   * Replaces the set of streams; subscribing to `map` again brings a fresh keyframe.
   * @param {readonly string[]} streams
   */
  subscribe(streams) {
    if (this.socket?.readyState === WebSocket.OPEN) this.socket.send(JSON.stringify({ subscribe: streams }));
  }

  /** @param {number} generation */
  async #connect(generation) {
    this.#setState({ ...this.state, phase: 'connecting', detail: '' });
    const authorised = !this.handlers.beforeConnect || await this.handlers.beforeConnect();
    // A stop or another start while waiting: that one is in charge now.
    if (generation !== this.#generation || this.state.phase === 'stopped') return;
    if (!authorised) {
      this.#retryLater('not authorised');
      return;
    }
    /** @type {WebSocket} */
    let socket;
    try {
      socket = new WebSocket(this.url());
    } catch (e) {
      this.#retryLater(e instanceof Error ? e.message : String(e));
      return;
    }
    socket.binaryType = 'arraybuffer';
    this.socket = socket;
    socket.onopen = () => {
      if (socket !== this.socket) return;
      this.#setState({ phase: 'open', attempt: 0, retryAtMs: 0, detail: '' });
      if (this.handlers.streams) socket.send(JSON.stringify({ subscribe: this.handlers.streams }));
      this.lastMessageMs = performance.now();
      this.watchdog = setInterval(() => {
        if (socket !== this.socket || performance.now() - this.lastMessageMs < SILENT_MS) return;
        this.#drop();
        this.#retryLater(`nothing received for ${SILENT_MS / 1000} s`);
      }, 1000);
    };
    socket.onmessage = (ev) => {
      if (socket !== this.socket) return;
      this.lastMessageMs = performance.now();
      if (typeof ev.data === 'string') {
        this.bytesReceived += ev.data.length;
        this.handlers.onText(ev.data);
      } else {
        this.bytesReceived += ev.data.byteLength;
        this.handlers.onBinary(ev.data);
      }
    };
    socket.onclose = (ev) => {
      if (socket !== this.socket || this.state.phase === 'stopped') return;
      this.#drop();
      this.#retryLater(ev.reason || (ev.code === 1006 ? 'connection lost' : `closed (${ev.code})`));
    };
  }

  /** @param {string} detail */
  #retryLater(detail) {
    if (this.state.phase === 'stopped') return;
    const attempt = this.state.attempt + 1;
    const delay = Math.min(MAX_RETRY_MS, FIRST_RETRY_MS * 2 ** (attempt - 1));
    this.#setState({ phase: 'waiting', attempt, retryAtMs: performance.now() + delay, detail });
    const generation = this.#generation;
    this.timer = setTimeout(() => { this.timer = null; this.#connect(generation); }, delay);
  }

  /** @param {ConnectionState} state */
  #setState(state) {
    this.state = state;
    this.handlers.onState?.(state);
  }
}
