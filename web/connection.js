// @ts-check
/**
 * The one WebSocket, `/ws`: connects, reconnects with back-off, and hands text and binary
 * messages on.
 * @module
 */

/** The first retry after a lost connection, then doubling up to the most. */
const FIRST_RETRY_MS = 500;
const MAX_RETRY_MS = 5000;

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
    this.bytesReceived = 0;
  }

  start() {
    if (this.state.phase !== 'stopped') return;
    this.#connect();
  }

  stop() {
    this.#setState({ phase: 'stopped', attempt: 0, retryAtMs: 0, detail: '' });
    if (this.timer) clearTimeout(this.timer);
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

  async #connect() {
    this.#setState({ ...this.state, phase: 'connecting', detail: '' });
    if (this.handlers.beforeConnect && !(await this.handlers.beforeConnect())) {
      this.#retryLater('not authorised');
      return;
    }
    if (this.state.phase === 'stopped') return;
    const socket = new WebSocket(this.url());
    socket.binaryType = 'arraybuffer';
    this.socket = socket;
    socket.onopen = () => {
      if (socket === this.socket) this.#setState({ phase: 'open', attempt: 0, retryAtMs: 0, detail: '' });
    };
    socket.onmessage = (ev) => {
      if (socket !== this.socket) return;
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
      this.socket = null;
      this.#retryLater(ev.reason || (ev.code === 1006 ? 'connection lost' : `closed (${ev.code})`));
    };
  }

  /** @param {string} detail */
  #retryLater(detail) {
    if (this.state.phase === 'stopped') return;
    const attempt = this.state.attempt + 1;
    const delay = Math.min(MAX_RETRY_MS, FIRST_RETRY_MS * 2 ** (attempt - 1));
    this.#setState({ phase: 'waiting', attempt, retryAtMs: performance.now() + delay, detail });
    this.timer = setTimeout(() => { this.timer = null; this.#connect(); }, delay);
  }

  /** @param {ConnectionState} state */
  #setState(state) {
    this.state = state;
    this.handlers.onState?.(state);
  }
}
