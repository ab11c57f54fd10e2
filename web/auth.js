// @ts-check
/**
 * The token (docs/api.md, "The token"): from `?token=` or this tab's storage, and the prompt
 * when the server answers 401.
 * @module
 */

import { byId } from './dom.js';

const STORAGE_KEY = 'botlab-token';

/** @returns {string | null} */
export function initialToken() {
  const fromUrl = new URLSearchParams(location.search).get('token');
  if (fromUrl) {
    sessionStorage.setItem(STORAGE_KEY, fromUrl);
    return fromUrl;
  }
  return sessionStorage.getItem(STORAGE_KEY);
}

/** @type {Promise<string> | null} */
let open = null;

/**
 * Asks for the token; one dialog however many requests were refused.
 * @param {string} problem shown above the field
 * @returns {Promise<string>}
 */
export function promptForToken(problem) {
  if (open) return open;
  const dialog = /** @type {HTMLDialogElement} */ (byId('token-dialog'));
  const input = /** @type {HTMLInputElement} */ (byId('token-input'));
  const error = byId('token-error');
  error.textContent = problem;
  error.hidden = !problem;
  open = new Promise((resolve) => {
    const form = byId('token-form');
    const onSubmit = (/** @type {Event} */ e) => {
      e.preventDefault();
      const token = input.value.trim();
      if (!token) return;
      form.removeEventListener('submit', onSubmit);
      dialog.close();
      sessionStorage.setItem(STORAGE_KEY, token);
      open = null;
      resolve(token);
    };
    form.addEventListener('submit', onSubmit);
    // Escape is the emergency stop here too; the dialog stays until a token is given.
    dialog.oncancel = (e) => e.preventDefault();
    dialog.showModal();
    input.focus();
  });
  return open;
}
