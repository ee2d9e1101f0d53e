// Why: the live campaign page is the one a researcher keeps open for hours. It loads a snapshot
// (campaign, generations, the cost series), then applies only what the server pushes; an update
// never resets the zoom or the selection (both live in the URL, so a link shows a colleague the
// same view). Tabs: the learning process with the best law; the flow (pseudo-visualisations and
// figures of unforced / open loop / selected law); the selected individual with its genealogy; the
// generations with a virtualised, server-sorted table; the paper's Table-3 statistics; the
// robustness of the best law and the open-loop reference in another flow condition; and a box to
// evaluate any law on the campaign's plant.

import { api, apiUrl, ApiError } from '../api.js';
import { follow } from '../events.js';
import { setParams } from '../router.js';
import { clear, h, toast } from '../lib/dom.js';
import { duration, goalName, int, num, OPS } from '../lib/format.js';
import { learningChart, legendSvg } from '../lib/learning.js';
import { compareCharts, figureFacts, figuresOf, pseudoFigure } from '../lib/figures.js';
import { drawTree } from '../lib/tree.js';
import { drawGenealogy } from '../lib/genealogy.js';
import { virtualTable } from '../lib/vtable.js';
import { robustPanel } from '../lib/robust.js';

const TABS = [['learning', 'Learning process'], ['flow', 'Flow'], ['individual', 'Individual'], ['generations', 'Generations'], ['statistics', 'Statistics'], ['robustness', 'Robustness'], ['evaluate', 'Evaluate a law']];

