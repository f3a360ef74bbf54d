// MLS displacement at grid nodes and refinement flags. Twin of `mls.rs`
// (`MlsField::displacement`) and `grid.rs` (`node_pos`, `lerp`, `misses`,
// `mark_cells`): same passes, same operation order. Compiled together with
// `resample.wgsl` into one module (entry points `map_main`, `mark_main`,
// `resample_main`).

struct MapParams {
    kind: u32,   // FieldKind::code: 0 affine, 1 similarity, 2 rigid, 3 translation, 4 identity
    count: u32,  // constraints
    k: i32,      // node spacing (1: exact mode)
    alpha: f32,
    a0: i32,     // first node column / row (lattice index)
    b0: i32,
    nx: u32,     // node columns / rows
    ny: u32,
    kf: i32,     // fine lattice spacing (divides k)
    fnx: u32,    // fine lattice columns / rows
    fny: u32,
    pad0: u32,
}

@group(0) @binding(0) var<uniform> P: MapParams;
@group(0) @binding(1) var<storage, read> points: array<vec4<f32>>; // px, py, ux, uy
@group(0) @binding(2) var<storage, read_write> nodes: array<vec2<f32>>;
// Per cell (indexed like its top-left node): evaluate exactly. Cleared per frame.
@group(0) @binding(3) var<storage, read_write> flags: array<atomic<u32>>;
// Fine lattice over the node range; only nodes of refined cells are written.
@group(0) @binding(4) var<storage, read_write> fine: array<vec2<f32>>;

const SNAP2: f32 = 1e-20;
const REFINE_TOL: f32 = 0.05;

fn weight(d2: f32) -> f32 {
    if (P.alpha == 1.0) {
        return 1.0 / d2;
    }
    return pow(d2, -P.alpha);
}

struct Affine {
    sxx: f32, sxy: f32, syy: f32,
    dxx: f32, dxy: f32, dyx: f32, dyy: f32,
}

// Affine (M − I) d* subtracted from u*; translation where the moments are
// singular (mls.rs `finish_affine`).
fn finish_affine(ds: vec2<f32>, us: vec2<f32>, b: Affine) -> vec2<f32> {
    let tr = b.sxx + b.syy;
    let det = b.sxx * b.syy - b.sxy * b.sxy;
    if (!(det > 1e-10 * tr * tr)) {
        return us;
    }
    let yx = (b.syy * ds.x - b.sxy * ds.y) / det;
    let yy = (b.sxx * ds.y - b.sxy * ds.x) / det;
    return vec2<f32>(us.x - (b.dxx * yx + b.dxy * yy), us.y - (b.dyx * yx + b.dyy * yy));
}

// Similarity or rigid (M − I) d* subtracted from u* (mls.rs `finish_complex`).
fn finish_complex(rigid: bool, ds: vec2<f32>, us: vec2<f32>, mu: f32, dr: f32, di: f32) -> vec2<f32> {
    var re: f32;
    var im: f32;
    if (rigid) {
        let cr = mu + dr;
        let ci = di;
        let h = sqrt(cr * cr + ci * ci);
        if (!(h > 0.0)) {
            return us;
        }
        if (cr > 0.0) {
            re = -(ci * ci) / (h * (cr + h));
        } else {
            re = (cr - h) / h;
        }
        im = ci / h;
    } else {
        if (!(mu > 0.0)) {
            return us;
        }
        re = dr / mu;
        im = di / mu;
    }
    return vec2<f32>(us.x - (re * ds.x - im * ds.y), us.y - (im * ds.x + re * ds.y));
}

fn mls_displacement(v: vec2<f32>) -> vec2<f32> {
    if (P.kind == 4u) {
        return vec2<f32>(0.0, 0.0);
    }
    if (P.kind == 3u) {
        return points[0].zw;
    }
    // Raw moments relative to v (mls.rs `accumulate`): all 12 for affine,
    // the complex ones for similarity and rigid (Σw|d|² = n when α = 1).
    let affine = P.kind == 0u;
    let unit = P.alpha == 1.0;
    var a: array<f32, 12>;
    for (var j = 0; j < 12; j++) {
        a[j] = 0.0;
    }
    for (var i = 0u; i < P.count; i++) {
        let p = points[i];
        let dx = p.x - v.x;
        let dy = p.y - v.y;
        let d2 = dx * dx + dy * dy;
        if (d2 < SNAP2) {
            return p.zw;
        }
        let w = weight(d2);
        let wx = w * dx;
        let wy = w * dy;
        a[0] += w;
        a[1] += wx;
        a[2] += wy;
        a[3] += w * p.z;
        a[4] += w * p.w;
        if (affine) {
            a[5] += wx * dx;
            a[6] += wx * dy;
            a[7] += wy * dy;
            a[8] += wx * p.z;
            a[9] += wy * p.z;
            a[10] += wx * p.w;
            a[11] += wy * p.w;
        } else {
            if (!unit) {
                a[5] += w * d2;
            }
            a[6] += wx * p.z + wy * p.w;
            a[7] += wx * p.w - wy * p.z;
        }
    }
    // Centred moments (mls.rs `from_sums`).
    let ds = vec2<f32>(a[1] / a[0], a[2] / a[0]);
    let us = vec2<f32>(a[3] / a[0], a[4] / a[0]);
    if (affine) {
        let b = Affine(
            a[5] - a[1] * ds.x,
            a[6] - a[1] * ds.y,
            a[7] - a[2] * ds.y,
            a[8] - a[3] * ds.x,
            a[9] - a[3] * ds.y,
            a[10] - a[4] * ds.x,
            a[11] - a[4] * ds.y,
        );
        return finish_affine(ds, us, b);
    }
    var s = a[5];
    if (unit) {
        s = f32(P.count);
    }
    let mu = s - (a[1] * ds.x + a[2] * ds.y);
    let dr = a[6] - (a[3] * ds.x + a[4] * ds.y);
    let di = a[7] - (a[4] * ds.x - a[3] * ds.y);
    return finish_complex(P.kind == 2u, ds, us, mu, dr, di);
}

