//! `bodyreshape bench warp`: the warp engine side by side with the peer
//! crate `moving-least-squares-image` and with a plain copy (the bandwidth
//! limit), on one 1080p scene with 150 body constraints.

use bodyreshape_core::warp::grid::NodeGrid;
use bodyreshape_core::warp::image::{ImageView, ImageViewMut, Sample};
use bodyreshape_core::warp::synth::{body_scene, texture};
use bodyreshape_core::warp::{
    prepare, warp_cpu, Backend, MlsField, Quality, Rect, WarpParams, Warper,
};
use clap::{Args, Subcommand};
use serde_json::{json, Value};
use std::time::Instant;

/// Benchmarks.
#[derive(Subcommand, Debug)]
pub enum Bench {
    /// Time the MLS warp (grid, exact, peer crate, copy, GPU) on a 1080p frame.
    Warp(WarpBench),
    /// Time the body tracker per stage on a clip (synthetic 720×576 by default).
    Track(crate::bench_track::TrackBench),
}

/// Options of `bench warp`.
#[derive(Args, Debug)]
pub struct WarpBench {
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Timed repetitions per measurement (the median is reported).
    #[arg(long, default_value_t = 9)]
    pub reps: usize,
    /// Number of body constraints.
    #[arg(long, default_value_t = 150)]
    pub constraints: usize,
    /// Skip the GPU backend.
    #[arg(long)]
    pub no_gpu: bool,
}

/// Run a benchmark subcommand.
pub fn run(cmd: &Bench) -> Result<(), String> {
    match cmd {
        Bench::Warp(opts) => warp(opts),
        Bench::Track(opts) => crate::bench_track::run(opts),
    }
}

/// Process CPU time (all threads) in ms, from /proc/self/stat (Linux).
pub(crate) fn cpu_ms() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // Fields after the parenthesised command name; utime, stime are 14, 15.
    let rest = stat.rsplit_once(')')?.1;
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks: f64 = f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?;
    Some(ticks * 10.0) // USER_HZ = 100
}

