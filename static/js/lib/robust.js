// Why: a law found at low speed is only worth something if it still works at high speed (the
// paper's robustness question). This panel runs the server's robustness job — a law, a periodic
// forcing, or a campaign's best law beside its open-loop reference — in the training and test
// conditions with the same evaluations each, and shows J in every condition (every evaluation, the
// mean ± rms, the pooled reference's own uncertainty) and the mean over the conditions, <J>.

import { api, ApiError, clearErrors, showError } from '../api.js';
import { followJob } from '../events.js';
import { setParams } from '../router.js';
import { clear, h, s } from './dom.js';
import { goalName, int, num } from './format.js';
import { jobProgress } from './job.js';

function css(name) { return getComputedStyle(document.documentElement).getPropertyValue(name).trim() || '#888'; }
const SUBJECT_COLOURS = ['--best', '--openloop', '--median'];

const same = (a, b) => JSON.stringify(a) === JSON.stringify(b);

/** A flow condition as a reader knows it. */
export function flowLabel(f) {
  if (f === 'ls') return 'LS (U1 4.7, U2 1.3 m/s)';
  if (f === 'hs') return 'HS (U1 9, U2 1.7 m/s)';
  const c = f?.custom;
  return c ? `U1 ${num(c.u1, 3)}, U2 ${num(c.u2, 3)} m/s, θ ${num(c.theta_mm, 3)} mm` : JSON.stringify(f);
}

function subjectLabel(sub) {
  if (sub?.law) return `law ${sub.law.lisp}`;
  if (sub?.forcing) return `forcing ${num(sub.forcing.f, 4)} Hz, dc ${num(sub.forcing.dc * 100, 3)} %`;
  return '?';
}

/** The reports of a finished job: [{label, report}]. */
function reportsOf(result) {
  if (result?.conditions) return [{ label: result.subject?.law ? 'law' : 'forcing', report: result }];
  return [
    { label: 'best MLC law', report: result.best_law },
    result.open_loop ? { label: 'open-loop reference', report: result.open_loop } : null,
  ].filter(Boolean);
}

