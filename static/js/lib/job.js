// Why: the server's background jobs (system identification, robustness) all report runs done of
// runs in all; one progress bar and one line of text show them the same way on every page, with
// the time left estimated by the server from the runs so far.

import { h } from './dom.js';
import { duration, int } from './format.js';

/** A progress bar with its text; `show(status, what)` draws a job status. */
export function jobProgress(id, label) {
  const bar = h('div', { class: 'progress', role: 'progressbar', 'aria-label': label, id, 'aria-valuemin': 0 }, h('span', { style: { width: '0%' } }));
  const text = h('span', { class: 'muted', id: `${id}-text`, 'aria-live': 'polite' });
  const el = h('div', { class: 'row job-progress' }, h('div', { style: { flex: '1 1 160px' } }, bar), text);
  return {
    el,
    text,
    show(s, what = '') {
      const total = s.total || 0;
      bar.firstChild.style.width = `${total ? Math.min(100, (100 * s.done) / total) : 0}%`;
      bar.setAttribute('aria-valuenow', s.done ?? 0); bar.setAttribute('aria-valuemax', total);
      bar.dataset.done = String(s.done ?? 0); bar.dataset.total = String(total); bar.dataset.status = s.status;
      text.textContent = s.status === 'running'
        ? `job ${s.id}: ${int(s.done)} / ${int(total)} runs${what ? ` (${what})` : ''} · ${duration(s.elapsed_s)} elapsed${s.eta_s != null ? ` · about ${duration(s.eta_s)} left` : ''}${s.stopping ? ' · stopping…' : ''}`
        : `job ${s.id}: ${s.status} after ${duration(s.elapsed_s)}${s.error ? ` — ${s.error}` : ''}`;
    },
  };
}
