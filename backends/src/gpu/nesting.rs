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

/// The deepest nesting of `if` and `switch` statements in any function of a naga module.
pub fn naga_selection_depth(module: &naga::Module) -> u32 {
    fn block(b: &naga::Block, depth: u32) -> u32 {
        b.iter().map(|s| stmt(s, depth)).max().unwrap_or(depth)
    }
    fn stmt(s: &naga::Statement, depth: u32) -> u32 {
        use naga::Statement as S;
        match s {
            S::If { accept, reject, .. } => block(accept, depth + 1).max(block(reject, depth + 1)),
            S::Switch { cases, .. } => cases
                .iter()
                .map(|c| block(&c.body, depth + 1))
                .max()
                .unwrap_or(depth + 1),
            S::Block(b) => block(b, depth),
            S::Loop {
                body, continuing, ..
            } => block(body, depth).max(block(continuing, depth)),
            _ => depth,
        }
    }
    let functions = module.functions.iter().map(|(_, f)| &f.body);
    let entries = module.entry_points.iter().map(|e| &e.function.body);
    functions
        .chain(entries)
        .map(|b| lalo_ir::stack::with_room(|| block(b, 0)))
        .max()
        .unwrap_or(0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn wgsl_ifs(depth: usize) -> String {
        let mut body = String::new();
        for i in 0..depth {
            body.push_str(&format!("if (x == {i}u) {{ y = {i}u; }} else {{\n"));
        }
        body.push_str(&"}".repeat(depth));
        format!("@compute @workgroup_size(1) fn main() {{ var x = 3u; var y = 0u; {body} }}")
    }

    #[test]
    fn an_if_chain_nests_one_level_per_if_in_wgsl_and_in_spirv() {
        // naga recurses once per level: a deep chain needs more than a test thread's stack in debug builds.
        lalo_ir::stack::on_large_stack(if_chains);
    }

    fn if_chains() {
        for depth in [0, 1, 7, 81] {
            let m = naga::front::wgsl::parse_str(&wgsl_ifs(depth)).unwrap();
            assert_eq!(naga_selection_depth(&m), depth as u32);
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
    fn ifs_in_sequence_do_not_nest() {
        let src = "@compute @workgroup_size(1) fn main() { var y = 0u; \
                   if (y == 0u) { y = 1u; } if (y == 1u) { y = 2u; } loop { if (y > 3u) { break; } y += 1u; } }";
        let m = naga::front::wgsl::parse_str(src).unwrap();
        assert_eq!(naga_selection_depth(&m), 1);
    }
}
