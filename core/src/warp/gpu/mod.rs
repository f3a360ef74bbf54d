//! GPU backend: four wgpu compute dispatches from one WGSL module
//! (`map.wgsl` + `resample.wgsl`): `map_main` (MLS at the grid nodes, twin of
//! `mls.rs`/`grid.rs`), `mark_main` (refinement flags, twin of
//! `NodeGrid::build`), `fine_main` (fine lattice of refined cells, twin of
//! `NodeGrid::fill_fine`) and `resample_main` (per-pixel displacement and
//! filtering, twin of `grid.rs`/`resample.rs`).
//!
//! Pixels travel as packed f32 (integer formats are converted on the CPU
//! with the same [`Sample`] conversions as the CPU path, so both backends
//! round identically). Device, pipelines and buffers live in [`GpuWarper`]
//! and are reused across frames; buffers only grow.

use super::grid::{fine_spacing, node_range};
use super::image::{ImageView, ImageViewMut, Sample};
use super::{check_views, prepare, Constraints, Filter, Rect, WarpError, WarpParams};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc};

fn gpu_err(e: impl std::fmt::Display) -> WarpError {
    WarpError::Gpu(e.to_string())
}

/// A storage buffer that grows on demand.
struct Grown {
    buf: wgpu::Buffer,
    cap: u64,
}

/// GPU context and per-frame buffers (reused while large enough).
struct Buffers {
    points: Grown,
    nodes: Grown,
    flags: Grown,
    fine: Grown,
    src: Grown,
    dst: Grown,
    readback: Grown,
    map_bind: wgpu::BindGroup,
    mark_bind: wgpu::BindGroup,
    fine_bind: wgpu::BindGroup,
    res_bind: [wgpu::BindGroup; 2],
}

/// Holds the wgpu device, both pipelines and the frame buffers.
pub struct GpuWarper {
    device: wgpu::Device,
    queue: wgpu::Queue,
    name: String,
    max_binding: u64,
    lost: Arc<AtomicBool>,
    map_pipe: wgpu::ComputePipeline,
    mark_pipe: wgpu::ComputePipeline,
    fine_pipe: wgpu::ComputePipeline,
    res_pipe: wgpu::ComputePipeline,
    map_uniform: wgpu::Buffer,
    res_uniform: wgpu::Buffer,
    bufs: Option<Buffers>,
}

