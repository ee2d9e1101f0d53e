// Why: the learning process is the figure an MLC researcher reads first (the paper's cost history):
// every evaluated individual's J per generation, marked by the operation that made it, with the
// best and median, the quartile band, the open-loop reference and unforced = 1, and 3-rms error bars
// for the best. uPlot draws the lines and axes; the (up to 100 000) points, the error bars and the
// band of bad values above the plot are drawn in its draw hook so they never stretch the axis. A
// data update never resets the user's zoom: the zoom is state (kept in the URL by the view), and
// the chart re-applies it after every setData.

import uPlot from '../../vendor/uplot/uPlot.esm.js';
import { OPS, opOf } from './format.js';

const BAD_BAND = 22; // px above the plot area for bad values
const OP_DX = { elitism: -0.28, replication: -0.14, crossover: 0, mutation: 0.14, random: 0.28 };

function css(name) { return getComputedStyle(document.documentElement).getPropertyValue(name).trim() || '#888'; }

/** Shapes per operation, so the plot reads without colour. */
export function drawShape(ctx, op, x, y, r) {
  ctx.beginPath();
  switch (op) {
    case 'elitism': // diamond, filled
      ctx.moveTo(x, y - r * 1.3); ctx.lineTo(x + r * 1.3, y); ctx.lineTo(x, y + r * 1.3); ctx.lineTo(x - r * 1.3, y); ctx.closePath(); ctx.fill(); break;
    case 'replication': // square
      ctx.rect(x - r, y - r, 2 * r, 2 * r); ctx.stroke(); break;
    case 'crossover': // circle
      ctx.arc(x, y, r, 0, 2 * Math.PI); ctx.stroke(); break;
    case 'mutation': // triangle
      ctx.moveTo(x, y - r * 1.2); ctx.lineTo(x + r * 1.1, y + r * 0.8); ctx.lineTo(x - r * 1.1, y + r * 0.8); ctx.closePath(); ctx.stroke(); break;
    default: // random: plus
      ctx.moveTo(x - r, y); ctx.lineTo(x + r, y); ctx.moveTo(x, y - r); ctx.lineTo(x, y + r); ctx.stroke();
  }
}

export function legendSvg(op) {
  const c = document.createElement('canvas');
  c.width = 14; c.height = 14;
  const ctx = c.getContext('2d');
  ctx.strokeStyle = ctx.fillStyle = css(`--op-${op}`);
  ctx.lineWidth = 1.5;
  drawShape(ctx, op, 7, 7, 4);
  return c;
}

/**
 * Creates the chart in `el`. opts: {log, zoom: {x:[a,b], y:[a,b]} | null, onZoom(zoom|null),
 * onPick({individual, generation, j})}. Returns {setSeries(series), setLog(bool), setZoom(z), resize(), destroy()}.
 */
