//! How deeply a shader nests its selection constructs, for drivers with a fixed limit.
//!
//! Mesa's llvmpipe (lavapipe) runs every invocation of a SIMD batch under an execution mask and keeps one
//! mask per enclosing `if` on a stack of `LP_MAX_TGSI_NESTING` = 80 entries (gallivm's
//! `lp_bld_limits.h`). `lp_exec_mask_cond_push` stops pushing past that depth without an error, so an `if`
//! nested deeper runs under the wrong mask and the shader computes wrong values silently (seen: the
//! per-invocation histogram lowered by expand-tuples/cond-tree, an `if` chain one level per bin, is right at
//! 80 bins and wrong at 88). The runtime refuses such a shader on llvmpipe instead.

/// The deepest nesting of selection constructs llvmpipe keeps execution masks for.
pub const LLVMPIPE_MAX_NESTING: u32 = 80;

/// The deepest nesting of `OpSelectionMerge` constructs in a SPIR-V module (loops are not counted: they keep
/// their own stack).
pub fn spirv_selection_depth(words: &[u32]) -> u32 {
    const OP_LOOP_MERGE: u32 = 246;
    const OP_SELECTION_MERGE: u32 = 247;
    const OP_LABEL: u32 = 248;
    // Merge blocks of the open constructs, innermost last, with whether each is a selection.
    let mut open: Vec<(u32, bool)> = Vec::new();
    let (mut selections, mut deepest) = (0u32, 0u32);
    let mut i = 5;
    while i < words.len() {
        let (count, op) = ((words[i] >> 16) as usize, words[i] & 0xffff);
        if count == 0 {
            break;
        }
        let arg = |k: usize| words.get(i + k).copied().unwrap_or(0);
        match op {
            OP_SELECTION_MERGE | OP_LOOP_MERGE => {
                let selection = op == OP_SELECTION_MERGE;
                open.push((arg(1), selection));
                selections += u32::from(selection);
                deepest = deepest.max(selections);
            }
            OP_LABEL => {
                while open.last().is_some_and(|&(merge, _)| merge == arg(1)) {
                    let (_, selection) = open.pop().expect("checked");
                    selections -= u32::from(selection);
                }
            }
            _ => {}
        }
        i += count;
    }
    deepest
}

/// The deepest nesting of selection constructs in what wgpu hands the Vulkan driver for WGSL `text`: the
/// SPIR-V of [`wgsl_to_vulkan_spirv`], not naga's IR (with wgpu's options the writer adds an `if` to every
/// loop, which bounds its iterations). `Ok(None)` when naga cannot parse or validate it: wgpu reports that
/// itself, with its message.
pub fn wgsl_selection_depth(text: &str) -> Result<Option<u32>, String> {
    Ok(wgsl_to_vulkan_spirv(text)?.map(|words| spirv_selection_depth(&words)))
}

/// The SPIR-V that wgpu 30's Vulkan backend writes for the compute entry point `main` of WGSL `text`
/// (`wgpu-hal`'s `Device::compile_stage`: every entry point is written on its own, at pipeline creation,
/// with the options of [`vulkan_spv_options`]). `Ok(None)` when naga cannot parse or validate it; an error
/// when the writer fails, as it would inside wgpu.
pub fn wgsl_to_vulkan_spirv(text: &str) -> Result<Option<Vec<u32>>, String> {
    let Ok(module) = naga::front::wgsl::parse_str(text) else {
        return Ok(None);
    };
    // wgpu validates with the device's capabilities; they decide what is accepted, not what is written.
    let Ok(info) = naga::valid::Validator::new(
        naga::valid::ValidationFlags::all(),
        naga::valid::Capabilities::all(),
    )
    .validate(&module) else {
        return Ok(None);
    };
    let mut options = vulkan_spv_options();
    // wgpu-hal maps the pipeline layout's entries, in order, to Vulkan bindings 0, 1, ...; lalo's layout
    // numbers its bindings 0, 1, ... in that order, so every binding keeps its number.
    for (_, var) in module.global_variables.iter() {
        if let Some(rb) = var.binding {
            options.binding_map.insert(
                rb,
                naga::back::spv::BindingInfo {
                    descriptor_set: rb.group,
                    binding: rb.binding,
                    binding_array_size: None,
                },
            );
        }
    }
    let pipeline = naga::back::spv::PipelineOptions {
        shader_stage: naga::ShaderStage::Compute,
        entry_point: "main".into(),
    };
    // No overrides to process: lalo's shaders declare none.
    naga::back::spv::write_vec(&module, &info, &options, Some(&pipeline))
        .map(Some)
        .map_err(|e| format!("naga's SPIR-V writer, as wgpu runs it: {e}"))
}