/// Wall time of one run of `f`, in ms.
fn once(f: &mut dyn FnMut()) -> f64 {
    let s = Instant::now();
    f();
    s.elapsed().as_secs_f64() * 1e3
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

/// Median wall time of `reps` runs of `f` after one warm-up run, and the
/// mean CPU time per run (all threads; `None` off Linux), in ms. On a busy
/// machine the wall time grows but the CPU time stays the work done.
fn time_ms(reps: usize, mut f: impl FnMut()) -> (f64, Option<f64>) {
    once(&mut f);
    let c0 = cpu_ms();
    let t: Vec<f64> = (0..reps.max(1)).map(|_| once(&mut f)).collect();
    let cpu = c0.zip(cpu_ms()).map(|(a, b)| (b - a) / t.len() as f64);
    (median(t), cpu)
}

/// `f` and `g` run alternately `reps` times after one warm-up each, so both
/// see the same machine state: their median wall times and the median of
/// the per-pair ratios f/g, in ms.
fn time_pair(reps: usize, mut f: impl FnMut(), mut g: impl FnMut()) -> (f64, f64, f64) {
    once(&mut f);
    once(&mut g);
    let (mut tf, mut tg, mut ratio) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..reps.max(1) {
        let (a, b) = (once(&mut f), once(&mut g));
        tf.push(a);
        tg.push(b);
        ratio.push(a / b);
    }
    (median(tf), median(tg), median(ratio))
}

fn frame<T: Sample>(r: Rect, c: usize, full: f32) -> Vec<T> {
    let mut v = Vec::with_capacity(r.width() * r.height() * c);
    for y in r.y0..r.y1 {
        for x in r.x0..r.x1 {
            v.extend((0..c).map(|ch| T::from_f32(texture(x, y, ch) * full)));
        }
    }
    v
}

/// Max |grid − exact| displacement over every other pixel (odd coordinates,
/// so never only on nodes), in px.
fn grid_error(field: &MlsField, r: Rect, k: u32) -> f64 {
    let g = NodeGrid::build(field, r, k);
    let mut worst = 0f32;
    for y in (r.y0 + 1..r.y1).step_by(2) {
        for x in (r.x0 + 1..r.x1).step_by(2) {
            let e = field.displacement([x as f32 + 0.5, y as f32 + 0.5]);
            let d = g.displacement(x, y);
            worst = worst.max(((e[0] - d[0]).powi(2) + (e[1] - d[1]).powi(2)).sqrt());
        }
    }
    worst as f64
}

fn warp(opts: &WarpBench) -> Result<(), String> {
    let (w, h) = (1920u32, 1080u32);
    let scene = body_scene(w, h, opts.constraints, 0.1, 1);
    let r = scene.frame;
    let cons = &scene.constraints;
    let grid = WarpParams::default();
    let exact = WarpParams {
        quality: Quality::Exact,
        ..grid
    };
    let field = prepare(&grid, cons).map_err(|e| e.to_string())?;
    let e = |e: bodyreshape_core::warp::WarpError| e.to_string();

    // RGBA f32: grid, exact, copy.
    let src = frame::<f32>(r, 4, 1.0);
    let sv = ImageView::packed(&src, r, 4).map_err(e)?;
    let mut dst = vec![0f32; src.len()];
    let run = |p: &WarpParams, dst: &mut [f32]| {
        let mut dv = ImageViewMut::packed(dst, r, 4).expect("packed view");
        warp_cpu(p, cons, &sv, &mut dv, r).expect("valid warp");
    };
    // CPU time of the grid alone (the alternated runs below mix in the copy).
    let (_, grid_f32_cpu) = time_ms(opts.reps, || run(&grid, &mut dst));
    let (exact_f32, _) = time_ms(opts.reps.min(3), || run(&exact, &mut dst));
    // Grid and copy alternate, into their own outputs.
    let mut copy_dst = vec![0f32; src.len()];
    let (grid_f32, copy_f32, grid_vs_copy) = time_pair(
        opts.reps,
        || run(&grid, &mut dst),
        || copy_dst.copy_from_slice(std::hint::black_box(&src)),
    );

    // RGB u8: ours vs the peer on the same frame and constraints.
    let src8 = frame::<u8>(r, 3, 255.0);
    let sv8 = ImageView::packed(&src8, r, 3).map_err(e)?;
    let mut dst8 = vec![0u8; src8.len()];
    let (grid_u8, grid_u8_cpu) = time_ms(opts.reps, || {
        let mut dv = ImageViewMut::packed(&mut dst8, r, 3).expect("packed view");
        warp_cpu(&grid, cons, &sv8, &mut dv, r).expect("valid warp");
    });
    let (copy_u8, _) = time_ms(opts.reps, || {
        dst8.copy_from_slice(std::hint::black_box(&src8))
    });
    let k = grid.grid_k();
    let grid_err = grid_error(&field, r, k);
    // The map alone (nodes, refinement flags, fine lattice).
    let (map_ms, map_cpu) = time_ms(opts.reps, || {
        std::hint::black_box(NodeGrid::build(&field, r, k));
    });
    // The peer at our k, and at the coarsest subresolution whose error is no
    // larger than ours (its grid has no refinement, so it needs a finer one).
    let peer = peer::measure(&src8, w, h, cons, k, &field, opts.reps);
    let peer_equal = peer.as_ref().and_then(|p| {
        if p.max_error <= grid_err {
            return None;
        }
        (1..k).rev().find_map(|f| {
            let q = peer::measure(&src8, w, h, cons, f, &field, opts.reps.min(3))?;
            (q.max_error <= grid_err).then_some((f, q))
        })
    });

    // GPU, when an adapter exists.
    let gpu = if opts.no_gpu {
        Value::Null
    } else {
        match Warper::new(Backend::Gpu) {
            Ok(mut wp) => {
                let (ms, _) = time_ms(opts.reps, || {
                    let mut dv = ImageViewMut::packed(&mut dst, r, 4).expect("packed view");
                    wp.warp(&grid, cons, &sv, &mut dv, r).expect("valid warp");
                });
                json!({ "adapter": wp.device_name(), "grid_rgba_f32_ms": ms })
            }
            Err(err) => json!({ "adapter": Value::Null, "error": err.to_string() }),
        }
    };

    let mut out = json!({
        "frame": { "width": w, "height": h },
        "constraints": cons.src.len(),
        "threads": rayon::current_num_threads(),
        "grid_k": k,
        "rgba_f32": {
            "grid_ms": grid_f32, "grid_cpu_ms": grid_f32_cpu, "exact_ms": exact_f32, "copy_ms": copy_f32
        },
        "rgb_u8": { "grid_ms": grid_u8, "grid_cpu_ms": grid_u8_cpu, "copy_ms": copy_u8 },
        "grid_map_ms": map_ms,
        "grid_map_cpu_ms": map_cpu,
        "grid_max_error_px": grid_err,
        "grid_vs_copy": grid_vs_copy,
        "gpu": gpu,
    });
    if let Some(p) = peer {
        out["rgb_u8"]["peer_ms"] = json!(p.ms);
        out["rgb_u8"]["peer_cpu_ms"] = json!(p.cpu_ms);
        out["peer"] = json!({
            "crate": "moving-least-squares-image 0.1 (reverse_sparse, rayon)",
            "subresolution": k,
            "max_error_px": p.max_error,
        });
        out["grid_vs_peer_same_k"] = json!(grid_u8 / p.ms);
        // Equal or lower error: the peer at our k if that is accurate enough.
        let (f, q) = peer_equal.unwrap_or((k, p));
        out["peer_equal_error"] = json!({
            "subresolution": f, "ms": q.ms, "cpu_ms": q.cpu_ms, "max_error_px": q.max_error
        });
        out["grid_vs_peer"] = json!(grid_u8 / q.ms);
    }
    if opts.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&out).map_err(|e| e.to_string())?
        );
    } else {
        print_table(&out);
    }
    Ok(())
}

