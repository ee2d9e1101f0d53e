// Why: a generation (or a campaign) can hold 100 000 rows; the DOM cannot. This table keeps only
// the visible rows in the DOM (absolutely placed inside a spacer of the full height), fetches rows
// from the server page by page as they come into view, and sorts on the server. Arrow keys move
// through the rows, Enter opens one.

import { clear, h } from './dom.js';

const PAGE = 200;

/**
 * columns: [{key, title, num?, sort?, narrow?, render?(row)}]; fetchPage(offset, limit, sort,
 * order) -> {total, rows}; onOpen(row).
 */
export function virtualTable({ columns, fetchPage, onOpen, rowHeight = 26, height = 420, sort = null, order = 'asc', label = 'table' }) {
  const tmpl = columns.map((c) => c.width || (c.num ? 'minmax(70px, 1fr)' : 'minmax(90px, 2fr)')).join(' ');
  const head = h('div', { class: 'vt-head', role: 'row', style: { gridTemplateColumns: tmpl } });
  const spacer = h('div', { style: { position: 'relative', width: '100%' } });
  const body = h('div', { class: 'vt-body', tabindex: 0, role: 'rowgroup', 'aria-label': `${label}: arrow keys move, Enter opens`, style: { height: `${height}px` } }, spacer);
  const status = h('div', { class: 'muted', 'aria-live': 'polite' });
  const el = h('div', { class: 'vt', role: 'table', 'aria-label': label }, head, body, status);
  let total = 0;
  let pages = new Map();
  let pending = new Map();
  let gen = 0;
  let cursor = -1;
  let selectedKey = null;
  let loadTimer = 0;
  const narrowCls = (c) => (c.narrow === false ? 'vt-hide-narrow' : null);

  const renderHead = () => {
    clear(head);
    for (const c of columns) {
      const cell = h('div', { role: 'columnheader', class: narrowCls(c) });
      if (c.sort) {
        const b = h('button', { type: 'button', 'aria-sort': sort === c.sort ? (order === 'asc' ? 'ascending' : 'descending') : 'none' }, c.title);
        b.addEventListener('click', () => {
          if (sort === c.sort) order = order === 'asc' ? 'desc' : 'asc'; else { sort = c.sort; order = c.defaultOrder || 'asc'; }
          renderHead();
          reset();
        });
        cell.append(b);
      } else cell.append(h('div', { style: { padding: '4px 0' } }, c.title));
      head.append(cell);
    }
  };

  const rowAt = (i) => pages.get(Math.floor(i / PAGE))?.[i % PAGE];

  const load = (p) => {
    if (pages.has(p) || pending.has(p)) return;
    const my = gen;
    const t0 = performance.now();
    const pr = fetchPage(p * PAGE, PAGE, sort, order).then((res) => {
      if (my !== gen) return;
      pending.delete(p);
      total = res.total;
      pages.set(p, res.rows);
      spacer.style.height = `${total * rowHeight}px`;
      status.textContent = `${total.toLocaleString('en-US')} rows`;
      el.dataset.lastFetchMs = String(Math.round(performance.now() - t0));
      draw();
    }).catch((e) => { pending.delete(p); status.textContent = e.message; });
    pending.set(p, pr);
  };

  const draw = () => {
    const top = body.scrollTop;
    const first = Math.max(0, Math.floor(top / rowHeight) - 5);
    const last = Math.min(total - 1, Math.ceil((top + body.clientHeight) / rowHeight) + 5);
    // Fetch only where the user stops: a fast scroll over 100 000 rows must not queue a
    // request for every page it passes.
    clearTimeout(loadTimer);
    const want = () => { for (let p = Math.floor(first / PAGE); p <= Math.floor(Math.max(first, last) / PAGE); p++) load(p); };
    if (!pages.size && !pending.size) want(); else loadTimer = setTimeout(want, 120);
    const frag = document.createDocumentFragment();
    for (let i = first; i <= last; i++) {
      const r = rowAt(i);
      const row = h('div', { class: 'vt-row', role: 'row', 'data-index': i, style: { top: `${i * rowHeight}px`, gridTemplateColumns: tmpl } });
      if (r) {
        if (r.bad) row.classList.add('bad');
        if (selectedKey && r.individual === selectedKey) row.classList.add('sel');
        if (i === cursor) row.setAttribute('aria-current', 'true');
        for (const c of columns) {
          const v = c.render ? c.render(r) : r[c.key];
          row.append(h('div', { role: 'cell', class: [c.num ? 'n' : null, narrowCls(c)].filter(Boolean).join(' ') || null, title: typeof v === 'string' ? v : null }, v));
        }
        row.addEventListener('click', () => { cursor = i; onOpen(r); });
      } else row.append(h('div', { class: 'muted' }, '…'));
      if (i === cursor) row.style.outline = '2px dashed var(--accent)';
      frag.append(row);
    }
    spacer.replaceChildren(frag);
  };

  let raf = 0;
  body.addEventListener('scroll', () => { if (!raf) raf = requestAnimationFrame(() => { raf = 0; draw(); }); });
  body.addEventListener('keydown', (e) => {
    const step = { ArrowDown: 1, ArrowUp: -1, PageDown: 15, PageUp: -15, Home: -1e9, End: 1e9 }[e.key];
    if (step !== undefined) {
      e.preventDefault();
      cursor = Math.max(0, Math.min(total - 1, (cursor < 0 ? 0 : cursor) + step));
      const y = cursor * rowHeight;
      if (y < body.scrollTop) body.scrollTop = y;
      else if (y + rowHeight > body.scrollTop + body.clientHeight) body.scrollTop = y + rowHeight - body.clientHeight;
      draw();
    } else if (e.key === 'Enter' && cursor >= 0) {
      const r = rowAt(cursor);
      if (r) onOpen(r);
    }
  });

  function reset() {
    gen++;
    pages = new Map();
    pending = new Map();
    body.scrollTop = 0;
    cursor = -1;
    load(0);
    draw();
  }

  renderHead();
  return {
    el,
    body,
    reset,
    refresh() { gen++; pages = new Map(); pending = new Map(); load(Math.floor(body.scrollTop / rowHeight / PAGE)); },
    select(key) { selectedKey = key; draw(); },
    get total() { return total; },
    firstLoad() { reset(); return pending.get(0); },
  };
}
