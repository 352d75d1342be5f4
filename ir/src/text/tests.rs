//! Parse errors: what they say and where they point.

use super::*;

/// The error of parsing `body` as the body of a kernel with one `u32` output, an input `b` and a
/// parameter `p`: (message, line, column). The body starts on line 6, column 3.
fn body_error(body: &str) -> (String, u32, u32) {
    let src = format!(
        "kernel t dims(1) {{\n  input b: [u32];\n  param p: u32;\n  output o: u32;\n\n  {body}\n}}\n"
    );
    let e = parse_module(&src).expect_err(&src);
    (e.message, e.span.line, e.span.col)
}

fn module_error(src: &str) -> (String, u32, u32) {
    let e = parse_module(src).expect_err(src);
    (e.message, e.span.line, e.span.col)
}

fn err(msg: &str, line: u32, col: u32) -> (String, u32, u32) {
    (msg.to_string(), line, col)
}

#[test]
fn unknown_names() {
    assert_eq!(body_error("add(x, 1u)"), err("unknown variable `x`", 6, 7));
    assert_eq!(body_error("$q"), err("unknown parameter `$q`", 6, 4));
    assert_eq!(body_error("c[0u]"), err("unknown input buffer `c`", 6, 3));
    // A let binds in its body only, and a block's names end with the block.
    assert_eq!(
        body_error("let x = x; 1u"),
        err("unknown variable `x`", 6, 11)
    );
    assert_eq!(
        body_error("let y = { let x = 1u; x }; x"),
        err("unknown variable `x`", 6, 30)
    );
    // A while state is not in scope in its own initial value, nor after the loop.
    assert_eq!(
        body_error("while s = s { true } do { s }"),
        err("unknown variable `s`", 6, 13)
    );
    assert_eq!(
        body_error("let r = while s = 0u { true } do { s }; s"),
        err("unknown variable `s`", 6, 43)
    );
}

#[test]
fn duplicate_declarations() {
    assert_eq!(
        module_error(
            "kernel a dims(1) { output o: u32; 1u }\nkernel a dims(1) { output o: u32; 1u }"
        ),
        err("duplicate kernel `a` (first defined at 1:8)", 2, 8)
    );
    assert_eq!(
        module_error(
            "kernel a dims(1) {\n  param x: u32;\n  param x: i32;\n  output o: u32;\n  1u\n}"
        ),
        err("duplicate parameter `x` (first declared at 2:9)", 3, 9)
    );
    assert_eq!(
        module_error("kernel a dims(1) {\n  input x: [u32];\n  output x: u32;\n  1u\n}"),
        err("duplicate buffer `x` (first declared at 2:9)", 3, 10)
    );
}

#[test]
fn expected_tokens() {
    assert_eq!(
        body_error("add(1u, 2u;"),
        err("expected `)` after arguments of `add`, found `;`", 6, 13)
    );
    assert_eq!(
        body_error("if true { 1u } { 2u }"),
        err(
            "expected `else` after the `then` block of `if`, found `{`",
            6,
            18
        )
    );
    assert_eq!(
        body_error("let = 1u; 2u"),
        err("expected a variable name after `let`, found `=`", 6, 7)
    );
    assert_eq!(
        body_error("let if = 1u; 2u"),
        err(
            "expected a variable name after `let`, found keyword `if`",
            6,
            7
        )
    );
    assert_eq!(
        body_error("(1u, 2u"),
        err(
            "expected `,` or `)` in a parenthesized expression, found `}`",
            7,
            1
        )
    );
    assert_eq!(
        body_error("1u 2u"),
        err("expected `}` to close kernel `t`, found `2u`", 6, 6)
    );
    assert_eq!(
        module_error("kernel t dims(1) {\n  output o: u32;\n  1u"),
        err("expected `}` to close kernel `t`, found end of input", 3, 5)
    );
    assert_eq!(
        body_error("else"),
        err("expected an expression, found `else`", 6, 3)
    );
    assert_eq!(
        body_error("cast<vec>(1u)"),
        err("expected a scalar type in `cast<...>`, found `vec`", 6, 8)
    );
    assert_eq!(
        body_error("global_id.z"),
        err("expected `x` or `y` after `global_id.`, found `z`", 6, 13)
    );
    assert_eq!(
        module_error("output o: u32;"),
        err("expected `kernel` to start a kernel, found `output`", 1, 1)
    );
}

