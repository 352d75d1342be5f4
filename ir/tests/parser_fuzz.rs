//! The parser on arbitrary input: it returns `Ok` or `Err`, never panics, and whatever it accepts survives
//! the verifier (no panic either) and round-trips through the printer.

use lalo_ir::eq::modules_equal;
use lalo_ir::random::{random_module, RandomConfig};
use lalo_ir::text::{parse_module, print_module};
use lalo_ir::verify::{verify_module, Stage, VerifyOptions};
use lalo_ir::{PrimOp, Scalar};
use proptest::prelude::*;

/// Parses `src`; on success checks the verifier does not panic and the module round-trips.
fn check(src: &str) {
    let Ok(m) = parse_module(src) else {
        return;
    };
    for stage in [Stage::Source, Stage::NoVecs, Stage::Lowered] {
        let _ = verify_module(&m, &VerifyOptions { stage });
    }
    let text = print_module(&m);
    let back = parse_module(&text).unwrap_or_else(|e| {
        panic!(
            "printed text of accepted input does not parse: {}\n--- input:\n{src}",
            e.render("printed", &text)
        )
    });
    assert!(
        modules_equal(&m, &back),
        "round trip changed\n{src}\n---\n{text}"
    );
    assert_eq!(print_module(&back), text, "printing is not idempotent");
}

/// Literals, names, punctuation and near-misses; with the grammar's words ([`grammar_words`]) they are the
/// soup's tokens.
const OTHER_TOKENS: &[&str] = &[
    "-inf",
    "thread-major",
    "interleaved",
    "a-b",
    "(",
    ")",
    "{",
    "}",
    "[",
    "]",
    "<",
    ">",
    ",",
    ";",
    ":",
    ".",
    "=",
    "$",
    "$p",
    "x",
    "s",
    "b",
    "p",
    "k",
    "x",
    "y",
    "0",
    "1",
    "2",
    "16",
    "0u",
    "1u",
    "7u",
    "-3i",
    "2147483648i",
    "0xffu",
    "0x7fc00001",
    "1.5",
    "-0.0",
    "1e-45",
    "1e",
    "5x",
    "-",
    "//",
    "\n",
    "é",
    "#",
];

/// Every word of the grammar (keywords, scalar types, operation names), then [`OTHER_TOKENS`].
fn tokens() -> Vec<&'static str> {
    let words = lalo_ir::text::KEYWORDS.iter().copied();
    let scalars = Scalar::ALL.iter().map(|s| s.name());
    let ops = PrimOp::ALL.iter().map(|op| op.name());
    words
        .chain(scalars)
        .chain(ops)
        .chain(OTHER_TOKENS.iter().copied())
        .collect()
}

/// A kernel header that declares what the soup may refer to.
const HEADER: &str =
    "kernel k dims(1) grid(4) {\n  input b: [u32; 4];\n  param p: u32;\n  output o: u32;\n";

fn soup() -> impl Strategy<Value = String> {
    (
        any::<bool>(),
        prop::collection::vec(prop::sample::select(tokens()), 0..60),
    )
        .prop_map(|(with_header, toks)| {
            let body = toks.join(" ");
            if with_header {
                format!("{HEADER}{body}\n}}\n")
            } else {
                body
            }
        })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(1000))]

    #[test]
    fn random_bytes(bytes in prop::collection::vec(any::<u8>(), 0..200)) {
        check(&String::from_utf8_lossy(&bytes));
    }

    #[test]
    fn random_ascii(src in "[ -~\n]{0,200}") {
        check(&src);
    }

    #[test]
    fn token_soup(src in soup()) {
        check(&src);
    }

    /// Valid modules with a few characters deleted, duplicated or replaced by a token: near-misses
    /// that get deep into the parser.
    #[test]
    fn mutated_modules(
        seed in any::<u64>(),
        edits in prop::collection::vec((any::<prop::sample::Index>(), 0..4usize, 0..3u8, prop::sample::select(tokens())), 1..4),
    ) {
        let cfg = RandomConfig { kernels: 1, max_nodes: 60, ..RandomConfig::default() };
        let mut src: Vec<char> = print_module(&random_module(seed, &cfg)).chars().collect();
        for (at, len, kind, token) in edits {
            let start = at.index(src.len() + 1);
            let end = (start + len).min(src.len());
            match kind {
                0 => {
                    src.drain(start..end);
                }
                1 => {
                    let copy: Vec<char> = src[start..end].to_vec();
                    src.splice(start..start, copy);
                }
                _ => {
                    src.splice(start..end, token.chars());
                }
            }
        }
        check(&src.into_iter().collect::<String>());
    }
}

#[test]
fn pathological_inputs_fail_cleanly() {
    let deep_parens = "(".repeat(200_000);
    let deep_blocks = format!("{HEADER}{}", "{ ".repeat(200_000));
    let deep_ifs = format!("{HEADER}{}", "if true { ".repeat(200_000));
    let unclosed_while = format!("{HEADER}while s = 0u {{ true }} do {{ s");
    for src in [
        deep_parens.as_str(),
        &deep_blocks,
        &deep_ifs,
        &unclosed_while,
        "",
        "kernel",
        "kernel k dims(99999999999) {",
        "kernel k dims(1) grid(0, 0) { output o: u32; 1u }",
    ] {
        check(src);
    }
    // An empty source is an empty module; a lone header is an error.
    assert!(parse_module("").is_ok_and(|m| m.kernels.is_empty()));
    assert!(parse_module("// nothing\n").is_ok_and(|m| m.kernels.is_empty()));
    assert!(parse_module("kernel").is_err());
    assert!(parse_module(&deep_ifs).is_err());
}