fn node_pos(a: i32, k: i32) -> f32 {
    return f32(a * k) + 0.5;
}

fn lerp2(a: vec2<f32>, b: vec2<f32>, t: f32) -> vec2<f32> {
    return a + (b - a) * t;
}

fn node(a: i32, b: i32) -> vec2<f32> {
    return nodes[u32(b - P.b0) * P.nx + u32(a - P.a0)];
}

@compute @workgroup_size(8, 8)
fn map_main(@builtin(global_invocation_id) id: vec3<u32>) {
    if (id.x >= P.nx || id.y >= P.ny) {
        return;
    }
    let v = vec2<f32>(node_pos(P.a0 + i32(id.x), P.k), node_pos(P.b0 + i32(id.y), P.k));
    nodes[id.y * P.nx + id.x] = mls_displacement(v);
}

// The grid interpolated at constraint p misses its displacement.
fn misses(p: vec4<f32>) -> bool {
    let k = f32(P.k);
    let sx = (p.x - 0.5) / k;
    let sy = (p.y - 0.5) / k;
    let fa = floor(sx);
    let fb = floor(sy);
    let a = i32(fa);
    let b = i32(fb);
    if (a < P.a0 || b < P.b0 || a + 1 >= P.a0 + i32(P.nx) || b + 1 >= P.b0 + i32(P.ny)) {
        return false;
    }
    let tx = sx - fa;
    let ty = sy - fb;
    let c0 = lerp2(node(a, b), node(a, b + 1), ty);
    let c1 = lerp2(node(a + 1, b), node(a + 1, b + 1), ty);
    let e = lerp2(c0, c1, tx) - p.zw;
    return e.x * e.x + e.y * e.y > REFINE_TOL * REFINE_TOL;
}

fn gap(v: f32, c: i32, kf: f32) -> f32 {
    let c0 = f32(c) * kf + 0.5;
    let c1 = f32(c) * kf + kf - 0.5;
    return max(max(c0 - v, v - c1), 0.0);
}

// One invocation per constraint: flag the cells within 2k of a missed one.
@compute @workgroup_size(64)
fn mark_main(@builtin(global_invocation_id) id: vec3<u32>) {
    if (id.x >= P.count || P.k <= 1) {
        return;
    }
    let p = points[id.x];
    if (!misses(p)) {
        return;
    }
    let kf = f32(P.k);
    let r = 2.0 * kf;
    let al = max(i32(floor((p.x - r - kf + 0.5) / kf)), P.a0);
    let ah = min(i32(floor((p.x + r - 0.5) / kf)), P.a0 + i32(P.nx) - 2);
    let bl = max(i32(floor((p.y - r - kf + 0.5) / kf)), P.b0);
    let bh = min(i32(floor((p.y + r - 0.5) / kf)), P.b0 + i32(P.ny) - 2);
    for (var b = bl; b <= bh; b++) {
        for (var a = al; a <= ah; a++) {
            let gx = gap(p.x, a, kf);
            let gy = gap(p.y, b, kf);
            if (gx * gx + gy * gy <= r * r) {
                atomicStore(&flags[u32(b - P.b0) * P.nx + u32(a - P.a0)], 1u);
            }
        }
    }
}

fn refined_rel(a: i32, b: i32) -> bool {
    return atomicLoad(&flags[u32(b) * P.nx + u32(a)]) != 0u;
}

// Fine node (i, j) (relative indices) borders a refined cell (grid.rs
// `fine_needed`).
fn fine_needed(i: i32, j: i32) -> bool {
    let m = P.k / P.kf;
    let cx = i32(P.nx) - 1;
    let cy = i32(P.ny) - 1;
    let a = i / m;
    let b = j / m;
    var ax = array<i32, 2>(a, -1);
    var by = array<i32, 2>(b, -1);
    if (i % m == 0 && a > 0) {
        ax[1] = a - 1;
    }
    if (j % m == 0 && b > 0) {
        by[1] = b - 1;
    }
    for (var q = 0; q < 2; q++) {
        for (var r = 0; r < 2; r++) {
            let cb = by[q];
            let ca = ax[r];
            if (cb >= 0 && cb < cy && ca >= 0 && ca < cx && refined_rel(ca, cb)) {
                return true;
            }
        }
    }
    return false;
}

@compute @workgroup_size(8, 8)
fn fine_main(@builtin(global_invocation_id) id: vec3<u32>) {
    if (id.x >= P.fnx || id.y >= P.fny) {
        return;
    }
    let i = i32(id.x);
    let j = i32(id.y);
    if (!fine_needed(i, j)) {
        return;
    }
    let m = P.k / P.kf;
    let v = vec2<f32>(node_pos(P.a0 * m + i, P.kf), node_pos(P.b0 * m + j, P.kf));
    fine[id.y * P.fnx + id.x] = mls_displacement(v);
}
