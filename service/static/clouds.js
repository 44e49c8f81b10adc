// Point clouds in the page: parsing the scan the user uploaded (the API keeps its input but does
// not offer it as an artifact), and the distance from each input point to the mesh.
//
// Parsed here: PLY (ascii and binary, three's PLYLoader), PCD (ascii, binary, binary_compressed,
// three's PCDLoader) and XYZ-like text (x y z per line, extra columns ignored). Other formats
// (E57, LAS/LAZ, PTX, NPY, ...) are not parsed in the browser: the viewer then shows the mesh
// and the completed points only.

import { PCDLoader } from "./vendor/three/addons/loaders/PCDLoader.js";
import { PLYLoader } from "./vendor/three/addons/loaders/PLYLoader.js";

/** The most points drawn as an overlay (a random subset above it keeps the page responsive). */
export const MAX_OVERLAY_POINTS = 300_000;

/** Larger uploads are not parsed in the page (the whole file would sit in browser memory). */
export const MAX_PARSE_BYTES = 256 * 1024 ** 2;

/** Metres per unit, as models/structures.py: METRES_PER_UNIT. */
export const METRES_PER_UNIT = {
  m: 1.0, mm: 1e-3, cm: 1e-2, um: 1e-6, km: 1e3, in: 0.0254, ft: 0.3048, "us-ft": 1200 / 3937, unknown: 1.0,
};

const PARSERS = {
  ply: (buffer) => new PLYLoader().parse(buffer).getAttribute("position").array,
  pcd: (buffer) => new PCDLoader().parse(buffer).geometry.getAttribute("position").array,
  xyz: (buffer) => parseXyz(new TextDecoder().decode(buffer)),
  txt: (buffer) => parseXyz(new TextDecoder().decode(buffer)),
  pts: (buffer) => parseXyz(new TextDecoder().decode(buffer)),
};

