// Why: a linear model of the forced mixing layer is the first thing a control researcher asks
// for, and the first thing to distrust. This page runs the server's ERA/OKID identification as a
// background job and shows what a reader needs to judge it: the Bode diagram per probe, how fast
// the Hankel singular values decay (is there an order at all?), how well the model reconstructs a
// sequence it has not seen, and the open-loop map the model predicts next to the one the
// simulated flow gives. Below it, the robustness of a law or a forcing across flow conditions.
// The job id lives in the URL, so a link shows a colleague the same result.

import uPlot from '../../vendor/uplot/uPlot.esm.js';
import { api, ApiError, clearErrors, showError } from '../api.js';
import { followJob } from '../events.js';
import { setParams } from '../router.js';
import { clear, h } from '../lib/dom.js';
import { int, num } from '../lib/format.js';
import { jobProgress } from '../lib/job.js';
import { robustPanel } from '../lib/robust.js';

function css(name) { return getComputedStyle(document.documentElement).getPropertyValue(name).trim() || '#888'; }

const NP = 21;
const PROBE_PITCH_MM = 9.2;
const DEFAULT_PROBES = [0, 5, 10, 15, 20];
/** y of a probe across the rake (mm; > 0 on the high-speed side). */
const probeY = (i) => Number(((i - (NP - 1) / 2) * PROBE_PITCH_MM).toFixed(1));
const probeLabel = (i) => `probe ${i} (y ${probeY(i) > 0 ? '+' : ''}${probeY(i)} mm)`;
/** Low-speed side blue, centre green, high-speed side red: position reads as colour. */
const probeColour = (i) => `hsl(${Math.round(220 - (220 * i) / (NP - 1))}, 70%, 42%)`;
const LINE_COLOURS = ['--fg', '--median', '--best', '--openloop', '--op-mutation'];

/** Log-axis tick labels: powers of ten as 1e-3, 1e-2, ...; the steps between left blank. */
function logTicks(u, vs) {
  return vs.map((v) => {
    if (v == null || v <= 0) return '';
    const e = Math.log10(v);
    if (Math.abs(e - Math.round(e)) > 1e-9) return '';
    return Math.abs(e) <= 2 ? String(Number(v.toPrecision(1))) : `1e${Math.round(e)}`;
  });
}

/**
 * A uPlot chart into `el`: axes labelled with units, optional log axes, vertical marks.
 * series: [{label, stroke, dash, show, points, scale}]; data: [x, ...ys].
 */
function plot(el, { title, xlabel, ylabel, xlog, ylog, series, data, marks = [], height = 260, extraAxes = [], scales = {} }) {
  const axis = (label, log) => ({
    label, stroke: css('--fg'), grid: { stroke: css('--line') }, ticks: { stroke: css('--line') }, size: 60,
    ...(log ? { values: logTicks } : {}),
  });
  const u = new uPlot({
    width: Math.max(280, el.clientWidth || 560), height, title,
    // A log axis ends at the data, not at the next decade (uPlot's default).
    scales: { x: { time: false, distr: xlog ? 3 : 1, ...(xlog ? { range: (u, lo, hi) => [lo, hi] } : {}) }, y: { distr: ylog ? 3 : 1 }, ...scales },
    axes: [axis(xlabel, xlog), axis(ylabel, ylog), ...extraAxes],
    series: [{ label: xlabel }, ...series.map((s) => ({ width: 1.6, spanGaps: true, ...s }))],
    legend: { show: true },
    cursor: { points: { show: true } },
    hooks: {
      draw: [(p) => {
        const { ctx } = p; const { top, height: hh } = p.bbox;
        for (const m of marks) {
          if (!Number.isFinite(m.x) || m.x < p.scales.x.min || m.x > p.scales.x.max) continue;
          const x = p.valToPos(m.x, 'x', true);
          ctx.save(); ctx.strokeStyle = css('--muted'); ctx.setLineDash([4, 4]); ctx.lineWidth = 1.5 * uPlot.pxRatio;
          ctx.beginPath(); ctx.moveTo(x, top); ctx.lineTo(x, top + hh); ctx.stroke();
          ctx.fillStyle = css('--fg'); ctx.font = `${12 * uPlot.pxRatio}px sans-serif`;
          ctx.fillText(m.label, x + 4 * uPlot.pxRatio, top + 14 * uPlot.pxRatio); ctx.restore();
        }
      }],
    },
  }, data, el);
  // What the e2e test and a reader of the DOM can check: how many finite points are drawn.
  el.dataset.points = String(data.slice(1).reduce((n, ys, k) => n + (series[k].show === false ? 0 : ys.filter((v) => v != null && Number.isFinite(v)).length), 0));
  el.dataset.series = String(series.filter((s) => s.show !== false).length);
  return u;
}

