// Why: one campaign is one draw of a random process; whether MLC works is judged across seeds.
// This page overlays the best-J histories of several campaigns (thin lines) with their median and
// the band between the lowest and highest across campaigns per generation. The chosen campaigns
// are in the URL (?ids=1,2,3).

import uPlot from '../../vendor/uplot/uPlot.esm.js';
import { api } from '../api.js';
import { setParams } from '../router.js';
import { clear, h } from '../lib/dom.js';
import { goalName, num } from '../lib/format.js';

function css(name) { return getComputedStyle(document.documentElement).getPropertyValue(name).trim() || '#888'; }

export async function mount(root, route) {
  let ids = (route.params.ids || '').split(',').filter(Boolean).map(Number);
  const campaigns = await api('/campaigns');
  let plot = null;
  const box = h('div', { class: 'panel' });
  const chartEl = h('div', { class: 'plot', id: 'compare-plot' });
  const list = h('fieldset', {}, h('legend', {}, 'Campaigns to overlay'));
  for (const c of campaigns) {
    const cb = h('input', { type: 'checkbox', value: c.id, id: `cmp-${c.id}` });
    cb.checked = ids.includes(c.id);
    cb.addEventListener('change', () => {
      ids = [...list.querySelectorAll('input:checked')].map((i) => Number(i.value));
      setParams({ ids: ids.join(',') || null });
      draw();
    });
    list.append(h('div', {}, cb, h('label', { for: `cmp-${c.id}` }, ` ${c.id}: ${c.name} — ${goalName(c.goal)}, ${c.status}, best J ${num(c.best_j)}`)));
  }
  const sameSeeds = h('button', { type: 'button' }, 'Select campaigns with the same config name');
  sameSeeds.addEventListener('click', () => {
    const first = campaigns.find((c) => ids.includes(c.id));
    if (!first) return;
    list.querySelectorAll('input').forEach((i) => { i.checked = campaigns.find((c) => c.id === Number(i.value))?.name.split(' ')[0] === first.name.split(' ')[0]; });
    list.dispatchEvent(new Event('change'));
    ids = [...list.querySelectorAll('input:checked')].map((i) => Number(i.value));
    setParams({ ids: ids.join(',') || null });
    draw();
  });
  const note = h('p', { class: 'muted' });
  root.append(h('h1', {}, 'Compare campaigns'), h('div', { class: 'panel' }, list, sameSeeds), box);
  box.append(note, chartEl);

  async function draw() {
    plot?.destroy(); plot = null;
    clear(chartEl);
    if (!ids.length) { note.textContent = 'Pick two or more campaigns (e.g. the same preset with different seeds).'; return; }
    const all = await Promise.all(ids.map((i) => api(`/campaigns/${i}/series?max_points=1`).then((s) => ({ id: i, s })).catch(() => null)));
    const got = all.filter(Boolean);
    const n = Math.max(0, ...got.map((g) => g.s.generation.length ? g.s.generation.at(-1) : 0));
    const xs = Array.from({ length: n }, (_, k) => k + 1);
    const cols = got.map(({ s }) => xs.map((g) => { const i = s.generation.indexOf(g); return i >= 0 && Number.isFinite(s.best[i]) ? s.best[i] : null; }));
    const stat = (f) => xs.map((_, k) => { const v = cols.map((c) => c[k]).filter((x) => x != null).sort((a, b) => a - b); return v.length ? f(v) : null; });
    const med = stat((v) => (v.length % 2 ? v[(v.length - 1) / 2] : (v[v.length / 2 - 1] + v[v.length / 2]) / 2));
    const lo = stat((v) => v[0]); const hi = stat((v) => v.at(-1));
    note.textContent = `${got.length} campaigns: best J per generation (thin), their median (thick) and the band from the lowest to the highest.`;
    const dashes = [[], [6, 3], [2, 3], [10, 3, 2, 3], [1, 2]];
    plot = new uPlot({
      width: Math.max(280, chartEl.clientWidth || 800), height: 380,
      scales: { x: { time: false } },
      axes: [{ label: 'generation', stroke: css('--fg'), grid: { stroke: css('--line') }, incrs: [1, 2, 5, 10, 20, 50, 100] }, { label: 'best J', stroke: css('--fg'), grid: { stroke: css('--line') }, size: 60 }],
      series: [{ label: 'generation' },
        { label: 'lowest', stroke: css('--median'), width: 0.5 }, { label: 'highest', stroke: css('--median'), width: 0.5 },
        { label: 'median across campaigns', stroke: css('--best'), width: 3 },
        ...got.map((g, i) => ({ label: `#${g.id}`, stroke: css('--muted'), width: 1, dash: dashes[i % 5] }))],
      bands: [{ series: [2, 1], fill: css('--band') }],
    }, [xs, lo, hi, med, ...cols], chartEl);
  }
  await draw();
  return { unmount() { plot?.destroy(); } };
}
