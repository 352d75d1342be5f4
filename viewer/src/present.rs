//! The device side of a frame after the kernel: the overflow count (a 4-byte reduction), the present pass
//! that draws the kernel's `rgba` storage buffer onto the surface texture, GPU timestamps, and the readback
//! of what was presented for a screenshot.
//!
//! Nothing of the image goes through the host: the fragment shader reads the kernel's output buffer and
//! writes the surface texture. Per frame the host writes the camera (the kernel's uniform block) and reads
//! 16 bytes of timestamps and the 4-byte overflow count; a screenshot reads the surface texture itself.
//! Every byte the viewer moves goes through [`write`] or [`map_read`], which count it into a [`Traffic`].

use anyhow::{anyhow, bail, Result};
use lalo_backends::gpu::{Gpu, ResidentKernel};
use std::borrow::Cow;
use std::time::Duration;

/// Draws a full-screen triangle; each fragment shows its pixel of the kernel's packed RGBA8 output.
const PRESENT_WGSL: &str = r#"
struct Info { width: u32, height: u32 }
@group(0) @binding(0) var<uniform> info: Info;
@group(0) @binding(1) var<storage, read> rgba: array<u32>;

@vertex
fn vs(@builtin(vertex_index) i: u32) -> @builtin(position) vec4<f32> {
    let x = f32((i << 1u) & 2u);
    let y = f32(i & 2u);
    return vec4<f32>(x * 2.0 - 1.0, 1.0 - y * 2.0, 0.0, 1.0);
}

@fragment
fn fs(@builtin(position) p: vec4<f32>) -> @location(0) vec4<f32> {
    let x = u32(p.x);
    let y = u32(p.y);
    if (x >= info.width || y >= info.height) {
        return vec4<f32>(0.0, 0.0, 0.0, 1.0);
    }
    // unorm8 -> f32 -> unorm8 is exact: each byte comes back as itself.
    return unpack4x8unorm(rgba[y * info.width + x]);
}
"#;

/// Counts the pixels whose `overflow` word is nonzero.
const COUNT_WGSL: &str = r#"
struct Info { width: u32, height: u32 }
@group(0) @binding(0) var<uniform> info: Info;
@group(0) @binding(1) var<storage, read> overflow: array<u32>;
@group(0) @binding(2) var<storage, read_write> count: atomic<u32>;

@compute @workgroup_size(256)
fn main(@builtin(global_invocation_id) g: vec3<u32>, @builtin(num_workgroups) n: vec3<u32>) {
    let i = g.y * n.x * 256u + g.x;
    if (i < info.width * info.height && overflow[i] != 0u) {
        atomicAdd(&count, 1u);
    }
}
"#;

/// Workgroups of the count pass along x at most (the adapter's per-dimension limit is at least 65,535).
const COUNT_GROUPS_X: u32 = 65_535;

/// Where the frame's copies land in the readback buffer: the two timestamps, then the overflow count.
const TIMESTAMPS_AT: u64 = 0;
const COUNT_AT: u64 = 16;

/// Bytes moved between host and device, counted where they are queued or mapped, not derived from sizes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Traffic {
    /// Host to device: the bytes of every `write_buffer`.
    pub up: u64,
    /// Device to host: the bytes of every mapped range read.
    pub down: u64,
}

/// Queues `data` for `buf` at `offset`, counting it.
pub fn write(gpu: &Gpu, t: &mut Traffic, buf: &wgpu::Buffer, offset: u64, data: &[u8]) {
    gpu.queue().write_buffer(buf, offset, data);
    t.up += data.len() as u64;
}

/// The present and count pipelines and the small buffers every frame uses.
pub struct Presenter {
    format: wgpu::TextureFormat,
    present: wgpu::RenderPipeline,
    count: wgpu::ComputePipeline,
    info: wgpu::Buffer,
    counter: wgpu::Buffer,
    queries: Option<(wgpu::QuerySet, wgpu::Buffer)>,
    readback: wgpu::Buffer,
    period_ns: f64,
}

/// The bind groups of one resident kernel, or of an image the host writes ([`Presenter::bind_image`]).
pub struct Bound {
    present: wgpu::BindGroup,
    /// The overflow count over the kernel's `overflow` output (`None` for a host image).
    count: Option<wgpu::BindGroup>,
    /// The buffer the host writes the image into (`None` for a kernel's own `rgba` output).
    image: Option<wgpu::Buffer>,
    size: (u32, u32),
}

