// @ts-check
/**
 * Small DOM helpers shared by the panels.
 * @module
 */

/**
 * The element with `id`, typed by the caller; throws when the page lacks it.
 * @template {HTMLElement} [E=HTMLElement]
 * @param {string} id
 * @returns {E}
 */
export function byId(id) {
  const el = document.getElementById(id);
  if (!el) throw new Error(`the page has no #${id}`);
  return /** @type {E} */ (el);
}

/**
 * Creates an element.
 * @template {keyof HTMLElementTagNameMap} K
 * @param {K} tag
 * @param {Record<string, string | number | boolean>} [attrs] attributes; `text` sets the text
 * @param {Array<Node | string>} [children]
 * @returns {HTMLElementTagNameMap[K]}
 */
export function el(tag, attrs = {}, children = []) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (k === 'text') e.textContent = String(v);
    else if (v === true) e.setAttribute(k, '');
    else if (v !== false) e.setAttribute(k, String(v));
  }
  e.append(...children);
  return e;
}

/**
 * Sets the text only when it changed (the status arrives at 10 Hz).
 * @param {HTMLElement} e
 * @param {string} text
 */
export function setText(e, text) {
  if (e.textContent !== text) e.textContent = text;
}

/**
 * Fills a `<dl>` with terms and values, reusing its rows.
 * @param {HTMLElement} dl
 * @param {Array<[string, string]>} rows
 */
export function setFacts(dl, rows) {
  const cells = dl.children;
  if (cells.length !== rows.length * 2) {
    dl.replaceChildren(...rows.flatMap(([k, v]) => [el('dt', { text: k }), el('dd', { text: v })]));
    return;
  }
  rows.forEach(([k, v], i) => {
    setText(/** @type {HTMLElement} */ (cells[2 * i]), k);
    setText(/** @type {HTMLElement} */ (cells[2 * i + 1]), v);
  });
}

/**
 * A number with a fixed number of decimals, or a dash.
 * @param {number | null | undefined} v
 * @param {number} [digits]
 */
export function fmt(v, digits = 2) {
  return typeof v === 'number' && Number.isFinite(v) ? v.toFixed(digits) : '–';
}

/**
 * A pose as `x, y m · θ°`.
 * @param {{x: number, y: number, theta: number} | null | undefined} p
 */
export function fmtPose(p) {
  return p ? `${fmt(p.x)}, ${fmt(p.y)} m · ${fmt((p.theta * 180) / Math.PI, 0)}°` : '–';
}

/**
 * Whether a key event is typing into a field (the drive keys must leave it alone).
 * @param {EventTarget | null} target
 */
export function isTextEntry(target) {
  if (!(target instanceof HTMLElement)) return false;
  if (target.isContentEditable) return true;
  if (target instanceof HTMLTextAreaElement || target instanceof HTMLSelectElement) return true;
  return target instanceof HTMLInputElement && !['checkbox', 'radio', 'range', 'button', 'submit', 'file'].includes(target.type);
}