fn print_table(v: &Value) {
    println!(
        "warp bench: {}x{}, {} constraints, {} threads, grid k = {}",
        v["frame"]["width"], v["frame"]["height"], v["constraints"], v["threads"], v["grid_k"]
    );
    let ms = |x: &Value| {
        x.as_f64()
            .map_or("-".to_string(), |m| format!("{m:8.2} ms"))
    };
    println!(
        "  RGBA f32  grid   {}  (CPU {})",
        ms(&v["rgba_f32"]["grid_ms"]),
        ms(&v["rgba_f32"]["grid_cpu_ms"])
    );
    println!("  RGBA f32  exact  {}", ms(&v["rgba_f32"]["exact_ms"]));
    println!(
        "  grid map only    {}  (CPU {})",
        ms(&v["grid_map_ms"]),
        ms(&v["grid_map_cpu_ms"])
    );
    println!("  RGBA f32  copy   {}", ms(&v["rgba_f32"]["copy_ms"]));
    println!(
        "  RGB u8    grid   {}  (CPU {})",
        ms(&v["rgb_u8"]["grid_ms"]),
        ms(&v["rgb_u8"]["grid_cpu_ms"])
    );
    println!(
        "  RGB u8    peer   {}  (CPU {})",
        ms(&v["rgb_u8"]["peer_ms"]),
        ms(&v["rgb_u8"]["peer_cpu_ms"])
    );
    println!("  RGB u8    copy   {}", ms(&v["rgb_u8"]["copy_ms"]));
    println!(
        "  grid max error   {:.4} px, peer {}",
        v["grid_max_error_px"].as_f64().unwrap_or(f64::NAN),
        v["peer"]["max_error_px"]
    );
    let pe = &v["peer_equal_error"];
    println!(
        "  peer at equal error: subresolution {}, {} (error {} px)",
        pe["subresolution"],
        ms(&pe["ms"]),
        pe["max_error_px"]
    );
    println!(
        "  grid_vs_peer {}  grid_vs_peer_same_k {}  grid_vs_copy {}",
        v["grid_vs_peer"], v["grid_vs_peer_same_k"], v["grid_vs_copy"]
    );
    if let Some(a) = v["gpu"]["adapter"].as_str() {
        println!(
            "  GPU [{a}] grid RGBA f32 {}",
            ms(&v["gpu"]["grid_rgba_f32_ms"])
        );
    }
}

