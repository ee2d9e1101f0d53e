// Why: MLC users ask where a good law came from — which crossover of which parents, back to the
// random first generation. The ancestry is a DAG laid out by generation (rows) and drawn as SVG;
// each node is a keyboard-focusable button that selects that individual.

import { s } from './dom.js';
import { num, opOf } from './format.js';

const SHORT = { elitism: 'E', replication: 'R', crossover: 'X', mutation: 'M', random: '∗' };

/**
 * ancestry: [{individual, parents, operation, first_generation, j}] (the selected one included or
 * given as `self`). onPick(hash) is called on click / Enter.
 */
export function drawGenealogy(ancestry, self, onPick) {
  const byId = new Map(ancestry.map((a) => [a.individual, a]));
  if (self && !byId.has(self.individual)) byId.set(self.individual, self);
  const rows = new Map();
  for (const a of byId.values()) {
    const g = a.first_generation ?? 1;
    if (!rows.has(g)) rows.set(g, []);
    rows.get(g).push(a);
  }
  const gens = [...rows.keys()].sort((a, b) => a - b);
  const bw = 92; const bh = 34; const gx = 14; const gy = 46;
  const widest = Math.max(...gens.map((g) => rows.get(g).length));
  const W = 60 + widest * (bw + gx);
  const H = 20 + gens.length * (bh + gy);
  const pos = new Map();
  gens.forEach((g, r) => {
    const list = rows.get(g).sort((a, b) => String(a.individual).localeCompare(String(b.individual)));
    const off = (widest - list.length) * (bw + gx) / 2;
    list.forEach((a, i) => pos.set(a.individual, { x: 56 + off + i * (bw + gx), y: 10 + r * (bh + gy) }));
  });
  const svg = s('svg', { width: W, height: H, viewBox: `0 0 ${W} ${H}`, role: 'group', 'aria-label': 'genealogy back to generation 1' });
  gens.forEach((g, r) => svg.append(s('text', { x: 4, y: 10 + r * (bh + gy) + bh / 2 + 4 }, `g${g}`)));
  for (const a of byId.values()) {
    const p = pos.get(a.individual);
    for (const par of a.parents || []) {
      const q = pos.get(par);
      if (!q) continue;
      svg.append(s('path', { class: 'edge', d: `M${q.x + bw / 2},${q.y + bh} C${q.x + bw / 2},${q.y + bh + gy / 2} ${p.x + bw / 2},${p.y - gy / 2} ${p.x + bw / 2},${p.y}`, 'marker-end': '' }));
    }
  }
  for (const a of byId.values()) {
    const p = pos.get(a.individual);
    const op = opOf(a.operation);
    const isSelf = self && a.individual === self.individual;
    const g = s('g', { class: `gnode${isSelf ? ' self' : ''}`, tabindex: 0, role: 'button', 'data-individual': a.individual,
      'aria-label': `${a.operation} in generation ${a.first_generation}, J ${num(a.j)}${isSelf ? ' (selected)' : ''}` });
    g.append(s('title', {}, `${a.individual}\n${a.operation}, generation ${a.first_generation}\nJ = ${num(a.j)}`));
    g.append(s('rect', { class: 'node', x: p.x, y: p.y, width: bw, height: bh, rx: 4, style: `stroke: var(--op-${op})` }));
    g.append(s('text', { x: p.x + 6, y: p.y + 14 }, `${SHORT[op]} ${String(a.individual).slice(0, 8)}`));
    g.append(s('text', { x: p.x + 6, y: p.y + 28 }, `J ${num(a.j, 3)}`));
    const pick = () => onPick(a.individual);
    g.addEventListener('click', pick);
    g.addEventListener('keydown', (e) => { if (e.key === 'Enter' || e.key === ' ') { e.preventDefault(); pick(); } });
    svg.append(g);
  }
  return svg;
}
