// Why: a law is read as a formula but understood as a tree (which sensor feeds which operator);
// the tree is drawn as SVG by this small module (leaves spaced evenly, each parent above the middle
// of its children), since no plotting library draws expression trees.

import { s } from './dom.js';
import { num } from './format.js';

function label(n) {
  if (n.op !== undefined) return String(n.op);
  if (n.input !== undefined) return String(n.input);
  if (n.value !== undefined) return num(n.value, 3);
  return '?';
}

/** An SVG element drawing `tree` ({op, children} | {value} | {input}). */
export function drawTree(tree, { dx = 46, dy = 44 } = {}) {
  let next = 0;
  const nodes = [];
  const edges = [];
  const place = (n, depth) => {
    const kids = n.children || [];
    let x;
    if (!kids.length) x = next++;
    else {
      const xs = kids.map((c) => place(c, depth + 1));
      x = (xs[0] + xs[xs.length - 1]) / 2;
      xs.forEach((cx, i) => edges.push([x, depth, cx, depth + 1, kids[i]]));
    }
    nodes.push({ x, depth, n });
    return x;
  };
  place(tree, 0);
  const maxDepth = Math.max(...nodes.map((d) => d.depth));
  const W = Math.max(1, next) * dx + 20;
  const H = (maxDepth + 1) * dy + 20;
  const X = (x) => 10 + dx / 2 + x * dx;
  const Y = (d) => 10 + 14 + d * dy;
  const svg = s('svg', { width: W, height: H, viewBox: `0 0 ${W} ${H}`, role: 'img', 'aria-label': 'expression tree' });
  for (const [x1, d1, x2, d2] of edges) svg.append(s('line', { class: 'edge', x1: X(x1), y1: Y(d1), x2: X(x2), y2: Y(d2) }));
  for (const { x, depth, n } of nodes) {
    const t = label(n);
    const w = Math.max(24, t.length * 7 + 10);
    const isOp = n.op !== undefined;
    const g = s('g', {});
    g.append(s(isOp ? 'ellipse' : 'rect', isOp
      ? { class: 'node op', cx: X(x), cy: Y(depth), rx: w / 2, ry: 12 }
      : { class: 'node', x: X(x) - w / 2, y: Y(depth) - 11, width: w, height: 22, rx: 3 }));
    g.append(s('text', { x: X(x), y: Y(depth) + 4, 'text-anchor': 'middle' }, t));
    svg.append(g);
  }
  return svg;
}
