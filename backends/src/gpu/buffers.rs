//! Buffers and uploads: binding sizes checked against the adapter's limits, the uniform block of each tile,
//! and the storage buffers with the inputs written into them.

use super::{ms, Gpu, GpuError, GpuRunOptions, Tile};
use crate::inputs::Inputs;
use crate::layout::{BindingKind, BindingLayout, PARAMS_HEADER_WORDS};
use lalo_ir::Kernel;
use std::time::Instant;

/// The buffers of one run, uploaded.
pub(super) struct Uploaded {
    /// One uniform block per tile, `params_stride` bytes apart.
    pub uniform: wgpu::Buffer,
    /// Bytes between two tiles' uniform blocks (the block size rounded up to the offset alignment).
    pub params_stride: u64,
    /// Bytes of one uniform block.
    pub params_bytes: u64,
    /// The storage buffers, in binding order after the uniform block.
    pub buffers: Vec<wgpu::Buffer>,
    /// Host time to create and fill them.
    pub upload_ms: f64,
    /// Bytes queued for the device: the uniform blocks and the non-empty inputs, as written.
    pub bytes: u64,
}

impl Gpu {
    /// The byte size of every binding (scratch for `scratch_invocations` slabs), checked against the adapter's
    /// limits.
    pub(super) fn buffer_sizes(
        &self,
        k: &Kernel,
        layout: &BindingLayout,
        inputs: &Inputs,
        scratch_invocations: u64,
        limits: &wgpu::Limits,
    ) -> Result<Vec<u64>, GpuError> {
        let invocations = inputs.invocations();
        let mut sizes = Vec::with_capacity(layout.bindings.len());
        for b in &layout.bindings {
            let (size, limit, limit_name) = match b.kind {
                BindingKind::Params => (
                    u64::from(layout.params_bytes),
                    limits.max_uniform_buffer_binding_size,
                    "max_uniform_buffer_binding_size",
                ),
                BindingKind::Input(i) => (
                    inputs.buffers[i as usize].len() as u64 * 4,
                    limits.max_storage_buffer_binding_size,
                    "max_storage_buffer_binding_size",
                ),
                BindingKind::Output(_) => (
                    invocations * 4,
                    limits.max_storage_buffer_binding_size,
                    "max_storage_buffer_binding_size",
                ),
                BindingKind::Scratch => (
                    k.scratch.map_or(0, |s| s.bytes(scratch_invocations)),
                    limits.max_storage_buffer_binding_size,
                    "max_storage_buffer_binding_size",
                ),
            };
            let too_large = |limit: u64, limit_name| GpuError::BufferTooLarge {
                kernel: k.name.clone(),
                buffer: b.name.clone(),
                size,
                limit,
                limit_name,
                adapter: self.adapter.name.clone(),
                note: Box::default(),
            };
            if size > limit {
                return Err(too_large(limit, limit_name));
            }
            if size > limits.max_buffer_size {
                return Err(too_large(limits.max_buffer_size, "max_buffer_size"));
            }
            // A binding may not be empty; an empty input reads as zeros past its end either way.
            sizes.push(size.max(4));
        }
        Ok(sizes)
    }

    /// Creates the uniform and storage buffers of a run, writes the tiles' uniform blocks and the inputs, and
    /// waits for the copies.
    pub(super) fn upload(
        &self,
        k: &Kernel,
        layout: &BindingLayout,
        sizes: &[u64],
        inputs: &Inputs,
        tiles: &[Tile],
        o: &GpuRunOptions,
    ) -> Result<Uploaded, GpuError> {
        let dev = &self.device;
        let storage = wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST;
        let align = u64::from(dev.limits().min_uniform_buffer_offset_alignment).max(16);
        let params_bytes = u64::from(layout.params_bytes);
        let params_stride = params_bytes.div_ceil(align) * align;

        let upload_start = Instant::now();
        let uniform = dev.create_buffer(&wgpu::BufferDescriptor {
            label: Some("params"),
            size: params_stride * tiles.len() as u64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let mut bytes = 0;
        for (i, t) in tiles.iter().enumerate() {
            let block = words_bytes(&params_words(layout, inputs, t));
            self.queue
                .write_buffer(&uniform, i as u64 * params_stride, &block);
            bytes += block.len() as u64;
        }
        let buffers: Vec<wgpu::Buffer> = layout
            .bindings
            .iter()
            .zip(sizes)
            .skip(1)
            .map(|(b, &size)| {
                let usage = match b.kind {
                    BindingKind::Output(_) => storage | wgpu::BufferUsages::COPY_SRC,
                    _ => storage,
                };
                let buf = dev.create_buffer(&wgpu::BufferDescriptor {
                    label: Some(&b.name),
                    size,
                    usage,
                    mapped_at_creation: false,
                });
                if let BindingKind::Input(i) = b.kind {
                    let data = &inputs.buffers[i as usize];
                    if !data.is_empty() {
                        let data = words_bytes(&data.words);
                        self.queue.write_buffer(&buf, 0, &data);
                        bytes += data.len() as u64;
                    }
                }
                buf
            })
            .collect();
        let index = self.queue.submit([]);
        self.wait(k, index, o.timeout, "upload")?;
        let upload_ms = ms(upload_start.elapsed());
        Ok(Uploaded {
            uniform,
            params_stride,
            params_bytes,
            buffers,
            upload_ms,
            bytes,
        })
    }
}

/// The words of one tile's uniform block: grid size, grid offset, scratch base, parameters, zero padding.
pub(super) fn params_words(layout: &BindingLayout, inputs: &Inputs, tile: &Tile) -> Vec<u32> {
    let mut words = vec![
        inputs.grid.0,
        inputs.grid.1,
        tile.offset.0,
        tile.offset.1,
        tile.scratch_base,
    ];
    debug_assert_eq!(words.len() as u32, PARAMS_HEADER_WORDS);
    words.extend(inputs.params.iter().map(|p| p.word()));
    words.resize(layout.params_bytes as usize / 4, 0);
    words
}

/// Words as little-endian bytes, as buffers hold them.
pub(super) fn words_bytes(words: &[u32]) -> Vec<u8> {
    words.iter().flat_map(|w| w.to_le_bytes()).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use lalo_ir::Scalar;

    #[test]
    fn uniform_block_holds_grid_offset_and_params_padded() {
        let mut k = Kernel::new("k", lalo_ir::Grid::default());
        k.params.push(lalo_ir::Param {
            name: "a".into(),
            ty: Scalar::Bool,
        });
        k.params.push(lalo_ir::Param {
            name: "b".into(),
            ty: Scalar::F32,
        });
        let layout = BindingLayout::of(&k);
        let inputs = Inputs {
            grid: (7, 3),
            params: vec![lalo_ir::Literal::Bool(true), lalo_ir::Literal::f32(-0.0)],
            buffers: vec![],
        };
        let tile = Tile {
            offset: (5, 2),
            groups: (1, 1),
            scratch_base: 96,
        };
        let w = params_words(&layout, &inputs, &tile);
        assert_eq!(w, vec![7, 3, 5, 2, 96, 1, 0x8000_0000, 0]);
    }
}
