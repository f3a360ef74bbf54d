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
}

@group(0) @binding(0) var<uniform> P: MapParams;
@group(0) @binding(1) var<storage, read> points: array<vec4<f32>>; // px, py, ux, uy
@group(0) @binding(2) var<storage, read_write> nodes: array<vec2<f32>>;
// Per cell (indexed like its top-left node): evaluate exactly. Cleared per frame.
@group(0) @binding(3) var<storage, read_write> flags: array<atomic<u32>>;

const SNAP2: f32 = 1e-20;
const REFINE_TOL: f32 = 0.05;

fn weight(d2: f32) -> f32 {
    if (P.alpha == 1.0) {
        return 1.0 / d2;
    }
    return pow(d2, -P.alpha);
}

struct Pass2 {
    sxx: f32, sxy: f32, syy: f32,
    dxx: f32, dxy: f32, dyx: f32, dyy: f32,
}

// (M − I) d* subtracted from u*; translation where the moments are singular.
fn finish(kind: u32, ds: vec2<f32>, us: vec2<f32>, b: Pass2) -> vec2<f32> {
    var re: f32;
    var im: f32;
    if (kind == 0u) {
        let tr = b.sxx + b.syy;
        let det = b.sxx * b.syy - b.sxy * b.sxy;
        if (!(det > 1e-10 * tr * tr)) {
            return us;
        }
        let yx = (b.syy * ds.x - b.sxy * ds.y) / det;
        let yy = (b.sxx * ds.y - b.sxy * ds.x) / det;
        return vec2<f32>(us.x - (b.dxx * yx + b.dxy * yy), us.y - (b.dyx * yx + b.dyy * yy));
    } else if (kind == 1u) {
        let mu = b.sxx + b.syy;
        if (!(mu > 0.0)) {
            return us;
        }
        re = (b.dxx + b.dyy) / mu;
        im = (b.dyx - b.dxy) / mu;
    } else {
        let cr = b.sxx + b.syy + (b.dxx + b.dyy);
        let ci = b.dyx - b.dxy;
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
    // Pass 1: weights and centroids (relative to v).
    var sw = 0.0;
    var sdx = 0.0;
    var sdy = 0.0;
    var sux = 0.0;
    var suy = 0.0;
    for (var i = 0u; i < P.count; i++) {
        let p = points[i];
        let dx = p.x - v.x;
        let dy = p.y - v.y;
        let d2 = dx * dx + dy * dy;
        if (d2 < SNAP2) {
            return p.zw;
        }
        let w = weight(d2);
        sw += w;
        sdx += w * dx;
        sdy += w * dy;
        sux += w * p.z;
        suy += w * p.w;
    }
    let ds = vec2<f32>(sdx / sw, sdy / sw);
    let us = vec2<f32>(sux / sw, suy / sw);
    // Pass 2: centred moments.
    var b = Pass2(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    for (var i = 0u; i < P.count; i++) {
        let p = points[i];
        let dx = p.x - v.x;
        let dy = p.y - v.y;
        let w = weight(dx * dx + dy * dy);
        let hx = dx - ds.x;
        let hy = dy - ds.y;
        let ex = p.z - us.x;
        let ey = p.w - us.y;
        b.sxx += w * hx * hx;
        b.sxy += w * hx * hy;
        b.syy += w * hy * hy;
        b.dxx += w * ex * hx;
        b.dxy += w * ex * hy;
        b.dyx += w * ey * hx;
        b.dyy += w * ey * hy;
    }
    return finish(P.kind, ds, us, b);
}

fn node_pos(a: i32) -> f32 {
    return f32(a * P.k) + 0.5;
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
    let v = vec2<f32>(node_pos(P.a0 + i32(id.x)), node_pos(P.b0 + i32(id.y)));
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
