// @ts-check
/**
 * The controller settings as a form built from the server's own object (GET /api/pid): checked
 * as you type, applied on change (PUT /api/pid takes the whole object, so the form always sends
 * everything it was given), refreshed from the `pid` stream where you are not editing.
 * @module
 */

import { ApiError } from './api.js';
import { el, setText } from './dom.js';
import {
  CHOICES, MOTION_BLOCK, boundFor, checkNumber, describeBound, displayNumber, labelFor, leaves,
  orderedEntries, validate, valueAt, withValue,
} from './pidschema.js';

/** @typedef {import('./types.js').PidSettings} PidSettings */
/** @typedef {import('./api.js').Api} Api */

export class PidForm {
  /**
   * @param {HTMLFormElement} form
   * @param {HTMLElement} statusLine
   * @param {Api} api
   */
  constructor(form, statusLine, api) {
    this.form = form;
    this.statusLine = statusLine;
    this.api = api;
    /** @type {PidSettings | null} the settings the server last reported */
    this.base = null;
    this.shape = '';
    this.live = true;
    /** Paths edited since the last successful apply. @type {Set<string>} */
    this.dirty = new Set();
    /** @type {ReturnType<typeof setTimeout> | null} */
    this.timer = null;
    form.addEventListener('input', (e) => this.#onInput(e));
    form.addEventListener('change', () => { if (this.live) this.#schedule(); });
    form.addEventListener('submit', (e) => { e.preventDefault(); this.apply(); });
  }

  /**
   * New settings from the server: rebuilds the form when their shape changed, otherwise
   * updates the fields that are not being edited.
   * @param {PidSettings} settings
   */
  show(settings) {
    this.base = settings;
    const shape = leaves(settings).map((l) => l.path).join();
    if (shape !== this.shape) {
      this.shape = shape;
      this.#build(settings);
      this.dirty.clear();
    }
    for (const input of this.#inputs()) {
      if (input === document.activeElement || this.dirty.has(input.name)) continue;
      this.#setInput(input, valueAt(settings, input.name));
    }
    this.#openActiveBlock();
  }

  /** The form's settings: the server's object with every field of the form written in. */
  current() {
    if (!this.base) return null;
    let settings = this.base;
    for (const input of this.#inputs()) settings = withValue(settings, input.name, this.#readInput(input));
    return settings;
  }

  async apply() {
    if (this.timer) { clearTimeout(this.timer); this.timer = null; }
    const settings = this.current();
    if (!settings) return;
    const problems = validate(settings);
    if (problems.length) {
      this.#status(`Not applied: ${problems.map((p) => `${p.path} ${p.message}`).join('; ')}`, true);
      return;
    }
    const changed = [...this.dirty];
    try {
      const applied = await this.api.putPid(settings);
      // A field edited again while the request was out keeps its new value (and stays dirty).
      const now = this.current();
      for (const p of changed) {
        if (now && JSON.stringify(valueAt(now, p)) === JSON.stringify(valueAt(settings, p))) this.dirty.delete(p);
      }
      this.show(applied);
      const what = changed.length ? changed.map((p) => `${p} = ${displayNumberOrValue(valueAt(applied, p))}`).join(', ') : 'all settings';
      this.#status(`Applied ${new Date().toLocaleTimeString()}: ${what}. The server saves them to its --config file when it has one.`, false);
    } catch (e) {
      this.#status(`Refused${e instanceof ApiError ? ` (${e.code})` : ''}: ${e instanceof Error ? e.message : e}`, true);
    }
  }

  async reload() {
    this.dirty.clear();
    this.shape = '';
    this.show(await this.api.getPid());
    this.#status('Reloaded from the server', false);
  }

  #schedule() {
    if (this.timer) clearTimeout(this.timer);
    this.timer = setTimeout(() => { this.timer = null; this.apply(); }, 150);
  }

  /** @param {Event} e */
  #onInput(e) {
    const input = /** @type {HTMLInputElement | HTMLSelectElement} */ (e.target);
    if (!input.name) return;
    this.dirty.add(input.name);
    this.#checkField(input);
    if (input.name === 'motion.kind') this.#openActiveBlock();
  }

  /**
   * Marks a number field that is out of bounds.
   * @param {HTMLInputElement | HTMLSelectElement} input
   */
  #checkField(input) {
    if (!(input instanceof HTMLInputElement) || input.type !== 'number') return true;
    const problem = input.value.trim() === '' ? 'must be a number' : checkNumber(input.name, Number(input.value));
    input.setAttribute('aria-invalid', String(!!problem));
    const note = /** @type {HTMLElement | null} */ (input.closest('.field')?.querySelector('.problem') ?? null);
    if (note) { note.hidden = !problem; setText(note, problem ?? ''); }
    return !problem;
  }

  /** @param {string} text @param {boolean} bad */
  #status(text, bad) {
    setText(this.statusLine, text);
    this.statusLine.classList.toggle('error', bad);
  }