function field(name, label, input, hint) {
  const id = input.id;
  return h('div', { class: 'field', 'data-field': name },
    h('label', { for: id }, label), input,
    h('div', { class: 'hint', id: `${id}-hint` }, hint),
    h('p', { class: 'field-error', id: `${id}-err`, role: 'alert' }));
}

function numInput(id, value, attrs = {}) {
  return h('input', { id, type: 'number', value, step: 'any', 'aria-describedby': `${id}-hint ${id}-err`, ...attrs });
}

export async function mount(root, route) {
  let params = route.params;
  const plots = [];
  const disposers = [];
  root.append(h('h1', {}, 'System identification and robustness'));

  // ---------------------------------------------------------------- the form
  const flow = h('select', { id: 'sysid-flow', 'aria-describedby': 'sysid-flow-hint sysid-flow-err' },
    h('option', { value: 'ls' }, 'LS: U1 4.7 m/s, U2 1.3 m/s, laminar'), h('option', { value: 'hs' }, 'HS: U1 9 m/s, U2 1.7 m/s, turbulent'));
  const x = numInput('sysid-x', 200, { min: 1, max: 2000 });
  const order = numInput('sysid-order', 15, { min: 1, max: 200, step: 1 });
  const repeats = numInput('sysid-repeats', 300, { min: 2, max: 100000, step: 1 });
  const holdout = numInput('sysid-holdout', '', { min: 2, step: 1, placeholder: 'as R' });
  const observer = numInput('sysid-observer', 40, { min: 1, max: 200, step: 1 });
  const markov = numInput('sysid-markov', 100, { min: 3, max: 2000, step: 1 });
  const tRun = numInput('sysid-trun', 30, { min: 1, max: 600 });
  const mapSeeds = numInput('sysid-mapseeds', 3, { min: 0, max: 100, step: 1 });
  const seed = numInput('sysid-seed', 1, { min: 0, step: 1 });
  const runBtn = h('button', { type: 'submit', class: 'primary', id: 'sysid-run' }, 'Identify');
  const cancelBtn = h('button', { type: 'button', id: 'sysid-cancel', hidden: true }, 'Cancel');
  const progress = jobProgress('sysid-progress', 'identification runs done');
  const form = h('form', { class: 'panel', id: 'sysid-form', novalidate: true },
    h('h2', {}, 'Identify a linear model of the mixing layer (ERA/OKID)'),
    h('p', { class: 'muted' }, 'The jets are switched on and off by a pseudo-random sequence (Poisson hold times, mean 0.1 s); the same sequence is run R times with different noise and u′ of the 21 probes is phase-averaged, coarsened to 4 ms, and fitted by OKID (Markov parameters) and ERA (a balanced state-space model of order r). The model is judged on a second, held-out sequence and its predicted open-loop map set beside the simulated map. One run is 2 s of settle plus t_run; the paper’s R = 300 takes about half a minute on two cores.'),
    h('div', { class: 'fields' },
      field('flow', 'flow condition', flow, 'of the simulated mixing layer'),
      field('x', 'x (mm)', x, 'rake station downstream of the trailing edge, (0, 2000]'),
      field('order', 'model order r', order, 'ERA order; at most the Hankel matrix’s columns (markov/2)'),
      field('repeats', 'repeats R', repeats, 'phase-averaged runs of the sequence, 2 – 100 000')),
    h('details', {}, h('summary', {}, 'More settings'),
      h('div', { class: 'fields' },
        field('holdout_repeats', 'held-out repeats', holdout, 'runs of the held-out sequence (empty: R)'),
        field('observer_order', 'OKID observer order l', observer, 'past samples of 4 ms, 1 – 200'),
        field('markov', 'Markov parameters', markov, 'recovered by OKID (4 ms each), 3 – 2000'),
        field('t_run', 't_run (s)', tRun, 'recorded length of one run, 1 – 600 s'),
        field('map_seeds', 'map seeds', mapSeeds, 'noise seeds of the open-loop map beside J_model (0: no map)'),
        field('seed', 'seed', seed, 'of the sequences and every run’s noise'))),
    h('p', { class: 'form-error', role: 'alert' }),
    h('div', { class: 'row' }, runBtn, cancelBtn), progress.el);
  const out = h('div', { id: 'sysid-result' });
  root.append(form, out);

  const int0 = (el) => (el.value === '' ? undefined : Number(el.value));
  const body = () => ({
    flow: flow.value, x: int0(x), order: int0(order), repeats: int0(repeats), holdout_repeats: int0(holdout),
    observer_order: int0(observer), markov: int0(markov), t_run: int0(tRun), map_seeds: int0(mapSeeds), seed: int0(seed),
  });
  const fill = (req) => {
    if (!req) return;
    if (req.plant?.flow?.u1 != null) flow.value = req.plant.flow.u1 > 6 ? 'hs' : 'ls';
    if (req.plant?.x != null) x.value = Number((req.plant.x * 1000).toPrecision(6));
    order.value = req.order; repeats.value = req.repeats; holdout.value = req.holdout_repeats ?? '';
    observer.value = req.okid?.observer_order ?? observer.value; markov.value = req.okid?.markov ?? markov.value;
    tRun.value = req.t_run; mapSeeds.value = req.map_seeds; seed.value = req.seed;
  };

  let sub = null;
  let jobId = null;
  const showProgress = (s) => {
    const req = s.request;
    progress.show(s, req ? `${int(req.repeats)} identification + ${int(req.holdout_repeats ?? req.repeats)} held-out runs + ${int(req.map_seeds)} map seeds` : '');
  };
  const watch = (id, request) => {
    sub?.close();
    jobId = id;
    runBtn.disabled = true; cancelBtn.hidden = false;
    clear(out).append(h('p', { class: 'panel muted' }, 'Identifying… the figures appear when the job ends.'));
    sub = followJob(`/sysid/${id}`, {
      poll: () => api(`/sysid/${id}`),
      onProgress: (s) => showProgress({ request, ...s }),
      onEnd: (s) => {
        showProgress(s);
        runBtn.disabled = false; cancelBtn.hidden = true;
        if (s.status === 'finished') render(s.result);
        else clear(out).append(h('p', { class: 'panel form-error', role: 'alert', id: 'sysid-failed' }, `The identification ${s.status}${s.error ? `: ${s.error}` : ''}.`));
      },
    });
  };
  form.addEventListener('submit', async (e) => {
    e.preventDefault();
    clearErrors(form);
    try {
      const s = await api('/sysid', { method: 'POST', body: body() });
      setParams({ job: s.id }, { push: true });
      showProgress(s);
      watch(s.id, s.request);
    } catch (err) {
      if (err instanceof ApiError) showError(form, err); else showError(form, { message: String(err) });
    }
  });
  cancelBtn.addEventListener('click', async () => {
    if (jobId == null) return;
    try { await api(`/sysid/${jobId}`, { method: 'DELETE' }); } catch (err) { progress.text.textContent = err.message; }
  });
  disposers.push(() => sub?.close());

  // ---------------------------------------------------------------- the figures
  function render(r) {
    plots.forEach((p) => p.destroy()); plots.length = 0;
    clear(out);
    fill(r.request);
    const f = r.bode.freq_hz;
    const np = r.bode.magnitude.length;
    const probes = [...Array(np).keys()];
    const shown = new Set(DEFAULT_PROBES.filter((i) => i < np));
    const fc = r.flow_condition;
    const sv = r.hankel_singular_values;
    const facts = [
      ['flow', `U1 ${num(fc.u1, 3)} m/s, U2 ${num(fc.u2, 3)} m/s, x = ${num(r.x_mm, 4)} mm`],
      ['runs', `R = ${int(r.request.repeats)} identification + ${int(r.holdout_repeats)} held-out, each ${num(r.request.settle, 3)} s settle + ${num(r.request.t_run, 4)} s at ${num(r.request.dt * 1e3, 3)} ms (${int(r.samples)} samples)`],
      ['OKID', `observer order ${r.request.okid.observer_order}, ${r.markov_okid[0].length} Markov parameters, rank ${r.okid_rank} of ${r.okid_unknowns}`],
      ['ERA', `Hankel ${r.hankel_rows} × ${r.hankel_cols} blocks, order ${r.order}, spectral radius ${num(r.spectral_radius, 4)}`],
      ['held-out error', h('span', { id: 'sysid-error-total' }, `${num(r.prediction_error_total, 3)} over all probes (1 = predicting zero); OKID’s FIR: ${num(r.fir_prediction_error_total, 3)}`)],
      ['unforced K_u', Number.isFinite(r.k_u) ? `${num(r.k_u, 4)} m²/s² (the map’s, ${r.request.map_seeds} seeds)` : 'no map (map seeds 0)'],
      ['wall time', `${num(r.timing.total_s, 3)} s (simulate ${num(r.timing.simulate_s, 3)}, fit ${num(r.timing.fit_s, 3)}, map ${num(r.timing.map_s, 3)})`],
    ];
    const kv = h('dl', { class: 'kv', id: 'sysid-facts' });
    for (const [k, v] of facts) kv.append(h('dt', {}, k), h('dd', {}, v));
    out.append(h('div', { class: 'panel' }, h('h2', {}, 'The identified model'), kv));

    // Bode magnitude and phase: one curve per probe; the legend toggles probes.
    const magEl = h('div', { class: 'plot', id: 'sysid-bode-mag' });
    const phEl = h('div', { class: 'plot', id: 'sysid-bode-phase' });
    out.append(h('div', { class: 'panel' }, h('h2', {}, 'Bode diagram: jets’ on/off command → u′ of each probe'),
      h('p', { class: 'muted' }, `Five probes across the rake are shown (blue: low-speed side, red: high-speed side); click a probe in a legend to show or hide it. ${f.length} frequencies from ${num(f[0], 3)} Hz to ${num(f.at(-1), 4)} Hz (0.98 of Nyquist at ${num(r.request.dt * 1e3, 3)} ms).`),
      h('div', { class: 'grid2' }, magEl, phEl)));
    const probeSeries = () => probes.map((i) => ({ label: probeLabel(i), stroke: probeColour(i), show: shown.has(i) }));
    plots.push(plot(magEl, { title: 'magnitude |G(f)|', xlabel: 'f (Hz)', ylabel: '|G| (m/s per unit command)', xlog: true, ylog: true,
      series: probeSeries(), data: [f, ...probes.map((i) => r.bode.magnitude[i])] }));
    plots.push(plot(phEl, { title: 'phase (unwrapped)', xlabel: 'f (Hz)', ylabel: 'phase (degrees)', xlog: true,
      series: probeSeries(), data: [f, ...probes.map((i) => r.bode.phase_rad[i].map((p) => (p * 180) / Math.PI))] }));

    // Hankel singular values and the order sweep.
    const hsvEl = h('div', { class: 'plot', id: 'sysid-hankel' });
    const sweepEl = h('div', { class: 'plot', id: 'sysid-sweep' });
    const ratio = (k) => (sv[k - 1] / sv[0]);
    out.append(h('div', { class: 'panel' }, h('h2', {}, 'Is there an order? Hankel singular values and the order sweep'),
      h('p', { class: 'muted' }, `σ_k / σ_1 of ERA’s Hankel matrix (${sv.length} in all; σ_${r.order} / σ_1 = ${num(ratio(r.order), 3)}, σ_${Math.min(sv.length, r.order + 1)} / σ_1 = ${num(ratio(Math.min(sv.length, r.order + 1)), 3)}). A gap would point at an order; right: the held-out and identification errors of ERA models of other orders on the same Markov parameters.`),
      h('div', { class: 'grid2' }, hsvEl, sweepEl)));
    plots.push(plot(hsvEl, { title: 'Hankel singular values', xlabel: 'index k', ylabel: 'σ_k / σ_1', ylog: true,
      series: [{ label: 'σ_k / σ_1', stroke: css('--fg'), points: { show: true, size: 5 } }],
      data: [sv.map((_, k) => k + 1), sv.map((v) => v / sv[0])], marks: [{ x: r.order, label: `order ${r.order}` }] }));
    const sw = r.order_sweep;
    plots.push(plot(sweepEl, { title: 'error against model order', xlabel: 'model order r', ylabel: 'normalised rms error',
      series: [{ label: 'held-out', stroke: css('--best'), points: { show: true, size: 5 } }, { label: 'identification (fit)', stroke: css('--median'), dash: [6, 3], points: { show: true, size: 5 } }],
      data: [sw.map((o) => o.order), sw.map((o) => o.prediction_error_total), sw.map((o) => o.fit_error_total)], marks: [{ x: r.order, label: 'chosen' }] }));

    // Errors per probe, and one probe's reconstruction of the held-out sequence.
    const errEl = h('div', { class: 'plot', id: 'sysid-errors' });
    const recEl = h('div', { class: 'plot', id: 'sysid-reconstruction' });
    const probeSel = h('select', { id: 'sysid-probe', 'aria-label': 'probe of the reconstruction' }, probes.map((i) => h('option', { value: i }, probeLabel(i))));
    probeSel.value = String(Number.isInteger(Number(params.probe)) && Number(params.probe) < np ? Number(params.probe) : 10);
    out.append(h('div', { class: 'panel' }, h('h2', {}, 'Reconstruction of the held-out sequence'),
      h('p', { class: 'muted' }, 'Normalised rms error |y − ŷ| / |y| per probe (1 = no better than predicting zero). The noise floor is what is left of the turbulence in the phase average: the error a perfect model would show. Right: the last seconds of one probe’s phase average and the model’s prediction, with the command.'),
      h('div', { class: 'grid2' }, errEl, h('div', {}, h('label', {}, 'probe ', probeSel), recEl))));
    const pIdx = probes;
    plots.push(plot(errEl, { title: 'error per probe', xlabel: 'probe (0: low-speed side, 10: centre)', ylabel: 'normalised rms error',
      series: [
        { label: 'held-out', stroke: css('--best'), width: 2, points: { show: true, size: 5 } },
        { label: 'identification (fit)', stroke: css('--median'), dash: [6, 3], points: { show: true, size: 4 } },
        { label: 'OKID as FIR, held-out', stroke: css('--openloop'), dash: [2, 3] },
        { label: 'noise floor', stroke: css('--muted'), dash: [10, 3, 2, 3] },
      ],
      data: [pIdx, r.prediction_error, r.fit_error, r.fir_prediction_error, r.noise_floor] }));
    let recPlot = null;
    const drawRec = () => {
      recPlot?.destroy(); clear(recEl);
      const i = Number(probeSel.value);
      const w = r.prediction_window;
      const t = w.command.map((_, k) => w.t0_s + k * w.dt);
      recPlot = plot(recEl, { title: `${probeLabel(i)}: error ${num(r.prediction_error[i], 3)}`, xlabel: 't (s)', ylabel: 'u′ (m/s), phase-averaged',
        series: [
          { label: `measured (average of ${r.holdout_repeats} runs)`, stroke: css('--fg') },
          { label: `model (order ${r.order})`, stroke: css('--best'), dash: [6, 3] },
          { label: 'command (right axis)', stroke: css('--openloop'), width: 1, scale: 'cmd', paths: uPlot.paths.stepped({ align: 1 }) },
        ],
        scales: { cmd: { range: [-0.1, 4] } },
        extraAxes: [{ scale: 'cmd', side: 1, label: 'command (1 = on)', stroke: css('--openloop'), grid: { show: false }, size: 50, values: (u, vs) => vs.map((v) => (v === 0 || v === 1 ? String(v) : '')) }],
        data: [t, w.measured[i], w.predicted[i], w.command] });
    };
    drawRec();
    probeSel.addEventListener('change', () => { setParams({ probe: probeSel.value }); drawRec(); });
    disposers.push(() => recPlot?.destroy());

    // J_model(f) against the simulated open-loop map.
    const jEl = h('div', { class: 'plot', id: 'sysid-jmodel' });
    const dcs = [...new Set(r.j_model.map((p) => p.dc))].sort((a, b) => a - b);
    const dcSel = h('select', { id: 'sysid-dc', 'aria-label': 'duty cycle' }, dcs.map((d) => h('option', { value: d }, `dc ${num(d * 100, 3)} %`)));
    dcSel.value = String(dcs.includes(Number(params.dc)) ? Number(params.dc) : (dcs.includes(0.5) ? 0.5 : dcs[0]));
    const noMap = !Number.isFinite(r.k_u);
    out.append(h('div', { class: 'panel' }, h('h2', {}, 'The open-loop map the model predicts, beside the simulated one'),
      h('p', { class: 'muted' }, noMap
        ? 'This job ran without a map (map seeds 0): J_model needs the map’s unforced K_u and is not defined.'
        : `J_model = (K_u + K_model) / K_u, K_model the coherent energy of the model’s steady response to square-wave forcing at f with duty dc (harmonics below Nyquist); the map: J_K = K / K_u and J_W = W / W_u of the simulated flow (mean of ${r.request.map_seeds} seeds). A linear model cannot predict forcing that lowers the turbulence: J_model ≥ 1.`),
      h('label', {}, 'duty cycle ', dcSel), jEl));
    let jPlot = null;
    const drawJ = () => {
      jPlot?.destroy(); clear(jEl);
      const d = Number(dcSel.value);
      const pts = r.j_model.filter((p) => p.dc === d).sort((a, b) => a.f - b.f);
      jPlot = plot(jEl, { title: `J against forcing frequency, dc ${num(d * 100, 3)} %`, xlabel: 'forcing frequency f (Hz)', ylabel: 'J (dimensionless, 1 = unforced)', xlog: true, height: 300,
        series: [
          { label: 'J_model (linear model, K)', stroke: css('--best'), width: 2, points: { show: true, size: 5 } },
          { label: 'J_K (simulated map)', stroke: css('--fg'), width: 2, points: { show: true, size: 5 } },
          { label: 'J_W (simulated map)', stroke: css('--openloop'), dash: [6, 3] },
        ],
        data: [pts.map((p) => p.f), pts.map((p) => p.j_model), pts.map((p) => p.j_k_map), pts.map((p) => p.j_w_map)] });
    };
    drawJ();
    dcSel.addEventListener('change', () => { setParams({ dc: dcSel.value }); drawJ(); });
    disposers.push(() => jPlot?.destroy());
    out.dataset.done = 'true';
  }

  // ---------------------------------------------------------------- robustness
  const robust = robustPanel({ params, idParam: 'robust' });
  root.append(robust.el);
  disposers.push(() => robust.destroy());

  // ---------------------------------------------------------------- a job from the URL
  if (params.job) {
    try {
      const s = await api(`/sysid/${encodeURIComponent(params.job)}`);
      fill(s.request);
      showProgress(s);
      if (s.status === 'running') watch(s.id, s.request);
      else if (s.status === 'finished') render(s.result);
      else out.append(h('p', { class: 'panel form-error', role: 'alert' }, `Job ${s.id} ${s.status}${s.error ? `: ${s.error}` : ''}.`));
    } catch (e) {
      out.append(h('p', { class: 'panel muted' }, `Job ${params.job} is not on this server any more (jobs are kept in memory): ${e.message}`));
    }
  }

  return {
    update(r) { params = r.params; },
    unmount() { plots.forEach((p) => p.destroy()); disposers.forEach((f) => f()); },
  };
}
