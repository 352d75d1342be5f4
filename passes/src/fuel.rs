//! `add-loop-fuel`: bounds every `while` so that a kernel that would loop forever terminates on a GPU.
//!
//! Each `while s = init { c } do { b }` becomes a loop over `(s, n, f, go)`: `n` counts its iterations,
//! `f` collects the flags of loops nested in `init`, `c` and `b`, and `go` is `c` of the current state,
//! computed once per state as before. The loop runs while `and(go, lt(n, limit))`; it stopped because of
//! the limit exactly when `go` is still true at exit. The flags of all loops an invocation evaluated are
//! or-ed along the data flow (a loop in an untaken `if` arm contributes nothing) into one new output,
//! [`FUEL_OUTPUT`], that the GPU runtime checks.
//!
//! Unlike the interpreter's fuel (one budget per invocation over all loops together), the limit here is
//! per execution of one `while`: a nested loop gets `limit` iterations each time its parent runs it.

use crate::{OptionInfo, Pass, PassError, PassInfo, PassOptions, PassStats};
use lalo_ir::{Expr, ExprId, Kernel, Literal, Module, Output, PrimOp, Scalar, Span, VarId};
use std::collections::HashMap;

pub use lalo_ir::abi::FUEL_OUTPUT;

/// The limit used when the pipeline gives none (the interpreter's default fuel).
pub const DEFAULT_LIMIT: u32 = 16_777_216;

/// The registry entry of `add-loop-fuel(limit=N)`.
pub static LOOP_FUEL: PassInfo = PassInfo {
    name: "add-loop-fuel",
    description:
        "bound every while loop by an iteration counter and add an output `fuel_exhausted` \
                  flagging the invocations that hit it",
    options: &[OptionInfo {
        name: "limit",
        values: &[],
        default: Some("16777216"),
        description: "iterations allowed per execution of each loop (an integer 0..=4294967295)",
    }],
    create: create_loop_fuel,
};

fn create_loop_fuel(opts: &PassOptions) -> Result<Box<dyn Pass>, PassError> {
    let limit = match opts.get("limit") {
        None => DEFAULT_LIMIT,
        Some(v) => v.parse::<u32>().map_err(|_| PassError {
            pass: LOOP_FUEL.name.into(),
            kernel: None,
            message: format!("limit must be an integer from 0 to 4294967295, not `{v}`"),
            span: Span::default(),
        })?,
    };
    Ok(Box::new(LoopFuel { limit }))
}

/// The pass built from [`LOOP_FUEL`].
struct LoopFuel {
    limit: u32,
}

impl Pass for LoopFuel {
    fn info(&self) -> &'static PassInfo {
        &LOOP_FUEL
    }

    fn run(&self, mut module: Module) -> Result<(Module, PassStats), PassError> {
        let mut stats = PassStats::default();
        for k in &mut module.kernels {
            if k.outputs.iter().any(|o| o.name == FUEL_OUTPUT) {
                return Err(PassError {
                    pass: LOOP_FUEL.name.into(),
                    kernel: Some(k.name.clone()),
                    message: format!(
                        "the kernel already has an output `{FUEL_OUTPUT}` (was add-loop-fuel run twice?)"
                    ),
                    span: k.span,
                });
            }
            let loops = k
                .exprs
                .iter()
                .filter(|(_, e)| matches!(e, Expr::While { .. }))
                .count();
            *k = add_loop_fuel(k, self.limit);
            stats.notes.push(format!(
                "kernel `{}`: {loops} loop(s) bounded to {} iterations each",
                k.name, self.limit
            ));
        }
        Ok((module, stats))
    }
}

