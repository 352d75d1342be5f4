//! A kernel kept on the device: its inputs uploaded once, then dispatched any number of times with new
//! parameters, its outputs left in device buffers for the caller's own passes (the viewer presents the
//! `rgba` output straight from its storage buffer, with no copy through the host).

use super::buffers::{params_words, words_bytes, Uploaded};
use super::{error_chain, Gpu, GpuError, GpuRunOptions, ShaderInput, Tile};
use crate::inputs::{BufferData, Inputs};
use crate::layout::{BindingKind, BindingLayout};
use lalo_ir::{Kernel, Literal};
use std::time::Duration;

/// A kernel uploaded to the device and ready to dispatch ([`Gpu::resident`]).
pub struct ResidentKernel {
    kernel: Kernel,
    layout: BindingLayout,
    /// Grid and parameters only.
    inputs: Inputs,
    tiles: Vec<Tile>,
    pipeline: wgpu::ComputePipeline,
    up: Uploaded,
    groups: Vec<wgpu::BindGroup>,
    timeout: Duration,
}

impl std::fmt::Debug for ResidentKernel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ResidentKernel")
            .field("kernel", &self.kernel.name)
            .field("grid", &self.inputs.grid)
            .field("tiles", &self.tiles.len())
            .finish_non_exhaustive()
    }
}

impl Gpu {
    /// Builds the pipeline of `k` (whose code is `shader`) and uploads `inputs`, for [`ResidentKernel::encode`].
    pub fn resident(
        &self,
        k: &Kernel,
        shader: &ShaderInput,
        inputs: &Inputs,
        o: &GpuRunOptions,
    ) -> Result<ResidentKernel, GpuError> {
        let (layout, plan, sizes) = self.plan_run(k, inputs, o)?;
        let pipeline = self.pipeline(k, shader, &layout, o)?;
        let scope = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let made = self
            .upload(k, &layout, &sizes, inputs, &plan.tiles, o)
            .map(|up| {
                let groups = self.bind_groups(&up, plan.tiles.len(), &pipeline);
                (up, groups)
            });
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(GpuError::Run {
                kernel: k.name.clone(),
                message: error_chain(&e),
            });
        }
        let (up, groups) = made?;
        Ok(ResidentKernel {
            kernel: k.clone(),
            layout,
            // The buffers are on the device; the grid and parameters are what later uniform blocks need.
            inputs: Inputs {
                grid: inputs.grid,
                params: inputs.params.clone(),
                buffers: Vec::new(),
            },
            tiles: plan.tiles,
            pipeline,
            up,
            groups,
            timeout: o.timeout,
        })
    }
}

impl ResidentKernel {
    /// The grid it runs over.
    pub fn grid(&self) -> (u32, u32) {
        self.inputs.grid
    }

    /// The kernel it runs.
    pub fn kernel(&self) -> &Kernel {
        &self.kernel
    }

    /// Bytes written to the device when it was made (uniform blocks and inputs), counted at each write.
    pub fn uploaded_bytes(&self) -> u64 {
        self.up.bytes
    }

    /// Replaces the kernel's parameters (in declaration order) for the next dispatches: every tile's
    /// uniform block is written again. The bytes queued for the device.
    pub fn set_params(&mut self, gpu: &Gpu, params: &[Literal]) -> Result<u64, GpuError> {
        if params.len() != self.kernel.params.len() {
            return Err(GpuError::Options(format!(
                "kernel `{}` takes {} parameters, {} were given",
                self.kernel.name,
                self.kernel.params.len(),
                params.len()
            )));
        }
        self.inputs.params = params.to_vec();
        let mut bytes = 0;
        for (i, t) in self.tiles.iter().enumerate() {
            let block = words_bytes(&params_words(&self.layout, &self.inputs, t));
            gpu.queue
                .write_buffer(&self.up.uniform, i as u64 * self.up.params_stride, &block);
            bytes += block.len() as u64;
        }
        Ok(bytes)
    }

    /// Records one run of the kernel over its whole grid (every tile) into `enc`, in one compute pass.
    pub fn encode(
        &self,
        enc: &mut wgpu::CommandEncoder,
        timestamps: Option<wgpu::ComputePassTimestampWrites<'_>>,
    ) {
        let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some(&self.kernel.name),
            timestamp_writes: timestamps,
        });
        pass.set_pipeline(&self.pipeline);
        for (t, g) in self.tiles.iter().zip(&self.groups) {
            pass.set_bind_group(0, g, &[]);
            pass.dispatch_workgroups(t.groups.0, t.groups.1, 1);
        }
    }

    /// The device buffer of output `name` (one 32-bit element per invocation, row-major).
    pub fn output(&self, name: &str) -> Option<&wgpu::Buffer> {
        let i = self.kernel.outputs.iter().position(|o| o.name == name)?;
        self.device_buffer(BindingKind::Output(i as u32))
    }

    /// The device buffer bound as `kind`.
    fn device_buffer(&self, kind: BindingKind) -> Option<&wgpu::Buffer> {
        self.layout
            .bindings
            .iter()
            .skip(1)
            .zip(&self.up.buffers)
            .find(|(b, _)| b.kind == kind)
            .map(|(_, buf)| buf)
    }

    /// Replaces the contents of input `name` for the next dispatches (same element type and length: the
    /// device buffer keeps its size). The bytes queued for the device.
    pub fn write_input(&self, gpu: &Gpu, name: &str, data: &BufferData) -> Result<u64, GpuError> {
        let refuse = |why: String| {
            Err(GpuError::Options(format!(
                "kernel `{}`, input `{name}`: {why}",
                self.kernel.name
            )))
        };
        let Some(i) = self.kernel.inputs.iter().position(|b| b.name == name) else {
            return refuse("the kernel has no such input".into());
        };
        let decl = &self.kernel.inputs[i];
        if data.elem != decl.elem {
            return refuse(format!(
                "{} elements given, the kernel reads {}",
                data.elem, decl.elem
            ));
        }
        let Some(buf) = self.device_buffer(BindingKind::Input(i as u32)) else {
            return refuse("the kernel never reads it, so it has no device buffer".into());
        };
        let bytes = words_bytes(&data.words);
        if bytes.len() as u64 != buf.size() {
            return refuse(format!(
                "{} bytes given for a device buffer of {} bytes",
                bytes.len(),
                buf.size()
            ));
        }
        gpu.queue.write_buffer(buf, 0, &bytes);
        Ok(bytes.len() as u64)
    }

    /// Copies every output back to the host (what the last submitted dispatch wrote).
    pub fn read_outputs(&self, gpu: &Gpu) -> Result<Vec<BufferData>, GpuError> {
        let o = GpuRunOptions {
            timeout: self.timeout,
            ..GpuRunOptions::default()
        };
        let (outputs, _) = gpu.read_outputs(
            &self.kernel,
            &self.layout,
            &self.up.buffers,
            &self.inputs,
            &o,
        )?;
        Ok(outputs)
    }
}