export async function mount(root, route) {
  const id = route.id;
  const t0 = performance.now();
  let params = route.params;
  let campaign = await api(`/campaigns/${encodeURIComponent(id)}`);
  const gens = new Map(); // generation -> row (never duplicated)
  let series = null;
  let best = null;
  let chart = null;
  let newCount = 0;
  const disposers = [];

  // ---------------------------------------------------------------- header
  const title = h('h1', {});
  const statusEl = h('span', {});
  const bar = h('div', { class: 'progress', role: 'progressbar', 'aria-label': 'evaluations done' }, h('span', {}));
  const facts = h('dl', { class: 'kv', id: 'facts' });
  const actions = h('div', { class: 'ops-actions' });
  // Evaluations in flight (Slurm, or a command plant on this machine): counts as badges, each evaluation in a table.
  const flightEl = h('div', { class: 'in-flight', id: 'in-flight', hidden: true });
  const header = h('div', { class: 'panel' }, h('div', { class: 'row' }, title, statusEl), bar, flightEl, h('div', { class: 'row', style: { marginTop: '6px' } }, facts), actions);
  const tablist = h('div', { class: 'tabs', role: 'tablist', 'aria-label': 'Campaign views' });
  const panels = {};
  root.append(header, tablist);
  for (const [key, label] of TABS) {
    const b = h('button', { role: 'tab', id: `tab-${key}`, 'aria-controls': `panel-${key}`, type: 'button', 'data-tab': key }, label);
    b.addEventListener('click', () => setParams({ tab: key }, { push: true, notify: true }));
    b.addEventListener('keydown', (e) => {
      const i = TABS.findIndex(([k]) => k === key);
      const j = e.key === 'ArrowRight' ? i + 1 : e.key === 'ArrowLeft' ? i - 1 : null;
      if (j === null) return;
      const k = TABS[(j + TABS.length) % TABS.length][0];
      setParams({ tab: k }, { push: true, notify: true });
      tablist.querySelector(`[data-tab="${k}"]`).focus();
    });
    tablist.append(b);
    panels[key] = h('section', { role: 'tabpanel', id: `panel-${key}`, 'aria-labelledby': `tab-${key}`, hidden: true });
    root.append(panels[key]);
  }
  let live = {};
  const renderHeader = () => {
    const c = campaign;
    title.textContent = c.name || `campaign ${c.id}`;
    clear(statusEl).append(h('span', { class: `status ${c.status}`, id: 'campaign-status', title: c.message || '' }, c.status));
    // A progress event may already name the generation after the last one: clamp to N.
    const g = Math.min(c.generations ?? Infinity, Math.max(live.generation ?? 0, c.generation ?? 0, gens.size ? Math.max(...gens.keys()) : 0));
    const evals = live.evaluations ?? c.evaluations;
    const expected = live.expected ?? c.expected;
    bar.firstChild.style.width = `${expected ? Math.min(100, (100 * evals) / expected) : 0}%`;
    bar.setAttribute('aria-valuenow', evals ?? 0); bar.setAttribute('aria-valuemax', expected ?? 0);
    const active = ['running', 'queued'].includes(c.status);
    const kv = [
      ['goal', `${goalName(c.goal)} · ${c.plant}`],
      ['generation', h('span', { id: 'gen-counter', 'data-generation': g, 'data-generations': c.generations }, `${g} / ${c.generations ?? '?'}`)],
      ['evaluations', `${int(evals)} / ${int(expected)}`],
      ['rate', (live.rate ?? c.rate) ? `${num(live.rate ?? c.rate, 3)} evaluations/s` : '—'],
      ['elapsed', duration(c.elapsed_s)],
      ['ETA', active ? duration(live.eta_s ?? c.eta_s) : '—'],
      ['best J', h('span', { id: 'best-j' }, num(c.best_j ?? live.best_j_so_far))],
    ];
    clear(facts);
    for (const [k, v] of kv) facts.append(h('dt', {}, k), h('dd', {}, v));
    if (c.message) facts.append(h('dt', {}, 'message'), h('dd', {}, c.message));
    actions.replaceChildren(...[
      active ? h('button', { onclick: () => act('stop') }, 'Stop') : null,
      ['stopped', 'failed', 'created'].includes(c.status) && !active ? h('button', { onclick: () => act('resume') }, 'Resume') : null,
      h('a', { class: 'button', href: `/new?clone=${c.id}`, 'data-link': true }, 'Clone'),
      h('a', { class: 'button', href: `/maps/${c.id}`, 'data-link': true }, 'Open-loop map'),
      h('a', { class: 'button', href: `/compare?ids=${c.id}`, 'data-link': true }, 'Compare'),
      h('a', { class: 'button', href: apiUrl(`/campaigns/${c.id}/export?format=csv`), download: `campaign-${c.id}.csv` }, 'Export CSV'),
      h('a', { class: 'button', href: apiUrl(`/campaigns/${c.id}/export?format=json`), download: `campaign-${c.id}.json` }, 'Export JSON')].filter(Boolean));
  };
  let flight = { summary: null, rows: [] };
  const renderFlight = () => {
    const s = flight.summary;
    const any = s && (s.queued || s.running || s.lost || s.retried);
    flightEl.hidden = !any || !['running', 'queued'].includes(campaign.status);
    if (flightEl.hidden) return;
    const nodes = Object.entries(s.nodes || {}).map(([n, k]) => `${n} ×${k}`).join(', ');
    const badges = [
      h('span', { class: 'flight queued', 'data-count': s.queued }, `${int(s.queued)} queued`),
      h('span', { class: 'flight running', 'data-count': s.running, title: nodes }, `${int(s.running)} running${nodes ? ` on ${nodes}` : ''}`),
      s.retried ? h('span', { class: 'flight retried', 'data-count': s.retried }, `${int(s.retried)} retried`) : null,
      s.lost ? h('span', { class: 'flight lost', 'data-count': s.lost }, `${int(s.lost)} lost, to retry`) : null,
    ].filter(Boolean);
    const MAX = 100;
    const rows = flight.rows.slice(0, MAX).map((r) => h('tr', { class: `flight-row ${r.state}` },
      h('td', {}, r.generation), h('td', {}, r.reference_run != null ? `ref ${r.reference_run}` : `${r.slot}.${r.repetition}`),
      h('td', {}, r.attempt), h('td', {}, h('span', { class: `flight ${r.state}` }, r.state)), h('td', {}, r.job),
      h('td', {}, r.node ?? ''), h('td', { class: 'muted' }, r.reason ?? '')));
    const open = flightEl.querySelector('details')?.open ?? false;
    flightEl.replaceChildren(h('span', { class: 'muted' }, 'in flight: '), ...badges,
      h('details', { open },
        h('summary', {}, `evaluations in flight (${int(flight.rows.length)}${flight.rows.length > MAX ? `, first ${MAX}` : ''})`),
        h('table', { class: 'flight-table' },
          h('thead', {}, h('tr', {}, ['gen', 'slot.rep', 'attempt', 'state', 'job', 'node', 'reason'].map((c) => h('th', {}, c)))),
          h('tbody', {}, rows))));
  };
  async function loadFlight() {
    if (!campaign.in_flight) { flight = { summary: null, rows: [] }; renderFlight(); return; }
    try { flight = { summary: campaign.in_flight, rows: await api(`/campaigns/${id}/in-flight`) }; } catch { /* the next refresh tries again */ }
    renderFlight();
  }
  async function act(what) {
    try { await api(`/campaigns/${id}/${what}`, { method: 'POST' }); } catch (e) { toast(e.message); }
    refreshCampaign();
  }

  // ---------------------------------------------------------------- learning tab
  const logBtn = h('button', { type: 'button', 'aria-pressed': String(params.log === '1') }, 'log J');
  const followBtn = h('button', { type: 'button', 'aria-pressed': 'true', title: 'follow new generations (resets the zoom)' }, 'follow');
  const badge = h('button', { type: 'button', class: 'badge', hidden: true, id: 'new-badge' });
  const resetBtn = h('button', { type: 'button' }, 'reset zoom');
  const chartEl = h('div', { class: 'plot', id: 'learning-plot', 'aria-label': 'learning process: J of every evaluated individual per generation' });
  const legend = h('div', { class: 'legend-ops', 'aria-label': 'operations' },
    OPS.map((o) => h('span', {}, legendSvg(o), o)),
    h('span', {}, '│ best (with ±3 rms), median, quartile band, open loop, unforced; bad values in the top band'));
  const bestBox = h('div', { class: 'panel', id: 'best-law' });
  panels.learning.append(
    h('div', { class: 'panel' },
      h('div', { class: 'plot-tools' }, logBtn, followBtn, badge, resetBtn, h('span', { class: 'muted' }, 'drag to zoom · double-click resets · click a point to open that individual')),
      legend, chartEl),
    bestBox);
  const zoomFromUrl = () => {
    if (!params.zx) return null;
    const x = params.zx.split(',').map(Number);
    const y = params.zy ? params.zy.split(',').map(Number) : null;
    if (x.length !== 2 || !x.every(Number.isFinite)) return null;
    return { x, y: y && y.length === 2 && y.every(Number.isFinite) ? y : null };
  };
  const setFollow = (on) => {
    followBtn.setAttribute('aria-pressed', String(on));
    if (on) { newCount = 0; badge.hidden = true; }
  };
  const initChart = () => {
    chart = learningChart(chartEl, {
      log: params.log === '1',
      zoom: zoomFromUrl(),
      onZoom(z) {
        const f = (a) => a.map((v) => Number(v.toPrecision(6))).join(',');
        setParams({ zx: z ? f(z.x) : null, zy: z?.y ? f(z.y) : null });
        setFollow(!z);
      },
      onPick(p) { setParams({ ind: p.individual, tab: 'individual' }, { push: true, notify: true }); },
    });
    setFollow(!zoomFromUrl());
    disposers.push(() => chart.destroy());
  };
  logBtn.addEventListener('click', () => {
    const on = logBtn.getAttribute('aria-pressed') !== 'true';
    logBtn.setAttribute('aria-pressed', String(on));
    setParams({ log: on ? '1' : null, zx: null, zy: null });
    chart.setLog(on); setFollow(true);
  });
  followBtn.addEventListener('click', () => { chart.setZoom(null, true); });
  badge.addEventListener('click', () => { chart.setZoom(null, true); });
  resetBtn.addEventListener('click', () => { chart.setZoom(null, true); });

  const renderBest = async () => {
    try { best = await api(`/campaigns/${id}/best`); } catch (e) { clear(bestBox).append(h('h2', {}, 'Best law'), h('p', { class: 'muted' }, e.status === 404 ? 'No complete generation yet.' : e.message)); return; }
    clear(bestBox).append(
      h('h2', {}, 'Best law'),
      h('div', { class: 'formula', id: 'best-infix' }, best.infix),
      h('details', {}, h('summary', {}, 'LISP'), h('pre', { class: 'formula', id: 'best-lisp' }, best.lisp)),
      h('p', {}, `J = ${num(best.j)} (mean ${num(best.j_mean)} ± ${num(best.j_se)} standard error, rms ${num(best.j_rms)} over ${best.evaluations} evaluations) · `,
        h('a', { href: linkTo({ tab: 'individual', ind: best.individual }), 'data-link': true }, 'open this individual')),
      h('div', { class: 'tree-box', id: 'best-tree' }));
    try {
      const parsed = await api('/laws/parse', { method: 'POST', body: { lisp: best.lisp } });
      bestBox.querySelector('#best-tree').append(drawTree(parsed.tree));
    } catch (e) { bestBox.querySelector('#best-tree').textContent = e.message; }
  };
  const linkTo = (changes) => {
    const u = new URL(window.location.href);
    for (const [k, v] of Object.entries(changes)) if (v == null) u.searchParams.delete(k); else u.searchParams.set(k, v);
    return u.pathname + u.search;
  };

  let seriesTimer = null;
  let seriesBusy = false;
  const loadSeries = async () => {
    if (seriesBusy) { clearTimeout(seriesTimer); seriesTimer = setTimeout(loadSeries, 300); return; }
    seriesBusy = true;
    try {
      series = await api(`/campaigns/${id}/series?max_points=20000`);
      chart.setSeries(series);
      chartEl.dataset.totalPoints = String(series.total_points ?? '');
    } catch (e) { toast(`series: ${e.message}`); } finally { seriesBusy = false; }
  };
  const seriesSoon = () => { clearTimeout(seriesTimer); seriesTimer = setTimeout(loadSeries, 250); };

  // ---------------------------------------------------------------- generations
  let genTimer = null;
  const genBody = h('tbody', { id: 'generation-rows' });
  const loadGenerations = async () => {
    const after = gens.size ? Math.max(...[...gens.values()].filter((r) => r.complete).map((r) => r.generation), 0) : 0;
    try {
      const rows = await api(`/campaigns/${id}/generations?after=${after}`);
      for (const r of rows) gens.set(r.generation, r);
      renderGenTable();
      renderHeader();
    } catch (e) { toast(`generations: ${e.message}`); }
  };
  const generationsSoon = () => { clearTimeout(genTimer); genTimer = setTimeout(loadGenerations, 150); };
  const renderGenTable = () => {
    clear(genBody);
    for (const g of [...gens.keys()].sort((a, b) => a - b)) {
      const r = gens.get(g);
      const st = r.statistics?.j || {};
      const ol = r.open_loop;
      const tr = h('tr', { 'data-generation': g, tabindex: 0, class: String(g) === params.g ? 'sel' : null },
        h('td', { class: 'num' }, g), h('td', { class: 'num' }, num(r.best_j)), h('td', { class: 'num' }, num(st.median)),
        h('td', { class: 'num' }, `${num(st.q1)} – ${num(st.q3)}`), h('td', { class: 'num' }, r.statistics?.cost?.bad ?? '—'),
        h('td', { class: 'num' }, num(r.unforced?.j)), h('td', { class: 'num' }, ol ? `${num(ol.measured?.j)} (${num(ol.f, 3)} Hz, ${num(ol.dc * 100, 2)} %)` : '—'),
        h('td', {}, r.complete ? '✓' : 'running'));
      const open = () => setParams({ g }, { push: true, notify: true });
      tr.addEventListener('click', open);
      tr.addEventListener('keydown', (e) => { if (e.key === 'Enter') open(); });
      genBody.append(tr);
    }
  };
  const genSel = h('span', { id: 'table-generation' });
  const table = virtualTable({
    label: 'individuals of the generation',
    sort: params.sort || 'j', order: params.order || (campaign.goal?.startsWith('max') ? 'desc' : 'asc'),
    columns: [
      { key: 'rank', title: '#', num: true, width: '60px', render: (r) => String(r._i + 1) },
      { key: 'j', title: 'J', num: true, sort: 'j', width: '90px', render: (r) => num(r.j) },
      { key: 'evaluations', title: 'evals', num: true, width: '60px', narrow: false },
      { key: 'size', title: 'size', num: true, sort: 'size', width: '60px' },
      { key: 'operation', title: 'operation', width: '110px', narrow: false },
      { key: 'first_generation', title: 'born', num: true, sort: 'first_generation', width: '60px', narrow: false },
      { key: 'infix', title: 'law', render: (r) => r.infix },
    ],
    fetchPage: async (offset, limit, sort, order) => {
      const g = tableGeneration();
      if (!g) return { total: 0, rows: [] };
      const res = await api(`/campaigns/${id}/generations/${g}/individuals?sort=${sort}&order=${order}&limit=${limit}&offset=${offset}`);
      res.rows.forEach((r, i) => { r._i = offset + i; });
      return res;
    },
    onOpen: (r) => setParams({ ind: r.individual, tab: 'individual' }, { push: true, notify: true }),
  });
  const tableGeneration = () => Number(params.g) || (gens.size ? Math.max(...[...gens.values()].filter((r) => r.complete).map((r) => r.generation), 0) || Math.max(...gens.keys()) : 0);
  panels.generations.append(
    h('div', { class: 'panel scroll-x' }, h('h2', {}, 'Generations'),
      h('table', { 'aria-label': 'generations' },
        h('thead', {}, h('tr', {}, ['g', 'best J', 'median J', 'q1 – q3', 'bad', 'unforced J', 'open loop J (f, dc)', ''].map((t) => h('th', { scope: 'col', class: t ? 'num' : null }, t)))),
        genBody)),
    h('div', { class: 'panel' }, h('h2', {}, 'Individuals of generation ', genSel), h('p', { class: 'muted' }, 'Sorted on the server; click a column to sort, a row to open the individual.'), table.el));

  // ---------------------------------------------------------------- flow tab
  const flowBox = h('div', {});
  panels.flow.append(h('div', { class: 'panel' }, h('p', { class: 'muted' }, 'u′ of every probe over the stored window, grey scale fixed at [−1.5, 1.5] m/s, the actuation on top. The third column is the selected individual (else the best).'), flowBox));
  let flowKey = null;
  let flowPlots = [];
  const evalOf = async (hash) => {
    const ind = await api(`/campaigns/${id}/individuals/${encodeURIComponent(hash)}`);
    const ev = ind.evaluations?.[0];
    return { ind, ev };
  };
  const refFigures = async (g, which) => {
    try { return figuresOf(await api(`/campaigns/${id}/references/${g}/figures?which=${which}`)); } catch (e) {
      if (g !== 1) { try { return figuresOf(await api(`/campaigns/${id}/references/1/figures?which=${which}`)); } catch { /* fall through */ } }
      return { error: e.message };
    }
  };
  const renderFlow = async () => {
    const hash = params.ind || best?.individual;
    const key = `${hash}|${params.ev || ''}`;
    if (key === flowKey) return;
    flowKey = key;
    flowPlots.forEach((p) => p.destroy()); flowPlots = [];
    clear(flowBox).append(h('p', { class: 'muted' }, 'Loading figures…'));
    let sel = null; let selTitle = 'selected law'; let g = 1;
    if (hash) {
      try {
        const { ind, ev } = await evalOf(hash);
        const evId = params.ev ? params.ev.split('.').map(Number) : ev ? [ev.generation, ev.slot, ev.repetition] : null;
        if (evId) {
          g = evId[0];
          sel = figuresOf(await api(`/campaigns/${id}/evaluations/${evId[0]}/${evId[1]}/${evId[2]}/figures`));
          selTitle = `${params.ind ? 'selected' : 'best'} law (g${evId[0]}, slot ${evId[1]}, rep ${evId[2]})`;
          sel._caption = `${ind.infix.slice(0, 120)} · ${figureFacts(sel)}`;
        }
      } catch (e) { sel = { error: e.message }; }
    }
    const [unf, ol] = await Promise.all([refFigures(g, 'unforced'), campaign.plant === 'mixing_layer' || campaign.plant === 'rig' ? refFigures(g, 'open_loop') : null]);
    const cols = [['unforced', unf], ['open loop', ol], [selTitle, sel]];
    clear(flowBox);
    const grid = h('div', { class: 'grid3', id: 'pseudo-grid' });
    for (const [t, f] of cols) {
      if (!f || f.error || !f.pseudo) grid.append(h('div', {}, h('h3', {}, t), h('p', { class: 'muted' }, f?.error || (f ? 'no pseudo-visualisation for this plant' : 'none for this campaign'))));
      else grid.append(pseudoFigure(f, t, f._caption || figureFacts(f)));
    }
    flowBox.append(grid);
    flowPlots = compareCharts(flowBox, cols.filter(([, f]) => f && !f.error && f.profile).map(([label, fig]) => ({ label, fig })));
  };
  disposers.push(() => flowPlots.forEach((p) => p.destroy()));

  // ---------------------------------------------------------------- individual tab
  const indBox = h('div', {});
  panels.individual.append(indBox);
  let indKey = null;
  const renderIndividual = async () => {
    const hash = params.ind;
    if (hash === indKey) return;
    indKey = hash;
    if (!hash) { clear(indBox).append(h('p', { class: 'panel muted' }, 'Click a point of the learning process or a row of the generation table to open an individual.')); return; }
    clear(indBox).append(h('p', { class: 'muted' }, 'Loading…'));
    let ind;
    try { ind = await api(`/campaigns/${id}/individuals/${encodeURIComponent(hash)}`); } catch (e) { clear(indBox).append(h('p', { class: 'panel form-error' }, e.message)); return; }
    if (indKey !== hash) return;
    const evRows = h('tbody', {});
    for (const e of ind.evaluations || []) {
      const key = `${e.generation}.${e.slot}.${e.repetition}`;
      const tr = h('tr', { tabindex: 0, class: params.ev === key ? 'sel' : null },
        h('td', { class: 'num' }, e.generation), h('td', { class: 'num' }, e.slot), h('td', { class: 'num' }, e.repetition),
        h('td', { class: 'num' }, num(e.j)), h('td', { class: 'num' }, num(e.k)), h('td', { class: 'num' }, num(e.w)), h('td', { class: 'num' }, num(e.c_mu)),
        h('td', { class: 'num' }, num(e.duty)), h('td', { class: 'num' }, num(e.dominant_hz)), h('td', {}, e.bad ? 'bad' : ''),
        h('td', {}, h('a', { href: linkTo({ tab: 'flow', ind: hash, ev: key }), 'data-link': true }, 'figures')));
      evRows.append(tr);
    }
    const parents = (ind.parents || []).map((p) => h('a', { href: linkTo({ ind: p, ev: null }), 'data-link': true, class: 'mono' }, p));
    const genealogy = h('div', { class: 'gen-box', id: 'genealogy' });
    clear(indBox).append(
      h('div', { class: 'panel', id: 'individual', 'data-individual': ind.individual },
        h('h2', {}, 'Individual ', h('code', {}, ind.individual)),
        h('div', { class: 'formula', id: 'ind-infix' }, ind.infix),
        h('details', {}, h('summary', {}, 'LISP'), h('pre', { class: 'formula' }, ind.lisp)),
        h('dl', { class: 'kv' },
          h('dt', {}, 'size / depth'), h('dd', {}, `${ind.size} nodes, depth ${ind.depth}`),
          h('dt', {}, 'made by'), h('dd', {}, `${ind.operation} in generation ${ind.first_generation}`),
          h('dt', {}, 'parents'), h('dd', {}, parents.length ? parents.flatMap((p, i) => (i ? [', ', p] : [p])) : 'none (random)')),
        h('p', {}, h('a', { class: 'button', href: linkTo({ tab: 'flow', ind: hash }), 'data-link': true }, 'Show its flow beside the references'), ' ',
          h('a', { class: 'button', href: linkTo({ tab: 'evaluate', law: ind.lisp }), 'data-link': true }, 'Evaluate it again'))),
      h('div', { class: 'grid2' },
        h('div', { class: 'panel' }, h('h3', {}, 'Tree'), h('div', { class: 'tree-box' }, ind.tree ? drawTree(ind.tree) : 'no tree')),
        h('div', { class: 'panel' }, h('h3', {}, 'Genealogy back to generation 1'), h('p', { class: 'muted' }, 'E elitism, R replication, X crossover, M mutation, ∗ random; Enter or click opens an ancestor.'), genealogy,
          ind.ancestry_truncated ? h('p', { class: 'muted' }, `Cut at ${ind.ancestry.length} ancestors (the server’s limit).`) : null)),
      h('div', { class: 'panel scroll-x' }, h('h3', {}, 'Evaluations'),
        h('table', {}, h('thead', {}, h('tr', {}, ['g', 'slot', 'rep', 'J', 'K', 'W', 'C_μ', 'duty', 'f_dom (Hz)', '', ''].map((t) => h('th', {}, t)))), evRows)));
    genealogy.append(drawGenealogy(ind.ancestry || [], { individual: ind.individual, parents: ind.parents, operation: ind.operation, first_generation: ind.first_generation, j: ind.evaluations?.[0]?.j }, (p) => setParams({ ind: p, ev: null }, { push: true, notify: true })));
    table.select(hash);
  };

  // ---------------------------------------------------------------- statistics tab
  const statsBox = h('div', { class: 'panel' });
  panels.statistics.append(statsBox);
  const meanRms = (xs) => {
    const v = xs.filter(Number.isFinite);
    if (!v.length) return [NaN, NaN, 0];
    const m = v.reduce((a, b) => a + b, 0) / v.length;
    return [m, Math.sqrt(v.reduce((a, b) => a + (b - m) ** 2, 0) / v.length), v.length];
  };
  const renderStats = () => {
    const rows = [...gens.values()];
    const sm = campaign.summary && typeof campaign.summary === 'object' ? campaign.summary : null;
    const [um, ur, un] = meanRms(rows.map((r) => r.unforced?.j));
    let [om, or, on] = meanRms(rows.map((r) => r.open_loop?.measured?.j));
    if (sm?.open_loop) { om = sm.open_loop.j_mean; or = sm.open_loop.j_rms; }
    const ol = sm?.open_loop || rows.find((r) => r.open_loop)?.open_loop;
    const bm = sm?.best || best;
    const td = (v, d) => h('td', { class: 'num' }, typeof v === 'string' ? v : num(v, d));
    const ref = sm?.reference;
    // The unforced J is 1 by definition; its uncertainty is the reference's own.
    const tbl = h('table', { id: 'table3' },
      h('thead', {}, h('tr', {}, ['', 'mean J', 'rms J', '± se', 'measurements', 'frequency (Hz)', 'duty (%)', 'C_μ'].map((t) => h('th', { class: t ? 'num' : null, scope: 'col' }, t)))),
      h('tbody', {},
        h('tr', {}, h('th', { scope: 'row' }, 'unforced'), td(um), td(ur), td(ref ? ref.rel_se : NaN), td(String(ref ? ref.runs : un)), td('—'), td('—'), td('—')),
        ol ? h('tr', {}, h('th', { scope: 'row' }, 'open-loop reference'), td(om), td(or), td(sm?.open_loop ? sm.open_loop.j_se : NaN), td(String(on)), td(ol.f, 4), td(ol.dc * 100, 3), td('—')) : null,
        bm ? h('tr', {}, h('th', { scope: 'row' }, 'best MLC law'), td(bm.j_mean), td(bm.j_rms), td(bm.j_se), td(String(bm.evaluations ?? '—')),
          td(sm ? sm.dominant_hz : NaN, 4), td(sm ? sm.duty * 100 : NaN, 3), td(sm ? sm.c_mu : NaN, 3)) : null));
    clear(statsBox).append(h('h2', {}, 'Statistics (the paper’s Table 3)'),
      h('p', { class: 'muted' }, 'Mean and rms of J: the references over their measurement in every generation, the best law over every evaluation of it (re-evaluations included). Frequency is the forcing’s for the open loop and the dominant actuation frequency for the law.'),
      h('div', { class: 'scroll-x' }, tbl));
    if (ref) {
      statsBox.append(h('p', { class: 'muted', id: 'reference-note' },
        `Unforced reference: ${ref.policy.replace('_', ' ')} policy, ${ref.runs_per_measurement} run(s) per measurement; the last estimate averages ${ref.runs} run(s), relative standard error ${num(ref.rel_se * 100, 2)} % (one run scatters by ${num(ref.single_run_rel_sd * 100, 2)} %). ± se is the standard error of the mean J with the reference’s included: no J is more precise than its reference.`));
    }
    if (bm) statsBox.append(h('p', {}, 'Best law: ', h('code', {}, bm.infix)));
    if (sm?.wall_s) statsBox.append(h('p', { class: 'muted' }, `Wall time of the last run: ${duration(sm.wall_s)}.`));
    statsBox.append(h('p', {}, 'Export every evaluation: ', h('a', { href: apiUrl(`/campaigns/${id}/export?format=csv`) }, 'CSV'), ' · ', h('a', { href: apiUrl(`/campaigns/${id}/export?format=json`) }, 'JSON')));
  };

  // ---------------------------------------------------------------- robustness tab
  let robust = null;
  const renderRobustness = () => {
    if (robust) return;
    if (campaign.plant !== 'mixing_layer' || !campaign.goal || campaign.goal === 'plant_cost') {
      panels.robustness.append(h('p', { class: 'panel muted' }, 'Robustness runs the simulated mixing layer in other flow conditions; this campaign’s plant or goal has none.'));
      robust = {};
      return;
    }
    robust = robustPanel({ campaign, params, idParam: 'robust' });
    panels.robustness.append(robust.el);
    disposers.push(() => robust.destroy?.());
  };

  // ---------------------------------------------------------------- evaluate tab
  const lawInput = h('textarea', { id: 'law-input', rows: 3, spellcheck: 'false', 'aria-describedby': 'law-error law-parsed' });
  const lawErr = h('pre', { class: 'field-error', id: 'law-error', role: 'alert' });
  const lawParsed = h('div', { id: 'law-parsed' });
  const runBtn = h('button', { type: 'button', class: 'primary' }, 'Run on this campaign’s plant');
  const runOut = h('div', { id: 'law-run' });
  const lawForm = h('div', { class: 'panel', 'data-field': 'lisp' },
    h('h2', {}, 'Evaluate a law'),
    h('label', { for: 'law-input' }, 'LISP law (OpenMLC dialect, e.g. ', h('code', {}, '(tanh (* 3.2 S0))'), ')'), lawInput, lawErr, lawParsed,
    h('div', { class: 'row' }, runBtn, h('span', { class: 'muted' }, 'Runs one evaluation on the campaign’s plant and flow (blocking on the server; a few seconds).')), runOut);
  panels.evaluate.append(lawForm);
  let parseTimer = null;
  const parseLaw = async () => {
    const lisp = lawInput.value.trim();
    lawErr.textContent = ''; lawInput.removeAttribute('aria-invalid'); clear(lawParsed);
    if (!lisp) return null;
    try {
      const p = await api('/laws/parse', { method: 'POST', body: { lisp } });
      lawParsed.append(h('div', { class: 'formula' }, p.infix), h('p', { class: 'muted' }, `${p.size} nodes, depth ${p.depth}`), h('div', { class: 'tree-box' }, drawTree(p.tree)));
      return p;
    } catch (e) {
      lawInput.setAttribute('aria-invalid', 'true');
      const col = e.column;
      lawErr.textContent = col != null ? `${lisp}\n${' '.repeat(Math.max(0, col - 1))}^ column ${col}: ${e.message}` : e.message;
      lawErr.dataset.column = col ?? '';
      return null;
    }
  };
  lawInput.addEventListener('input', () => { clearTimeout(parseTimer); parseTimer = setTimeout(parseLaw, 250); setParams({ law: lawInput.value.trim() || null }); });
  runBtn.addEventListener('click', async () => {
    const p = await parseLaw();
    if (!p) return;
    runBtn.disabled = true;
    clear(runOut).append(h('p', { class: 'muted' }, 'Running…'));
    try {
      const rep = await api('/laws/run', { method: 'POST', body: { lisp: p.lisp, campaign: Number(id), figures: true } });
      let bestFig = null;
      if (best) { try { const { ev } = await evalOf(best.individual); if (ev) bestFig = figuresOf(await api(`/campaigns/${id}/evaluations/${ev.generation}/${ev.slot}/${ev.repetition}/figures`)); } catch { /* shown without */ } }
      runOut.replaceChildren(...[
        h('table', { id: 'law-compare' }, h('thead', {}, h('tr', {}, h('th', {}, ''), h('th', { class: 'num' }, 'J'), h('th', { class: 'num' }, 'J_K'), h('th', { class: 'num' }, 'J_W'), h('th', { class: 'num' }, 'C_μ'), h('th', { class: 'num' }, 'duty'), h('th', { class: 'num' }, 'f_dom (Hz)'))),
          h('tbody', {},
            h('tr', {}, h('th', {}, 'this law'), ...[rep.j, rep.j_k, rep.j_w, rep.c_mu, rep.duty, rep.dominant_hz].map((v) => h('td', { class: 'num' }, num(v)))),
            best ? h('tr', {}, h('th', {}, 'best of the campaign'), h('td', { class: 'num' }, num(best.j)), h('td', { colspan: 5, class: 'muted' }, best.infix.slice(0, 80))) : null)),
        rep.status ? h('p', { class: 'muted' }, `status: ${rep.status}${rep.bad ? ' (bad value)' : ''}`) : null].filter(Boolean));
      if (rep.figures) {
        const grid = h('div', { class: 'grid2' }, pseudoFigure(rep.figures, 'this law', figureFacts(rep.figures)), bestFig ? pseudoFigure(bestFig, 'best of the campaign', figureFacts(bestFig)) : h('div', {}));
        runOut.append(grid);
        flowPlots.push(...compareCharts(runOut, [{ label: 'this law', fig: rep.figures }, bestFig ? { label: 'best', fig: bestFig } : null].filter(Boolean)));
      }
    } catch (e) {
      clear(runOut).append(h('p', { class: 'form-error', role: 'alert' }, e instanceof ApiError ? e.message : String(e)));
    } finally { runBtn.disabled = false; }
  });

  // ---------------------------------------------------------------- state from the URL
  const show = () => {
    const tab = TABS.some(([k]) => k === params.tab) ? params.tab : 'learning';
    for (const [k] of TABS) {
      const on = k === tab;
      panels[k].hidden = !on;
      const b = tablist.querySelector(`[data-tab="${k}"]`);
      b.setAttribute('aria-selected', String(on)); b.tabIndex = on ? 0 : -1;
    }
    if (tab === 'flow') renderFlow();
    if (tab === 'individual') renderIndividual();
    if (tab === 'statistics') renderStats();
    if (tab === 'robustness') renderRobustness();
    if (tab === 'generations') {
      const g = tableGeneration();
      if (genSel.textContent !== String(g)) { genSel.textContent = String(g); table.reset(); }
      genBody.querySelectorAll('tr').forEach((tr) => tr.classList.toggle('sel', tr.dataset.generation === String(g)));
    }
    if (tab === 'evaluate' && params.law && lawInput.value.trim() !== params.law) { lawInput.value = params.law; parseLaw(); }
    if (tab === 'evaluate' && !lawInput.value && best) { lawInput.value = best.lisp; parseLaw(); }
  };

  let onStatus = () => {};
  const refreshCampaign = async () => {
    try {
      const before = campaign.status;
      campaign = await api(`/campaigns/${id}`);
      renderHeader();
      loadFlight();
      onStatus();
      // A campaign that ended between two events: take its last generations.
      if (before !== campaign.status) { loadGenerations(); seriesSoon(); renderBest(); }
    } catch (e) { toast(e.message); }
  };

  // ---------------------------------------------------------------- first render
  renderHeader();
  loadFlight();
  initChart();
  await Promise.all([loadGenerations(), loadSeries(), renderBest()]);
  const firstRender = performance.now() - t0;
  root.dataset.firstRenderMs = String(Math.round(firstRender));
  show();

  const onGeneration = (d) => {
    const known = gens.has(d.generation) && gens.get(d.generation).complete;
    if (!known && chart.zoom) { newCount++; badge.hidden = false; badge.textContent = `${newCount} new`; }
    generationsSoon();
    seriesSoon();
    renderBest();
    if (!panels.generations.hidden && !params.g) { genSel.textContent = ''; setTimeout(show, 300); }
  };
  // Follow the stream only while the campaign can change: the server ends a finished
  // campaign's stream, and an EventSource would reconnect to it every few seconds.
  let sub = null;
  const isActive = () => ['created', 'queued', 'running'].includes(campaign.status);
  const syncFollow = () => {
    if (isActive() && !sub) {
      sub = follow(id, {
        onEvent(kind, d) {
          if (kind === 'evaluation_states') { flight = { summary: d.summary, rows: d.in_flight || [] }; renderFlight(); } else if (kind === 'progress') {
            live = d; if (d.best_j_so_far != null && campaign.best_j == null) campaign.best_j = d.best_j_so_far;
            renderHeader();
          } else if (kind === 'generation') onGeneration(d);
          else if (kind === 'references') generationsSoon();
          else if (['started', 'ended', 'failed'].includes(kind)) {
            refreshCampaign();
            if (kind !== 'started') { generationsSoon(); seriesSoon(); renderBest(); }
          }
        },
        onResync() { refreshCampaign(); loadGenerations(); seriesSoon(); renderBest(); },
      });
    } else if (!isActive() && sub) { sub.close(); sub = null; }
  };
  syncFollow();
  onStatus = syncFollow;
  const tick = setInterval(refreshCampaign, 10000);

  return {
    update(r) {
      params = r.params;
      const z = zoomFromUrl();
      const cur = chart.zoom;
      if (JSON.stringify(z) !== JSON.stringify(cur && { x: cur.x.map((v) => Number(v.toPrecision(6))), y: cur.y ? cur.y.map((v) => Number(v.toPrecision(6))) : null })) { chart.setZoom(z); setFollow(!z); }
      show();
    },
    unmount() { sub?.close(); clearInterval(tick); clearTimeout(seriesTimer); clearTimeout(genTimer); disposers.forEach((f) => f()); },
  };
}