export function learningChart(el, opts) {
  let series = null;
  let log = !!opts.log;
  let zoom = opts.zoom || null;
  let u = null;
  let pts = null; // {g: Float64Array, j, op: Uint8Array, bad: Uint8Array, ind: [...]}

  const goodRange = () => {
    let lo = Infinity; let hi = -Infinity;
    const take = (v) => { if (Number.isFinite(v) && (!log || v > 0)) { if (v < lo) lo = v; if (v > hi) hi = v; } };
    if (pts) for (let i = 0; i < pts.j.length; i++) if (!pts.bad[i]) take(pts.j[i]);
    if (series) {
      for (const k of ['best', 'median', 'q1', 'q3', 'open_loop', 'unforced']) (series[k] || []).forEach(take);
      (series.best || []).forEach((b, i) => { const r = series.best_rms?.[i]; if (Number.isFinite(r)) { take(b - 3 * r); take(b + 3 * r); } });
    }
    if (!Number.isFinite(lo)) { lo = log ? 0.1 : 0; hi = log ? 10 : 1; }
    if (log) return [lo / 1.15, hi * 1.15];
    const pad = (hi - lo) * 0.05 || Math.abs(hi) * 0.1 || 1;
    return [lo - pad, hi + pad];
  };

  const xRange = () => {
    const g = series?.generation || [];
    const n = g.length ? g[g.length - 1] : 1;
    return [0.5, Math.max(1.5, n + 0.5)];
  };

  const drawPoints = (u) => {
    if (!pts) return;
    const { ctx } = u;
    const pr = uPlot.pxRatio;
    const r = 3 * pr;
    const { left, top, width, height } = u.bbox;
    ctx.save();
    ctx.lineWidth = 1.2 * pr;
    // Bad values: their own band above the plot area, at their generation.
    ctx.fillStyle = css('--muted');
    ctx.font = `${10 * pr}px system-ui, sans-serif`;
    ctx.fillText('bad', left - 28 * pr, top - BAD_BAND * pr / 2 + 3 * pr);
    ctx.strokeStyle = css('--line');
    ctx.strokeRect(left, top - BAD_BAND * pr + 2 * pr, width, BAD_BAND * pr - 6 * pr);
    ctx.beginPath(); ctx.rect(left, top - BAD_BAND * pr, width, height + BAD_BAND * pr); ctx.clip();
    const colours = OPS.map((o) => css(`--op-${o}`));
    const xmin = u.scales.x.min; const xmax = u.scales.x.max;
    const ymin = u.scales.y.min; const ymax = u.scales.y.max;
    for (let o = 0; o < OPS.length; o++) {
      ctx.strokeStyle = ctx.fillStyle = colours[o];
      ctx.globalAlpha = OPS[o] === 'elitism' ? 1 : 0.75;
      const dx = OP_DX[OPS[o]];
      for (let i = 0; i < pts.j.length; i++) {
        if (pts.op[i] !== o) continue;
        const gx = pts.g[i] + dx;
        if (gx < xmin || gx > xmax) continue;
        const x = u.valToPos(gx, 'x', true);
        if (pts.bad[i] || !Number.isFinite(pts.j[i])) {
          drawShape(ctx, OPS[o], x, top - BAD_BAND * pr / 2, r * 0.8);
          continue;
        }
        const v = pts.j[i];
        if (v < ymin || v > ymax || (log && v <= 0)) continue;
        drawShape(ctx, OPS[o], x, u.valToPos(v, 'y', true), r);
      }
    }
    ctx.globalAlpha = 1;
    // 3-rms error bars of the best (every evaluation of the best individual).
    if (series?.best_rms) {
      ctx.strokeStyle = css('--best');
      ctx.lineWidth = 1.5 * pr;
      series.generation.forEach((g, i) => {
        const b = series.best[i]; const s = series.best_rms[i];
        if (!Number.isFinite(b) || !Number.isFinite(s) || s <= 0) return;
        const x = u.valToPos(g, 'x', true);
        let lo = b - 3 * s; const hi = b + 3 * s;
        if (log && lo <= 0) lo = ymin;
        const y1 = u.valToPos(lo, 'y', true); const y2 = u.valToPos(hi, 'y', true);
        ctx.beginPath();
        ctx.moveTo(x, y1); ctx.lineTo(x, y2);
        ctx.moveTo(x - 4 * pr, y1); ctx.lineTo(x + 4 * pr, y1);
        ctx.moveTo(x - 4 * pr, y2); ctx.lineTo(x + 4 * pr, y2);
        ctx.stroke();
      });
    }
    ctx.restore();
  };

  const build = () => {
    if (u) u.destroy();
    const size = { width: Math.max(280, el.clientWidth), height: el.clientWidth < 500 ? 300 : 380 };
    const dash = (d) => d;
    u = new uPlot({
      ...size,
      padding: [BAD_BAND + 6, 12, 0, 0],
      scales: {
        x: { time: false, range: (u, a, b) => (zoom?.x ? zoom.x : xRange()) },
        y: { distr: log ? 3 : 1, log: 10, range: (u, a, b) => (zoom?.y ? zoom.y : goodRange()) },
      },
      axes: [
        { label: 'generation', stroke: css('--fg'), grid: { stroke: css('--line') }, ticks: { stroke: css('--line') }, incrs: [1, 2, 5, 10, 20, 50, 100] },
        { label: 'J', stroke: css('--fg'), grid: { stroke: css('--line') }, ticks: { stroke: css('--line') }, size: 60 },
      ],
      series: [
        { label: 'generation' },
        { label: 'best', stroke: css('--best'), width: 2, points: { show: true, size: 8, fill: css('--best') } },
        { label: 'median', stroke: css('--median'), width: 1.5, dash: dash([6, 3]) },
        { label: 'q1', stroke: css('--median'), width: 0.5, points: { show: false } },
        { label: 'q3', stroke: css('--median'), width: 0.5, points: { show: false } },
        { label: 'open loop', stroke: css('--openloop'), width: 2, dash: [2, 4] },
        { label: 'unforced', stroke: css('--unforced'), width: 1.5, dash: [10, 4] },
      ],
      bands: [{ series: [4, 3], fill: css('--band') }],
      cursor: { drag: { x: true, y: true, uni: 30, setScale: false }, bind: { dblclick: () => null }, points: { show: false } },
      legend: { show: true, live: true },
      hooks: {
        draw: [drawPoints],
        // Scales are committed after a batch (e.g. inside a selection); expose them for tests here.
        setScale: [(u) => {
          el.dataset.xmin = String(u.scales.x.min); el.dataset.xmax = String(u.scales.x.max);
          el.dataset.ymin = String(u.scales.y.min); el.dataset.ymax = String(u.scales.y.max);
        }],
        setSelect: [(u) => {
          const { left, top, width, height } = u.select;
          if (width < 5 && height < 5) return;
          const x = [u.posToVal(left, 'x'), u.posToVal(left + width, 'x')];
          const y = height >= 5 ? [u.posToVal(top + height, 'y'), u.posToVal(top, 'y')] : [u.scales.y.min, u.scales.y.max];
          u.setSelect({ left: 0, top: 0, width: 0, height: 0 }, false);
          justDragged = true;
          setTimeout(() => { justDragged = false; }, 60);
          setZoom({ x, y }, true);
        }],
      },
    }, toData(), el);
    el.dataset.bestPoints = String((series?.best || []).filter(Number.isFinite).length);
    el.dataset.generations = String((series?.generation || []).length);
    u.over.addEventListener('click', pick);
    u.over.addEventListener('dblclick', () => setZoom(null, true));
  };

  let justDragged = false;
  const pick = (e) => {
    if (!pts || !u) return;
    if (justDragged) { justDragged = false; return; } // the end of a drag, not a click
    const rect = u.over.getBoundingClientRect();
    const cx = e.clientX - rect.left; const cy = e.clientY - rect.top;
    let best = -1; let bd = 144; // 12 px radius
    for (let i = 0; i < pts.j.length; i++) {
      if (pts.bad[i] || !Number.isFinite(pts.j[i])) continue;
      const x = u.valToPos(pts.g[i] + OP_DX[OPS[pts.op[i]]], 'x');
      const y = u.valToPos(pts.j[i], 'y');
      const d = (x - cx) ** 2 + (y - cy) ** 2;
      if (d < bd) { bd = d; best = i; }
    }
    if (best >= 0) opts.onPick?.({ individual: pts.ind[best], generation: pts.g[best], j: pts.j[best] });
  };

  const toData = () => {
    const s = series || {};
    const g = s.generation || [];
    const col = (k) => (s[k] || []).map((v) => (Number.isFinite(v) && (!log || v > 0) ? v : null));
    return [g, col('best'), col('median'), col('q1'), col('q3'), col('open_loop'), col('unforced')];
  };

  const apply = () => {
    u.setData(toData(), true);
    el.dataset.bestPoints = String((series?.best || []).filter(Number.isFinite).length);
    el.dataset.generations = String((series?.generation || []).length);
  };

  function setZoom(z, fromUser = false) {
    zoom = z;
    apply();
    if (fromUser) opts.onZoom?.(zoom);
  }

  const ro = new ResizeObserver(() => { if (u && Math.abs(u.width - el.clientWidth) > 2) u.setSize({ width: Math.max(280, el.clientWidth), height: u.height }); });
  ro.observe(el);
  build();

  return {
    setSeries(s) {
      series = s;
      const p = s.points || {};
      const n = (p.j || []).length;
      pts = { g: Float64Array.from(p.generation || []), j: Float64Array.from((p.j || []).map((v) => (v === null ? NaN : v))), op: new Uint8Array(n), bad: new Uint8Array(n), ind: p.individual || [] };
      for (let i = 0; i < n; i++) { pts.op[i] = OPS.indexOf(opOf(p.operation?.[i])); pts.bad[i] = p.bad?.[i] ? 1 : 0; }
      apply();
    },
    setLog(v) { log = v; zoom = null; build(); apply(); },
    setZoom,
    get zoom() { return zoom; },
    get plot() { return u; },
    destroy() { ro.disconnect(); u?.destroy(); },
  };
}
