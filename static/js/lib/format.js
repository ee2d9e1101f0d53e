// Why: numbers are shown the same way everywhere (J to 4 significant digits, durations as h/m/s,
// missing values as an explicit dash), so two views never disagree about a value's look.

export function num(x, digits = 4) {
  if (x === null || x === undefined) return '—';
  if (typeof x !== 'number') return String(x);
  if (!Number.isFinite(x)) return Number.isNaN(x) ? 'NaN' : (x > 0 ? '∞' : '−∞');
  if (x === 0) return '0';
  const a = Math.abs(x);
  if (a >= 1e5 || a < 1e-3) return x.toExponential(digits - 1);
  return Number(x.toPrecision(digits)).toString();
}

export function int(x) {
  if (x === null || x === undefined || !Number.isFinite(x)) return '—';
  return Math.round(x).toLocaleString('en-US');
}

export function duration(s) {
  if (s === null || s === undefined || !Number.isFinite(s) || s < 0) return '—';
  s = Math.round(s);
  if (s < 60) return `${s} s`;
  const m = Math.floor(s / 60); const r = s % 60;
  if (m < 60) return `${m} min ${r} s`;
  const hh = Math.floor(m / 60);
  return `${hh} h ${m % 60} min`;
}

export function goalName(g) {
  return { max_w: 'max W (mixing)', max_k: 'max K (energy)', min_w: 'min W', min_k: 'min K', plant_cost: 'plant cost' }[g] || g || '—';
}

/** The operations of the GP, in legend order; `mutation:...` names fold into mutation. */
export const OPS = ['elitism', 'replication', 'crossover', 'mutation', 'random'];
export function opOf(name) {
  const n = String(name || '').toLowerCase();
  if (n.startsWith('elit')) return 'elitism';
  if (n.startsWith('repl')) return 'replication';
  if (n.startsWith('cross')) return 'crossover';
  if (n.startsWith('mut')) return 'mutation';
  if (n.startsWith('rand') || n === 'initial') return 'random';
  return 'random';
}
