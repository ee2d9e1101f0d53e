// Why: a link must reproduce what a colleague sees, so every piece of view state (campaign, tab,
// generation, selected individual, zoom, log axis) lives in the URL. This module parses the URL
// into a route, lets views change their parameters (pushing history for navigations, replacing
// it for continuous changes such as zoom), and calls the app back on back/forward.

let onChange = () => {};

export function parse(loc = window.location) {
  const parts = loc.pathname.replace(/\/+$/, '').split('/').filter(Boolean);
  const params = Object.fromEntries(new URLSearchParams(loc.search));
  let page = 'list'; let id = null;
  if (parts[0] === 'new') page = 'new';
  else if (parts[0] === 'campaigns' && parts[1]) { page = 'campaign'; id = parts[1]; }
  else if (parts[0] === 'maps') { page = 'maps'; id = parts[1] || null; }
  else if (parts[0] === 'compare') page = 'compare';
  else if (parts[0] === 'sysid') page = 'sysid';
  return { page, id, params, path: loc.pathname };
}

export function start(fn) {
  onChange = fn;
  window.addEventListener('popstate', () => onChange(parse()));
  document.addEventListener('click', (e) => {
    const a = e.target.closest('a[data-link]');
    if (!a || e.defaultPrevented || e.button !== 0 || e.metaKey || e.ctrlKey || e.shiftKey || e.altKey) return;
    e.preventDefault();
    navigate(a.getAttribute('href'));
  });
  onChange(parse());
}

/** Goes to another URL of the app (a new history entry unless replace). */
export function navigate(url, { replace = false } = {}) {
  if (replace) history.replaceState(null, '', url); else history.pushState(null, '', url);
  onChange(parse());
}

/**
 * Changes some query parameters of the current URL (null removes one). `push` makes a history
 * entry (tab, selection); without it the entry is replaced (zoom, scrolling). The app is told, so
 * the current view updates in place.
 */
export function setParams(changes, { push = false, notify = false } = {}) {
  const url = new URL(window.location.href);
  for (const [k, v] of Object.entries(changes)) {
    if (v === null || v === undefined || v === '') url.searchParams.delete(k); else url.searchParams.set(k, String(v));
  }
  const next = url.pathname + url.search;
  if (next === window.location.pathname + window.location.search) return;
  if (push) history.pushState(null, '', next); else history.replaceState(null, '', next);
  if (notify) onChange(parse());
}

export function params() { return parse().params; }
