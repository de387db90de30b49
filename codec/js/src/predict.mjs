// The spatial predictors of entropy codecs 2 and 3 (spec/apca.md §6.4): mesh levels over the
// faces (breadth-first from the lowest index of each connected component) and Morton order.

import { ApcaFormatError } from './bytes.mjs';

/**
 * Mesh levels of V vertices over the undirected edges of `faces` (Uint32Array, 3 per triangle).
 * Returns {order (vertices by (level, index)), level (per vertex), levelStart (offsets of each
 * level in `order`), parStart/parList (CSR of each position's parents, its level − 1
 * neighbours, as positions in `order`), scratch}.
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
  // Each vertex's list sorted in place (insertion sort: the lists are short), then deduplicated
  // into nbList.
  const nbStart = new Uint32Array(V + 1);
  const nbList = new Uint32Array(start[V]);
  let nn = 0;
  for (let v = 0; v < V; v++) {
    const s = start[v];
    const e = start[v + 1];
    for (let i = s + 1; i < e; i++) {
      const x = adj[i];
      let j = i - 1;
      for (; j >= s && adj[j] > x; j--) adj[j + 1] = adj[j];
      adj[j + 1] = x;
    }
    let last = -1;
    for (let i = s; i < e; i++) {
      const w = adj[i];
      if (w !== last && w !== v) nbList[nn++] = w;
      last = w;
    }
    nbStart[v + 1] = nn;
  }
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
  // Parents in position space (level order): position p's parents are parList[parStart[p]..).
  const posOf = new Uint32Array(V);
  for (let p = 0; p < V; p++) posOf[order[p]] = p;
  const parStart = new Uint32Array(V + 1);
  const par = new Uint32Array(nn); // parents are neighbours
  let np = 0;
  for (let p = 0; p < V; p++) {
    const v = order[p];
    for (let k = nbStart[v]; k < nbStart[v + 1]; k++) {
      const w = nbList[k];
      if (level[w] === level[v] - 1) par[np++] = posOf[w];
    }
    parStart[p + 1] = np;
  }
  // scratch: unpredictLevels' buffers by position, kept here as one call runs per basis row.
  const scratch = { code: new Float64Array(V), pi1: new Float64Array(V) };
  return { order, level, levelStart, nLevels: maxLevel + 1, parStart, parList: par.slice(0, np), scratch };
}

/**
 * Codes by vertex (into `out`) from residuals by position (level order) with the level predictor
 * of weight w (§6.4): code = r + π1 + ⌊(w·(π1 − π2) + 2)/4⌋; a level-0 code is its residual.
 * The divisions are exact as Math.floor(a / b): |a| < 2^53 and b > 0 are integers, so the
 * rounded quotient never reaches the next integer.
 */
export function unpredictLevels(lv, rpos, w, out) {
  const { order, levelStart, parStart, parList } = lv;
  const V = order.length;
  const { code, pi1 } = lv.scratch; // by position
  const n0 = levelStart[1];
  for (let p = 0; p < n0; p++) {
    code[p] = rpos[p];
    pi1[p] = rpos[p];
  }
  for (let p = n0; p < V; p++) {
    let s1 = 0;
    let s2 = 0;
    const k0 = parStart[p];
    const k1 = parStart[p + 1];
    for (let k = k0; k < k1; k++) {
      const u = parList[k];
      s1 += code[u];
      s2 += pi1[u];
    }
    const n = k1 - k0;
    const a = Math.floor((2 * s1 + n) / (2 * n));
    const b = Math.floor((2 * s2 + n) / (2 * n));
    pi1[p] = a;
    code[p] = rpos[p] + a + Math.floor((w * (a - b) + 2) / 4);
  }
  for (let p = 0; p < V; p++) out[order[p]] = code[p];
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
