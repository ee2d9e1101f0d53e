// Why: the flow is what the cost summarises, so the figures of the unforced flow, the open-loop
// reference and a law are shown the same way wherever they appear: a pseudo-visualisation each,
// and their variance profiles, actuation spectra (dominant frequency marked) and plenum traces
// overlaid in one chart per quantity so the eye compares them directly.

import uPlot from '../../vendor/uplot/uPlot.esm.js';
import { h } from './dom.js';
import { num } from './format.js';
import { drawPseudo, PV_RANGE } from './pseudo.js';

function css(name) { return getComputedStyle(document.documentElement).getPropertyValue(name).trim() || '#888'; }
const COLOURS = ['--unforced', '--openloop', '--best', '--median'];
const DASHES = [[10, 4], [2, 4], [], [6, 3]];

/** Probe order from top (largest y) to bottom. */
function probeOrder(fig) {
  const p = fig.pseudo.n_probes;
  const y = fig.probe_y_mm;
  const idx = [...Array(p).keys()];
  if (y && y.length === p) idx.sort((a, b) => y[b] - y[a]); else idx.reverse();
  return idx;
}

/**
 * The figures of a re-simulation answer: the evaluation, reference and map routes wrap them as
 * {figures, identical, ...} (the re-run's numbers beside the stored ones); `laws/run` returns a
 * report whose `figures` is the same object. Passes a bare figures object through.
 */
export function figuresOf(answer) {
  if (!answer || answer.pseudo || !answer.figures) return answer;
  return Object.assign(answer.figures, { identical: answer.identical });
}

/** A pseudo-visualisation figure with its scale and caption. */
export function pseudoFigure(fig, title, caption) {
  const canvas = h('canvas', { class: 'pv', role: 'img', 'aria-label': `pseudo-visualisation: ${title}` });
  if (fig?.pseudo?.n_samples) drawPseudo(canvas, fig.pseudo, { order: probeOrder(fig) });
  const secs = fig?.pseudo ? num(fig.pseudo.n_samples * fig.pseudo.dt, 3) : '?';
  return h('figure', { class: 'pv-wrap' },
    h('h3', {}, title),
    canvas,
    h('div', { class: 'greybar', 'aria-hidden': 'true' }),
    h('div', { class: 'scale-note' }, h('span', {}, `u′ −${PV_RANGE} m/s`), h('span', {}, `${secs} s · top stripe: actuation (black = on)`), h('span', {}, `+${PV_RANGE} m/s`)),
    h('figcaption', {}, caption || ''));
}

function chart(el, { title, xlabel, ylabel, xlog, ylog, data, labels, marks }) {
  const width = Math.max(260, el.clientWidth || 360);
  const u = new uPlot({
    width, height: 220, title,
    scales: { x: { time: false, distr: xlog ? 3 : 1 }, y: { distr: ylog ? 3 : 1 } },
    axes: [
      { label: xlabel, stroke: css('--fg'), grid: { stroke: css('--line') }, ticks: { stroke: css('--line') } },
      // A log axis spans decades: uPlot's default labels round 0.001 to "0".
      { label: ylabel, stroke: css('--fg'), grid: { stroke: css('--line') }, ticks: { stroke: css('--line') }, size: 56,
        ...(ylog ? { values: (u, vs) => vs.map((v) => (v == null ? '' : Number(v).toExponential(0))) } : {}) },
    ],
    series: [{ label: xlabel }, ...labels.map((l, i) => ({ label: l, stroke: css(COLOURS[i % 4]), width: 1.6, dash: DASHES[i % 4], spanGaps: true }))],
    legend: { show: true },
    hooks: {
      draw: [(u) => {
        if (!marks) return;
        const { ctx } = u; const { top, height } = u.bbox;
        marks.forEach((m, i) => {
          if (!Number.isFinite(m) || m <= 0 || m < u.scales.x.min || m > u.scales.x.max) return;
          const x = u.valToPos(m, 'x', true);
          ctx.save(); ctx.strokeStyle = css(COLOURS[i % 4]); ctx.setLineDash([3, 3]); ctx.lineWidth = 1.5 * uPlot.pxRatio;
          ctx.beginPath(); ctx.moveTo(x, top); ctx.lineTo(x, top + height); ctx.stroke(); ctx.restore();
        });
      }],
    },
  }, data, el);
  return u;
}

/**
 * Charts comparing figures: items = [{label, fig}], into `box`. Returns the uPlot instances
 * (destroy them when the view goes).
 */
export function compareCharts(box, items) {
  const plots = [];
  const have = items.filter((i) => i.fig);
  if (!have.length) return plots;
  const labels = have.map((i) => i.label);
  // Variance profiles against probe position.
  const prof = have.map((i) => {
    const y = i.fig.probe_y_mm && i.fig.probe_y_mm.length === i.fig.profile.length ? i.fig.probe_y_mm : i.fig.profile.map((_, k) => k);
    const o = [...y.keys()].sort((a, b) => y[a] - y[b]);
    return [o.map((k) => y[k]), o.map((k) => i.fig.profile[k])];
  });
  const ylab = have[0].fig.probe_y_mm ? 'probe y (mm)' : 'probe';
  const pEl = h('div', { class: 'plot', 'data-chart': 'profile' });
  const sEl = h('div', { class: 'plot', 'data-chart': 'spectrum' });
  const tEl = h('div', { class: 'plot', 'data-chart': 'plenum' });
  const dom = have.map((i) => i.fig.spectrum?.dominant_hz);
  box.append(h('div', { class: 'grid3' },
    h('figure', {}, pEl, h('figcaption', {}, 'Variance profile ⟨u′²⟩ (m²/s²) across the rake.')),
    h('figure', {}, sEl, h('figcaption', {}, `Actuation spectrum; dotted lines: dominant frequency (${have.map((i, k) => `${i.label} ${num(dom[k], 3)} Hz`).join(', ')}).`)),
    h('figure', {}, tEl, h('figcaption', {}, have.some((i) => i.fig.plenum) ? 'Plenum pressure (mbar).' : 'No plenum on this plant.'))));
  plots.push(chart(pEl, { title: 'variance profile', xlabel: ylab, ylabel: '⟨u′²⟩', data: uPlot.join(prof), labels }));
  const spec = have.map((i) => {
    const f = i.fig.spectrum?.freq_hz || []; const p = i.fig.spectrum?.power || [];
    const xs = []; const ys = [];
    f.forEach((x, k) => { if (x > 0 && p[k] > 0) { xs.push(x); ys.push(p[k]); } });
    return [xs, ys];
  });
  if (spec.some((s) => s[0].length)) plots.push(chart(sEl, { title: 'actuation spectrum', xlabel: 'f (Hz)', ylabel: 'power', xlog: true, ylog: true, data: uPlot.join(spec), labels, marks: dom }));
  const tr = have.map((i) => {
    const t = i.fig.plenum;
    if (!t) return [[], []];
    return [t.values.map((_, k) => k * t.dt), Array.from(t.values)];
  });
  if (tr.some((s) => s[0].length)) plots.push(chart(tEl, { title: 'plenum pressure', xlabel: 't (s)', ylabel: 'mbar', data: uPlot.join(tr), labels }));
  return plots;
}

export function figureFacts(fig) {
  if (!fig) return '';
  return [`duty ${num(fig.duty * 100, 3)} %`, fig.c_mu != null ? `C_μ ${num(fig.c_mu, 3)}` : null, `dominant ${num(fig.spectrum?.dominant_hz, 3)} Hz`].filter(Boolean).join(' · ');
}