/// What one frame measured.
#[derive(Clone, Copy, Debug)]
pub struct FrameStats {
    /// The kernel's compute pass by GPU timestamps; `None` without timestamp queries.
    pub kernel_ms: Option<f64>,
    /// Pixels whose traversal overflowed the stack.
    pub overflow_pixels: u32,
}

impl Presenter {
    /// Pipelines for a surface of `format`.
    pub fn new(gpu: &Gpu, format: wgpu::TextureFormat) -> Presenter {
        let dev = gpu.device();
        let module = |label, src: &str| {
            dev.create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some(label),
                source: wgpu::ShaderSource::Wgsl(Cow::Owned(src.to_owned())),
            })
        };
        let present_module = module("lalo present", PRESENT_WGSL);
        let present = dev.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some("lalo present"),
            layout: None,
            vertex: wgpu::VertexState {
                module: &present_module,
                entry_point: Some("vs"),
                compilation_options: Default::default(),
                buffers: &[],
            },
            primitive: wgpu::PrimitiveState::default(),
            depth_stencil: None,
            multisample: wgpu::MultisampleState::default(),
            fragment: Some(wgpu::FragmentState {
                module: &present_module,
                entry_point: Some("fs"),
                compilation_options: Default::default(),
                targets: &[Some(wgpu::ColorTargetState {
                    format,
                    blend: None,
                    write_mask: wgpu::ColorWrites::ALL,
                })],
            }),
            multiview_mask: None,
            cache: None,
        });
        let count_module = module("lalo overflow count", COUNT_WGSL);
        let count = dev.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: Some("lalo overflow count"),
            layout: None,
            module: &count_module,
            entry_point: Some("main"),
            compilation_options: Default::default(),
            cache: None,
        });
        let buffer = |label, size, usage| {
            dev.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size,
                usage,
                mapped_at_creation: false,
            })
        };
        use wgpu::BufferUsages as U;
        let info = buffer("lalo present info", 16, U::UNIFORM | U::COPY_DST);
        let counter = buffer(
            "lalo overflow count",
            4,
            U::STORAGE | U::COPY_SRC | U::COPY_DST,
        );
        let queries = gpu.has_timestamps().then(|| {
            let set = dev.create_query_set(&wgpu::QuerySetDescriptor {
                label: Some("lalo view timestamps"),
                ty: wgpu::QueryType::Timestamp,
                count: 2,
            });
            let resolve = buffer("lalo view timestamps", 16, U::QUERY_RESOLVE | U::COPY_SRC);
            (set, resolve)
        });
        let readback = buffer(
            "lalo view readback",
            COUNT_AT + 4,
            U::MAP_READ | U::COPY_DST,
        );
        Presenter {
            format,
            present,
            count,
            info,
            counter,
            queries,
            readback,
            period_ns: f64::from(gpu.queue().get_timestamp_period()),
        }
    }

    /// Binds the `rgba` and `overflow` outputs of `rk`; the image size it writes is counted in `t`.
    pub fn bind(&self, gpu: &Gpu, rk: &ResidentKernel, t: &mut Traffic) -> Result<Bound> {
        let dev = gpu.device();
        let output = |name| {
            rk.output(name)
                .ok_or_else(|| anyhow!("the kernel has no `{name}` output"))
        };
        let (rgba, overflow) = (output("rgba")?, output("overflow")?);
        // The image size, written once per kernel: frames write only the camera.
        let (w, h) = rk.grid();
        let info: Vec<u8> = [w, h, 0, 0].iter().flat_map(|v| v.to_le_bytes()).collect();
        write(gpu, t, &self.info, 0, &info);
        let present = dev.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("lalo present"),
            layout: &self.present.get_bind_group_layout(0),
            entries: &[
                entry(0, self.info.as_entire_binding()),
                entry(1, rgba.as_entire_binding()),
            ],
        });
        let count = dev.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("lalo overflow count"),
            layout: &self.count.get_bind_group_layout(0),
            entries: &[
                entry(0, self.info.as_entire_binding()),
                entry(1, overflow.as_entire_binding()),
                entry(2, self.counter.as_entire_binding()),
            ],
        });
        Ok(Bound {
            present,
            count: Some(count),
            image: None,
            size: rk.grid(),
        })
    }

    /// A buffer for an RGBA8 image of `size` that the host writes each frame ([`Presenter::show`]) and the
    /// present pass draws; the image size it writes is counted in `t`.
    pub fn bind_image(&self, gpu: &Gpu, (w, h): (u32, u32), t: &mut Traffic) -> Bound {
        let dev = gpu.device();
        let image = dev.create_buffer(&wgpu::BufferDescriptor {
            label: Some("lalo view host image"),
            size: (4 * u64::from(w) * u64::from(h)).max(4),
            usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let info: Vec<u8> = [w, h, 0, 0].iter().flat_map(|v| v.to_le_bytes()).collect();
        write(gpu, t, &self.info, 0, &info);
        let present = dev.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("lalo present host image"),
            layout: &self.present.get_bind_group_layout(0),
            entries: &[
                entry(0, self.info.as_entire_binding()),
                entry(1, image.as_entire_binding()),
            ],
        });
        Bound {
            present,
            count: None,
            image: Some(image),
            size: (w, h),
        }
    }

    /// Writes `rgba` (RGBA8 rows of the bound size) as the next image of a host-image binding, counted in `t`.
    pub fn show(&self, gpu: &Gpu, bound: &Bound, rgba: &[u8], t: &mut Traffic) -> Result<()> {
        let Some(image) = &bound.image else {
            bail!("this binding draws a kernel's own output; there is no host image to write");
        };
        let (w, h) = bound.size;
        if rgba.len() as u64 != 4 * u64::from(w) * u64::from(h) {
            bail!(
                "an image of {} bytes for a {w}x{h} binding ({} bytes)",
                rgba.len(),
                4 * u64::from(w) * u64::from(h)
            );
        }
        write(gpu, t, image, 0, rgba);
        Ok(())
    }

    /// Runs `rk` alone in one submission and waits for it: the host milliseconds from submit to done.
    /// (Lavapipe's GPU timestamps around a pass that nothing in its submission follows were found not
    /// to bracket its dispatch from the second frame on: 0.02 to 0.2 ms for a 20 ms dispatch, whatever pass
    /// was put after it; so a pass run alone is timed on the host.)
    pub fn run_waited(&self, gpu: &Gpu, rk: &ResidentKernel, timeout: Duration) -> Result<f64> {
        let mut enc = gpu
            .device()
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("lalo view pass"),
            });
        rk.encode(&mut enc, None);
        let start = std::time::Instant::now();
        let index = gpu.queue().submit([enc.finish()]);
        wait(gpu, index, timeout)?;
        Ok(start.elapsed().as_secs_f64() * 1e3)
    }

    /// The compute pass's timestamp writes, where the adapter has timestamp queries.
    fn timestamp_writes(&self) -> Option<wgpu::ComputePassTimestampWrites<'_>> {
        self.queries
            .as_ref()
            .map(|(set, _)| wgpu::ComputePassTimestampWrites {
                query_set: set,
                beginning_of_pass_write_index: Some(0),
                end_of_pass_write_index: Some(1),
            })
    }

    /// Milliseconds between the two timestamps at the start of `b`.
    fn elapsed_ms(&self, b: &[u8]) -> f64 {
        let word = |i: usize| u64::from_le_bytes(b[i..i + 8].try_into().unwrap_or_default());
        word(8).saturating_sub(word(0)) as f64 * self.period_ns / 1e6
    }

    /// Runs the kernel `rk` (with `Some`), counts its overflow, draws the bound image onto `target` and,
    /// with `capture`, copies the drawn texture into a buffer; submits. The caller presents the texture
    /// after this returns. With `None` (a host image) only the draw and the capture are recorded.
    pub fn frame(
        &self,
        gpu: &Gpu,
        rk: Option<&ResidentKernel>,
        bound: &Bound,
        target: &wgpu::Texture,
        capture: bool,
    ) -> Result<(wgpu::SubmissionIndex, Option<Capture>)> {
        let dev = gpu.device();
        let (w, h) = bound.size;
        let mut enc = dev.create_command_encoder(&wgpu::CommandEncoderDescriptor {
            label: Some("lalo view frame"),
        });
        let kernel = match (rk, &bound.count) {
            (Some(rk), Some(count)) => Some((rk, count)),
            (None, None) => None,
            _ => bail!("a kernel's frame needs its own binding, a host image's none"),
        };
        if let Some((rk, count)) = kernel {
            rk.encode(&mut enc, self.timestamp_writes());
            enc.clear_buffer(&self.counter, 0, None);
            let pixels = u64::from(w) * u64::from(h);
            let groups = pixels.div_ceil(256);
            let gx = groups.min(u64::from(COUNT_GROUPS_X)) as u32;
            let gy = groups.div_ceil(u64::from(gx.max(1))) as u32;
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("lalo overflow count"),
                timestamp_writes: None,
            });
            pass.set_pipeline(&self.count);
            pass.set_bind_group(0, count, &[]);
            pass.dispatch_workgroups(gx, gy, 1);
        }
        let view = target.create_view(&wgpu::TextureViewDescriptor::default());
        {
            let mut pass = enc.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("lalo present"),
                color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                    view: &view,
                    depth_slice: None,
                    resolve_target: None,
                    ops: wgpu::Operations {
                        load: wgpu::LoadOp::Clear(wgpu::Color::BLACK),
                        store: wgpu::StoreOp::Store,
                    },
                })],
                depth_stencil_attachment: None,
                timestamp_writes: None,
                occlusion_query_set: None,
                multiview_mask: None,
            });
            pass.set_pipeline(&self.present);
            pass.set_bind_group(0, &bound.present, &[]);
            pass.draw(0..3, 0..1);
        }
        if kernel.is_some() {
            if let Some((set, resolve)) = &self.queries {
                enc.resolve_query_set(set, 0..2, resolve, 0);
                enc.copy_buffer_to_buffer(resolve, 0, &self.readback, TIMESTAMPS_AT, 16);
            }
            enc.copy_buffer_to_buffer(&self.counter, 0, &self.readback, COUNT_AT, 4);
        }
        let capture = capture.then(|| Capture::encode(dev, &mut enc, target, self.format));
        let index = gpu.queue().submit([enc.finish()]);
        Ok((index, capture))
    }

    /// Waits for the frame's submission and reads its timestamps and overflow count: only the bytes the
    /// frame copied (20 with timestamps, else the 4 of the count), counted in `t`.
    pub fn stats(
        &self,
        gpu: &Gpu,
        index: wgpu::SubmissionIndex,
        timeout: Duration,
        t: &mut Traffic,
    ) -> Result<FrameStats> {
        wait(gpu, index, timeout)?;
        let from = if self.queries.is_some() {
            TIMESTAMPS_AT
        } else {
            COUNT_AT
        };
        let b = map_read(gpu, &self.readback, from..COUNT_AT + 4, timeout, t)?;
        let at = |i: u64| (i - from) as usize;
        let kernel_ms = self
            .queries
            .as_ref()
            .map(|_| self.elapsed_ms(&b[at(TIMESTAMPS_AT)..]));
        let c = at(COUNT_AT);
        let overflow_pixels = u32::from_le_bytes(b[c..c + 4].try_into().unwrap_or_default());
        Ok(FrameStats {
            kernel_ms,
            overflow_pixels,
        })
    }
}