/// The peer crate, when built with the `peer-bench` feature.
mod peer {
    use super::*;

    pub struct Peer {
        pub ms: f64,
        pub cpu_ms: Option<f64>,
        pub max_error: f64,
    }

    #[cfg(feature = "peer-bench")]
    pub fn measure(
        src8: &[u8],
        w: u32,
        h: u32,
        cons: &bodyreshape_core::warp::Constraints,
        factor: u32,
        field: &MlsField,
        reps: usize,
    ) -> Option<Peer> {
        use moving_least_squares::deform_rigid;
        use moving_least_squares_image::reverse_sparse;
        let img = image023::RgbImage::from_raw(w, h, src8.to_vec())?;
        let s: Vec<(f32, f32)> = cons.src.iter().map(|p| (p[0], p[1])).collect();
        let t: Vec<(f32, f32)> = cons.dst.iter().map(|p| (p[0], p[1])).collect();
        let (ms, cpu_ms) = time_ms(reps, || {
            std::hint::black_box(reverse_sparse(&img, &s, &t, factor, deform_rigid));
        });
        // Its map: rigid MLS (t → s) at pixel coordinates (x, y) on nodes every
        // `factor` px, bilinear in between, as `reverse_sparse` computes it;
        // compared with our exact map at the same points.
        let (nx, ny) = ((w - 1) / factor + 2, (h - 1) / factor + 2);
        let nodes: Vec<(f32, f32)> = (0..ny * nx)
            .map(|i| {
                deform_rigid(
                    &t,
                    &s,
                    (((i % nx) * factor) as f32, ((i / nx) * factor) as f32),
                )
            })
            .collect();
        let node = |u: u32, v: u32| nodes[(v * nx + u) as usize];
        let mut worst = 0f64;
        for y in (1..h).step_by(2) {
            let (v, fy) = (y / factor, (y % factor) as f32 / factor as f32);
            for x in (1..w).step_by(2) {
                let (u, fx) = (x / factor, (x % factor) as f32 / factor as f32);
                let (a, b) = (node(u, v), node(u + 1, v));
                let (c, d) = (node(u, v + 1), node(u + 1, v + 1));
                let lerp = |p: f32, q: f32, f: f32| p + (q - p) * f;
                let px = lerp(lerp(a.0, b.0, fx), lerp(c.0, d.0, fx), fy);
                let py = lerp(lerp(a.1, b.1, fx), lerp(c.1, d.1, fx), fy);
                let o = field.displacement([x as f32, y as f32]);
                let (ex, ey) = (px - (x as f32 + o[0]), py - (y as f32 + o[1]));
                worst = worst.max(((ex * ex + ey * ey) as f64).sqrt());
            }
        }
        Some(Peer {
            ms,
            cpu_ms,
            max_error: worst,
        })
    }

    #[cfg(not(feature = "peer-bench"))]
    pub fn measure(
        _: &[u8],
        _: u32,
        _: u32,
        _: &bodyreshape_core::warp::Constraints,
        _: u32,
        _: &MlsField,
        _: usize,
    ) -> Option<Peer> {
        eprintln!("peer benchmark not built (feature `peer-bench`)");
        None
    }
}
