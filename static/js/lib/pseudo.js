// Why: a pseudo-visualisation is the flow as the researcher sees it in the paper — u' of every
// probe against time in grey scale, the actuation on top — and it is thousands of pixels, so it is
// written straight into canvas ImageData (no chart library draws this well). The heat map of the
// open-loop map uses the same pixel path. The grey scale is fixed ([-1.5, 1.5] m/s) so two images
// side by side are comparable.

export const PV_RANGE = 1.5;

function grey(v, lo, hi) {
  if (!Number.isFinite(v)) return 128;
  const t = (v - lo) / (hi - lo);
  return Math.max(0, Math.min(255, Math.round(t * 255)));
}

/**
 * Draws `pseudo` ({dt, n_probes, n_samples, u (probe-major), actuation}) into `canvas`.
 * `order`: probe indices from top to bottom (highest y first). Returns {width, height}.
 */
export function drawPseudo(canvas, pseudo, { order = null, rowPx = 6, stripePx = 10, range = PV_RANGE } = {}) {
  const n = pseudo.n_samples | 0;
  const p = pseudo.n_probes | 0;
  const rows = order || [...Array(p).keys()].reverse();
  const gap = 2;
  const height = stripePx + gap + p * rowPx;
  canvas.width = Math.max(1, n);
  canvas.height = height;
  const ctx = canvas.getContext('2d');
  const img = ctx.createImageData(canvas.width, height);
  const d = img.data;
  const put = (x, y, g, r = g, b = g) => { const i = 4 * (y * canvas.width + x); d[i] = r; d[i + 1] = g; d[i + 2] = b; d[i + 3] = 255; };
  const act = pseudo.actuation || [];
  let amax = 0;
  for (const a of act) if (Number.isFinite(a)) amax = Math.max(amax, Math.abs(a));
  for (let x = 0; x < n; x++) {
    // Actuation stripe: black = valves open (command on), white = closed.
    const a = act[x];
    const g = amax > 0 && Number.isFinite(a) ? 255 - Math.round((Math.max(0, a) / amax) * 255) : 255;
    for (let y = 0; y < stripePx; y++) put(x, y, g);
    for (let y = stripePx; y < stripePx + gap; y++) put(x, y, 160, 60, 60);
  }
  const u = pseudo.u;
  rows.forEach((probe, r) => {
    const y0 = stripePx + gap + r * rowPx;
    const base = probe * n;
    for (let x = 0; x < n; x++) {
      const g = grey(u[base + x], -range, range);
      for (let y = y0; y < y0 + rowPx; y++) put(x, y, g);
    }
  });
  ctx.putImageData(img, 0, 0);
  canvas.dataset.distinct = String(distinctGreys(u));
  return { width: canvas.width, height };
}

function distinctGreys(u) {
  const seen = new Set();
  for (let i = 0; i < u.length && seen.size < 64; i += 7) seen.add(grey(u[i], -PV_RANGE, PV_RANGE));
  return seen.size;
}

/** A perceptually ordered, colour-blind-safe ramp (cividis-like) for the heat map. */
function ramp(t) {
  t = Math.max(0, Math.min(1, t));
  const stops = [[0, 32, 77], [87, 92, 109], [166, 157, 117], [253, 231, 55]];
  const s = t * (stops.length - 1);
  const i = Math.min(stops.length - 2, Math.floor(s));
  const f = s - i;
  return stops[i].map((c, k) => Math.round(c + (stops[i + 1][k] - c) * f));
}
export function rampCss(t) { const [r, g, b] = ramp(t); return `rgb(${r},${g},${b})`; }

/** Heat map of a grid (rows x cols, values row-major) into `canvas`, `cell` pixels per cell. */
export function drawHeat(canvas, grid, rows, cols, { lo, hi, cell = 12 } = {}) {
  canvas.width = cols * cell;
  canvas.height = rows * cell;
  const ctx = canvas.getContext('2d');
  const img = ctx.createImageData(canvas.width, canvas.height);
  const d = img.data;
  for (let r = 0; r < rows; r++) {
    for (let c = 0; c < cols; c++) {
      const v = grid[r * cols + c];
      const [R, G, B] = Number.isFinite(v) ? ramp((v - lo) / (hi - lo || 1)) : [255, 0, 255];
      for (let y = r * cell; y < (r + 1) * cell; y++) {
        for (let x = c * cell; x < (c + 1) * cell; x++) {
          const i = 4 * (y * canvas.width + x);
          d[i] = R; d[i + 1] = G; d[i + 2] = B; d[i + 3] = 255;
        }
      }
    }
  }
  ctx.putImageData(img, 0, 0);
}