/** Every evaluation's J per condition as dots, mean ± rms as a bar, J = 1 dashed (SVG). */
function stripChart(items, train, conditions) {
  const W = 640; const H = 260; const L = 56; const R = 12; const T = 14; const B = 58;
  const all = items.flatMap((it) => it.report.conditions.flatMap((c) => c.j.filter(Number.isFinite)));
  let lo = Math.min(1, ...all); let hi = Math.max(1, ...all);
  const pad = 0.08 * (hi - lo || 1); lo -= pad; hi += pad;
  const y = (v) => T + ((hi - v) / (hi - lo)) * (H - T - B);
  const colW = (W - L - R) / conditions.length;
  const svg = s('svg', { viewBox: `0 0 ${W} ${H}`, width: '100%', role: 'img', id: 'robust-chart', 'aria-label': 'J of every evaluation in each flow condition, mean and rms' });
  const ticks = 5;
  for (let k = 0; k <= ticks; k++) {
    const v = lo + ((hi - lo) * k) / ticks;
    svg.append(s('line', { x1: L, x2: W - R, y1: y(v), y2: y(v), stroke: css('--line') }),
      s('text', { x: L - 6, y: y(v) + 4, 'text-anchor': 'end', 'font-size': 11, fill: css('--fg') }, num(v, 3)));
  }
  svg.append(s('line', { x1: L, x2: W - R, y1: y(1), y2: y(1), stroke: css('--unforced'), 'stroke-dasharray': '5 4' }),
    s('text', { x: W - R - 2, y: y(1) - 4, 'text-anchor': 'end', 'font-size': 11, fill: css('--muted') }, 'J = 1: unforced'),
    s('text', { x: 14, y: (T + H - B) / 2, transform: `rotate(-90 14 ${(T + H - B) / 2})`, 'text-anchor': 'middle', 'font-size': 12, fill: css('--fg') }, 'J (dimensionless)'));
  conditions.forEach((f, ci) => {
    const x0 = L + ci * colW;
    const role = train.some((t) => same(t, f)) ? 'training' : 'test';
    svg.append(s('text', { x: x0 + colW / 2, y: H - B + 18, 'text-anchor': 'middle', 'font-size': 12, fill: css('--fg') }, flowLabel(f)),
      s('text', { x: x0 + colW / 2, y: H - B + 34, 'text-anchor': 'middle', 'font-size': 11, fill: css('--muted') }, `${role} condition`));
    items.forEach((it, si) => {
      const c = it.report.conditions.find((cc) => same(cc.flow, f));
      if (!c) return;
      const cx = x0 + (colW * (si + 1)) / (items.length + 1);
      const colour = css(SUBJECT_COLOURS[si % SUBJECT_COLOURS.length]);
      c.j.forEach((v, k) => {
        if (!Number.isFinite(v)) return;
        const jitter = ((k % 7) - 3) * 2.2;
        svg.append(s('circle', { cx: cx - 14 + jitter, cy: y(v), r: 2.6, fill: colour, opacity: 0.7 }, s('title', {}, `evaluation ${k + 1}: J ${num(v)}`)));
      });
      if (Number.isFinite(c.j_mean)) {
        const top = y(c.j_mean + (c.j_rms || 0)); const bot = y(c.j_mean - (c.j_rms || 0));
        svg.append(s('line', { x1: cx + 6, x2: cx + 6, y1: top, y2: bot, stroke: colour, 'stroke-width': 2 }),
          s('line', { x1: cx - 2, x2: cx + 14, y1: y(c.j_mean), y2: y(c.j_mean), stroke: colour, 'stroke-width': 3 }, s('title', {}, `${it.label}: mean J ${num(c.j_mean)} ± ${num(c.j_rms)} (rms)`)),
          s('text', { x: cx + 18, y: y(c.j_mean) + 4, 'font-size': 11, fill: colour }, num(c.j_mean, 3)));
      }
    });
  });
  items.forEach((it, si) => {
    const lx = L + si * 210;
    svg.append(s('rect', { x: lx, y: H - 16, width: 12, height: 4, fill: css(SUBJECT_COLOURS[si % SUBJECT_COLOURS.length]) }),
      s('text', { x: lx + 16, y: H - 11, 'font-size': 11, fill: css('--fg') }, `${it.label}: <J> = ${num(it.report.mean_j, 4)}`));
  });
  return svg;
}

/** The result of a robustness job: a table and the strip chart. */
export function renderRobust(box, status) {
  const req = status.request || {};
  const items = reportsOf(status.result);
  const conditions = items[0].report.conditions.map((c) => c.flow);
  const train = req.train || [];
  const rows = [];
  for (const it of items) {
    for (const c of it.report.conditions) {
      const role = train.some((t) => same(t, c.flow)) ? 'training' : 'test';
      rows.push(h('tr', { 'data-condition': typeof c.flow === 'string' ? c.flow : 'custom' },
        h('th', { scope: 'row' }, it.label), h('td', {}, flowLabel(c.flow)), h('td', {}, role),
        h('td', { class: 'num' }, num(c.j_mean)), h('td', { class: 'num' }, num(c.j_rms)),
        h('td', { class: 'num' }, `${int(c.evaluations)}${c.bad ? ` (${c.bad} bad)` : ''}`),
        h('td', { class: 'num' }, `± ${num(100 * c.reference_rel_se, 2)} %`)));
    }
    rows.push(h('tr', { class: 'mean-row' }, h('th', { scope: 'row' }, it.label), h('td', { colspan: 2 }, 'mean over the conditions, <J>'),
      h('td', { class: 'num robust-mean' }, h('strong', {}, num(it.report.mean_j))), h('td', { colspan: 3 })));
  }
  const r0 = items[0].report;
  clear(box).append(
    h('p', {}, items.map((it) => `${it.label}: ${subjectLabel(it.report.subject)}`).join(' · ')),
    h('p', { class: 'muted' }, `Goal ${goalName(r0.goal)}, x = ${num(r0.station_mm, 4)} mm, T = ${num(req.t, 3)} s, ${int(req.evaluations)} evaluations per condition, seed ${r0.seed}. J is normalised in each condition by its own unforced reference (the mean of as many unforced runs); “reference ±” is that reference’s relative standard error, which every J of the condition shares.`),
    h('div', { class: 'scroll-x' }, h('table', { id: 'robust-table' },
      h('thead', {}, h('tr', {}, ['', 'condition', 'role', 'mean J', 'rms J', 'evaluations', 'reference ±'].map((t, i) => h('th', { scope: 'col', class: i >= 3 ? 'num' : null }, t)))),
      h('tbody', {}, rows))),
    stripChart(items, train, conditions));
  box.dataset.done = 'true';
}

