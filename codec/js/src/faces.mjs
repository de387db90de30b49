// FACES codecs 2 and 3 (spec/apca.md §6.6, since 1.3): the triangle list grown one triangle at
// a time across the open edges ("gates") of the triangles decoded so far, in the manner of
// Edgebreaker (Rossignac 1999), with valence-like contexts (Touma & Gotsman 1998).

import { BlockStream } from './ans.mjs';
import { ApcaFormatError, Cursor } from './bytes.mjs';

const WHAT = 'FACES';

function fail(msg) {
  return new ApcaFormatError(`${WHAT}: ${msg}`);
}

/** A decoded stream with a read cursor and a range check. */
class Stream {
  constructor(values, name, lo, hi) {
    this.values = values;
    this.pos = 0;
    this.name = name;
    this.lo = lo;
    this.hi = hi;
  }

  next() {
    if (this.pos >= this.values.length) throw fail(`stream ${this.name} runs out`);
    const x = this.values[this.pos++];
    if (x < this.lo || x > this.hi) throw fail(`stream ${this.name} holds ${x}, expected in [${this.lo}, ${this.hi}]`);
    return x;
  }
}

/** Binary min-heap of gate ids by (min(src, dst), max(src, dst), id). */
class GateHeap {
  constructor(src, dst) {
    this.src = src;
    this.dst = dst;
    this.items = [];
  }

  less(a, b) {
    const { src, dst } = this;
    const a0 = Math.min(src[a], dst[a]);
    const b0 = Math.min(src[b], dst[b]);
    if (a0 !== b0) return a0 < b0;
    const a1 = Math.max(src[a], dst[a]);
    const b1 = Math.max(src[b], dst[b]);
    if (a1 !== b1) return a1 < b1;
    return a < b;
  }

  push(g) {
    const h = this.items;
    h.push(g);
    let i = h.length - 1;
    while (i > 0) {
      const p = (i - 1) >> 1;
      if (!this.less(h[i], h[p])) break;
      [h[i], h[p]] = [h[p], h[i]];
      i = p;
    }
  }

  pop() {
    const h = this.items;
    const top = h[0];
    const last = h.pop();
    if (h.length) {
      h[0] = last;
      let i = 0;
      for (;;) {
        const l = 2 * i + 1;
        const r = l + 1;
        let m = i;
        if (l < h.length && this.less(h[l], h[m])) m = l;
        if (r < h.length && this.less(h[r], h[m])) m = r;
        if (m === i) break;
        [h[i], h[m]] = [h[m], h[i]];
        i = m;
      }
    }
    return top;
  }

  get length() {
    return this.items.length;
  }
}

/** Unreached vertices as a Fenwick tree: rank queries and selection by rank. */
class Unreached {
  constructor(V) {
    this.V = V;
    this.tree = new Int32Array(V + 1);
    for (let i = 1; i <= V; i++) {
      this.tree[i] += 1;
      const j = i + (i & -i);
      if (j <= V) this.tree[j] += this.tree[i];
    }
    this.count = V;
    this.top = 1;
    while (this.top * 2 <= V) this.top *= 2;
  }

  /** ρ(i): unreached vertices of index < i. */
  rank(i) {
    let s = 0;
    for (; i > 0; i -= i & -i) s += this.tree[i];
    return s;
  }

  /** The unreached vertex of 0-based rank k. */
  select(k) {
    let pos = 0;
    for (let step = this.top; step > 0; step >>= 1) {
      if (pos + step <= this.V && this.tree[pos + step] <= k) {
        pos += step;
        k -= this.tree[pos];
      }
    }
    return pos; // index pos (0-based) is the (k+1)-th one
  }

  remove(v) {
    for (let i = v + 1; i <= this.V; i += i & -i) this.tree[i] -= 1;
    this.count -= 1;
  }
}

// Lists of gate ids by key, the latest last, as chains (head of a key, prev[gate]): §6.6's
// lookups want the latest open gate of a list, and a closed gate at a list's end is never
// wanted again, so the lookup drops it, as popping it off a stack would.

/** Gate lists keyed by vertex. */
class VertexGates {
  constructor(V, nGates) {
    this.head = new Int32Array(V).fill(-1);
    this.prev = new Int32Array(nGates);
  }

  push(v, g) {
    this.prev[g] = this.head[v];
    this.head[v] = g;
  }

  /** The latest open gate (open[g] = 1) of v's list, or −1. */
  latestOpen(v, open) {
    let g = this.head[v];
    while (g >= 0 && !open[g]) g = this.prev[g];
    this.head[v] = g;
    return g;
  }
}