/** The format name the page can parse for this file, or null. `head` decides over the extension. */
export function parsableFormat(filename, head) {
  const text = new TextDecoder("latin1").decode(head.slice(0, 64));
  if (text.startsWith("ply")) return "ply";
  if (/^(#.*\n)*VERSION|^# \.PCD/m.test(text)) return "pcd";
  const ext = (filename.split(".").pop() || "").toLowerCase();
  return ext in PARSERS ? ext : null;
}

/**
 * Whitespace or comma separated rows; the first three numbers of a row are x y z. Float64, so
 * georeferenced coordinates (UTM northings ~5e6 m) keep millimetres.
 */
export function parseXyz(text) {
  const out = [];
  for (const line of text.split(/\r?\n/)) {
    const cols = line.trim().split(/[\s,;]+/);
    if (cols.length < 3) continue;
    const x = Number(cols[0]), y = Number(cols[1]), z = Number(cols[2]);
    // a PTS file's first line is the point count: one column, skipped above
    if (Number.isFinite(x) && Number.isFinite(y) && Number.isFinite(z)) out.push(x, y, z);
  }
  return Float64Array.from(out);
}

/**
 * Points of an uploaded scan as a Float64Array (N*3) in the file's own units, without
 * non-finite rows, or null when the page cannot parse this format or the file is larger than
 * MAX_PARSE_BYTES. PLY and PCD coordinates come through three's loaders as float32.
 */
export async function parseCloud(file) {
  if (file.size > MAX_PARSE_BYTES) return null;
  const buffer = await file.arrayBuffer();
  const format = parsableFormat(file.name, new Uint8Array(buffer, 0, Math.min(64, buffer.byteLength)));
  if (!format) return null;
  const raw = PARSERS[format](buffer);
  const out = new Float64Array(raw.length);
  let n = 0;
  for (let i = 0; i + 2 < raw.length; i += 3) {
    if (Number.isFinite(raw[i]) && Number.isFinite(raw[i + 1]) && Number.isFinite(raw[i + 2])) {
      out[n++] = raw[i]; out[n++] = raw[i + 1]; out[n++] = raw[i + 2];
    }
  }
  return { format, points: out.slice(0, n) };
}

/** A random subset of at most `max` points (deterministic: fixed seed), or the points themselves. */
export function subsample(points, max = MAX_OVERLAY_POINTS) {
  const n = points.length / 3;
  if (n <= max) return points;
  let seed = 12345;
  const rand = () => ((seed = (seed * 1103515245 + 12345) >>> 0) / 4294967296);
  const idx = Array.from({ length: n }, (_, i) => i);
  for (let i = 0; i < max; i++) {
    const j = i + Math.floor(rand() * (n - i));
    [idx[i], idx[j]] = [idx[j], idx[i]];
  }
  const out = new Float64Array(max * 3);
  for (let i = 0; i < max; i++) out.set(points.subarray(idx[i] * 3, idx[i] * 3 + 3), i * 3);
  return out;
}

// closest point on triangle (a, b, c) to p, squared distance (Ericson, Real-Time Collision Detection 5.1.5)
function triDist2(p, v, ia, ib, ic) {
  const ax = v[ia], ay = v[ia + 1], az = v[ia + 2];
  const abx = v[ib] - ax, aby = v[ib + 1] - ay, abz = v[ib + 2] - az;
  const acx = v[ic] - ax, acy = v[ic + 1] - ay, acz = v[ic + 2] - az;
  const apx = p[0] - ax, apy = p[1] - ay, apz = p[2] - az;
  const d1 = abx * apx + aby * apy + abz * apz, d2 = acx * apx + acy * apy + acz * apz;
  let s, t;
  if (d1 <= 0 && d2 <= 0) { s = 0; t = 0; } else {
    const bpx = apx - abx, bpy = apy - aby, bpz = apz - abz;
    const d3 = abx * bpx + aby * bpy + abz * bpz, d4 = acx * bpx + acy * bpy + acz * bpz;
    const cpx = apx - acx, cpy = apy - acy, cpz = apz - acz;
    const d5 = abx * cpx + aby * cpy + abz * cpz, d6 = acx * cpx + acy * cpy + acz * cpz;
    const vc = d1 * d4 - d3 * d2, vb = d5 * d2 - d1 * d6, va = d3 * d6 - d5 * d4;
    if (d3 >= 0 && d4 <= d3) { s = 1; t = 0; }
    else if (d6 >= 0 && d5 <= d6) { s = 0; t = 1; }
    else if (vc <= 0 && d1 >= 0 && d3 <= 0) { s = d1 / (d1 - d3); t = 0; }
    else if (vb <= 0 && d2 >= 0 && d6 <= 0) { s = 0; t = d2 / (d2 - d6); }
    else if (va <= 0 && d4 - d3 >= 0 && d5 - d6 >= 0) { t = (d4 - d3) / ((d4 - d3) + (d5 - d6)); s = 1 - t; }
    else { const den = 1 / (va + vb + vc); s = vb * den; t = vc * den; }
  }
  const dx = apx - s * abx - t * acx, dy = apy - s * aby - t * acy, dz = apz - s * abz - t * acz;
  return dx * dx + dy * dy + dz * dz;
}

/**
 * Distance from each point to the mesh: the nearest mesh vertex (uniform grid search), then the
 * closest point on the triangles around that vertex. An upper bound on the true point-to-surface
 * distance, exact whenever the closest surface point lies on a triangle touching the nearest
 * vertex (almost always on marching-cubes meshes, whose triangles are about one cell wide).
 *
 * points: Float64Array (N*3); vertices: Float64Array (V*3); faces: Uint32Array (F*3), same frame.
 * Returns Float64Array (N).
 */
export function pointToMeshDistances(points, vertices, faces) {
  const nv = vertices.length / 3, np = points.length / 3;
  const lo = [Infinity, Infinity, Infinity], hi = [-Infinity, -Infinity, -Infinity];
  for (let i = 0; i < nv; i++) for (let k = 0; k < 3; k++) {
    lo[k] = Math.min(lo[k], vertices[i * 3 + k]); hi[k] = Math.max(hi[k], vertices[i * 3 + k]);
  }
  // about two vertices per occupied cell on a surface: cell ~ extent / sqrt(V)
  const extent = Math.max(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]) || 1;
  const cell = extent / Math.max(1, Math.sqrt(nv / 2));
  const dims = [0, 1, 2].map((k) => Math.max(1, Math.ceil((hi[k] - lo[k]) / cell) + 1));
  const cellOf = (x, k) => Math.min(dims[k] - 1, Math.max(0, Math.floor((x - lo[k]) / cell)));
  const ncells = dims[0] * dims[1] * dims[2];
  const start = new Uint32Array(ncells + 1), order = new Uint32Array(nv), cellIdx = new Uint32Array(nv);
  for (let i = 0; i < nv; i++) {
    const c = cellOf(vertices[i * 3], 0) + dims[0] * (cellOf(vertices[i * 3 + 1], 1) + dims[1] * cellOf(vertices[i * 3 + 2], 2));
    cellIdx[i] = c; start[c + 1]++;
  }
  for (let c = 0; c < ncells; c++) start[c + 1] += start[c];
  const fill = start.slice(0, ncells);
  for (let i = 0; i < nv; i++) order[fill[cellIdx[i]]++] = i;
  // vertex -> incident faces (CSR)
  const fstart = new Uint32Array(nv + 1), forder = new Uint32Array(faces.length);
  for (let j = 0; j < faces.length; j++) fstart[faces[j] + 1]++;
  for (let i = 0; i < nv; i++) fstart[i + 1] += fstart[i];
  const ffill = fstart.slice(0, nv);
  for (let j = 0; j < faces.length; j++) forder[ffill[faces[j]]++] = (j / 3) | 0;

  const out = new Float64Array(np);
  const p = [0, 0, 0];
  const maxRing = Math.max(...dims);
  for (let q = 0; q < np; q++) {
    p[0] = points[q * 3]; p[1] = points[q * 3 + 1]; p[2] = points[q * 3 + 2];
    const c = [cellOf(p[0], 0), cellOf(p[1], 1), cellOf(p[2], 2)];
    // a point outside the grid is at least `outside` away from every cell it clamps to
    let outside2 = 0;
    for (let k = 0; k < 3; k++) { const d = Math.max(lo[k] - p[k], 0, p[k] - hi[k]); outside2 += d * d; }
    let best = Infinity, bestV = -1;
    for (let r = 0; r <= maxRing; r++) {
      for (let z = c[2] - r; z <= c[2] + r; z++) {
        if (z < 0 || z >= dims[2]) continue;
        for (let y = c[1] - r; y <= c[1] + r; y++) {
          if (y < 0 || y >= dims[1]) continue;
          for (let x = c[0] - r; x <= c[0] + r; x++) {
            if (x < 0 || x >= dims[0]) continue;
            // only the shell of the ring r cube is new
            if (Math.max(Math.abs(x - c[0]), Math.abs(y - c[1]), Math.abs(z - c[2])) !== r) continue;
            const cc = x + dims[0] * (y + dims[1] * z);
            for (let s = start[cc]; s < start[cc + 1]; s++) {
              const v = order[s] * 3;
              const dx = vertices[v] - p[0], dy = vertices[v + 1] - p[1], dz = vertices[v + 2] - p[2];
              const d2 = dx * dx + dy * dy + dz * dz;
              if (d2 < best) { best = d2; bestV = order[s]; }
            }
          }
        }
      }
      // every vertex not yet seen lies beyond ring r: at least r * cell (plus the outside gap) away
      const reach = r * cell;
      if (bestV >= 0 && best <= reach * reach + outside2) break;
    }
    for (let s = fstart[bestV]; s < fstart[bestV + 1]; s++) {
      const f = forder[s] * 3;
      const d2 = triDist2(p, vertices, faces[f] * 3, faces[f + 1] * 3, faces[f + 2] * 3);
      if (d2 < best) best = d2;
    }
    out[q] = Math.sqrt(best);
  }
  return out;
}

/** mean, median, p95, max of distances. */
export function summarize(d) {
  if (!d.length) return null;
  const sorted = Float64Array.from(d).sort();
  const at = (q) => sorted[Math.min(sorted.length - 1, Math.floor(q * (sorted.length - 1) + 0.5))];
  let sum = 0;
  for (const x of sorted) sum += x;
  return { points: sorted.length, mean: sum / sorted.length, median: at(0.5), p95: at(0.95), max: sorted[sorted.length - 1] };
}

// viridis at 5 stops (matplotlib's), linearly interpolated
const VIRIDIS = [[0.267, 0.005, 0.329], [0.229, 0.322, 0.546], [0.128, 0.567, 0.551], [0.369, 0.789, 0.383], [0.993, 0.906, 0.144]];

/** RGB in [0, 1] for t in [0, 1] (clamped). */
export function colormap(t) {
  const x = Math.min(1, Math.max(0, t)) * (VIRIDIS.length - 1);
  const i = Math.min(VIRIDIS.length - 2, Math.floor(x)), f = x - i;
  return VIRIDIS[i].map((a, k) => a + f * (VIRIDIS[i + 1][k] - a));
}

export const COLORMAP_CSS = `linear-gradient(to right, ${VIRIDIS.map((c) => `rgb(${c.map((v) => Math.round(v * 255)).join(",")})`).join(", ")})`;
