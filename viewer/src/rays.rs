//! `lalo view --rays` and `--ray-order shuffled`: a ray set made on the host from each frame's primary hits
//! and traced by a second kernel kept on the device, the image composed on the host and drawn by the present
//! pass, exactly as `lalo render` makes it.
//!
//! Per frame: the camera kernel runs (timed on the host, as each pass here is), its outputs are read back, the ray set is generated
//! ([`RaySet::for_frame`]) and written into the ray kernel's `rays` input, the ray kernel runs (timed), its
//! outputs are read back and the image ([`rays::frame_image`]) is written for the present pass. Every byte is
//! counted into the frame's [`Traffic`]: this mode moves the frame through the host, and the report says how
//! much.

use crate::present::{Bound, Presenter, Traffic};
use anyhow::{anyhow, Result};
use lalo_backends::gpu::{Gpu, GpuRunOptions, ResidentKernel};
use lalo_raytrace::bvh::Bvh;
use lalo_raytrace::camera::Camera;
use lalo_raytrace::kernel::{self, KernelFrame};
use lalo_raytrace::pipeline::{self, GpuKernel, RaysReport, RenderConfig};
use lalo_raytrace::rays::{self, RayKind, RaySet};
use lalo_raytrace::reference::MISS;
use lalo_raytrace::{hit_checksum, Scene};
use std::time::Duration;

/// The ray kernel on the device and the image binding it is shown through.
pub struct RayStage {
    /// The ray kernel as built.
    pub gk: GpuKernel,
    rk: ResidentKernel,
    bound: Bound,
}

/// What one frame's ray set measured.
pub struct Traced {
    /// The ray kernel's pass, host time from submit to done ([`Presenter::run_waited`]).
    pub kernel_ms: f64,
    /// Pixels whose camera ray or secondary rays overflowed the stack.
    pub overflow_pixels: u32,
    /// The rays traced, with the camera pass's time, as `lalo render`'s report gives them.
    pub report: RaysReport,
}

impl RayStage {
    /// Builds and uploads the kernel that traces `cfg.rays` (resolved) at `cfg`'s size, with room for the
    /// most rays a frame can make, and a host image to show; the bytes written counted in `t`.
    pub fn new(
        gpu: &Gpu,
        presenter: &Presenter,
        cfg: &RenderConfig,
        (scene, bvh, camera): (&Scene, &Bvh, &Camera),
        t: &mut Traffic,
    ) -> Result<RayStage> {
        let (w, h) = (cfg.width, cfg.height);
        let capacity = w as usize * h as usize * cfg.rays.per_hit() as usize;
        let gk = pipeline::gpu_ray_kernel(cfg, scene, bvh, camera, capacity)?;
        let opts = GpuRunOptions {
            timeout: cfg.timeout,
            ..GpuRunOptions::default()
        };
        let rk = gpu
            .resident(&gk.kernel, &gk.shader, &gk.inputs, &opts)
            .map_err(|e| anyhow!("{e}"))?;
        t.up += rk.uploaded_bytes();
        let bound = presenter.bind_image(gpu, (w, h), t);
        Ok(RayStage { gk, rk, bound })
    }

    /// The binding the present pass draws.
    pub fn bound(&self) -> &Bound {
        &self.bound
    }

    /// One frame: the camera kernel `primary` (its camera already written), then the rays of `kind` from
    /// its hits in `order`, then the image written for the present pass.
    #[allow(clippy::too_many_arguments)]
    pub fn frame(
        &self,
        gpu: &Gpu,
        presenter: &Presenter,
        primary: (&GpuKernel, &ResidentKernel),
        (scene, camera): (&Scene, &Camera),
        kind: RayKind,
        order: rays::RayOrder,
        timeout: Duration,
        t: &mut Traffic,
    ) -> Result<Traced> {
        let (pgk, prk) = primary;
        let (w, h) = prk.grid();
        let primary_ms = presenter.run_waited(gpu, prk, timeout)?;
        let frame = read(gpu, prk, t)?;
        let set = RaySet::for_frame(
            kind,
            order,
            scene,
            camera,
            w,
            h,
            &frame.ids,
            &frame.depth(),
            pgk.origin,
        )?;
        let buffer = set.buffer_on(self.rk.grid())?;
        t.up += self
            .rk
            .write_input(gpu, "rays", &buffer)
            .map_err(|e| anyhow!("{e}"))?;
        let kernel_ms = presenter.run_waited(gpu, &self.rk, timeout)?;
        let traced = read(gpu, &self.rk, t)?;
        let ids = set.unpermute(&traced.ids)?;
        let overflow = set.unpermute(&traced.overflow)?;
        let (rgba, marked) = rays::frame_image(
            &set,
            scene,
            (w, h),
            (&frame.ids, &frame.overflow),
            (&ids, &overflow),
        );
        presenter.show(gpu, &self.bound, &rgba, t)?;
        let report = RaysReport {
            kind: set.kind.to_string(),
            order: set.order.name(),
            count: set.len(),
            primary_hits: frame.ids.iter().filter(|&&id| id != MISS).count(),
            skipped: set.skipped,
            hits: ids.iter().filter(|&&id| id != MISS).count(),
            primary_ms: Some(primary_ms),
            hit_checksum: hit_checksum(&ids),
        };
        Ok(Traced {
            kernel_ms,
            overflow_pixels: marked.iter().filter(|&&o| o).count() as u32,
            report,
        })
    }
}

/// Reads every output of `rk` back (the runtime maps each whole), counted in `t`.
fn read(gpu: &Gpu, rk: &ResidentKernel, t: &mut Traffic) -> Result<KernelFrame> {
    let outputs = rk.read_outputs(gpu).map_err(|e| anyhow!("{e}"))?;
    t.down += output_bytes(rk);
    kernel::decode(&outputs)
}

/// The bytes of `rk`'s output buffers, as [`ResidentKernel::read_outputs`] maps them.
pub fn output_bytes(rk: &ResidentKernel) -> u64 {
    rk.kernel()
        .outputs
        .iter()
        .filter_map(|o| rk.output(&o.name))
        .map(|b| b.size())
        .sum()
}