/// `k` with every `while` bounded to `limit` iterations per execution and an added `u32` output
/// [`FUEL_OUTPUT`] that is 1 where any loop of the invocation stopped because of the limit, else 0.
///
/// Where the limit suffices, every other output is unchanged. A kernel that already has an output called
/// [`FUEL_OUTPUT`] gets a second one; the pass refuses such a kernel instead.
pub fn add_loop_fuel(k: &Kernel, limit: u32) -> Kernel {
    let mut out = k.clone();
    let mut r = Rewriter {
        k: &mut out,
        limit,
        has_loop: HashMap::new(),
        done: HashMap::new(),
    };
    let body = k.body;
    let span = k.span;
    let n_outputs = k.outputs.len();
    let rewritten = r.rewrite(body);
    let (value, flag) = match rewritten {
        Rw::Plain(v) => (v, None),
        Rw::Pair(p) => {
            let t = r.k.add_var("fuel_result");
            (r.proj_of(t, 0, span), Some((t, p)))
        }
    };
    let flag_word = match flag {
        Some((t, _)) => {
            let f = r.proj_of(t, 1, span);
            r.node(
                Expr::Cast {
                    to: Scalar::U32,
                    arg: f,
                },
                span,
            )
        }
        None => r.node(Expr::Const(Literal::U32(0)), span),
    };
    // The new body: the old outputs, then the flag.
    let new_body = match n_outputs {
        0 => flag_word,
        1 => r.node(Expr::Tuple(vec![value, flag_word]), span),
        n => {
            let o = r.k.add_var("fuel_outputs");
            let mut parts: Vec<ExprId> = (0..n as u32).map(|i| r.proj_of(o, i, span)).collect();
            parts.push(flag_word);
            let tuple = r.node(Expr::Tuple(parts), span);
            r.node(
                Expr::Let {
                    var: o,
                    value,
                    body: tuple,
                },
                span,
            )
        }
    };
    let new_body = match flag {
        Some((t, p)) => r.node(
            Expr::Let {
                var: t,
                value: p,
                body: new_body,
            },
            span,
        ),
        None => new_body,
    };
    out.body = new_body;
    out.outputs.push(Output {
        name: FUEL_OUTPUT.into(),
        elem: Scalar::U32,
    });
    out
}

/// A rewritten node: unchanged in type (no loop below it), or a pair `(value, exhausted: bool)`.
#[derive(Clone, Copy, Debug)]
enum Rw {
    Plain(ExprId),
    Pair(ExprId),
}

struct Rewriter<'a> {
    k: &'a mut Kernel,
    limit: u32,
    /// Whether a `while` is reachable from a node of the original kernel.
    has_loop: HashMap<ExprId, bool>,
    /// Rewritten nodes, so that shared nodes stay shared.
    done: HashMap<ExprId, Rw>,
}

