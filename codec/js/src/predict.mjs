// The spatial predictors of entropy codecs 2 and 3 (spec/apca.md §6.4): mesh levels over the
// faces (breadth-first from the lowest index of each connected component) and Morton order.

import { ApcaFormatError } from './bytes.mjs';

/** ⌊a / b⌋ for integers (b > 0), exact for |a| < 2^53. */
export function floorDiv(a, b) {
  let q = Math.floor(a / b);
  if (q * b > a) q -= 1;
  else if ((q + 1) * b <= a) q += 1;
  return q;
}

/**
 * Mesh levels of V vertices over the undirected edges of `faces` (Uint32Array, 3 per triangle).
 * Returns {order (vertices by (level, index)), level (per vertex), levelStart (offsets of each
 * level in `order`), parStart/parList (CSR of each vertex's level − 1 neighbours)}.
 */
export function meshLevels(V, faces) {
  const T = faces.length / 3;
  // Undirected adjacency, deduplicated, as CSR.
  const deg = new Uint32Array(V + 1);
  for (let t = 0; t < T; t++) {
    const a = faces[3 * t];
    const b = faces[3 * t + 1];
    const c = faces[3 * t + 2];
    deg[a] += 2;
    deg[b] += 2;
    deg[c] += 2;
  }
  const start = new Uint32Array(V + 1);
  for (let v = 0; v < V; v++) start[v + 1] = start[v] + deg[v];
  const fill = start.slice(0, V);
  const adj = new Uint32Array(start[V]);
  const push = (u, w) => {
    adj[fill[u]++] = w;
  };
  for (let t = 0; t < T; t++) {
    const a = faces[3 * t];
    const b = faces[3 * t + 1];
    const c = faces[3 * t + 2];
    push(a, b); push(b, a);
    push(b, c); push(c, b);
    push(c, a); push(a, c);
  }
  const nbStart = new Uint32Array(V + 1);
  const nb = [];
  for (let v = 0; v < V; v++) {
    const list = adj.subarray(start[v], start[v + 1]).sort(); // a typed array sorts numerically
    let last = -1;
    for (const w of list) {
      if (w !== last && w !== v) nb.push(w);
      last = w;
    }
    nbStart[v + 1] = nb.length;
  }
  const nbList = Uint32Array.from(nb);
  // Breadth-first levels from the lowest index of each component.
  const level = new Int32Array(V).fill(-1);
  const queue = new Uint32Array(V);
  for (let root = 0; root < V; root++) {
    if (level[root] >= 0) continue;
    level[root] = 0;
    let head = 0;
    let tail = 0;
    queue[tail++] = root;
    while (head < tail) {
      const u = queue[head++];
      for (let k = nbStart[u]; k < nbStart[u + 1]; k++) {
        const w = nbList[k];
        if (level[w] < 0) {
          level[w] = level[u] + 1;
          queue[tail++] = w;
        }
      }
    }
  }
  let maxLevel = 0;
  for (let v = 0; v < V; v++) if (level[v] > maxLevel) maxLevel = level[v];
  const count = new Uint32Array(maxLevel + 2);
  for (let v = 0; v < V; v++) count[level[v] + 1]++;
  const levelStart = new Uint32Array(maxLevel + 2);
  for (let l = 0; l <= maxLevel; l++) levelStart[l + 1] = levelStart[l] + count[l + 1];
  const pos = levelStart.slice(0, maxLevel + 1);
  const order = new Uint32Array(V);
  for (let v = 0; v < V; v++) order[pos[level[v]]++] = v;
  const parStart = new Uint32Array(V + 1);
  const par = [];
  for (let v = 0; v < V; v++) {
    for (let k = nbStart[v]; k < nbStart[v + 1]; k++) {
      const w = nbList[k];
      if (level[w] === level[v] - 1) par.push(w);
    }
    parStart[v + 1] = par.length;
  }
  return { order, level, levelStart, nLevels: maxLevel + 1, parStart, parList: Uint32Array.from(par) };
}

/** ⌊(2S + n) / (2n)⌋: the rounded mean of `values` over the n parents of v (§6.4). */
function roundedMean(values, parStart, parList, v) {
  const n = parStart[v + 1] - parStart[v];
  let S = 0;
  for (let k = parStart[v]; k < parStart[v + 1]; k++) S += values[parList[k]];
  return floorDiv(2 * S + n, 2 * n);
}

/**
 * Reconstructs codes (by vertex) from residuals (by vertex) with the level predictor of weight
 * w: code = residual + π1 + ⌊(w·(π1 − π2) + 2)/4⌋; a level-0 vertex's code is its residual.
 */
export function unpredictLevels(lv, residual, w, out) {
  const { order, levelStart, parStart, parList } = lv;
  const V = order.length;
  const pi1 = new Float64Array(V);
  for (let p = 0; p < levelStart[1]; p++) {
    const v = order[p];
    out[v] = residual[v];
    pi1[v] = out[v];
  }
  for (let p = levelStart[1]; p < V; p++) {
    const v = order[p];
    const a = roundedMean(out, parStart, parList, v);
    const b = roundedMean(pi1, parStart, parList, v);
    pi1[v] = a;
    out[v] = residual[v] + a + floorDiv(w * (a - b) + 2, 4);
  }
  return out;
}

/**
 * Morton order of the vertices (§6.4, `predict` 0) from the decoded MEAN codes (integers, [V, 3]):
 * per axis g = trunc(((q − lo) / d) · 1023) with d the axis' extent (1 where it is 0), 10 bits per
 * axis interleaved with x in the lowest bit; vertices by (key, index).
 */
export function mortonOrder(codes, V) {
  const lo = [Infinity, Infinity, Infinity];
  const hi = [-Infinity, -Infinity, -Infinity];
  for (let v = 0; v < V; v++) {
    for (let a = 0; a < 3; a++) {
      const x = codes[3 * v + a];
      if (x < lo[a]) lo[a] = x;
      if (x > hi[a]) hi[a] = x;
    }
  }
  const d = [0, 1, 2].map((a) => hi[a] - lo[a] || 1);
  const keys = new Float64Array(V);
  const cell = [0, 0, 0];
  for (let v = 0; v < V; v++) {
    for (let a = 0; a < 3; a++) cell[a] = Math.trunc(((codes[3 * v + a] - lo[a]) / d[a]) * 1023);
    let key = 0;
    for (let bit = 9; bit >= 0; bit--) {
      for (let a = 2; a >= 0; a--) key = key * 2 + ((cell[a] >> bit) & 1);
    }
    keys[v] = key;
  }
  const order = Array.from({ length: V }, (_, v) => v);
  order.sort((x, y) => keys[x] - keys[y] || x - y);
  return Uint32Array.from(order);
}

export function checkFaces(faces, V) {
  for (let i = 0; i < faces.length; i++) {
    if (faces[i] >= V) {
      throw new ApcaFormatError(`FACES: vertex index ${faces[i]} at position ${i}, expected < V = ${V}`);
    }
  }
}
