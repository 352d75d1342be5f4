//! Reads proven in range from an input's declared `min_len` (`lalo_ir::range`): the pattern of a row of a
//! table, and the reads it must not prove.

use lalo_ir::range::Prover;
use lalo_ir::text::{parse_module, print_module};
use lalo_ir::{Expr, Kernel};

fn kernel(src: &str) -> Kernel {
    let m = parse_module(src).unwrap_or_else(|e| panic!("{}", e.render("test", src)));
    m.kernels.into_iter().next().unwrap()
}

/// Whether the kernel's one read of `a` is proven in range.
fn proven(decl: &str, body: &str) -> bool {
    let src = format!(
        "kernel k dims(1) {{ input a: [u32]{decl}; input b: [u32] min_len 8; output o: u32; {body} }}"
    );
    let k = kernel(&src);
    let p = Prover::new(&k);
    let reads = p.reads();
    assert_eq!(reads[0].reads, 1, "{src}");
    reads[0].proven == 1
}

#[test]
fn a_row_clamped_to_the_last_and_a_field_within_it_is_proven() {
    let row = "let c = min(global_id.x, sub(div(len(a), 4u), 1u));";
    assert!(proven(
        " min_len 4",
        &format!("{row} a[add(mul(c, 4u), 3u)]")
    ));
    assert!(proven(" min_len 4", &format!("{row} a[mul(c, 4u)]")));
    assert!(proven(
        " min_len 9",
        &format!("{row} a[add(mul(4u, c), 0u)]")
    ));
    // The operands of `min` in either order; a row of one element.
    assert!(proven(
        " min_len 1",
        "a[min(sub(div(len(a), 1u), 1u), global_id.x)]"
    ));
    assert!(proven(" min_len 1", "a[min(global_id.x, sub(len(a), 1u))]"));
}

#[test]
fn a_read_the_facts_do_not_bound_is_not_proven() {
    let row = "let c = min(global_id.x, sub(div(len(a), 4u), 1u));";
    // No fact, or a fact below a row: `len(a) / 4 - 1` may wrap to u32::MAX.
    assert!(!proven("", &format!("{row} a[add(mul(c, 4u), 3u)]")));
    assert!(!proven(
        " min_len 3",
        &format!("{row} a[add(mul(c, 4u), 3u)]")
    ));
    // A field past the row, a row of another size, another buffer's length, no clamp.
    assert!(!proven(
        " min_len 4",
        &format!("{row} a[add(mul(c, 4u), 4u)]")
    ));
    assert!(!proven(
        " min_len 8",
        &format!("{row} a[add(mul(c, 8u), 1u)]")
    ));
    assert!(!proven(
        " min_len 8",
        "let c = min(global_id.x, sub(div(len(b), 4u), 1u)); a[mul(c, 4u)]"
    ));
    assert!(!proven(" min_len 4", "a[mul(global_id.x, 4u)]"));
    assert!(!proven(" min_len 4", "a[global_id.x]"));
    // max is no bound.
    assert!(!proven(
        " min_len 1",
        "a[max(global_id.x, sub(len(a), 1u))]"
    ));
}

#[test]
fn min_len_and_len_print_and_parse_back() {
    let src = "kernel k dims(1) { input a: [u32; 12] min_len 4; output o: u32; \
               a[min(global_id.x, sub(len(a), 1u))] }";
    let m = parse_module(src).unwrap();
    assert_eq!(m.kernels[0].inputs[0].min_len, 4);
    assert!(m.kernels[0]
        .exprs
        .iter()
        .any(|(_, e)| matches!(e, Expr::Len(0))));
    let printed = print_module(&m);
    assert!(
        printed.contains("input a: [u32; 12] min_len 4;"),
        "{printed}"
    );
    assert!(printed.contains("len(a)"), "{printed}");
    assert_eq!(print_module(&parse_module(&printed).unwrap()), printed);
    // `len` alone still names a variable.
    kernel("kernel k dims(1) { output o: u32; let len = 3u; add(len, 1u) }");
    let e = parse_module("kernel k dims(1) { output o: u32; len(x) }").unwrap_err();
    assert!(
        e.message.contains("unknown input buffer `x`"),
        "{}",
        e.message
    );
}