/** Gate lists keyed by directed edge p·V + q (V² keys: a Map of the heads). */
class EdgeGates {
  constructor(nGates) {
    this.head = new Map();
    this.prev = new Int32Array(nGates);
  }

  push(key, g) {
    this.prev[g] = this.head.get(key) ?? -1;
    this.head.set(key, g);
  }

  /** The latest open gate (open[g] = 1) of key's list, or −1. */
  latestOpen(key, open) {
    const h = this.head.get(key);
    if (h === undefined) return -1;
    let g = h;
    while (g >= 0 && !open[g]) g = this.prev[g];
    if (g !== h) this.head.set(key, g);
    return g;
  }
}

/** The T triangles (Uint32Array, 3 per triangle) of a FACES payload of codec `codec` (2 or 3). */
// The mantissa streams MANT[2..28] that follow the integer streams `blocks` (values ±e, e the
// bit length): stream e holds one value of e − 1 bits per integer of length e, in stream order.
function mantissas(blocks, read) {
  const mcount = new Array(29).fill(0);
  for (const block of blocks) {
    for (const x of block) {
      const e = Math.abs(x);
      if (e > 28) throw fail(`an integer of bit length ${e} (at most 28)`);
      if (e >= 2) mcount[e]++;
    }
  }
  const mant = [];
  for (let e = 2; e <= 28; e++) mant[e] = new Stream(read(mcount[e]), `MANT[${e}]`, 0, 2 ** (e - 1) - 1);
  return mant;
}