#[test]
fn operand_counts() {
    assert_eq!(
        body_error("add(1u)"),
        err("`add` takes 2 operands, found 1", 6, 3)
    );
    assert_eq!(
        body_error("neg(1i, 2i)"),
        err("`neg` takes 1 operand, found 2", 6, 3)
    );
    assert_eq!(
        body_error("select()"),
        err("`select` takes 3 operands, found 0", 6, 3)
    );
    assert_eq!(
        body_error("vec_write(b, 0u)"),
        err("unknown variable `b`", 6, 13)
    );
    assert_eq!(
        body_error("vec_index(vec_fill<2>(1u))"),
        err("`vec_index` takes 2 operands, found 1", 6, 3)
    );
    assert_eq!(
        body_error("cast<u32>(1i, 2i)"),
        err("`cast` takes 1 operand, found 2", 6, 3)
    );
}

#[test]
fn literals() {
    assert_eq!(
        body_error("2147483648i"),
        err(
            "integer literal `2147483648i` is out of range for `i32`",
            6,
            3
        )
    );
    assert_eq!(
        body_error("-2147483649i"),
        err(
            "integer literal `-2147483649i` is out of range for `i32`",
            6,
            3
        )
    );
    assert_eq!(
        body_error("0x100000000u"),
        err(
            "integer literal `0x100000000u` is out of range for `u32`",
            6,
            3
        )
    );
    assert_eq!(
        body_error("99999999999999999999999u"),
        err(
            "integer literal `99999999999999999999999u` is out of range",
            6,
            3
        )
    );
    assert_eq!(
        body_error("-1u"),
        err(
            "integer literal `-1u` is negative but `u32` is unsigned",
            6,
            3
        )
    );
    assert_eq!(
        body_error("5"),
        err(
            "integer literal `5` needs a type suffix: `5i` for i32 or `5u` for u32",
            6,
            3
        )
    );
    assert_eq!(
        body_error("5x"),
        err(
            "invalid suffix `x` on integer literal `5` (expected `i` or `u`)",
            6,
            3
        )
    );
    assert_eq!(
        body_error("1.5f"),
        err("unexpected suffix `f` on float literal `1.5`", 6, 3)
    );
    assert_eq!(
        body_error("- 1i"),
        err(
            "unexpected `-`: a negative literal is written without a space, as `-3i`, `-0.5` or `-inf`",
            6,
            3
        )
    );
    assert_eq!(
        body_error("f32_bits(0x100000000)"),
        err(
            "`4294967296` is too large for the bits of `f32_bits` (at most 4294967295)",
            6,
            12
        )
    );
    assert_eq!(body_error("1u # 2u"), err("unexpected character `#`", 6, 6));
    // vec_fill's length is the verifier's business, not the parser's.
    let src = "kernel t dims(1) { output o: u32; vec_index(vec_fill<0>(1u), 0u) }";
    assert!(parse_module(src).is_ok());
}

#[test]
fn nesting_is_bounded() {
    let nested = |n: usize| format!("{}1i{}", "neg(".repeat(n), ")".repeat(n));
    let src = |body: &str| format!("kernel t dims(1) {{ output o: i32; {body} }}");
    assert!(parse_module(&src(&nested(MAX_NESTING - 1))).is_ok());
    let e = parse_module(&src(&nested(MAX_NESTING))).expect_err("too deep");
    assert_eq!(
        e.message,
        "expression nested too deeply (more than 2000 levels)"
    );
    assert_eq!(e.span.col as usize, 35 + 4 * MAX_NESTING);
    // Far deeper input fails the same way instead of overflowing the stack.
    let e = parse_module(&src(&"(".repeat(1_000_000))).expect_err("too deep");
    assert!(e.message.starts_with("expression nested too deeply"));
}

