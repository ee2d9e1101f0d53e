// Why: one place knows how to talk to /api/v1 — the token (asked once, kept for the browser
// session), JSON in and out, and the API's error shape {"error": {code, message, field, column}},
// which it turns into an ApiError that forms can put next to the field at fault. Views never call
// fetch themselves.

const BASE = '/api/v1';
const TOKEN_KEY = 'mlc.token';

export class ApiError extends Error {
  constructor(status, error) {
    super(error?.message || `HTTP ${status}`);
    this.status = status;
    this.code = error?.code || `http_${status}`;
    this.field = error?.field ?? null;
    this.column = error?.column ?? null;
  }
}

let token = sessionStorage.getItem(TOKEN_KEY);
let askToken = null;
let asking = null;

/** The app installs a function that asks the user for the token (returns a promise of it). */
export function setTokenPrompt(fn) { askToken = fn; }
export function currentToken() { return token; }

async function obtainToken(wrong) {
  if (!askToken) throw new ApiError(401, { code: 'unauthorized', message: 'a token is required' });
  // Several requests may fail at once: ask only once.
  if (!asking) asking = askToken(wrong).finally(() => { asking = null; });
  token = await asking;
  sessionStorage.setItem(TOKEN_KEY, token);
}

/** An API URL with ?token= added when a token is in use (EventSource and links cannot send headers). */
export function apiUrl(path) {
  const url = BASE + path;
  if (!token) return url;
  return url + (url.includes('?') ? '&' : '?') + 'token=' + encodeURIComponent(token);
}

/** Calls the API; resolves to the parsed JSON (null for 204), throws ApiError. */
export async function api(path, { method = 'GET', body, signal } = {}) {
  for (let attempt = 0; attempt < 4; attempt++) {
    const headers = { Accept: 'application/json' };
    if (body !== undefined) headers['Content-Type'] = 'application/json';
    if (token) headers.Authorization = `Bearer ${token}`;
    let res;
    try {
      res = await fetch(BASE + path, { method, headers, signal, body: body === undefined ? undefined : JSON.stringify(body) });
    } catch (e) {
      if (e.name === 'AbortError') throw e;
      throw new ApiError(0, { code: 'network', message: `the server cannot be reached (${e.message})` });
    }
    if (res.status === 401) { await obtainToken(attempt > 0 || !!token); continue; }
    if (res.status === 204) return null;
    const text = await res.text();
    let json = null;
    try { json = text ? JSON.parse(text) : null; } catch { /* not JSON: handled below */ }
    if (!res.ok) throw new ApiError(res.status, json?.error || { message: text.slice(0, 200) || res.statusText });
    return json;
  }
  throw new ApiError(401, { code: 'unauthorized', message: 'the token was refused' });
}

/** Clears earlier errors of a form and shows `err` at its field (`[data-field=path]`), else at the form. */
export function showError(form, err) {
  clearErrors(form);
  const path = err?.field;
  // The field itself, else the nearest enclosing one (a list or object edited as one value).
  let box = null;
  for (let p = path; p && !box; p = p.includes('.') ? p.slice(0, p.lastIndexOf('.')) : '') {
    box = form.querySelector(`[data-field="${CSS.escape(p)}"]`);
    if (!box && /\[\d+\]$/.test(p)) box = form.querySelector(`[data-field="${CSS.escape(p.replace(/\[\d+\]$/, ''))}"]`);
  }
  if (box) {
    const msg = box.querySelector('.field-error');
    msg.textContent = box.dataset.field === path ? err.message : `${path}: ${err.message}`;
    const input = box.querySelector('input, select, textarea');
    if (input) { input.setAttribute('aria-invalid', 'true'); input.focus(); }
    box.scrollIntoView({ block: 'center' });
    return box;
  }
  const general = form.querySelector('.form-error');
  if (general) general.textContent = (path ? `${path}: ` : '') + (err?.message || String(err));
  return general;
}

export function clearErrors(form) {
  form.querySelectorAll('.field-error').forEach((e) => { e.textContent = ''; });
  form.querySelectorAll('[aria-invalid]').forEach((e) => e.removeAttribute('aria-invalid'));
  const general = form.querySelector('.form-error');
  if (general) general.textContent = '';
}