export function decodeTraversal(bytes, start, end, T, V, codec) {
  const c0 = new Cursor(bytes, start, end, WHAT);
  c0.need(2);
  const order = bytes[c0.pos++];
  const cap = bytes[c0.pos++];
  if (order > 1 || (codec === 3 && order !== 0)) throw fail(`order byte ${order}, expected ${codec === 3 ? 0 : '0 or 1'}`);
  if (cap > 5) throw fail(`cap byte ${cap}, expected in [0, 5]`);
  // Unordered pairs of capped triangle counts: K contexts. The header states the counts of
  // FACE[κ], SLOT[i], RANK and SEED; the others follow from the blocks before them.
  const K = ((cap + 1) * (cap + 2)) / 2;
  const NC = K + 8;
  const stated = [];
  for (let s = 0; s < NC; s++) stated.push(c0.varint());
  // §6.6 bounds the stated counts (a few varint bytes could otherwise ask for gigabytes); the
  // derived counts are at most the stated ones they follow from.
  const total = stated.reduce((a, b) => a + b, 0);
  if (total > 14 * T + 16) throw fail(`stream counts add up to ${total} symbols, more than 14·T + 16 = ${14 * T + 16}`);
  const bs = new BlockStream(bytes, c0.pos, end, WHAT, true);
  const read = (n) => bs.block(n, new Float64Array(n));
  const countOf = (block, x) => block.reduce((a, y) => a + (y === x ? 1 : 0), 0);
  const blocks = [];
  for (let i = 0; i < K; i++) blocks.push(read(stated[i])); // FACE
  for (let i = 0; i < K; i++) blocks.push(read(countOf(blocks[i], 0))); // NEW: the 0s of FACE
  let ones = 0;
  for (let i = K; i < 2 * K; i++) ones += countOf(blocks[i], 1);
  blocks.push(read(ones)); // KNOWN: the 1s of all NEW
  blocks.push(read(countOf(blocks[2 * K], 2))); // OTHER: the 2s of KNOWN
  for (let i = 0; i < 8; i++) blocks.push(read(stated[K + i])); // SLOT[0..5], RANK, SEED
  blocks.push(read(countOf(blocks[2 * K + 9], 1))); // SEED_KNOWN: the 1s of SEED
  // Mantissa counts: the values ±e (e ≥ 2) of the integer streams OTHER, RANK, SEED_KNOWN.
  const mant = mantissas([2 * K + 1, 2 * K + 8, 2 * K + 10].map((s) => blocks[s]), read);
  bs.finish();

  const FACE = [];
  const NEW = [];
  for (let i = 0; i < K; i++) {
    FACE.push(new Stream(blocks[i], `FACE[${i}]`, 0, 1));
    NEW.push(new Stream(blocks[K + i], `NEW[${i}]`, 0, 1));
  }
  const KNOWN = new Stream(blocks[2 * K], 'KNOWN', 0, 2);
  const OTHER = new Stream(blocks[2 * K + 1], 'OTHER', -28, 28);
  const SLOT = [];
  for (let i = 0; i < 6; i++) SLOT.push(new Stream(blocks[2 * K + 2 + i], `SLOT[${i}]`, 0, 1));
  const RANK = new Stream(blocks[2 * K + 8], 'RANK', -28, 28);
  const SEED = new Stream(blocks[2 * K + 9], 'SEED', 0, 1);
  const SEED_KNOWN = new Stream(blocks[2 * K + 10], 'SEED_KNOWN', -28, 28);
  const integer = (s) => {
    const v = s.next();
    const e = Math.abs(v);
    if (e <= 1) return v;
    const m = mant[e].next();
    return Math.sign(v) * (2 ** (e - 1) + m);
  };

  const reached = new Uint8Array(V);
  const nf = new Int32Array(V);
  const unreached = new Unreached(V);
  let R = 0;
  let last = -1;
  // Gates: src, dst, opp, open; lookups of open gates by (src, dst), by dst and by src.
  const gsrc = [];
  const gdst = [];
  const gopp = [];
  const gopen = [];
  const edges = new EdgeGates(3 * T); // at most 3 gates per triangle
  const entering = new VertexGates(V, 3 * T);
  const leaving = new VertexGates(V, 3 * T);
  const stack = [];
  const heap = new GateHeap(gsrc, gdst);
  const queued = () => (order === 0 ? stack.length : heap.length);
  const add = (p, q, r) => {
    const g = edges.latestOpen(q * V + p, gopen);
    if (g >= 0) {
      gopen[g] = 0; // glue
      return;
    }
    const id = gsrc.length;
    gsrc.push(p);
    gdst.push(q);
    gopp.push(r);
    gopen.push(1);
    edges.push(p * V + q, id);
    entering.push(q, id);
    leaving.push(p, id);
    if (order === 0) stack.push(id);
    else heap.push(id);
  };
  const reach = (c) => {
    reached[c] = 1;
    unreached.remove(c);
    R += 1;
    last = c;
  };
  const byRank = (ref) => {
    const r = integer(RANK);
    const k = unreached.rank(Math.min(ref, V)) + r;
    if (!(k >= 0 && k < unreached.count)) throw fail(`rank ${k} among ${unreached.count} unreached vertices`);
    return unreached.select(k);
  };
  const newVertex = () => {
    if (R >= V) throw fail('a new vertex after all V are reached');
    return codec === 3 ? R : byRank(last + 1);
  };
  const reachedVertex = (c) => {
    if (!(Number.isInteger(c) && c >= 0 && c < V && reached[c])) throw fail(`vertex ${c} is not a reached vertex`);
    return c;
  };

  const faces = new Uint32Array(3 * T);
  let t = 0;
  const emit = (a, b, c) => {
    faces[3 * t] = a;
    faces[3 * t + 1] = b;
    faces[3 * t + 2] = c;
    t += 1;
    nf[a] += 1;
    nf[b] += 1;
    nf[c] += 1;
  };
  while (t < T) {
    if (!queued()) {
      const c = [];
      for (let j = 0; j < 3; j++) {
        if (SEED.next() === 1) {
          c.push(reachedVertex(last + integer(SEED_KNOWN)));
        } else {
          const v = newVertex();
          reach(v);
          c.push(v);
        }
      }
      emit(c[0], c[1], c[2]);
      add(c[0], c[1], c[2]);
      add(c[1], c[2], c[0]);
      add(c[2], c[0], c[1]);
      continue;
    }
    const g = order === 0 ? stack.pop() : heap.pop();
    if (!gopen[g]) continue;
    gopen[g] = 0;
    const u = gsrc[g];
    const v = gdst[g];
    const w = gopp[g];
    const a = Math.min(nf[u] - 1, cap);
    const b = Math.min(nf[v] - 1, cap);
    const h = Math.max(a, b);
    const kappa = (h * (h + 1)) / 2 + Math.min(a, b);
    if (FACE[kappa].next() === 1) continue;
    let c;
    if (NEW[kappa].next() === 0) {
      if (R >= V) throw fail('a new vertex after all V are reached');
      if (codec === 3) c = R;
      else {
        const cand = [last + 1, Math.max(u, v) + 1, u + v - w, Math.min(u, v) + 1, Math.max(u, v) - 1, Math.min(u, v) - 1];
        const seen = [];
        c = -1;
        for (let i = 0; i < 6; i++) {
          const x = cand[i];
          if (x < 0 || x >= V || reached[x] || seen.includes(x)) continue;
          seen.push(x);
          if (SLOT[i].next() === 0) {
            c = x;
            break;
          }
        }
        if (c < 0) c = byRank(Math.max(u, v) + 1);
      }
      reach(c);
    } else {
      const kind = KNOWN.next();
      if (kind === 0) {
        const ge = entering.latestOpen(u, gopen);
        if (ge < 0) throw fail(`no open gate enters vertex ${u}`);
        c = gsrc[ge];
      } else if (kind === 1) {
        const gl = leaving.latestOpen(v, gopen);
        if (gl < 0) throw fail(`no open gate leaves vertex ${v}`);
        c = gdst[gl];
      } else {
        c = reachedVertex(u + integer(OTHER));
      }
    }
    emit(v, u, c);
    add(c, v, u);
    add(u, c, v);
  }
  const streams = [...FACE, ...NEW, KNOWN, OTHER, ...SLOT, RANK, SEED, SEED_KNOWN, ...mant.slice(2)];
  for (const s of streams) {
    if (s.pos !== s.values.length) throw fail(`stream ${s.name} has ${s.values.length - s.pos} symbol(s) left after the last triangle`);
  }
  return faces;
}

