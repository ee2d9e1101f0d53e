// Why: the open-loop map is the baseline every MLC result is judged against (the best periodic
// forcing). It is read two ways: J_K and J_W against frequency on a log axis, one curve per duty
// cycle, and as a heat map over (frequency, duty cycle); a click on either shows that forcing's
// figures. The page shows a campaign's stored map, or runs a new map from a preset.

import uPlot from '../../vendor/uplot/uPlot.esm.js';
import { api } from '../api.js';
import { navigate, setParams } from '../router.js';
import { clear, h, toast } from '../lib/dom.js';
import { int, num } from '../lib/format.js';
import { drawHeat, rampCss } from '../lib/pseudo.js';
import { compareCharts, figureFacts, figuresOf, pseudoFigure } from '../lib/figures.js';

function css(name) { return getComputedStyle(document.documentElement).getPropertyValue(name).trim() || '#888'; }
const DC_COLOURS = ['--op-crossover', '--op-mutation', '--openloop', '--op-replication', '--best', '--median'];
const DC_DASH = [[], [6, 3], [2, 3], [10, 3, 2, 3], [1, 2], [12, 4]];

export async function mount(root, route) {
  let params = route.params;
  const plots = [];
  root.append(h('h1', {}, 'Open-loop map'));
  const campaigns = await api('/campaigns');
  const pick = h('select', { id: 'map-campaign', 'aria-label': 'campaign' }, h('option', { value: '' }, '— a campaign’s stored map —'),
    campaigns.map((c) => h('option', { value: c.id }, `${c.id}: ${c.name} (${c.plant}, ${c.goal})`)));
  pick.value = route.id || '';
  pick.addEventListener('change', () => navigate(pick.value ? `/maps/${pick.value}` : '/maps'));
  const presets = await api('/presets').catch(() => []);
  const presetSel = h('select', { id: 'map-preset', 'aria-label': 'preset for a new map' }, presets.filter((p) => p.config?.plant === 'mixing_layer').map((p) => h('option', { value: p.name }, p.name)));
  const seed = h('input', { type: 'number', id: 'map-seed', value: 1, min: 0, style: { width: '6em' }, 'aria-label': 'seed' });
  const runBtn = h('button', { type: 'button' }, 'Run a new map');
  const runMsg = h('span', { class: 'muted', 'aria-live': 'polite' });
  root.append(h('div', { class: 'panel row' }, h('label', {}, 'Show ', pick), h('span', {}, 'or'), presetSel, h('label', {}, 'seed ', seed), runBtn, runMsg));
  const body = h('div', {});
  root.append(body);

  runBtn.addEventListener('click', async () => {
    try {
      const cfg = presets.find((p) => p.name === presetSel.value)?.config;
      const r = await api('/maps', { method: 'POST', body: { config: cfg, seed: Number(seed.value) } });
      runMsg.textContent = `map ${r.id} running…`;
      const poll = async () => {
        const m = await api(`/maps/${r.id}`);
        // `points` is the count the job measures; the points themselves come in `result`.
        if (m.status === 'running' || m.status === 'queued') { runMsg.textContent = `map ${r.id}: ${m.points} points, running…`; setTimeout(poll, 1500); return; }
        runMsg.textContent = `map ${r.id}: ${m.status}${m.error ? ` — ${m.error}` : ''}`;
        render(m.result?.points || [], null, m.result?.best);
      };
      poll();
    } catch (e) { runMsg.textContent = e.message; }
  });

  function render(points, campaignId, bestPoint) {
    plots.forEach((p) => p.destroy()); plots.length = 0;
    clear(body);
    if (!points.length) { body.append(h('p', { class: 'panel muted' }, 'No map points (the campaign has no open-loop map, or it is still being measured).')); return; }
    const fs = [...new Set(points.map((p) => p.f))].sort((a, b) => a - b);
    const dcs = [...new Set(points.map((p) => p.dc))].sort((a, b) => a - b);
    const at = new Map(points.map((p) => [`${p.f}|${p.dc}`, p]));
    const q = params.q === 'j_k' ? 'j_k' : 'j_w';
    const line = (key, title, el) => {
      const data = [fs, ...dcs.map((dc) => fs.map((f) => at.get(`${f}|${dc}`)?.[key] ?? null))];
      const u = new uPlot({
        width: Math.max(280, el.clientWidth || 600), height: 260, title,
        scales: { x: { time: false, distr: 3 } },
        axes: [{ label: 'forcing frequency f (Hz)', stroke: css('--fg'), grid: { stroke: css('--line') } }, { label: title, stroke: css('--fg'), grid: { stroke: css('--line') }, size: 56 }],
        series: [{ label: 'f (Hz)' }, ...dcs.map((dc, i) => ({ label: `dc ${num(dc * 100, 3)} %`, stroke: css(DC_COLOURS[i % 6]), dash: DC_DASH[i % 6], width: 1.6, points: { show: true, size: 4 }, spanGaps: true }))],
        cursor: { points: { show: true } },
      }, data, el);
      u.over.addEventListener('click', () => {
        const i = u.cursor.idx;
        if (i == null) return;
        // the duty cycle whose curve is nearest the cursor
        const y = u.posToVal(u.cursor.top, 'y');
        let bi = 0; let bd = Infinity;
        dcs.forEach((dc, k) => { const v = data[k + 1][i]; if (v != null && Math.abs(v - y) < bd) { bd = Math.abs(v - y); bi = k; } });
        select(fs[i], dcs[bi]);
      });
      plots.push(u);
    };
    const kEl = h('div', { class: 'plot', id: 'map-jk' }); const wEl = h('div', { class: 'plot', id: 'map-jw' });
    body.append(h('div', { class: 'panel' }, h('h2', {}, 'J against forcing frequency, per duty cycle'), h('div', { class: 'grid2' }, kEl, wEl),
      h('p', { class: 'muted' }, `${fs.length} frequencies × ${dcs.length} duty cycles = ${int(points.length)} points. J = 1 is the unforced flow. Click a point for that forcing’s figures.`),
      bestPoint ? h('p', { id: 'map-best' }, `Best forcing for the goal (the open-loop reference): f = ${num(bestPoint.f, 4)} Hz, dc = ${num(bestPoint.dc * 100, 3)} %, J = ${num(bestPoint.j)} (J_K ${num(bestPoint.j_k)}, J_W ${num(bestPoint.j_w)}, C_μ ${num(bestPoint.c_mu)})`) : null));
    line('j_k', 'J_K', kEl);
    line('j_w', 'J_W', wEl);
    // Heat map: duty cycles as rows (largest on top), frequencies as columns.
    const vals = []; let lo = Infinity; let hi = -Infinity;
    for (let r = dcs.length - 1; r >= 0; r--) for (const f of fs) { const v = at.get(`${f}|${dcs[r]}`)?.[q]; vals.push(v ?? NaN); if (Number.isFinite(v)) { lo = Math.min(lo, v); hi = Math.max(hi, v); } }
    const canvas = h('canvas', { class: 'heat', id: 'map-heat', tabindex: 0, role: 'img', 'aria-label': `heat map of ${q} over frequency and duty cycle; arrow keys move, Enter shows figures` });
    drawHeat(canvas, vals, dcs.length, fs.length, { lo, hi, cell: Math.max(4, Math.floor(720 / fs.length)) });
    const qSel = h('select', { 'aria-label': 'quantity' }, h('option', { value: 'j_w' }, 'J_W'), h('option', { value: 'j_k' }, 'J_K'));
    qSel.value = q;
    qSel.addEventListener('change', () => { setParams({ q: qSel.value }); params = { ...params, q: qSel.value }; render(points, campaignId, bestPoint); });
    const legendBar = h('div', { class: 'row' }, h('span', {}, num(lo)), h('span', { style: { flex: '0 0 200px', height: '10px', background: `linear-gradient(to right, ${[0, 0.33, 0.66, 1].map(rampCss).join(',')})` } }), h('span', {}, num(hi)));
    const info = h('p', { id: 'map-info', 'aria-live': 'polite' });
    body.append(h('div', { class: 'panel' }, h('h2', {}, 'Heat map ', qSel),
      h('p', { class: 'muted' }, `rows: duty cycle ${dcs.map((d) => `${num(d * 100, 3)} %`).reverse().join(', ')} (top to bottom); columns: f from ${num(fs[0], 3)} to ${num(fs.at(-1), 3)} Hz, log-spaced`),
      canvas, legendBar, info));
    let cur = [0, 0];
    const cellAt = (e) => {
      const r = canvas.getBoundingClientRect();
      return [Math.floor(((e.clientX - r.left) / r.width) * fs.length), Math.floor(((e.clientY - r.top) / r.height) * dcs.length)];
    };
    const describe = ([c, r]) => {
      const p = at.get(`${fs[c]}|${dcs[dcs.length - 1 - r]}`);
      info.textContent = p ? `f ${num(p.f, 3)} Hz, dc ${num(p.dc * 100, 3)} %: J_K ${num(p.j_k)}, J_W ${num(p.j_w)}, C_μ ${num(p.c_mu)}` : '';
    };
    canvas.addEventListener('mousemove', (e) => describe(cellAt(e)));
    canvas.addEventListener('click', (e) => { cur = cellAt(e); select(fs[cur[0]], dcs[dcs.length - 1 - cur[1]]); });
    canvas.addEventListener('keydown', (e) => {
      const d = { ArrowLeft: [-1, 0], ArrowRight: [1, 0], ArrowUp: [0, -1], ArrowDown: [0, 1] }[e.key];
      if (d) { e.preventDefault(); cur = [Math.max(0, Math.min(fs.length - 1, cur[0] + d[0])), Math.max(0, Math.min(dcs.length - 1, cur[1] + d[1]))]; describe(cur); }
      if (e.key === 'Enter') select(fs[cur[0]], dcs[dcs.length - 1 - cur[1]]);
    });
    const figBox = h('div', { class: 'panel', id: 'map-figures' }, h('p', { class: 'muted' }, 'Select a forcing to see its flow.'));
    body.append(figBox);
    async function select(f, dc) {
      setParams({ f: num(f, 6), dc: num(dc, 6) });
      clear(figBox).append(h('h2', {}, `Forcing f = ${num(f, 4)} Hz, dc = ${num(dc * 100, 3)} %`), h('p', { class: 'muted' }, 'Loading…'));
      if (!campaignId) { figBox.lastChild.textContent = 'Figures are available for a campaign’s stored map.'; return; }
      try {
        const [fig, unf] = (await Promise.all([
          api(`/campaigns/${campaignId}/map/figures?f=${f}&dc=${dc}`),
          api(`/campaigns/${campaignId}/references/1/figures?which=unforced`).catch(() => null)])).map(figuresOf);
        clear(figBox).append(h('h2', {}, `Forcing f = ${num(f, 4)} Hz, dc = ${num(dc * 100, 3)} %`),
          h('div', { class: 'grid2' }, unf ? pseudoFigure(unf, 'unforced', figureFacts(unf)) : h('div'), pseudoFigure(fig, 'this forcing', figureFacts(fig))));
        plots.push(...compareCharts(figBox, [unf ? { label: 'unforced', fig: unf } : null, { label: 'forcing', fig }].filter(Boolean)));
      } catch (e) { figBox.lastChild.textContent = `No figures: ${e.message}`; }
    }
    if (params.f && params.dc) select(Number(params.f), Number(params.dc));
  }

  if (route.id) {
    try { const m = await api(`/campaigns/${encodeURIComponent(route.id)}/map`); render(Array.isArray(m) ? m : m.points || [], route.id, m.best); } catch (e) { body.append(h('p', { class: 'panel form-error' }, e.message)); }
  } else body.append(h('p', { class: 'panel muted' }, 'Choose a campaign with an open-loop reference, or run a new map.'));
  return { update(r) { params = r.params; }, unmount() { plots.forEach((p) => p.destroy()); void toast; } };
}