/// The options `wgpu-hal` 30 (`vulkan/adapter.rs`, `open`) gives naga's SPIR-V writer on a Vulkan 1.3 device
/// such as lavapipe, for a shader module made with the default (all) runtime checks. Those that change control
/// flow: loop bounding (an `if` in every loop) and the bounds-check policies (`Restrict` clamps, and wgpu's
/// other choice, `Unchecked`, with robust buffer access, branches no more). The rest change no branch.
pub fn vulkan_spv_options() -> naga::back::spv::Options<'static> {
    use naga::back::spv;
    use naga::proc::{BoundsCheckPolicies, BoundsCheckPolicy};
    let mut flags = spv::WriterFlags::LABEL_VARYINGS | spv::WriterFlags::FORCE_POINT_SIZE;
    // wgpu's instance flags from the build configuration: DEBUG in debug builds.
    flags.set(spv::WriterFlags::DEBUG, cfg!(debug_assertions));
    spv::Options {
        lang_version: (1, 6),
        flags,
        fake_missing_bindings: false,
        capabilities: None,
        bounds_check_policies: BoundsCheckPolicies {
            index: BoundsCheckPolicy::Restrict,
            buffer: BoundsCheckPolicy::Restrict,
            image_load: BoundsCheckPolicy::Restrict,
            binding_array: BoundsCheckPolicy::Unchecked,
        },
        zero_initialize_workgroup_memory: spv::ZeroInitializeWorkgroupMemoryMode::Native,
        force_loop_bounding: true,
        ray_query_initialization_tracking: true,
        trace_ray_argument_validation: true,
        use_storage_input_output_16: false,
        mesh_shader_primitive_indices_clamp: true,
        emit_int_div_checks: true,
        ..spv::Options::default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `depth` nested `if`s, each with `inner` in its accept arm and the next one in its reject arm; `core` in
    /// the innermost.
    fn wgsl_ifs(depth: usize, inner: &str, core: &str) -> String {
        let mut body = String::new();
        for i in 0..depth {
            body.push_str(&format!("if (x == {i}u) {{ {inner} }} else {{\n"));
        }
        body.push_str(core);
        body.push_str(&"}".repeat(depth));
        // A binding, as every kernel has: the writer must find it in the binding map.
        format!(
            "@group(0) @binding(0) var<storage, read_write> out: array<u32>;\n\
             @compute @workgroup_size(1) fn main() {{ var x = 3u; var y = 0u; {body} out[0] = y; }}"
        )
    }

    #[test]
    fn an_if_chain_nests_one_level_per_if_in_wgsl_and_in_spirv() {
        // naga recurses once per level: a deep chain needs more than a test thread's stack in debug builds.
        lalo_ir::stack::on_large_stack(if_chains);
    }

    fn if_chains() {
        for depth in [0, 1, 7, 81] {
            let src = wgsl_ifs(depth, "y = 1u;", "");
            assert_eq!(wgsl_selection_depth(&src), Ok(Some(depth as u32)));
            let m = naga::front::wgsl::parse_str(&src).unwrap();
            let info = naga::valid::Validator::new(
                naga::valid::ValidationFlags::all(),
                naga::valid::Capabilities::empty(),
            )
            .validate(&m)
            .unwrap();
            let words = naga::back::spv::write_vec(&m, &info, &Default::default(), None).unwrap();
            assert_eq!(spirv_selection_depth(&words), depth as u32, "depth {depth}");
        }
    }

    #[test]
    fn the_wgsl_depth_is_that_of_the_spirv_wgpu_writes_not_of_nagas_ir() {
        lalo_ir::stack::on_large_stack(|| {
            // No `if` in naga's IR; wgpu bounds the loop with one: the driver sees a depth of 1.
            let lone = "@compute @workgroup_size(1) fn main() { var x = 3u; \
                        loop { x += 1u; continuing { break if x > 5u; } } }";
            assert_eq!(wgsl_selection_depth(lone), Ok(Some(1)));
            // 80 `if`s in the IR; wgpu bounds the innermost loop with one more `if`: 81 reach the driver.
            let looped = wgsl_ifs(
                80,
                "y = 1u;",
                "loop { y += 1u; continuing { break if y > 5u; } }",
            );
            assert_eq!(wgsl_selection_depth(&looped), Ok(Some(81)));
            assert_eq!(wgsl_selection_depth("fn main( {"), Ok(None));
        });
    }

    #[test]
    fn ifs_in_sequence_do_not_nest() {
        let src = "@compute @workgroup_size(1) fn main() { var y = 0u; \
                   if (y == 0u) { y = 1u; } if (y == 1u) { y = 2u; } loop { if (y > 3u) { break; } y += 1u; } }";
        // The loop's own bounding `if` sits beside its body's, not around it.
        assert_eq!(wgsl_selection_depth(src), Ok(Some(1)));
    }
}