/**
 * The T triangles of a FACES payload of codec 4 (spec §6.6.1, since 1.5): the vertices in index
 * order, each vertex's triangles (those whose largest index it is) as fans around it, started
 * at an open edge named by its distance along the boundary from an anchor.
 */
export function decodeSweep(bytes, start, end, T, V) {
  const NC = 16;
  const NB = 3; // BD contexts κ
  const NU = 4; // unary BD decisions before FAR
  const NM = 3;
  const WALK = 24;
  const c0 = new Cursor(bytes, start, end, WHAT);
  const stated = [];
  for (let s = 0; s < NC + NB + NM; s++) stated.push(c0.varint());
  const nCount = stated.slice(0, NC).reduce((a, b) => a + b, 0);
  if (nCount !== V) throw fail(`${nCount} vertex counts (COUNT), expected V = ${V}`);
  const nRest = stated.slice(NC).reduce((a, b) => a + b, 0);
  if (nRest > 2 * T) throw fail(`${nRest} BD and MORE symbols, more than 2·T = ${2 * T}`);
  const bs = new BlockStream(bytes, c0.pos, end, WHAT, true);
  const read = (n) => bs.block(n, new Float64Array(n));
  const countOf = (block, x) => block.reduce((a, y) => a + (y === x ? 1 : 0), 0);
  const blocks = stated.slice(0, NC + NB).map(read); // COUNT, BD[κ] (i = 0)
  // BD[3 i + κ] (i ≥ 1): the 1s of BD[3 (i − 1) + κ]; FAR: the 1s of the last BD row
  for (let i = NB; i < NB * NU; i++) blocks.push(read(countOf(blocks[NC + i - NB], 1)));
  let far = 0;
  for (let i = NC + NB * (NU - 1); i < NC + NB * NU; i++) far += countOf(blocks[i], 1);
  blocks.push(read(far));
  const escapes = countOf(blocks[NC + NB * NU], 0);
  for (let i = 0; i < NM; i++) blocks.push(read(stated[NC + NB + i])); // MORE
  let turns = 0;
  for (let i = NC + NB * NU + 1; i < NC + NB * NU + 1 + NM; i++) turns += countOf(blocks[i], 0);
  const csel = read(turns);
  const ints = [read(escapes), read(escapes), read(countOf(csel, 1))]; // A, B, C
  const mant = mantissas(ints, read);
  bs.finish();
  const COUNT = blocks.slice(0, NC).map((b, i) => new Stream(b, `COUNT[${i}]`, -(2 ** 31), 2 ** 31));
  const BD = blocks.slice(NC, NC + NB * NU).map((b, i) => new Stream(b, `BD[${i}]`, 0, 1));
  const FAR = new Stream(blocks[NC + NB * NU], 'FAR', 0, 2 * WALK);
  const MORE = blocks.slice(NC + NB * NU + 1).map((b, i) => new Stream(b, `MORE[${i}]`, 0, 1));
  const CSEL = new Stream(csel, 'CSEL', 0, 1);
  const [A, B, C] = ints.map((b, i) => new Stream(b, 'ABC'[i], -28, 28));
  const integer = (s) => {
    const x = s.next();
    const e = Math.abs(x);
    if (e <= 1) return x;
    return Math.sign(x) * (2 ** (e - 1) + mant[e].next());
  };

  // Open edges (gates of §6.6): src, dst, open; by (src, dst), by dst and by src, latest last.
  const gsrc = [];
  const gdst = [];
  const gopen = [];
  const edges = new EdgeGates(3 * T); // at most 3 gates per triangle
  const entering = new VertexGates(V, 3 * T);
  const leaving = new VertexGates(V, 3 * T);
  const add = (p, q) => {
    const g = edges.latestOpen(q * V + p, gopen);
    if (g >= 0) {
      gopen[g] = 0;
      return;
    }
    const id = gsrc.length;
    gsrc.push(p);
    gdst.push(q);
    gopen.push(1);
    edges.push(p * V + q, id);
    entering.push(q, id);
    leaving.push(p, id);
  };
  const nextOut = (p) => {
    const g = leaving.latestOpen(p, gopen);
    return g < 0 ? -1 : gdst[g];
  };
  const nextIn = (p) => {
    const g = entering.latestOpen(p, gopen);
    return g < 0 ? -1 : gsrc[g];
  };
  const hasOpen = (x) => x >= 0 && (nextOut(x) >= 0 || nextIn(x) >= 0);
  // The open edge [src, dst] of rank j among the boundary positions from anchor x.
  const scan = (x, j) => {
    let rank = 0;
    let p = x;
    let r = x;
    let live = x >= 0;
    let rlive = x >= 0;
    for (let i = 0; i < WALK && (live || rlive); i++) {
      if (live) {
        const q = nextOut(p);
        if (q < 0) live = false;
        else {
          if (rank === j) return [p, q];
          rank += 1;
          p = q;
          live = p !== x;
        }
      }
      if (rlive) {
        const q = nextIn(r);
        if (q < 0) rlive = false;
        else {
          if (rank === j) return [q, r];
          rank += 1;
          r = q;
          rlive = r !== x;
        }
      }
    }
    throw fail(`no open edge of boundary rank ${j} from vertex ${x}`);
  };
  const corner = (c, v) => {
    if (!(c >= 0 && c <= v)) throw fail(`corner ${c} of a triangle at vertex ${v}, expected in [0, ${v}]`);
    return c;
  };

  const faces = new Uint32Array(3 * T);
  let t = 0;
  let p1 = 0;
  let p2 = 0;
  let pbd = 0;
  let last = -1;
  for (let v = 0; v < V; v++) {
    const count = p1 + COUNT[4 * Math.min(p1, 3) + Math.min(p2, 3)].next();
    if (!(count >= 0 && count <= T - t)) throw fail(`${count} triangles at vertex ${v}, ${T - t} left`);
    p2 = p1;
    p1 = count;
    let left = count;
    while (left > 0) {
      const x = hasOpen(v - 1) ? v - 1 : last;
      let j = -1;
      for (let i = 0; i < NU; i++) {
        if (BD[NB * i + pbd].next() === 0) {
          j = i;
          break;
        }
      }
      if (j < 0) {
        const f = FAR.next();
        if (f > 0) j = f + NU - 1;
      }
      pbd = j < 0 ? 2 : Math.min(j, 2);
      let a;
      let b;
      if (j < 0) {
        a = corner(v - integer(A), v);
        b = corner(a + integer(B), v);
      } else {
        [b, a] = scan(x, j);
      }
      for (;;) {
        faces[3 * t] = v;
        faces[3 * t + 1] = a;
        faces[3 * t + 2] = b;
        t += 1;
        left -= 1;
        add(v, a);
        add(a, b);
        add(b, v);
        if (left === 0) break;
        if (MORE[Math.min(left, 3) - 1].next() === 1) break;
        let c;
        if (CSEL.next() === 0) {
          c = nextIn(b);
          if (c < 0) throw fail(`no open edge enters vertex ${b}`);
        } else {
          c = corner(b + integer(C), v);
        }
        a = b;
        b = c;
      }
      last = b;
    }
  }
  if (t !== T) throw fail(`${t} triangles decoded, HEAD.T = ${T}`);
  for (const s of [...COUNT, ...BD, FAR, ...MORE, CSEL, A, B, C, ...mant.slice(2)]) {
    if (s.pos !== s.values.length) throw fail(`stream ${s.name} has ${s.values.length - s.pos} symbol(s) left after the last vertex`);
  }
  return faces;
}
