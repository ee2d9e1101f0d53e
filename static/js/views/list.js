// Why: the campaign list is the page a researcher returns to: every campaign's status, progress,
// best J and ETA at a glance, kept current by the server's events (not by polling), with the
// actions that steer a run (stop, resume, delete, clone into the form).

import { api, ApiError } from '../api.js';
import { follow } from '../events.js';
import { navigate } from '../router.js';
import { clear, h, toast } from '../lib/dom.js';
import { duration, goalName, int, num } from '../lib/format.js';

export async function mount(root) {
  const table = h('tbody');
  const cards = h('div', { class: 'cards' });
  const empty = h('p', { class: 'muted' });
  root.append(
    h('div', { class: 'row' }, h('h1', {}, 'Campaigns'), h('a', { class: 'button', href: '/new', 'data-link': true }, '+ New campaign')),
    empty,
    h('div', { class: 'panel scroll-x list-table' }, h('table', { 'aria-label': 'Campaigns' },
      h('thead', {}, h('tr', {}, ['Status', 'Name', 'Goal', 'Plant', 'Generation', 'Evaluations', 'Best J', 'Elapsed', 'ETA', 'Live', 'Actions']
        .map((t) => h('th', { scope: 'col', class: ['Generation', 'Evaluations', 'Best J', 'Elapsed', 'ETA'].includes(t) ? 'num' : null }, t)))),
      table)),
    cards,
  );
  let rows = [];
  let timer = null;
  const live = new Map(); // id -> last progress

  const render = () => {
    clear(table); clear(cards);
    empty.textContent = rows.length ? '' : 'No campaigns yet. Start one with “New campaign”.';
    for (const c of rows) {
      const p = live.get(c.id) || {};
      const evals = p.evaluations ?? c.evaluations;
      const eta = p.eta_s ?? c.eta_s;
      const active = c.status === 'running' || c.status === 'queued';
      const mkActions = () => h('div', { class: 'ops-actions' },
        active ? h('button', { onclick: () => act(c, 'stop'), 'aria-label': `Stop ${c.name}` }, 'Stop') : null,
        ['stopped', 'failed'].includes(c.status) || (c.status === 'created' && !active) ? h('button', { onclick: () => act(c, 'resume'), 'aria-label': `Resume ${c.name}` }, 'Resume') : null,
        h('button', { onclick: () => navigate(`/new?clone=${c.id}`), 'aria-label': `Clone ${c.name}` }, 'Clone'),
        !active ? h('button', { class: 'danger', onclick: () => del(c), 'aria-label': `Delete ${c.name}` }, 'Delete') : null);
      const actions = mkActions();
      const name = h('a', { href: `/campaigns/${c.id}`, 'data-link': true }, c.name || `campaign ${c.id}`);
      const status = h('span', { class: `status ${c.status}`, title: c.message || '' }, c.status);
      const livecell = c.status === 'running'
        ? h('div', {}, h('div', { class: 'progress', role: 'progressbar', 'aria-valuemin': 0, 'aria-valuemax': c.expected || 0, 'aria-valuenow': evals || 0 },
          h('span', { style: { width: `${c.expected ? Math.min(100, (100 * evals) / c.expected) : 0}%` } })),
        (p.rate ?? c.rate) ? h('small', { class: 'muted' }, `${num(p.rate ?? c.rate, 3)} eval/s`) : null)
        : h('span', { class: 'muted' }, c.message ? c.message.slice(0, 60) : '');
      table.append(h('tr', { 'data-id': c.id },
        h('td', {}, status), h('td', {}, name), h('td', {}, goalName(c.goal)), h('td', {}, c.plant),
        h('td', { class: 'num' }, `${p.generation ?? c.generation ?? 0} / ${c.generations ?? '?'}`),
        h('td', { class: 'num' }, `${int(evals)} / ${int(c.expected)}`),
        h('td', { class: 'num' }, num(c.best_j)),
        h('td', { class: 'num' }, duration(c.elapsed_s)),
        h('td', { class: 'num' }, active ? duration(eta) : '—'),
        h('td', {}, livecell), h('td', {}, actions)));
      cards.append(h('div', { class: 'panel', 'data-id': c.id },
        h('div', { class: 'row' }, status, h('strong', {}, name)),
        h('dl', { class: 'kv' },
          h('dt', {}, 'goal'), h('dd', {}, `${goalName(c.goal)} · ${c.plant}`),
          h('dt', {}, 'generation'), h('dd', {}, `${p.generation ?? c.generation ?? 0} / ${c.generations ?? '?'}`),
          h('dt', {}, 'evaluations'), h('dd', {}, `${int(evals)} / ${int(c.expected)}`),
          h('dt', {}, 'best J'), h('dd', {}, num(c.best_j)),
          h('dt', {}, 'elapsed / ETA'), h('dd', {}, `${duration(c.elapsed_s)} / ${active ? duration(eta) : '—'}`)),
        mkActions()));
    }
  };

  const load = async () => {
    try { rows = await api('/campaigns'); rows.sort((a, b) => b.id - a.id); render(); } catch (e) { empty.textContent = e.message; }
  };
  const reloadSoon = () => { clearTimeout(timer); timer = setTimeout(load, 300); };

  async function act(c, what) {
    try { await api(`/campaigns/${c.id}/${what}`, { method: 'POST' }); toast(`${what === 'stop' ? 'Stopping' : 'Resuming'} “${c.name}”`); } catch (e) { toast(e.message); }
    reloadSoon();
  }
  async function del(c) {
    if (!window.confirm(`Delete campaign “${c.name}” (id ${c.id}) and all its evaluations?`)) return;
    try { await api(`/campaigns/${c.id}`, { method: 'DELETE' }); } catch (e) { toast(e instanceof ApiError ? e.message : String(e)); }
    reloadSoon();
  }

  await load();
  const sub = follow(null, {
    onEvent(kind, d) {
      if (kind === 'progress') { live.set(d.campaign_id, d); render(); } else reloadSoon();
    },
    onResync: reloadSoon,
  });
  // Elapsed times move without events.
  const tick = setInterval(load, 15000);
  return { unmount() { sub.close(); clearInterval(tick); clearTimeout(timer); } };
}
