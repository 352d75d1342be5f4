//! Dispatch and timing: how a run is split into dispatches, the timed dispatch loop, and its statistics.

use super::buffers::Uploaded;
use super::{error, ms, tiles, Gpu, GpuError, GpuRunOptions};
use crate::inputs::Inputs;
use lalo_ir::{Kernel, ScratchLayout};
use std::time::Instant;

/// Median and range of repeated measurements, in milliseconds.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Stats {
    /// The median (the mean of the middle two for an even count).
    pub median: f64,
    /// The smallest.
    pub min: f64,
    /// The largest.
    pub max: f64,
}

impl Stats {
    /// The statistics of `samples` (all zero when there are none).
    pub fn of(samples: &[f64]) -> Stats {
        if samples.is_empty() {
            return Stats::default();
        }
        let mut s = samples.to_vec();
        s.sort_by(f64::total_cmp);
        let n = s.len();
        let median = if n % 2 == 1 {
            s[n / 2]
        } else {
            (s[n / 2 - 1] + s[n / 2]) / 2.0
        };
        Stats {
            median,
            min: s[0],
            max: s[n - 1],
        }
    }
}

/// Where dispatch times come from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TimingSource {
    /// GPU timestamp queries at the start and end of the compute pass.
    Timestamp,
    /// Host time around submit and wait.
    Host,
}

impl TimingSource {
    /// `timestamp` or `host`.
    pub fn name(self) -> &'static str {
        match self {
            TimingSource::Timestamp => "timestamp",
            TimingSource::Host => "host",
        }
    }
}

/// How long a run took.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Timing {
    /// Host time to write the uniform block and inputs and wait for the copy.
    pub upload_ms: f64,
    /// The timed dispatches (all tiles of one run together).
    pub dispatch_ms: Stats,
    /// Host time to copy the outputs to mappable buffers, map and read them.
    pub readback_ms: f64,
    /// Where `dispatch_ms` comes from.
    pub source: TimingSource,
}

impl Gpu {
    /// The dispatches of one run: the workgroup-count tiling, and for scratch over the binding limit the
    /// thread-major tiling (or, for interleaved scratch, the error that says why there is none).
    pub(super) fn dispatch_plan(
        &self,
        k: &Kernel,
        inputs: &Inputs,
        wg: (u32, u32),
        limits: &wgpu::Limits,
        o: &GpuRunOptions,
    ) -> Result<tiles::Plan, GpuError> {
        let max_groups = limits.max_compute_workgroups_per_dimension;
        let invocations = inputs.invocations();
        let whole = || tiles::Plan {
            tiles: tiles::plan(inputs.grid, wg, max_groups),
            scratch_invocations: invocations,
        };
        let Some(s) = k.scratch else {
            return Ok(whole());
        };
        if s.layout == ScratchLayout::Workgroup {
            // Workgroup memory: one workgroup's slabs, within the adapter's limit for a workgroup.
            let (size, limit) = (
                s.workgroup_bytes(),
                u64::from(limits.max_compute_workgroup_storage_size),
            );
            if size > limit {
                return Err(GpuError::BufferTooLarge {
                    kernel: k.name.clone(),
                    buffer: "workgroup stack".into(),
                    size,
                    limit,
                    limit_name: "max_compute_workgroup_storage_size",
                    adapter: self.adapter.name.clone(),
                    note: format!(
                        "; {} words per invocation for {} invocations (a smaller stack, or global-stack, fits)",
                        s.per_invocation,
                        lalo_ir::WORKGROUP_INVOCATIONS
                    )
                    .into(),
                });
            }
            return Ok(whole());
        }
        let (limit, limit_name) = scratch_limit(limits, o);
        let size = s.bytes(invocations);
        if size <= limit {
            return Ok(whole());
        }
        let too_large = |note: String| GpuError::BufferTooLarge {
            kernel: k.name.clone(),
            buffer: "scratch".into(),
            size,
            limit,
            limit_name,
            adapter: self.adapter.name.clone(),
            note: note.into(),
        };
        match s.layout {
            ScratchLayout::Interleaved => Err(too_large(
                "; the interleaved layout spreads every invocation's slab over the whole buffer, so it needs \
                 the whole scratch buffer in one binding (the thread-major layout, `layout=thread-major`, is \
                 split into dispatches that fit)"
                    .into(),
            )),
            ScratchLayout::Workgroup => unreachable!("workgroup memory is planned above"),
            ScratchLayout::ThreadMajor => {
                let slab = u64::from(s.per_invocation) * 4;
                tiles::plan_scratch(inputs.grid, wg, max_groups, s.per_invocation, limit / slab)
                    .map_err(|e| {
                        too_large(format!(
                            "; even split into dispatches it does not fit: {}, {} of scratch",
                            e.what,
                            error::bytes(e.invocations * slab)
                        ))
                    })
            }
        }
    }