impl GpuWarper {
    /// Open the first Vulkan adapter and build the pipelines. A software adapter (e.g. Mesa's
    /// lavapipe) is refused unless `allow_software`: it is slower than the CPU backend.
    pub fn new(allow_software: bool) -> Result<Self, WarpError> {
        let instance = wgpu::Instance::new(wgpu::InstanceDescriptor {
            backends: wgpu::Backends::VULKAN,
            ..wgpu::InstanceDescriptor::new_without_display_handle()
        });
        let adapter = pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions {
            power_preference: wgpu::PowerPreference::HighPerformance,
            ..Default::default()
        }))
        .map_err(|e| WarpError::Gpu(format!("no GPU adapter: {e}")))?;
        let info = adapter.get_info();
        if info.device_type == wgpu::DeviceType::Cpu && !allow_software {
            return Err(WarpError::Gpu(format!(
                "only a software Vulkan device ({}) was found",
                info.name
            )));
        }
        let limits = adapter.limits();
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("bodyreshape-warp"),
            required_limits: limits.clone(),
            ..Default::default()
        }))
        .map_err(gpu_err)?;
        let lost = Arc::new(AtomicBool::new(false));
        let flag = lost.clone();
        device.set_device_lost_callback(move |_, _| flag.store(true, Ordering::SeqCst));
        // wgpu's default handler panics; errors are caught by scopes instead.
        let flag = lost.clone();
        device.on_uncaptured_error(Arc::new(move |e| {
            eprintln!("bodyreshape warp: uncaptured GPU error: {e}");
            flag.store(true, Ordering::SeqCst);
        }));
        let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("map.wgsl + resample.wgsl"),
            source: wgpu::ShaderSource::Wgsl(
                concat!(include_str!("map.wgsl"), include_str!("resample.wgsl")).into(),
            ),
        });
        let pipe = |entry| {
            device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(entry),
                layout: None,
                module: &module,
                entry_point: Some(entry),
                compilation_options: Default::default(),
                cache: None,
            })
        };
        let (map_pipe, mark_pipe) = (pipe("map_main"), pipe("mark_main"));
        let (fine_pipe, res_pipe) = (pipe("fine_main"), pipe("resample_main"));
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(gpu_err(e));
        }
        let uniform = |size, label| {
            device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size,
                usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            })
        };
        let map_uniform = uniform(48, "map params");
        let res_uniform = uniform(48, "resample params");
        let info = adapter.get_info();
        Ok(Self {
            name: format!("{} ({:?}, {:?})", info.name, info.device_type, info.backend),
            max_binding: limits.max_storage_buffer_binding_size as u64,
            device,
            queue,
            lost,
            map_pipe,
            mark_pipe,
            fine_pipe,
            res_pipe,
            map_uniform,
            res_uniform,
            bufs: None,
        })
    }

    /// Adapter name, type and backend.
    pub fn adapter_name(&self) -> &str {
        &self.name
    }

    /// Destroy the device (see [`super::Warper::lose_device`]).
    pub fn destroy_device(&self) {
        self.device.destroy();
    }

    /// Make sure every buffer holds at least the given bytes (`[points,
    /// nodes, fine, source, destination]`); rebuild the bind groups only if
    /// one had to grow.
    fn ensure(&mut self, need: [u64; 5]) -> Result<(), WarpError> {
        if need.iter().any(|&b| b > self.max_binding) {
            return Err(WarpError::Gpu(
                "frame exceeds the adapter's storage buffer limit".into(),
            ));
        }
        // Flags: one u32 per node, half the bytes of the vec2 nodes.
        let [points, nodes, fine, src, dst] = need;
        let flags = nodes / 2;
        if let Some(b) = &self.bufs {
            let caps = [
                b.points.cap,
                b.nodes.cap,
                b.fine.cap,
                b.src.cap,
                b.dst.cap,
                b.flags.cap,
            ];
            if caps
                .iter()
                .zip([points, nodes, fine, src, dst, flags])
                .all(|(c, n)| *c >= n)
            {
                return Ok(());
            }
        }
        let old = self.bufs.take();
        let dev = &self.device;
        let max = self.max_binding.max(256);
        let grow = |old: Option<Grown>, need: u64, usage, label| match old {
            Some(g) if g.cap >= need => g,
            _ => {
                let cap = need.next_power_of_two().clamp(256, max);
                let buf = dev.create_buffer(&wgpu::BufferDescriptor {
                    label: Some(label),
                    size: cap,
                    usage,
                    mapped_at_creation: false,
                });
                Grown { buf, cap }
            }
        };
        use wgpu::BufferUsages as U;
        let mut o: [Option<Grown>; 7] = Default::default();
        if let Some(b) = old {
            o = [
                Some(b.points),
                Some(b.nodes),
                Some(b.flags),
                Some(b.fine),
                Some(b.src),
                Some(b.dst),
                Some(b.readback),
            ];
        }
        let [op, on, of, ofi, os, od, or] = o;
        let points = grow(op, points, U::STORAGE | U::COPY_DST, "points");
        let nodes = grow(on, nodes, U::STORAGE, "nodes");
        let flags = grow(of, flags, U::STORAGE | U::COPY_DST, "refine flags");
        let fine = grow(ofi, fine, U::STORAGE, "fine lattice");
        let src = grow(os, src, U::STORAGE | U::COPY_DST, "source");
        let readback = grow(or, dst, U::MAP_READ | U::COPY_DST, "readback");
        let dst = grow(od, dst, U::STORAGE | U::COPY_SRC, "destination");
        // Auto layouts hold only the bindings an entry point uses: one bind
        // group per pipeline and group, with exactly those bindings.
        let bind = |pipe: &wgpu::ComputePipeline, group, bufs: &[(u32, &wgpu::Buffer)]| {
            let entries: Vec<_> = bufs
                .iter()
                .map(|(i, b)| wgpu::BindGroupEntry {
                    binding: *i,
                    resource: b.as_entire_binding(),
                })
                .collect();
            dev.create_bind_group(&wgpu::BindGroupDescriptor {
                label: None,
                layout: &pipe.get_bind_group_layout(group),
                entries: &entries,
            })
        };
        let (u, p, n, f, fi) = (
            &self.map_uniform,
            &points.buf,
            &nodes.buf,
            &flags.buf,
            &fine.buf,
        );
        let map_bind = bind(&self.map_pipe, 0, &[(0, u), (1, p), (2, n)]);
        let mark_bind = bind(&self.mark_pipe, 0, &[(0, u), (1, p), (2, n), (3, f)]);
        let fine_bind = bind(&self.fine_pipe, 0, &[(0, u), (1, p), (3, f), (4, fi)]);
        let res_bind = [
            bind(&self.res_pipe, 0, &[(0, u), (2, n), (3, f), (4, fi)]),
            bind(
                &self.res_pipe,
                1,
                &[(0, &self.res_uniform), (1, &src.buf), (2, &dst.buf)],
            ),
        ];
        self.bufs = Some(Buffers {
            points,
            nodes,
            flags,
            fine,
            src,
            dst,
            readback,
            map_bind,
            mark_bind,
            fine_bind,
            res_bind,
        });
        Ok(())
    }

    /// Same contract as [`super::warp_cpu`]; errors other than
    /// [`WarpError::Gpu`] are input errors.
    pub fn warp<T: Sample>(
        &mut self,
        params: &WarpParams,
        constraints: &Constraints,
        src: &ImageView<T>,
        dst: &mut ImageViewMut<T>,
        window: Rect,
    ) -> Result<(), WarpError> {
        let field = prepare(params, constraints)?;
        check_views(src.layout(), dst.layout(), window)?;
        if self.lost.load(Ordering::SeqCst) {
            return Err(WarpError::Gpu("device lost".into()));
        }
        let k = params.grid_k() as i32;
        let (a0, b0, nx, ny) = node_range(window, k);
        let c = src.components();
        let sb = src.bounds();
        let packed = src.to_f32();
        let out_len = window.width() * window.height() * c;
        let pts: &[f32] = bytemuck::cast_slice(&field.points);
        let kf = fine_spacing(k);
        let m = (k / kf) as usize;
        let (fnx, fny) = ((nx - 1) * m + 1, (ny - 1) * m + 1);
        self.ensure([
            (pts.len() as u64 * 4).max(16),
            (nx * ny * 8) as u64,
            (fnx * fny * 8) as u64,
            (packed.len() * 4) as u64,
            (out_len * 4) as u64,
        ])?;
        let b = self.bufs.as_ref().expect("ensured");
        let u = |v: i32| v as u32;
        let map_params: [u32; 12] = [
            field.kind.code(),
            field.points.len() as u32,
            u(k),
            field.alpha.to_bits(),
            u(a0),
            u(b0),
            nx as u32,
            ny as u32,
            u(kf),
            fnx as u32,
            fny as u32,
            0,
        ];
        let filter = match params.filter {
            Filter::Bilinear => 0,
            Filter::Bicubic => 1,
        };
        let res_params: [u32; 12] = [
            u(window.x0),
            u(window.y0),
            window.width() as u32,
            window.height() as u32,
            u(sb.x0),
            u(sb.y0),
            u(sb.x1),
            u(sb.y1),
            c as u32,
            filter,
            0,
            0,
        ];
        let scope = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let q = &self.queue;
        q.write_buffer(&self.map_uniform, 0, bytemuck::cast_slice(&map_params));
        q.write_buffer(&self.res_uniform, 0, bytemuck::cast_slice(&res_params));
        if !pts.is_empty() {
            q.write_buffer(&b.points.buf, 0, bytemuck::cast_slice(pts));
        }
        q.write_buffer(&b.src.buf, 0, bytemuck::cast_slice(&packed));
        let mut enc = self.device.create_command_encoder(&Default::default());
        enc.clear_buffer(&b.flags.buf, 0, Some((nx * ny * 4) as u64));
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            pass.set_pipeline(&self.map_pipe);
            pass.set_bind_group(0, &b.map_bind, &[]);
            pass.dispatch_workgroups((nx as u32).div_ceil(8), (ny as u32).div_ceil(8), 1);
            if !field.points.is_empty() {
                pass.set_pipeline(&self.mark_pipe);
                pass.set_bind_group(0, &b.mark_bind, &[]);
                pass.dispatch_workgroups((field.points.len() as u32).div_ceil(64), 1, 1);
                if k > 1 {
                    pass.set_pipeline(&self.fine_pipe);
                    pass.set_bind_group(0, &b.fine_bind, &[]);
                    pass.dispatch_workgroups((fnx as u32).div_ceil(8), (fny as u32).div_ceil(8), 1);
                }
            }
            pass.set_pipeline(&self.res_pipe);
            pass.set_bind_group(0, &b.res_bind[0], &[]);
            pass.set_bind_group(1, &b.res_bind[1], &[]);
            pass.dispatch_workgroups(
                (window.width() as u32).div_ceil(16),
                (window.height() as u32).div_ceil(16),
                1,
            );
        }
        let bytes = (out_len * 4) as u64;
        enc.copy_buffer_to_buffer(&b.dst.buf, 0, &b.readback.buf, 0, bytes);
        q.submit([enc.finish()]);
        let slice = b.readback.buf.slice(..bytes);
        let (tx, rx) = mpsc::channel();
        slice.map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(gpu_err)?;
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(gpu_err(e));
        }
        rx.recv().map_err(gpu_err)?.map_err(gpu_err)?;
        {
            let mapped = slice.get_mapped_range().map_err(gpu_err)?;
            let out: &[f32] = bytemuck::cast_slice(&mapped);
            let w = window.width() * c;
            for (y, row) in dst.rows_mut(window) {
                let o = (y - window.y0) as usize * w;
                for (d, s) in row.iter_mut().zip(&out[o..o + w]) {
                    *d = T::from_f32(*s);
                }
            }
        }
        b.readback.buf.unmap();
        if self.lost.load(Ordering::SeqCst) {
            return Err(WarpError::Gpu("device lost".into()));
        }
        Ok(())
    }
}
