// Why: a campaign is started from the same config the CLI file and REST take, so the form is
// generated from the config itself (every field, grouped the way a researcher thinks about an
// experiment), shows the paper's default, unit and allowed range of each field from the server,
// and lets the server judge the values: its validation message appears at the field at fault,
// and nothing starts until it accepts. Submitting opens the live page.

import { api, ApiError, clearErrors, showError } from '../api.js';
import { navigate } from '../router.js';
import { clear, h } from '../lib/dom.js';
import { int } from '../lib/format.js';

const GROUPS = [
  ['plant', 'Plant and flow', (p) => p === 'plant' || p.startsWith('mixing_layer') || p.startsWith('rig')],
  ['goal', 'Goal and costs', (p) => p === 'goal' || p.startsWith('stop') || p === 'nonfinite_is_bad' || p === 'gp.bad_value_threshold'],
  ['inputs', 'Inputs of the laws', (p) => p.startsWith('inputs')],
  ['gp', 'Genetic programming', (p) => p.startsWith('gp.')],
  ['eval', 'Evaluation and references', (p) => ['t', 'settle', 'trace_seconds', 'parallelism'].includes(p) || p.startsWith('references')],
  ['seed', 'Name and seed', (p) => p === 'name' || p === 'seed'],
];

// Enumerations of the config (their JSON names); everything else is typed from the value itself.
const ENUMS = {
  plant: ['mixing_layer', 'gmfm', 'lorenz', 'rig'],
  goal: ['max_w', 'max_k', 'min_w', 'min_k', 'plant_cost'],
  'mixing_layer.pi': ['nominal', 'high_gain'],
  'references.policy': ['every_generation', 'once', 'pooled'],
  'gp.estimator': ['mean', 'median', 'last', 'worst'],
  'gp.duplicates': ['first_generation', 'every_generation'],
  'gp.operators': ['paper', 'arith', 'all'],
};
// Enumerations that may be left to the plant: the label of that choice.
const NULLABLE_ENUMS = {
  'references.policy': 'plant default (pooled for a simulation, every_generation for a rig)',
};
// Paths the campaign sets itself (shown, not editable).
const FIXED = new Set(['gp.seed', 'gp.outputs', 'gp.inputs']);
// Values that are JSON rather than one number: edited as JSON text.
const JSONISH = (v) => Array.isArray(v) || (v && typeof v === 'object');
const OPTIONAL = new Set(['t', 'settle', 'stop.patience', 'stop.target_j', 'gp.input_probability', 'inputs.filtered_cutoff_hz']);

function leaves(obj, prefix = '', out = []) {
  for (const [k, v] of Object.entries(obj)) {
    const p = prefix ? `${prefix}.${k}` : k;
    // Externally tagged enum with data ({"map": {...}}), lists and the population shapes stay whole.
    if (v && typeof v === 'object' && !Array.isArray(v) && !isVariant(p) && p !== 'gp.inputs') leaves(v, p, out);
    else out.push([p, v]);
  }
  return out;
}
function isVariant(p) { return p === 'references.open_loop'; }

function get(obj, path) { return path.split('.').reduce((o, k) => (o == null ? undefined : o[k]), obj); }

