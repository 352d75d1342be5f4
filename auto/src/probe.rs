//! The probe kernels the cost table is measured on: a loop of [`ITERATIONS`] steps per invocation, each
//! writing one element of a `vec<u32, N>` and reading one or three, at indices that walk like a stack's
//! top (one up or one down) or fall anywhere (a hash); and the same loop without the vector, whose time
//! is taken off. None of the study's kernels is among them, so the table can be scored on those.

use crate::features::Pattern;
use lalo_ir::text::parse_module;
use lalo_ir::Kernel;

/// Loop steps per invocation.
pub const ITERATIONS: u32 = 64;

/// Invocations per run (a 1D grid).
pub const INVOCATIONS: u32 = 65_536;

/// The vector lengths the sweep measures.
pub const LENGTHS: [u32; 7] = [2, 4, 8, 14, 16, 32, 64];

/// What one probe does per loop step.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Shape {
    /// The loop's arithmetic alone, no vector.
    Base,
    /// The same loop carrying a filled vector it never touches, read once after the loop: the vector's
    /// setup, taken off the write's cost.
    Fill,
    /// One write and one read.
    OneRead,
    /// One write and three reads.
    ThreeReads,
}

/// The probe kernel of `shape` at length `n` with indices of `pattern`.
pub fn kernel(shape: Shape, n: u32, pattern: Pattern) -> Kernel {
    let text = source(shape, n, pattern);
    let m = parse_module(&text).unwrap_or_else(|e| panic!("{}", e.render("probe.lalo", &text)));
    m.kernels.into_iter().next().expect("one kernel")
}

/// The probe's text.
pub fn source(shape: Shape, n: u32, pattern: Pattern) -> String {
    let top = n.saturating_sub(1);
    let (pos, reads) = match pattern {
        Pattern::Stack => (
            format!(
                "let up = and(eq(and(h, 1u), 1u), lt(s.3, {top}u));
    let p = select(up, add(s.3, 1u), select(gt(s.3, 0u), sub(s.3, 1u), s.3));"
            ),
            ["p", "sub(p, min(p, 1u))", "sub(p, min(p, 2u))"],
        ),
        Pattern::Random => (
            format!("let p = rem(h, {n}u);"),
            [
                "rem(shr(h, 8u), {n}u)",
                "rem(shr(h, 16u), {n}u)",
                "rem(shr(h, 24u), {n}u)",
            ],
        ),
    };
    let reads = reads.map(|r| r.replace("{n}", &n.to_string()));
    let step = match shape {
        Shape::Base | Shape::Fill => {
            "let a = add(s.4, add(h, p));\n    (add(s.0, 1u), s.1, h, p, a)".to_string()
        }
        Shape::OneRead => format!(
            "let v = vec_write(s.1, p, add(h, s.4));\n    let a = add(s.4, vec_index(v, {}));\n    \
             (add(s.0, 1u), v, h, p, a)",
            reads[0]
        ),
        Shape::ThreeReads => format!(
            "let v = vec_write(s.1, p, add(h, s.4));\n    \
             let a = add(add(s.4, vec_index(v, {})), add(vec_index(v, {}), vec_index(v, {})));\n    \
             (add(s.0, 1u), v, h, p, a)",
            reads[0], reads[1], reads[2]
        ),
    };
    // The base carries a scalar where the others carry the vector, so it has no vector at all.
    let carried = match shape {
        Shape::Base => "x".to_string(),
        _ => format!("vec_fill<{n}>(x)"),
    };
    let result = match shape {
        Shape::Fill => format!("add(r.4, vec_index(r.1, rem(x, {n}u)))"),
        _ => "r.4".to_string(),
    };
    format!(
        "// cost probe: {shape:?}, n = {n}, {pattern} indices
kernel probe dims(1) grid({INVOCATIONS}) {{
  output out: u32;
  let x = global_id.x;
  // state: (step, vector, hash, index, accumulator)
  let r = while s = (0u, {carried}, add(mul(x, 2654435761u), 1u), 0u, 0u) {{
    lt(s.0, {ITERATIONS}u)
  }} do {{
    let h0 = xor(s.2, shl(s.2, 13u));
    let h1 = xor(h0, shr(h0, 17u));
    let h = xor(h1, shl(h1, 5u));
    {pos}
    {step}
  }};
  {result}
}}
",
        pattern = pattern.name()
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::features::Features;
    use lalo_backends::inputs::Inputs;
    use lalo_backends::interp::{run_kernel, InterpOptions};

    #[test]
    fn every_probe_parses_runs_and_has_the_accesses_it_says() {
        for n in [1, 2, 14, 64] {
            for p in Pattern::ALL {
                for (shape, reads) in [
                    (Shape::Base, 0.0),
                    (Shape::Fill, 1.0),
                    (Shape::OneRead, 8.0),
                    (Shape::ThreeReads, 24.0),
                ] {
                    let k = kernel(shape, n, p);
                    let f = Features::of(&k).unwrap();
                    assert_eq!(
                        f.groups.iter().map(|g| g.reads).sum::<f64>(),
                        reads,
                        "{shape:?} {n}"
                    );
                    // The stack probe's reads below the top (`p - min(p, 1)`) are not stack-like to the
                    // classifier; its write and first read are.
                    if matches!(shape, Shape::OneRead | Shape::ThreeReads) {
                        assert!(
                            f.groups.iter().any(|g| g.pattern == p && g.writes == 8.0),
                            "{f:?}"
                        );
                    }
                    let inputs = Inputs {
                        grid: (64, 1),
                        params: vec![],
                        buffers: vec![],
                    };
                    let out = run_kernel(&k, &inputs, &InterpOptions::default()).unwrap();
                    assert_eq!(out[0].words.len(), 64);
                }
            }
        }
    }

    #[test]
    fn every_lowering_accepts_the_probes() {
        for l in lalo_passes::lower::LOWERINGS {
            let k = kernel(Shape::ThreeReads, 16, Pattern::Stack);
            let m = lalo_ir::Module { kernels: vec![k] };
            lalo_passes::manager::run_pipeline(
                &l.approach.pipeline(lalo_ir::BoundsPolicy::Restrict),
                m,
                &Default::default(),
                &mut |_| {},
            )
            .unwrap_or_else(|e| panic!("{}: {e}", l.approach));
        }
    }
}
