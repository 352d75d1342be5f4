//! The example programs, `examples/*.lalo`, for the tests of the backends and native crates.

#![allow(dead_code)]

use lalo_ir::Module;
use std::path::Path;

/// The modules of `examples/*.lalo`, by file stem, in name order.
pub fn example_modules() -> Vec<(String, Module)> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples");
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .expect("examples/ exists")
        .map(|e| e.expect("a readable directory entry").path())
        .filter(|p| p.extension().is_some_and(|x| x == "lalo"))
        .collect();
    files.sort();
    assert!(files.len() >= 4, "expected the examples, found {files:?}");
    files
        .iter()
        .map(|f| {
            let stem = f.file_stem().unwrap().to_string_lossy().to_string();
            (stem, parse(&std::fs::read_to_string(f).unwrap()))
        })
        .collect()
}

/// The module of `examples/STEM.lalo`.
pub fn example_module(stem: &str) -> Module {
    example_modules()
        .into_iter()
        .find(|(s, _)| s == stem)
        .unwrap_or_else(|| panic!("no example `{stem}`"))
        .1
}

/// Parses `src`, failing the test with the rendered error.
pub fn parse(src: &str) -> Module {
    lalo_ir::text::parse_module(src)
        .unwrap_or_else(|e| panic!("test source does not parse: {}", e.render("<test>", src)))
}
