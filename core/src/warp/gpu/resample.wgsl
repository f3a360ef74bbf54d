// Per-pixel displacement from the node grid and backward resampling. Twin of
// `grid.rs` (`cell`, `NodeGrid::displacement`) and `resample.rs` (`fetch`,
// `bilinear`, `cubic_weights`, `bicubic`, `Block::locate`). Outside the source
// bounds samples are transparent black. Appended to `map.wgsl` (uses its
// `P`, `nodes`, `flags`, `fine`, `node`, `lerp2` and `refined_rel`).

struct ResParams {
    wx0: i32,    // render window origin and size
    wy0: i32,
    ww: u32,
    wh: u32,
    sx0: i32,    // source bounds (half open)
    sy0: i32,
    sx1: i32,
    sy1: i32,
    comps: u32,  // 1, 3 or 4
    filt: u32,   // 0 bilinear, 1 bicubic
    pad0: u32,
    pad1: u32,
}

@group(1) @binding(0) var<uniform> R: ResParams;
@group(1) @binding(1) var<storage, read> src: array<f32>;   // packed source, comps per pixel
@group(1) @binding(2) var<storage, read_write> dst: array<f32>; // packed window, comps per pixel

fn lerp4(a: vec4<f32>, b: vec4<f32>, t: f32) -> vec4<f32> {
    return a + (b - a) * t;
}

// Floor division by k > 0 (i32 `div_euclid`).
fn floor_div(x: i32, k: i32) -> i32 {
    let q = x / k;
    if (x < 0 && q * k != x) {
        return q - 1;
    }
    return q;
}

fn cell_frac(x: i32, a: i32, k: i32) -> f32 {
    return f32(x - a * k) / f32(k);
}

// Fine-lattice interpolation in a refined cell (grid.rs `fine_at`).
fn fine_at(x: i32, y: i32) -> vec2<f32> {
    let m = P.k / P.kf;
    let i = floor_div(x, P.kf);
    let tx = cell_frac(x, i, P.kf);
    let j = floor_div(y, P.kf);
    let ty = cell_frac(y, j, P.kf);
    let o = u32(j - P.b0 * m) * P.fnx + u32(i - P.a0 * m);
    let c0 = lerp2(fine[o], fine[o + P.fnx], ty);
    let c1 = lerp2(fine[o + 1u], fine[o + P.fnx + 1u], ty);
    return lerp2(c0, c1, tx);
}

fn node_displacement(x: i32, y: i32) -> vec2<f32> {
    let b = floor_div(y, P.k);
    let ty = cell_frac(y, b, P.k);
    let a = floor_div(x, P.k);
    let tx = cell_frac(x, a, P.k);
    if (refined_rel(a - P.a0, b - P.b0)) {
        return fine_at(x, y);
    }
    let r0 = lerp2(node(a, b), node(a + 1, b), tx);
    let r1 = lerp2(node(a, b + 1), node(a + 1, b + 1), tx);
    return lerp2(r0, r1, ty);
}

fn fetch(x: i32, y: i32) -> vec4<f32> {
    var p = vec4<f32>(0.0);
    if (x < R.sx0 || x >= R.sx1 || y < R.sy0 || y >= R.sy1) {
        return p;
    }
    let base = (u32(y - R.sy0) * u32(R.sx1 - R.sx0) + u32(x - R.sx0)) * R.comps;
    for (var c = 0u; c < R.comps; c++) {
        p[c] = src[base + c];
    }
    return p;
}

fn bilinear(s: vec2<f32>) -> vec4<f32> {
    let f = floor(s);
    let t = s - f;
    let i = vec2<i32>(f);
    let top = lerp4(fetch(i.x, i.y), fetch(i.x + 1, i.y), t.x);
    let bot = lerp4(fetch(i.x, i.y + 1), fetch(i.x + 1, i.y + 1), t.x);
    return lerp4(top, bot, t.y);
}

fn cubic_weights(t: f32) -> vec4<f32> {
    return vec4<f32>(
        ((-0.5 * t + 1.0) * t - 0.5) * t,
        (1.5 * t - 2.5) * t * t + 1.0,
        ((-1.5 * t + 2.0) * t + 0.5) * t,
        (0.5 * t - 0.5) * t * t,
    );
}

fn bicubic(s: vec2<f32>) -> vec4<f32> {
    let f = floor(s);
    let wx = cubic_weights(s.x - f.x);
    let wy = cubic_weights(s.y - f.y);
    let i = vec2<i32>(f);
    var acc = vec4<f32>(0.0);
    for (var j = 0; j < 4; j++) {
        var row = vec4<f32>(0.0);
        for (var k = 0; k < 4; k++) {
            row += wx[k] * fetch(i.x - 1 + k, i.y - 1 + j);
        }
        acc += wy[j] * row;
    }
    return acc;
}

@compute @workgroup_size(16, 16)
fn resample_main(@builtin(global_invocation_id) id: vec3<u32>) {
    if (id.x >= R.ww || id.y >= R.wh) {
        return;
    }
    let x = R.wx0 + i32(id.x);
    let y = R.wy0 + i32(id.y);
    let d = node_displacement(x, y);
    let s = vec2<f32>(f32(x) + d.x, f32(y) + d.y);
    var v = vec4<f32>(0.0);
    if (abs(s.x) < 1.0e9 && abs(s.y) < 1.0e9) {
        if (R.filt == 0u) {
            v = bilinear(s);
        } else {
            v = bicubic(s);
        }
    }
    let o = (id.y * R.ww + id.x) * R.comps;
    for (var c = 0u; c < R.comps; c++) {
        dst[o + c] = v[c];
    }
}
