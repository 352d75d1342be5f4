//! Pins the printed IR of every kernel the crate builds: each traversal at several stack sizes under every
//! combination of the robustness measures, and the node-record kernel. A change to the kernel's code that
//! should not change what it builds (a refactor) keeps every hash; one that should is re-pinned with
//! `LALO_BLESS_KERNEL_IR=1`. `LALO_DUMP_KERNEL_IR=DIR` writes each kernel's text to `DIR` for a diff.

use lalo_ir::text::print_kernel;
use lalo_ir::Kernel;
use lalo_raytrace::kernel::node_record::node_stack_kernel;
use lalo_raytrace::kernel::{traversal_kernel, KernelConfig, Traversal};
use std::fmt::Write as _;
use std::path::Path;

const PINNED: &str = "tests/data/kernel_ir.hashes";

/// FNV-1a, 64 bits: stable across Rust versions and platforms, unlike `DefaultHasher`.
fn fnv1a(text: &str) -> u64 {
    text.bytes().fold(0xcbf2_9ce4_8422_2325, |h, byte| {
        (h ^ u64::from(byte)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// A stand-in for the printed text of a kernel whose text is too long to print: the node-record kernel
/// shares unbound nodes (a record, a whole-stack conditional), which the text repeats at every use, so it
/// grows exponentially with the stack. Each node is named by a hash of its own fields and its children's
/// names (variables by their names), bottom up over the arena: two kernels get the same form exactly when
/// their bodies are the same tree, which is when they print the same.
fn tree_form(k: &Kernel) -> String {
    let mut names: Vec<String> = Vec::with_capacity(k.exprs.len());
    for (id, e) in k.exprs.iter() {
        // `Debug` writes every handle as `[index]`; a variable's is named by the field before it.
        let debug = format!("{e:?}");
        let mut node = String::new();
        let mut rest = debug.as_str();
        while let Some(open) = rest.find('[') {
            let digits = rest[open + 1..]
                .bytes()
                .take_while(u8::is_ascii_digit)
                .count();
            let close = open + 1 + digits;
            if digits == 0 || rest.as_bytes().get(close) != Some(&b']') {
                // A list's bracket, not a handle.
                node.push_str(&rest[..=open]);
                rest = &rest[open + 1..];
                continue;
            }
            let (before, i) = (
                &rest[..open],
                rest[open + 1..close].parse::<usize>().unwrap(),
            );
            node.push_str(before);
            if ["Var(", "var: ", "state: "]
                .iter()
                .any(|f| before.ends_with(f))
            {
                node.push_str(k.vars.iter().nth(i).map(|(_, v)| v.name.as_str()).unwrap());
            } else {
                assert!(
                    i < id.index(),
                    "children precede their parents in the arena"
                );
                node.push_str(&names[i]);
            }
            rest = &rest[close + 1..];
        }
        node.push_str(rest);
        names.push(format!("{:016x}", fnv1a(&node)));
    }
    let header = format!(
        "{} {:?} {:?} {:?} {:?}",
        k.name, k.grid, k.params, k.inputs, k.outputs
    );
    format!("{header} {}", names[k.body.index()])
}

/// Every kernel, by a name that says its configuration, with its printed IR.
fn kernels() -> Vec<(String, String)> {
    let mut out = Vec::new();
    for traversal in Traversal::ALL {
        let stacks: &[u32] = match traversal {
            Traversal::Stack => &[0, 1, 3, 32],
            Traversal::ShortStack => &[1, 3, 32],
            Traversal::Stackless => &[0],
        };
        for &stack in stacks {
            for bits in 0..64u32 {
                let on = |i: u32| bits & (1 << i) != 0;
                let cfg = KernelConfig {
                    traversal,
                    robust_inverse: on(0),
                    ize_padding: on(1),
                    watertight: on(2),
                    exact_edges: on(3),
                    plane_distance: on(4),
                    fused_fma: on(5),
                    ..KernelConfig::new(stack)
                };
                let name = format!("{traversal}-n{stack}-r{bits:02}");
                let k = traversal_kernel(&cfg).unwrap_or_else(|e| panic!("{name}: {e}"));
                out.push((name, print_kernel(&k)));
            }
        }
    }
    for stack in [1, 2, 5, 16] {
        let k = node_stack_kernel(stack).unwrap();
        out.push((format!("node-record-n{stack}"), tree_form(&k)));
    }
    out
}

#[test]
fn every_kernel_prints_the_pinned_ir() {
    let kernels = kernels();
    if let Ok(dir) = std::env::var("LALO_DUMP_KERNEL_IR") {
        std::fs::create_dir_all(&dir).unwrap();
        for (name, text) in &kernels {
            std::fs::write(Path::new(&dir).join(format!("{name}.lalo")), text).unwrap();
        }
    }
    let mut table = String::new();
    for (name, text) in &kernels {
        writeln!(table, "{name} {:016x}", fnv1a(text)).unwrap();
    }
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(PINNED);
    if std::env::var_os("LALO_BLESS_KERNEL_IR").is_some() {
        std::fs::write(&path, &table).unwrap();
        return;
    }
    let pinned = std::fs::read_to_string(&path).unwrap();
    let changed: Vec<&str> = table
        .lines()
        .zip(pinned.lines())
        .filter(|(now, then)| now != then)
        .map(|(now, _)| now.split(' ').next().unwrap())
        .collect();
    assert!(
        changed.is_empty() && table.lines().count() == pinned.lines().count(),
        "the printed IR changed for {} kernels (first: {:?}); re-pin with LALO_BLESS_KERNEL_IR=1 if meant",
        changed.len(),
        changed.first()
    );
}