  /** @returns {Array<HTMLInputElement | HTMLSelectElement>} */
  #inputs() {
    return /** @type {any} */ ([...this.form.querySelectorAll('input[name], select[name]')]);
  }

  /**
   * @param {HTMLInputElement | HTMLSelectElement} input
   * @param {unknown} value
   */
  #setInput(input, value) {
    if (input instanceof HTMLInputElement && input.type === 'checkbox') input.checked = !!value;
    else input.value = typeof value === 'number' ? displayNumber(value) : String(value);
    this.#checkField(input);
  }

  /**
   * @param {HTMLInputElement | HTMLSelectElement} input
   * @returns {number | string | boolean}
   */
  #readInput(input) {
    if (input instanceof HTMLInputElement) {
      if (input.type === 'checkbox') return input.checked;
      if (input.type === 'number') return input.value.trim() === '' ? NaN : Number(input.value);
    }
    return input.value;
  }

  #openActiveBlock() {
    const kind = /** @type {HTMLSelectElement | null} */ (this.form.querySelector('[name="motion.kind"]'));
    if (!kind) return;
    const active = MOTION_BLOCK[/** @type {keyof typeof MOTION_BLOCK} */ (kind.value)];
    for (const d of this.form.querySelectorAll('details[data-block]')) {
      const block = /** @type {HTMLDetailsElement} */ (d);
      const isActive = block.dataset.block === active;
      block.open = isActive;
      setText(/** @type {HTMLElement} */ (block.querySelector('summary')), `${block.dataset.block?.replaceAll('_', ' ')}${isActive ? ' (in use)' : ' (not in use)'}`);
    }
  }

  /** @param {PidSettings} settings */
  #build(settings) {
    this.form.replaceChildren(...orderedEntries(settings).map(([key, value]) => this.#group(key, key, value)));
    this.form.append(el('button', { type: 'submit', hidden: true, text: 'apply' }));
  }

  /**
   * @param {string} path
   * @param {string} key
   * @param {any} value
   * @returns {HTMLElement}
   */
  #group(path, key, value) {
    if (value === null || typeof value !== 'object') return this.#field(path, key, value);
    const children = orderedEntries(value).map(([k, v]) => this.#group(`${path}.${k}`, k, v));
    if (path === 'motion.pure_pursuit' || path === 'motion.pid') {
      return el('details', { 'data-block': key }, [el('summary', { text: key }), ...children]);
    }
    return el('fieldset', {}, [el('legend', { text: labelFor(key).label }), ...children]);
  }

  /**
   * @param {string} path
   * @param {string} key
   * @param {unknown} value
   */
  #field(path, key, value) {
    const { label, unit } = labelFor(key);
    /** @type {HTMLInputElement | HTMLSelectElement} */
    let input;
    let hint = unit;
    if (typeof value === 'boolean') {
      input = el('input', { type: 'checkbox', name: path });
    } else if (typeof value === 'string') {
      input = CHOICES[path]
        ? el('select', { name: path }, CHOICES[path].map((c) => el('option', { value: c, text: c })))
        : el('input', { type: 'text', name: path });
    } else {
      const b = boundFor(path);
      input = el('input', { type: 'number', name: path, step: 'any', inputmode: 'decimal' });
      if (b.min !== undefined) input.min = String(b.min);
      if (b.max !== undefined) input.max = String(b.max);
      hint = [unit, describeBound(b)].filter(Boolean).join(', ');
    }
    input.id = `pid-${path.replaceAll('.', '-')}`;
    this.#setInput(input, value);
    return el('div', { class: 'field' }, [
      el('label', { for: input.id }, [el('span', { text: `${label} ` }, [el('small', { text: hint ? `(${hint})` : '' })])]),
      input,
      el('span', { class: 'problem', hidden: true }),
    ]);
  }
}

/** @param {unknown} v */
function displayNumberOrValue(v) {
  return typeof v === 'number' ? displayNumber(v) : String(v);
}