#[test]
fn render_shows_the_line_and_a_caret() {
    let src = "kernel t dims(1) {\n  output o: u32;\n  add(zz, 1u)\n}\n";
    let e = parse_module(src).unwrap_err();
    assert_eq!(
        e.render("f.lalo", src),
        "f.lalo:3:7: unknown variable `zz`\n  |\n3 |   add(zz, 1u)\n  |       ^^"
    );
    assert_eq!(e.to_string(), "3:7: unknown variable `zz`");
}

#[test]
fn keywords_are_not_identifiers() {
    for w in [
        "let",
        "add",
        "vec_fill",
        "f32",
        "kernel",
        "nan",
        "token_start",
    ] {
        assert!(is_reserved(w) && !is_identifier(w), "{w}");
    }
    for w in ["x", "_", "x_1", "vec", "token", "X9", "add_"] {
        assert!(is_identifier(w), "{w}");
    }
    for w in ["", "1x", "a-b", "é"] {
        assert!(!is_identifier(w), "{w}");
    }
}

/// The scratch declaration of the one kernel of `src`.
fn scratch_of(src: &str) -> crate::Scratch {
    let m = parse_module(src).unwrap_or_else(|e| panic!("{}", e.render("test", src)));
    m.kernels[0].scratch.expect("a scratch declaration")
}

#[test]
fn scratch_layouts_parse_print_and_default_to_thread_major() {
    use crate::ScratchLayout::{Interleaved, ThreadMajor};
    let src = |layout: &str| {
        format!(
            "kernel t dims(1) {{\n  output o: u32;\n  scratch: [u32; 16]{layout};\n\n  scratch_load<u32>(token_start, 0u)\n}}\n"
        )
    };
    // Text written before layouts existed reads as thread-major.
    assert_eq!(scratch_of(&src("")).layout, ThreadMajor);
    assert_eq!(scratch_of(&src(" thread-major")).layout, ThreadMajor);
    let s = scratch_of(&src(" interleaved"));
    assert_eq!((s.layout, s.per_invocation), (Interleaved, 16));
    // The default stays unwritten; interleaved is written and reads back the same.
    for (written, printed) in [
        ("", ""),
        (" thread-major", ""),
        (" interleaved", " interleaved"),
    ] {
        let m = parse_module(&src(written)).expect("parses");
        let text = print_module(&m);
        assert!(
            text.contains(&format!("scratch: [u32; 16]{printed};")),
            "{text}"
        );
        let back = parse_module(&text).expect("printed text parses");
        assert_eq!(back.kernels[0].scratch, m.kernels[0].scratch, "{text}");
    }
}

#[test]
fn an_unknown_scratch_layout_is_named_with_its_position() {
    assert_eq!(
        module_error("kernel t dims(1) {\n  output o: u32;\n  scratch: [u32; 4] tiled;\n  1u\n}"),
        err(
            "unknown scratch layout `tiled`; the layouts are `thread-major` (the default), `interleaved` and `workgroup`",
            3,
            21
        )
    );
    assert_eq!(
        module_error("kernel t dims(1) {\n  output o: u32;\n  scratch: [u32; 4] 1u;\n  1u\n}"),
        err(
            "expected `;` after the scratch declaration, found `1u`",
            3,
            21
        )
    );
}

#[test]
fn layouts_are_spelled_with_hyphens_and_names_with_underscores() {
    // The layout keyword is `thread-major`, as in pass options and the CLI; the old spelling is unknown.
    assert_eq!(
        module_error("kernel t dims(1) {\n  output o: u32;\n  scratch: [u32; 4] thread_major;\n  1u\n}"),
        err(
            "unknown scratch layout `thread_major`; the layouts are `thread-major` (the default), `interleaved` and `workgroup`",
            3,
            21
        )
    );
    // A hyphen joins letters into one word, which is never a name.
    assert_eq!(
        module_error("kernel t dims(1) {\n  output o: u32;\n  let a-b = 1u;\n  a\n}"),
        err("expected a variable name after `let`, found `a-b`: names are written with `_`, not `-`", 3, 7)
    );
}
