// Why: the entry module. It wires the router to the views (one module per page), owns the token
// dialog the API module calls when the server asks for a token, and shows the live connection in
// the header. A view is mounted once per page and updated in place while only its URL parameters
// change, so back/forward between tabs or selections never rebuilds the charts.

import { start } from './router.js';
import { setTokenPrompt } from './api.js';
import { onConnection } from './events.js';
import { clear, h } from './lib/dom.js';

const loaders = {
  list: () => import('./views/list.js'),
  new: () => import('./views/new.js'),
  campaign: () => import('./views/campaign.js'),
  maps: () => import('./views/map.js'),
  compare: () => import('./views/compare.js'),
  sysid: () => import('./views/sysid.js'),
};

const root = document.getElementById('view');
let current = null; // { page, id, view }
let seq = 0;

async function route(r) {
  const my = ++seq;
  document.querySelectorAll('[data-nav]').forEach((a) => {
    const on = a.dataset.nav === r.page || (r.page === 'campaign' && a.dataset.nav === 'list');
    if (on) a.setAttribute('aria-current', 'page'); else a.removeAttribute('aria-current');
  });
  if (current && current.page === r.page && current.id === r.id && current.view.update) {
    current.view.update(r);
    return;
  }
  if (current?.view?.unmount) current.view.unmount();
  current = null;
  clear(root);
  delete root.dataset.firstRenderMs;
  try {
    const mod = await loaders[r.page]();
    if (my !== seq) return;
    const view = await mod.mount(root, r);
    if (my !== seq) { view?.unmount?.(); return; }
    current = { page: r.page, id: r.id, view: view || {} };
  } catch (e) {
    console.error(e);
    clear(root).append(h('div', { class: 'panel form-error', role: 'alert' }, `This page could not be shown: ${e.message}`));
  }
}

setTokenPrompt((wrong) => new Promise((resolve) => {
  const dlg = document.getElementById('token-dialog');
  const input = document.getElementById('token-input');
  document.getElementById('token-error').textContent = wrong ? 'That token was refused; try again.' : '';
  input.value = '';
  const done = (e) => {
    e.preventDefault();
    if (!input.value) return;
    dlg.close();
    document.getElementById('token-form').removeEventListener('submit', done);
    resolve(input.value.trim());
  };
  document.getElementById('token-form').addEventListener('submit', done);
  dlg.addEventListener('cancel', (e) => e.preventDefault(), { once: true });
  dlg.showModal();
  input.focus();
}));

onConnection((s) => {
  const el = document.getElementById('conn');
  el.textContent = s === 'live' ? '● live' : s === 'reconnecting' ? '○ reconnecting…' : '';
});

start(route);