    /// Binds each tile's buffers and runs the warm-up and timed dispatches; the timed runs' milliseconds.
    pub(super) fn dispatch(
        &self,
        k: &Kernel,
        up: &Uploaded,
        tiles: &[tiles::Tile],
        pipeline: &wgpu::ComputePipeline,
        o: &GpuRunOptions,
    ) -> Result<Vec<f64>, GpuError> {
        let dev = &self.device;
        let groups = self.bind_groups(up, tiles.len(), pipeline);

        let stamps = self.timestamps.then(|| {
            let set = dev.create_query_set(&wgpu::QuerySetDescriptor {
                label: Some("lalo timestamps"),
                ty: wgpu::QueryType::Timestamp,
                count: 2,
            });
            let resolve = dev.create_buffer(&wgpu::BufferDescriptor {
                label: Some("timestamps"),
                size: 16,
                usage: wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC,
                mapped_at_creation: false,
            });
            let read = dev.create_buffer(&wgpu::BufferDescriptor {
                label: Some("timestamps read"),
                size: 16,
                usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            });
            (set, resolve, read)
        });
        let period_ns = f64::from(self.queue.get_timestamp_period());

        let repeats = o.repeats.max(1);
        let mut samples = Vec::with_capacity(repeats as usize);
        for run in 0..o.warmup + repeats {
            let mut enc = dev.create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("lalo dispatch"),
            });
            {
                let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                    label: Some(&k.name),
                    timestamp_writes: stamps.as_ref().map(|(set, _, _)| {
                        wgpu::ComputePassTimestampWrites {
                            query_set: set,
                            beginning_of_pass_write_index: Some(0),
                            end_of_pass_write_index: Some(1),
                        }
                    }),
                });
                pass.set_pipeline(pipeline);
                for (t, g) in tiles.iter().zip(&groups) {
                    pass.set_bind_group(0, g, &[]);
                    pass.dispatch_workgroups(t.groups.0, t.groups.1, 1);
                }
            }
            if let Some((set, resolve, read)) = &stamps {
                enc.resolve_query_set(set, 0..2, resolve, 0);
                enc.copy_buffer_to_buffer(resolve, 0, read, 0, 16);
            }
            let start = Instant::now();
            let index = self.queue.submit([enc.finish()]);
            self.wait(k, index, o.timeout, "dispatch")?;
            let host = ms(start.elapsed());
            if run < o.warmup {
                continue;
            }
            match &stamps {
                Some((_, _, read)) => {
                    let b = self.read_buffer(k, read, o.timeout)?;
                    let t0 = u64::from_le_bytes(b[0..8].try_into().unwrap_or_default());
                    let t1 = u64::from_le_bytes(b[8..16].try_into().unwrap_or_default());
                    samples.push(t1.saturating_sub(t0) as f64 * period_ns / 1e6);
                }
                None => samples.push(host),
            }
        }
        Ok(samples)
    }

    /// One bind group per tile: its slice of the uniform buffer, then every storage buffer.
    pub(super) fn bind_groups(
        &self,
        up: &Uploaded,
        tiles: usize,
        pipeline: &wgpu::ComputePipeline,
    ) -> Vec<wgpu::BindGroup> {
        let (params_stride, params_bytes) = (up.params_stride, up.params_bytes);
        (0..tiles)
            .map(|i| {
                let mut entries = vec![wgpu::BindGroupEntry {
                    binding: 0,
                    resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                        buffer: &up.uniform,
                        offset: i as u64 * params_stride,
                        size: wgpu::BufferSize::new(params_bytes),
                    }),
                }];
                entries.extend(up.buffers.iter().enumerate().map(|(j, buf)| {
                    wgpu::BindGroupEntry {
                        binding: j as u32 + 1,
                        resource: buf.as_entire_binding(),
                    }
                }));
                self.device.create_bind_group(&wgpu::BindGroupDescriptor {
                    label: Some("lalo tile"),
                    layout: &pipeline.get_bind_group_layout(0),
                    entries: &entries,
                })
            })
            .collect()
    }
}

/// The largest scratch binding allowed, in bytes, and the name of the limit that sets it.
fn scratch_limit(limits: &wgpu::Limits, o: &GpuRunOptions) -> (u64, &'static str) {
    let mut limit = (
        limits.max_storage_buffer_binding_size,
        "max_storage_buffer_binding_size",
    );
    if limits.max_buffer_size < limit.0 {
        limit = (limits.max_buffer_size, "max_buffer_size");
    }
    match o.max_scratch_binding_bytes {
        Some(b) if b < limit.0 => (b, "the run option max_scratch_binding_bytes"),
        _ => limit,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stats_median_and_range() {
        let s = Stats::of(&[3.0, 1.0, 2.0]);
        assert_eq!((s.median, s.min, s.max), (2.0, 1.0, 3.0));
        let s = Stats::of(&[4.0, 1.0, 2.0, 3.0]);
        assert_eq!((s.median, s.min, s.max), (2.5, 1.0, 4.0));
        assert_eq!(Stats::of(&[]), Stats::default());
    }
}