fn entry(binding: u32, resource: wgpu::BindingResource<'_>) -> wgpu::BindGroupEntry<'_> {
    wgpu::BindGroupEntry { binding, resource }
}

/// A copy of the presented texture on its way to the host.
pub struct Capture {
    buffer: wgpu::Buffer,
    size: (u32, u32),
    padded_row: u32,
    bgra: bool,
}

impl Capture {
    fn encode(
        dev: &wgpu::Device,
        enc: &mut wgpu::CommandEncoder,
        target: &wgpu::Texture,
        format: wgpu::TextureFormat,
    ) -> Capture {
        let (w, h) = (target.width(), target.height());
        let padded_row = (4 * w).div_ceil(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT)
            * wgpu::COPY_BYTES_PER_ROW_ALIGNMENT;
        let buffer = dev.create_buffer(&wgpu::BufferDescriptor {
            label: Some("lalo screenshot"),
            size: u64::from(padded_row) * u64::from(h),
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        enc.copy_texture_to_buffer(
            target.as_image_copy(),
            wgpu::TexelCopyBufferInfo {
                buffer: &buffer,
                layout: wgpu::TexelCopyBufferLayout {
                    offset: 0,
                    bytes_per_row: Some(padded_row),
                    rows_per_image: Some(h),
                },
            },
            target.size(),
        );
        Capture {
            buffer,
            size: (w, h),
            padded_row,
            bgra: matches!(format, wgpu::TextureFormat::Bgra8Unorm),
        }
    }

    /// The captured texture as RGBA8 rows (top row first), once its submission is done; the bytes mapped
    /// (rows padded to the copy alignment) are counted in `t`.
    pub fn read(
        self,
        gpu: &Gpu,
        timeout: Duration,
        t: &mut Traffic,
    ) -> Result<((u32, u32), Vec<u8>)> {
        let b = map_read(gpu, &self.buffer, .., timeout, t)?;
        let (w, h) = self.size;
        let mut out = Vec::with_capacity(4 * w as usize * h as usize);
        for row in b.chunks_exact(self.padded_row as usize).take(h as usize) {
            for px in row[..4 * w as usize].chunks_exact(4) {
                if self.bgra {
                    out.extend([px[2], px[1], px[0], px[3]]);
                } else {
                    out.extend_from_slice(px);
                }
            }
        }
        Ok((self.size, out))
    }
}

/// The surface formats the present pass can write byte for byte: 8-bit unorm, no sRGB encoding.
pub fn pick_format(offered: &[wgpu::TextureFormat]) -> Result<wgpu::TextureFormat> {
    use wgpu::TextureFormat as F;
    for f in [F::Bgra8Unorm, F::Rgba8Unorm] {
        if offered.contains(&f) {
            return Ok(f);
        }
    }
    bail!(
        "the window's surface offers no 8-bit linear format (Bgra8Unorm or Rgba8Unorm), only {offered:?}: \
         the kernel's bytes cannot be shown unchanged"
    )
}

fn wait(gpu: &Gpu, index: wgpu::SubmissionIndex, timeout: Duration) -> Result<()> {
    gpu.device()
        .poll(wgpu::PollType::Wait {
            submission_index: Some(index),
            timeout: Some(timeout),
        })
        .map(|_| ())
        .map_err(|e| anyhow!("waiting for a frame: {e}"))
}

/// Maps `range` of a buffer whose copies were submitted and returns its bytes, counting them.
pub fn map_read<R: std::ops::RangeBounds<u64> + Clone>(
    gpu: &Gpu,
    buf: &wgpu::Buffer,
    range: R,
    timeout: Duration,
    t: &mut Traffic,
) -> Result<Vec<u8>> {
    let (tx, rx) = std::sync::mpsc::channel();
    buf.map_async(wgpu::MapMode::Read, range.clone(), move |r| {
        let _ = tx.send(r);
    });
    gpu.device()
        .poll(wgpu::PollType::Wait {
            submission_index: None,
            timeout: Some(timeout),
        })
        .map_err(|e| anyhow!("waiting for a readback: {e}"))?;
    rx.recv_timeout(timeout)
        .map_err(|_| anyhow!("a readback never completed"))?
        .map_err(|e| anyhow!("mapping a buffer failed: {e}"))?;
    let bytes = buf
        .get_mapped_range(range)
        .map_err(|e| anyhow!("reading a mapped buffer: {e}"))?
        .to_vec();
    buf.unmap();
    t.down += bytes.len() as u64;
    Ok(bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shaders_parse_and_validate() {
        for src in [PRESENT_WGSL, COUNT_WGSL] {
            let m = naga::front::wgsl::parse_str(src).unwrap();
            naga::valid::Validator::new(
                naga::valid::ValidationFlags::all(),
                naga::valid::Capabilities::empty(),
            )
            .validate(&m)
            .unwrap();
        }
    }

    /// A write or map outside [`write`] and [`map_read`] would move bytes the report does not count.
    #[test]
    fn every_transfer_of_the_viewer_is_counted() {
        let sources = [
            include_str!("app.rs"),
            include_str!("lib.rs"),
            include_str!("orbit.rs"),
            include_str!("present.rs"),
            include_str!("rays.rs"),
            include_str!("report.rs"),
        ];
        // Spelled in pieces so that this test does not count itself.
        for (call, counted) in [
            (concat!(".write_", "buffer("), 1),
            (concat!(".map_", "async("), 1),
            (concat!(".get_mapped_", "range("), 1),
            (concat!("create_buffer_", "init("), 0),
            (concat!("mapped_at_creation: ", "true"), 0),
        ] {
            let n: usize = sources.iter().map(|s| s.matches(call).count()).sum();
            assert_eq!(n, counted, "`{call}`");
        }
    }

    #[test]
    fn only_linear_8_bit_formats_are_taken() {
        use wgpu::TextureFormat as F;
        assert_eq!(
            pick_format(&[F::Bgra8UnormSrgb, F::Bgra8Unorm]).unwrap(),
            F::Bgra8Unorm
        );
        assert!(pick_format(&[F::Bgra8UnormSrgb]).is_err());
    }
}