impl Rewriter<'_> {
    fn node(&mut self, e: Expr, span: Span) -> ExprId {
        self.k.add_spanned(e, span)
    }

    fn var(&mut self, v: VarId, span: Span) -> ExprId {
        self.node(Expr::Var(v), span)
    }

    fn proj(&mut self, tuple: ExprId, index: u32, span: Span) -> ExprId {
        self.node(Expr::Proj { tuple, index }, span)
    }

    fn proj_of(&mut self, v: VarId, index: u32, span: Span) -> ExprId {
        let t = self.var(v, span);
        self.proj(t, index, span)
    }

    fn prim(&mut self, op: PrimOp, args: Vec<ExprId>, span: Span) -> ExprId {
        self.node(Expr::Prim { op, args }, span)
    }

    fn or_all(&mut self, flags: Vec<ExprId>, span: Span) -> ExprId {
        let mut it = flags.into_iter();
        let first = match it.next() {
            Some(f) => f,
            None => return self.node(Expr::Const(Literal::Bool(false)), span),
        };
        it.fold(first, |acc, f| self.prim(PrimOp::Or, vec![acc, f], span))
    }

    fn has_loop(&mut self, e: ExprId) -> bool {
        if let Some(&b) = self.has_loop.get(&e) {
            return b;
        }
        let b = lalo_ir::stack::with_room(|| {
            let expr = self.k.expr(e).clone();
            let mut any = matches!(expr, Expr::While { .. });
            expr.for_each_child(|c| any |= self.has_loop(c));
            any
        });
        self.has_loop.insert(e, b);
        b
    }

    /// Binds a pair to a fresh variable and calls `k` with its value and flag; returns `let t = p in k(..)`.
    fn split(
        &mut self,
        r: Rw,
        name: &str,
        span: Span,
        k: impl FnOnce(&mut Self, ExprId, Option<ExprId>) -> ExprId,
    ) -> ExprId {
        match r {
            Rw::Plain(v) => k(self, v, None),
            Rw::Pair(p) => {
                let t = self.k.add_var(name);
                let value = self.proj_of(t, 0, span);
                let flag = self.proj_of(t, 1, span);
                let body = k(self, value, Some(flag));
                self.node(
                    Expr::Let {
                        var: t,
                        value: p,
                        body,
                    },
                    span,
                )
            }
        }
    }

    /// The pair form of `r`: `(r, false)` for a plain node.
    fn as_pair(&mut self, r: Rw, span: Span) -> ExprId {
        match r {
            Rw::Pair(p) => p,
            Rw::Plain(v) => {
                let f = self.node(Expr::Const(Literal::Bool(false)), span);
                self.node(Expr::Tuple(vec![v, f]), span)
            }
        }
    }

    fn rewrite(&mut self, e: ExprId) -> Rw {
        if let Some(&r) = self.done.get(&e) {
            return r;
        }
        let r = if self.has_loop(e) {
            lalo_ir::stack::with_room(|| self.rewrite_loopy(e))
        } else {
            Rw::Plain(e)
        };
        self.done.insert(e, r);
        r
    }

    /// Rewrites a node below which there is a loop; always returns a pair.
    fn rewrite_loopy(&mut self, e: ExprId) -> Rw {
        let span = self.k.span(e);
        let expr = self.k.expr(e).clone();
        let pair = match expr {
            Expr::Let { var, value, body } => {
                let value = self.rewrite(value);
                let body = self.rewrite(body);
                self.split(value, "fuel_let", span, |s, v, f1| {
                    let body = s.split(body, "fuel_body", span, |s, b, f2| {
                        let flag = s.or_all(f1.into_iter().chain(f2).collect(), span);
                        s.node(Expr::Tuple(vec![b, flag]), span)
                    });
                    s.node(
                        Expr::Let {
                            var,
                            value: v,
                            body,
                        },
                        span,
                    )
                })
            }
            Expr::Cond { cond, then, els } => {
                let cond = self.rewrite(cond);
                let then = self.rewrite(then);
                let els = self.rewrite(els);
                self.split(cond, "fuel_cond", span, |s, c, f1| {
                    let then = s.as_pair(then, span);
                    let els = s.as_pair(els, span);
                    let arms = s.node(Expr::Cond { cond: c, then, els }, span);
                    match f1 {
                        None => arms,
                        Some(f1) => s.split(Rw::Pair(arms), "fuel_arm", span, |s, v, f2| {
                            let flag = s.or_all(std::iter::once(f1).chain(f2).collect(), span);
                            s.node(Expr::Tuple(vec![v, flag]), span)
                        }),
                    }
                })
            }
            Expr::While {
                state,
                init,
                cond,
                body,
            } => self.rewrite_while(state, init, cond, body, span),
            other => {
                // Every operand is evaluated, so order does not matter: bind the pairs first.
                let children = other.children();
                let rws: Vec<Rw> = children.iter().map(|&c| self.rewrite(c)).collect();
                let mut map: HashMap<ExprId, ExprId> = HashMap::new();
                let mut flags = Vec::new();
                let mut binds = Vec::new();
                for (&c, &r) in children.iter().zip(&rws) {
                    if let (Rw::Pair(p), false) = (r, map.contains_key(&c)) {
                        let t = self.k.add_var("fuel_arg");
                        let v = self.proj_of(t, 0, span);
                        flags.push(self.proj_of(t, 1, span));
                        map.insert(c, v);
                        binds.push((t, p));
                    }
                }
                let rebuilt = other.map_children(|c| map.get(&c).copied().unwrap_or(c));
                let v = self.node(rebuilt, span);
                let flag = self.or_all(flags, span);
                let mut out = self.node(Expr::Tuple(vec![v, flag]), span);
                for (t, p) in binds.into_iter().rev() {
                    out = self.node(
                        Expr::Let {
                            var: t,
                            value: p,
                            body: out,
                        },
                        span,
                    );
                }
                out
            }
        };
        Rw::Pair(pair)
    }

    /// `while s = init { c } do { b }` over `(s, n, f, go)`; see the module documentation.
    fn rewrite_while(
        &mut self,
        s: VarId,
        init: ExprId,
        cond: ExprId,
        body: ExprId,
        span: Span,
    ) -> ExprId {
        let init = self.rewrite(init);
        let cond = self.rewrite(cond);
        let body = self.rewrite(body);
        let name = format!("{}_fuel", self.k.var_name(s));
        let p = self.k.add_var(name);

        // `let s = v; let (go, fc) = c; (s, n, or(flags), go)`.
        let step = |me: &mut Self, v: ExprId, n: ExprId, mut flags: Vec<ExprId>| {
            let inner = me.split(cond, "fuel_go", span, |me, go, fc| {
                flags.extend(fc);
                let sv = me.var(s, span);
                let flag = me.or_all(flags, span);
                me.node(Expr::Tuple(vec![sv, n, flag, go]), span)
            });
            me.node(
                Expr::Let {
                    var: s,
                    value: v,
                    body: inner,
                },
                span,
            )
        };

        let new_init = self.split(init, "fuel_init", span, |me, v, fi| {
            let zero = me.node(Expr::Const(Literal::U32(0)), span);
            step(me, v, zero, fi.into_iter().collect())
        });

        let go = self.proj_of(p, 3, span);
        let n = self.proj_of(p, 1, span);
        let lim = self.node(Expr::Const(Literal::U32(self.limit)), span);
        let below = self.prim(PrimOp::Lt, vec![n, lim], span);
        let new_cond = self.prim(PrimOp::And, vec![go, below], span);

        // `b` sees the old state in a scope of its own, closed before `s` is bound to the new state (a
        // variable is never bound again inside its own scope).
        let old_state = self.proj_of(p, 0, span);
        let next = match body {
            Rw::Plain(b) | Rw::Pair(b) => b,
        };
        let scoped = self.node(
            Expr::Let {
                var: s,
                value: old_state,
                body: next,
            },
            span,
        );
        let scoped = match body {
            Rw::Plain(_) => Rw::Plain(scoped),
            Rw::Pair(_) => Rw::Pair(scoped),
        };
        let new_body = self.split(scoped, "fuel_step", span, |me, v, fb| {
            let n = me.proj_of(p, 1, span);
            let one = me.node(Expr::Const(Literal::U32(1)), span);
            let n1 = me.prim(PrimOp::Add, vec![n, one], span);
            let f = me.proj_of(p, 2, span);
            step(me, v, n1, std::iter::once(f).chain(fb).collect())
        });

        let w = self.node(
            Expr::While {
                state: p,
                init: new_init,
                cond: new_cond,
                body: new_body,
            },
            span,
        );
        // Exhausted: nested flags, or the condition still held when the counter stopped the loop.
        let r = self.k.add_var("fuel_exit");
        let value = self.proj_of(r, 0, span);
        let nested = self.proj_of(r, 2, span);
        let go = self.proj_of(r, 3, span);
        let flag = self.or_all(vec![nested, go], span);
        let pair = self.node(Expr::Tuple(vec![value, flag]), span);
        self.node(
            Expr::Let {
                var: r,
                value: w,
                body: pair,
            },
            span,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use lalo_backends::inputs::{random_inputs, BufferData, Inputs};
    use lalo_backends::interp::{run_kernel, InterpOptions};
    use lalo_ir::random::{random_kernel, RandomConfig};
    use lalo_ir::text::parse_module;
    use lalo_ir::verify::{verify_kernel, VerifyOptions};

    fn kernel(src: &str) -> Kernel {
        let m = parse_module(src).unwrap_or_else(|e| panic!("{}", e.render("test", src)));
        m.kernels.into_iter().next().expect("one kernel")
    }

    /// Runs `k` with fuel `limit` in the interpreter, after checking that the fuelled kernel verifies.
    fn run_fuelled(k: &Kernel, limit: u32, inputs: &Inputs) -> Vec<BufferData> {
        let f = add_loop_fuel(k, limit);
        if let Err(errors) = verify_kernel(&f, &VerifyOptions::default()) {
            panic!("fuelled kernel does not verify: {errors:?}");
        }
        assert_eq!(f.outputs.last().map(|o| o.name.as_str()), Some(FUEL_OUTPUT));
        run_kernel(&f, inputs, &InterpOptions::default()).expect("fuelled kernel runs")
    }

    fn grid_inputs(k: &Kernel, n: u32) -> Inputs {
        random_inputs(k, 1, (n, 1))
    }

    #[test]
    fn counter_stops_at_the_limit_and_flags_only_real_exhaustion() {
        let k = kernel(
            "kernel count dims(1) grid(64) { output r: u32; \
             let x = global_id.x; while s = 0u { lt(s, x) } do { add(s, 1u) } }",
        );
        let inputs = grid_inputs(&k, 64);
        for limit in [0u32, 1, 7, 63, 64, 1000] {
            let out = run_fuelled(&k, limit, &inputs);
            let expect_r: Vec<u32> = (0..64).map(|x: u32| x.min(limit)).collect();
            // A loop that needs exactly `limit` iterations finishes normally.
            let expect_flag: Vec<u32> = (0..64).map(|x: u32| u32::from(x > limit)).collect();
            assert_eq!(out[0].words, expect_r, "limit {limit}");
            assert_eq!(out[1].words, expect_flag, "limit {limit}");
        }
    }

    #[test]
    fn an_endless_loop_terminates_flagged() {
        let k = kernel(
            "kernel forever dims(1) grid(4) { output r: u32; \
             while s = 0u { true } do { add(s, 1u) } }",
        );
        let out = run_fuelled(&k, 100, &grid_inputs(&k, 4));
        assert_eq!(out[0].words, vec![100; 4]);
        assert_eq!(out[1].words, vec![1; 4]);
    }

    #[test]
    fn nested_loops_untaken_arms_and_loops_in_conditions() {
        // Outer loop: x iterations; inner: i iterations (sum of 0..x); the else arm loops forever only
        // where x >= 20; the loop in the condition needs 3 iterations.
        let k = kernel(
            "kernel nest dims(1) grid(32) { output sum: u32; output e: u32; \
             let x = global_id.x; \
             let r = while s = (0u, 0u) { lt(s.0, x) } do { \
               let i = s.0; \
               let inner = while t = (0u, s.1) { lt(t.0, i) } do { (add(t.0, 1u), add(t.1, 1u)) }; \
               (add(i, 1u), inner.1) }; \
             let e = if lt(x, 20u) { 7u } else { while u = 0u { true } do { add(u, 1u) } }; \
             let c = while v = 0u { lt(v, while w = 0u { lt(w, 3u) } do { add(w, 1u) }) } do { add(v, 1u) }; \
             (add(r.1, c), e) }",
        );
        let inputs = grid_inputs(&k, 32);
        // Simulated independently: each loop execution stops after `limit` iterations.
        let model = |x: u32, limit: u32| {
            let mut flag = false;
            let outer = x.min(limit);
            flag |= x > limit;
            let mut sum = 0u32;
            for i in 0..outer {
                sum += i.min(limit);
                flag |= i > limit;
            }
            let e = if x < 20 {
                7
            } else {
                flag = true;
                limit
            };
            // `lt(v, 3)` with the inner count capped: the bound is min(3, limit).
            let bound = 3u32.min(limit);
            flag |= 3 > limit;
            let c = bound.min(limit);
            flag |= bound > limit;
            (sum + c, e, u32::from(flag))
        };
        for limit in [2u32, 3, 10, 40] {
            let out = run_fuelled(&k, limit, &inputs);
            for x in 0..32u32 {
                let (sum, e, flag) = model(x, limit);
                let i = x as usize;
                assert_eq!(
                    (out[0].words[i], out[1].words[i], out[2].words[i]),
                    (sum, e, flag),
                    "x {x}, limit {limit}"
                );
            }
        }
    }

    #[test]
    fn random_kernels_keep_their_outputs() {
        let cfg = RandomConfig::default();
        for seed in 0..60 {
            let k = random_kernel(seed, &cfg);
            let grid = if k.grid.dims == 2 { (5, 3) } else { (9, 1) };
            let inputs = random_inputs(&k, seed, grid);
            let plain =
                run_kernel(&k, &inputs, &InterpOptions::default()).expect("random kernel runs");
            // Random loops run at most 8 iterations: a limit of 8 never bites.
            let out = run_fuelled(&k, 8, &inputs);
            assert_eq!(&out[..plain.len()], &plain[..], "seed {seed}");
            assert!(
                out[plain.len()].words.iter().all(|&w| w == 0),
                "seed {seed}"
            );
            // With a tight limit, every invocation that is not flagged still gives the same outputs.
            for limit in [0, 1, 3] {
                let out = run_fuelled(&k, limit, &inputs);
                let flags = &out[plain.len()].words;
                for (i, &f) in flags.iter().enumerate() {
                    assert!(f <= 1, "seed {seed}: flag {f}");
                    if f == 0 {
                        for (a, b) in out.iter().zip(&plain) {
                            assert_eq!(
                                a.words[i], b.words[i],
                                "seed {seed}, limit {limit}, invocation {i}"
                            );
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn the_pass_refuses_a_second_run_and_checks_its_option() {
        let mut o = PassOptions::default();
        o.0.insert("limit".into(), "-1".into());
        let err = (LOOP_FUEL.create)(&o)
            .err()
            .expect("a negative limit is refused");
        assert!(err.message.contains("`-1`"), "{}", err.message);
        o.0.insert("limit".into(), "5".into());
        let pass = (LOOP_FUEL.create)(&o).expect("limit 5 is fine");
        let k = kernel("kernel k dims(1) { output r: u32; global_id.x }");
        let (m, _) = pass.run(Module { kernels: vec![k] }).expect("first run");
        assert_eq!(m.kernels[0].outputs.len(), 2);
        let err = pass.run(m).expect_err("second run refused");
        assert!(err.message.contains(FUEL_OUTPUT), "{}", err.message);
    }

    #[test]
    fn the_output_name_matches_the_runtime() {
        assert_eq!(FUEL_OUTPUT, lalo_backends::gpu::FUEL_OUTPUT);
    }
}