const CONDITIONS = [['ls', 'LS (U1 4.7, U2 1.3 m/s)'], ['hs', 'HS (U1 9, U2 1.7 m/s)']];
const condSelect = (id, value) => {
  const el = h('select', { id, 'aria-describedby': `${id}-err` }, CONDITIONS.map(([v, l]) => h('option', { value: v }, l)));
  el.value = value;
  return el;
};
const fieldBox = (name, label, input, hint) => h('div', { class: 'field', 'data-field': name },
  h('label', { for: input.id }, label), input, hint ? h('div', { class: 'hint' }, hint) : null, h('p', { class: 'field-error', id: `${input.id}-err`, role: 'alert' }));
const number = (id, value, attrs = {}) => h('input', { id, type: 'number', step: 'any', value, ...attrs });

/**
 * The robustness panel. Without `campaign`: a law or a forcing, trained in one condition and
 * tested in another. With `campaign` (its detail): that campaign's best law and open-loop
 * reference, trained in its own conditions. The job id goes into the URL parameter `idParam`.
 */
export function robustPanel({ campaign = null, params = {}, idParam = 'robust' } = {}) {
  const progress = jobProgress('robust-progress', 'robustness runs done');
  const runBtn = h('button', { type: 'submit', class: 'primary', id: 'robust-run' }, 'Run in every condition');
  const cancelBtn = h('button', { type: 'button', id: 'robust-cancel', hidden: true }, 'Cancel');
  const out = h('div', { id: 'robust-result' });
  const test = condSelect('robust-test', 'hs');
  const evaluations = number('robust-evaluations', 5, { min: 1, max: 1000, step: 1 });
  const seed = number('robust-seed', 1, { min: 0, step: 1 });
  let fields; let body; let intro;
  if (campaign) {
    const own = campaign.config?.mixing_layer?.flow || ['ls'];
    test.value = own.includes('hs') ? 'ls' : 'hs';
    intro = `The campaign’s best law and its open-loop reference (the best periodic forcing of its map), each run with the same evaluations in the campaign’s own condition${own.length > 1 ? 's' : ''} (${own.map(flowLabel).join(', ')}) and in a test condition, at its station, goal and T.`;
    fields = [fieldBox('test', 'test condition', test), fieldBox('evaluations', 'evaluations per condition', evaluations, '1 – 1000; as many unforced runs form each reference'), fieldBox('seed', 'seed', seed)];
    body = () => ({ campaign: campaign.id, test: test.value, evaluations: Number(evaluations.value), seed: Number(seed.value) });
  } else {
    const kindLaw = h('input', { type: 'radio', name: 'robust-kind', value: 'law', id: 'robust-kind-law' });
    const kindForcing = h('input', { type: 'radio', name: 'robust-kind', value: 'forcing', id: 'robust-kind-forcing', checked: true });
    const law = h('textarea', { id: 'robust-law', rows: 2, spellcheck: 'false', placeholder: '(tanh (* 3.2 S10))' });
    const f = number('robust-f', 19, { min: 0.01, max: 500 });
    const dc = number('robust-dc', 0.5, { min: 0.01, max: 0.99 });
    const train = condSelect('robust-train', 'ls');
    const x = number('robust-x', 200, { min: 1, max: 2000 });
    const goal = h('select', { id: 'robust-goal' }, ['max_w', 'max_k', 'min_w', 'min_k'].map((g) => h('option', { value: g }, goalName(g))));
    const t = number('robust-t', 10, { min: 0.1, max: 3600 });
    const lawBox = fieldBox('law', 'law (LISP over S0 … S20, the probes’ u′)', law);
    const fBox = fieldBox('forcing.f', 'forcing frequency f (Hz)', f);
    const dcBox = fieldBox('forcing.dc', 'duty cycle dc (0 – 1)', dc);
    const sync = () => { const isLaw = kindLaw.checked; lawBox.hidden = !isLaw; fBox.hidden = isLaw; dcBox.hidden = isLaw; };
    kindLaw.addEventListener('change', sync); kindForcing.addEventListener('change', sync);
    intro = 'A law or a periodic on/off forcing, run with the same evaluations in a training and a test flow condition.';
    fields = [
      h('div', { class: 'field', role: 'radiogroup', 'aria-label': 'what is run' }, h('label', {}, 'run'),
        h('label', { class: 'inline' }, kindForcing, ' periodic forcing'), h('label', { class: 'inline' }, kindLaw, ' a law')),
      lawBox, fBox, dcBox,
      fieldBox('train', 'training condition', train), fieldBox('test', 'test condition', test),
      fieldBox('x', 'x (mm)', x, 'rake station'), fieldBox('goal', 'goal (J reported)', goal),
      fieldBox('t', 'T (s)', t, 'evaluation time after the 2 s settle'),
      fieldBox('evaluations', 'evaluations per condition', evaluations, '1 – 1000; as many unforced runs form each reference'),
      fieldBox('seed', 'seed', seed)];
    sync();
    body = () => ({
      ...(kindLaw.checked ? { law: law.value.trim() } : { forcing: { f: Number(f.value), dc: Number(dc.value) } }),
      train: train.value, test: test.value, x: Number(x.value), goal: goal.value, t: Number(t.value),
      evaluations: Number(evaluations.value), seed: Number(seed.value),
    });
  }
  const form = h('form', { class: 'panel', id: 'robust-form', novalidate: true },
    h('h2', {}, campaign ? 'Robustness of this campaign’s result' : 'Robustness across flow conditions'),
    h('p', { class: 'muted' }, intro),
    h('div', { class: 'fields' }, fields),
    h('p', { class: 'form-error', role: 'alert' }),
    h('div', { class: 'row' }, runBtn, cancelBtn), progress.el, out);

  let sub = null; let jobId = null;
  const watch = (id) => {
    sub?.close(); jobId = id;
    runBtn.disabled = true; cancelBtn.hidden = false;
    clear(out).append(h('p', { class: 'muted' }, 'Running… J appears when every condition is done.'));
    sub = followJob(`/robust/${id}`, {
      poll: () => api(`/robust/${id}`),
      onProgress: (st) => progress.show(st, 'unforced and forced runs per condition'),
      onEnd: (st) => {
        progress.show(st);
        runBtn.disabled = false; cancelBtn.hidden = true;
        if (st.status === 'finished') renderRobust(out, st);
        else clear(out).append(h('p', { class: 'form-error', role: 'alert' }, `The robustness run ${st.status}${st.error ? `: ${st.error}` : ''}.`));
      },
    });
  };
  form.addEventListener('submit', async (e) => {
    e.preventDefault();
    clearErrors(form);
    try {
      const st = await api('/robust', { method: 'POST', body: body() });
      setParams({ [idParam]: st.id }, { push: true });
      progress.show(st);
      watch(st.id);
    } catch (err) {
      if (err instanceof ApiError && err.code === 'bad_lisp') {
        // The law's parse error at its column, under the law.
        showError(form, { ...err, message: `${err.message} (column ${err.column})`, field: 'law' });
      } else showError(form, err instanceof ApiError ? err : { message: String(err) });
    }
  });
  cancelBtn.addEventListener('click', async () => {
    if (jobId == null) return;
    try { await api(`/robust/${jobId}`, { method: 'DELETE' }); } catch (err) { progress.text.textContent = err.message; }
  });
  if (params[idParam]) {
    api(`/robust/${encodeURIComponent(params[idParam])}`).then((st) => {
      progress.show(st);
      if (st.status === 'running') watch(st.id);
      else if (st.status === 'finished') renderRobust(out, st);
    }).catch((e) => { out.append(h('p', { class: 'muted' }, `Robustness job ${params[idParam]} is not on this server any more: ${e.message}`)); });
  }
  return { el: form, destroy() { sub?.close(); } };
}