export async function mount(root, route) {
  const [presets, defaults] = await Promise.all([api('/presets'), api('/config/default')]);
  const limits = defaults.limits || {};
  const form = h('form', { novalidate: true, 'aria-label': 'New campaign' });
  const presetSel = h('select', { id: 'preset', name: 'preset' },
    h('option', { value: '' }, '(defaults: the paper’s standard experiment)'),
    presets.map((p) => h('option', { value: p.name }, `${p.name} — ${int(p.evaluations)} evaluations`)));
  const presetDesc = h('p', { class: 'muted', id: 'preset-desc' });
  const summary = h('p', { class: 'muted', 'aria-live': 'polite' });
  const fieldsBox = h('div');
  const general = h('div', { class: 'form-error', role: 'alert' });
  const submit = h('button', { type: 'submit', class: 'primary' }, 'Start campaign');
  root.append(h('h1', {}, 'New campaign'), form);
  form.append(
    h('div', { class: 'panel' },
      h('label', { for: 'preset' }, h('strong', {}, 'Preset '), '(the paper’s experiments and small variants) '), presetSel, presetDesc,
      h('p', { class: 'muted' }, 'Every field below starts at the preset’s value; changed fields are marked. Ranges come from the server, which checks them again.')),
    general, fieldsBox,
    h('div', { class: 'row' }, submit, summary));

  let base = null; // the config the fields started from
  let cloneOf = null;

  const strip = (cfg) => { const c = structuredClone(cfg); delete c.limits; return c; };

  function build(cfg) {
    base = strip(cfg);
    clear(fieldsBox);
    const all = leaves(base);
    for (const [gid, title, test] of GROUPS) {
      const mine = all.filter(([p]) => test(p));
      if (!mine.length) continue;
      const grid = h('div', { class: 'fields' });
      for (const [p, v] of mine) grid.append(field(p, v));
      fieldsBox.append(h('fieldset', { id: `group-${gid}` }, h('legend', {}, title), grid));
    }
    const rest = all.filter(([p]) => !GROUPS.some(([, , t]) => t(p)));
    if (rest.length) {
      const grid = h('div', { class: 'fields' });
      for (const [p, v] of rest) grid.append(field(p, v));
      fieldsBox.append(h('fieldset', {}, h('legend', {}, 'Other'), grid));
    }
    clearErrors(form);
  }

  function field(path, value) {
    const id = `f-${path.replace(/[^a-z0-9]+/gi, '-')}`;
    const lim = limits[path] || {};
    const dflt = get(strip(defaults), path);
    let input;
    let kind;
    if (ENUMS[path] || (path === 'references.open_loop')) {
      kind = 'enum';
      if (path === 'references.open_loop') {
        kind = 'json';
        input = h('textarea', { id, rows: 3, spellcheck: 'false' });
        input.value = JSON.stringify(value);
      } else {
        // An enum that may be absent (null: the plant's default) offers that as its first choice.
        const options = ENUMS[path].map((o) => h('option', { value: o }, o));
        if (NULLABLE_ENUMS[path]) options.unshift(h('option', { value: '' }, NULLABLE_ENUMS[path]));
        input = h('select', { id }, options);
        input.value = value ?? '';
      }
    } else if (typeof value === 'boolean') {
      kind = 'bool';
      input = h('input', { id, type: 'checkbox' });
      input.checked = value;
    } else if (typeof value === 'number' || (value === null && OPTIONAL.has(path))) {
      kind = 'number';
      input = h('input', { id, type: 'number', step: 'any', inputmode: 'decimal', min: lim.min, max: lim.max, placeholder: value === null ? (['t', 'settle'].includes(path) ? 'plant default' : 'none') : '' });
      input.value = value === null ? '' : String(value);
    } else if (JSONISH(value) || value === null) {
      kind = 'json';
      input = h('textarea', { id, rows: 1, spellcheck: 'false' });
      input.value = JSON.stringify(value);
    } else {
      kind = 'text';
      input = h('input', { id, type: 'text' });
      input.value = value ?? '';
    }
    if (FIXED.has(path)) input.disabled = true;
    input.dataset.path = path;
    input.dataset.kind = kind;
    const hint = [];
    if (lim.unit) hint.push(lim.unit);
    if (lim.min !== undefined || lim.max !== undefined) hint.push(`range [${lim.min ?? '−∞'}, ${lim.max ?? '∞'}]`);
    if (dflt !== undefined) hint.push(`paper default ${JSON.stringify(dflt)}`);
    if (FIXED.has(path)) hint.push('set by the campaign');
    const errId = `${id}-err`;
    input.setAttribute('aria-describedby', `${id}-hint ${errId}`);
    const box = h('div', { class: 'field', 'data-field': path },
      h('label', { for: id }, path), input,
      h('div', { class: 'hint', id: `${id}-hint` }, hint.join(' · ')),
      h('p', { class: 'field-error', id: errId, role: 'alert' }));
    const mark = () => { box.classList.toggle('changed', JSON.stringify(readInput(input)) !== JSON.stringify(value)); };
    input.addEventListener('input', mark);
    input.addEventListener('change', mark);
    return box;
  }

  function readInput(input) {
    switch (input.dataset.kind) {
      case 'bool': return input.checked;
      case 'enum': return input.value === '' && NULLABLE_ENUMS[input.dataset.path] ? null : input.value;
      case 'number': {
        if (input.value.trim() === '') return null;
        const n = Number(input.value);
        return Number.isFinite(n) ? n : input.value; // let the server name a bad number
      }
      case 'json': try { return JSON.parse(input.value); } catch { return input.value; }
      default: return input.value;
    }
  }

  function changes() {
    const set = {};
    for (const input of fieldsBox.querySelectorAll('[data-path]')) {
      if (input.disabled) continue;
      const v = readInput(input);
      if (JSON.stringify(v) !== JSON.stringify(get(base, input.dataset.path))) set[input.dataset.path] = v;
    }
    return set;
  }

  function setPath(obj, path, v) {
    const keys = path.split('.');
    let o = obj;
    for (const k of keys.slice(0, -1)) { if (o[k] == null || typeof o[k] !== 'object') o[k] = {}; o = o[k]; }
    o[keys.at(-1)] = v;
  }

  function choosePreset(name) {
    const p = presets.find((x) => x.name === name);
    presetDesc.textContent = p ? `${p.description} (${int(p.evaluations)} evaluations)` : 'The paper’s standard experiment: max W, low speed, x = 200 mm, Table 1’s GP parameters.';
    build(p ? p.config : defaults);
  }

  presetSel.addEventListener('change', () => {
    cloneOf = null;
    choosePreset(presetSel.value);
    const url = new URL(window.location.href);
    url.search = presetSel.value ? `?preset=${encodeURIComponent(presetSel.value)}` : '';
    history.replaceState(null, '', url.pathname + url.search);
  });

  form.addEventListener('input', () => { const n = Object.keys(changes()).length; summary.textContent = n ? `${n} field${n > 1 ? 's' : ''} changed` : ''; });
  form.addEventListener('submit', async (e) => {
    e.preventDefault();
    clearErrors(form);
    const set = changes();
    // The whole config, so the server validates exactly what the form shows (its field paths
    // are the form's).
    const body = structuredClone(base);
    for (const [p, v] of Object.entries(set)) setPath(body, p, v);
    submit.disabled = true;
    try {
      const res = await api('/campaigns', { method: 'POST', body });
      navigate(`/campaigns/${res.id}`);
    } catch (err) {
      showError(form, err instanceof ApiError ? err : { message: String(err) });
    } finally { submit.disabled = false; }
  });

  // Clone: the form starts from that campaign's stored config.
  const clone = route.params.clone;
  if (clone) {
    try {
      const c = await api(`/campaigns/${encodeURIComponent(clone)}`);
      cloneOf = c.id;
      const cfg = typeof c.config === 'string' ? JSON.parse(c.config) : c.config;
      cfg.name = `${cfg.name || c.name} (clone)`;
      presetDesc.textContent = `A copy of campaign ${c.id} “${c.name}”; change what you want to vary (the seed, for instance).`;
      build(cfg);
      return {};
    } catch (err) { general.textContent = `Cannot clone campaign ${clone}: ${err.message}`; }
  }
  const wanted = route.params.preset || '';
  presetSel.value = presets.some((p) => p.name === wanted) ? wanted : '';
  choosePreset(presetSel.value);
  return {};
}
