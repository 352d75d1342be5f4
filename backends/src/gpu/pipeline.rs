//! Pipeline creation: shader modules (WGSL through naga, SPIR-V passed through after checks) and the
//! compute pipeline with the explicit layout of [`crate::layout`].

use super::{error_chain, nesting, Gpu, GpuError, GpuRunOptions, ShaderInput};
use crate::layout::{BindingKind, BindingLayout};
use lalo_ir::Kernel;
use std::borrow::Cow;

/// The entry point every backend emits.
const ENTRY_POINT: &str = "main";

impl Gpu {
    /// Compiles `shader` into a compute pipeline with the explicit layout of `layout`.
    pub(super) fn pipeline(
        &self,
        k: &Kernel,
        shader: &ShaderInput,
        layout: &BindingLayout,
        o: &GpuRunOptions,
    ) -> Result<wgpu::ComputePipeline, GpuError> {
        let shader_error = |stage, message| GpuError::Shader {
            kernel: k.name.clone(),
            stage,
            message,
        };
        if let ShaderInput::Spirv(words) = shader {
            if !self.passthrough {
                return Err(GpuError::NoPassthrough {
                    adapter: self.adapter.name.clone(),
                });
            }
            check_spirv_header(words).map_err(|m| shader_error("spir-v header", m))?;
            if o.check_spirv {
                naga_check_spirv(words).map_err(|m| shader_error("spir-v (naga)", m))?;
            }
        }
        self.check_nesting(k, shader)?;
        let scope = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let module = match shader {
            ShaderInput::Wgsl(text) => {
                self.device
                    .create_shader_module(wgpu::ShaderModuleDescriptor {
                        label: Some(&k.name),
                        source: wgpu::ShaderSource::Wgsl(Cow::Borrowed(text)),
                    })
            }
            ShaderInput::Spirv(words) => {
                let desc = wgpu::ShaderModuleDescriptorPassthrough {
                    label: Some(&k.name),
                    entry_points: Cow::Owned(vec![wgpu::PassthroughShaderEntryPoint {
                        name: Cow::Borrowed(ENTRY_POINT),
                        workgroup_size: o.workgroup_for(k),
                    }]),
                    spirv: Some(Cow::Borrowed(words)),
                    ..Default::default()
                };
                // SAFETY: the words start with a valid SPIR-V header (checked above) and, unless the caller
                // opted out, passed naga's parser and validator; the pipeline layout below matches
                // `layout.rs`, which the SPIR-V backend follows.
                unsafe { self.device.create_shader_module_passthrough(desc) }
            }
        };
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(shader_error(
                match shader {
                    ShaderInput::Wgsl(_) => "wgsl",
                    ShaderInput::Spirv(_) => "shader module",
                },
                error_chain(&e),
            ));
        }

        let entries: Vec<wgpu::BindGroupLayoutEntry> = layout
            .bindings
            .iter()
            .map(|b| wgpu::BindGroupLayoutEntry {
                binding: b.binding,
                visibility: wgpu::ShaderStages::COMPUTE,
                ty: wgpu::BindingType::Buffer {
                    ty: match b.kind {
                        BindingKind::Params => wgpu::BufferBindingType::Uniform,
                        BindingKind::Input(_) => {
                            wgpu::BufferBindingType::Storage { read_only: true }
                        }
                        BindingKind::Output(_) | BindingKind::Scratch => {
                            wgpu::BufferBindingType::Storage { read_only: false }
                        }
                    },
                    has_dynamic_offset: false,
                    min_binding_size: None,
                },
                count: None,
            })
            .collect();
        let scope = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let bgl = self
            .device
            .create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
                label: Some("lalo group 0"),
                entries: &entries,
            });
        let pl = self
            .device
            .create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
                label: Some("lalo layout"),
                bind_group_layouts: &[Some(&bgl)],
                immediate_size: 0,
            });
        let pipeline = self
            .device
            .create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(&k.name),
                layout: Some(&pl),
                module: &module,
                entry_point: Some(ENTRY_POINT),
                compilation_options: wgpu::PipelineCompilationOptions::default(),
                cache: None,
            });
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(shader_error("pipeline", error_chain(&e)));
        }
        if let Some(m) = self.take_uncaptured() {
            return Err(shader_error("pipeline", m));
        }
        Ok(pipeline)
    }
}

impl Gpu {
    /// Refuses, on llvmpipe, a shader whose selection constructs nest deeper than its execution-mask stack
    /// (see `nesting.rs`): it would run and give wrong results.
    fn check_nesting(&self, k: &Kernel, shader: &ShaderInput) -> Result<(), GpuError> {
        if self.adapter.driver != "llvmpipe" {
            return Ok(());
        }
        let depth = match shader {
            ShaderInput::Spirv(words) => nesting::spirv_selection_depth(words),
            // The SPIR-V wgpu will write for the driver; a module naga refuses is wgpu's to report.
            ShaderInput::Wgsl(text) => {
                lalo_ir::stack::on_large_stack(|| nesting::wgsl_selection_depth(text))
                    .map_err(|message| GpuError::Shader {
                        kernel: k.name.clone(),
                        stage: "wgsl (spir-v for the driver)",
                        message,
                    })?
                    .unwrap_or(0)
            }
        };
        if depth > nesting::LLVMPIPE_MAX_NESTING {
            return Err(GpuError::NestingTooDeep {
                kernel: k.name.clone(),
                adapter: self.adapter.name.clone(),
                depth,
                limit: nesting::LLVMPIPE_MAX_NESTING,
            });
        }
        Ok(())
    }
}

/// The SPIR-V magic number, in host word order.
const SPIRV_MAGIC: u32 = 0x0723_0203;

/// Checks what the driver would otherwise trip over first: the header.
fn check_spirv_header(words: &[u32]) -> Result<(), String> {
    if words.len() < 5 {
        return Err(format!(
            "{} words, shorter than the 5-word SPIR-V header",
            words.len()
        ));
    }
    if words[0] != SPIRV_MAGIC {
        return Err(format!(
            "first word is {:#010x}, not the SPIR-V magic number {SPIRV_MAGIC:#010x}",
            words[0]
        ));
    }
    Ok(())
}

/// Parses and validates SPIR-V with naga, so that a malformed module never reaches the driver.
fn naga_check_spirv(words: &[u32]) -> Result<(), String> {
    lalo_ir::stack::on_large_stack(|| naga_check_spirv_here(words))
}

fn naga_check_spirv_here(words: &[u32]) -> Result<(), String> {
    let opts = naga::front::spv::Options::default();
    let module = naga::front::spv::Frontend::new(words.iter().copied(), &opts)
        .parse()
        .map_err(|e| e.to_string())?;
    naga::valid::Validator::new(
        naga::valid::ValidationFlags::all(),
        naga::valid::Capabilities::all(),
    )
    .validate(&module)
    .map_err(|e| error_chain(e.as_inner()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spirv_header_is_checked() {
        assert!(check_spirv_header(&[SPIRV_MAGIC, 0x10000, 0, 1]).is_err());
        assert!(check_spirv_header(&[0xdead_beef, 0x10000, 0, 1, 0]).is_err());
        assert!(check_spirv_header(&[SPIRV_MAGIC, 0x10000, 0, 1, 0]).is_ok());
    }
}
