//! The builder's closure-free `bind` and named fields: they build the same IR as `let_` and positional
//! projections, the result verifies, and a variable used after its scope has ended is caught; an
//! operator with a literal operand builds what `lit` and the operator build.

use lalo_ir::builder::{Ex, Fields, KernelBuilder, Vector};
use lalo_ir::eq::kernels_equal;
use lalo_ir::text::print_kernel;
use lalo_ir::verify::{verify_kernel, VerifyOptions};
use lalo_ir::{Expr, Kernel};

const NONE: u32 = u32::MAX;
const NODES: u32 = 40;

lalo_ir::fields! {
    /// The walk of `dfs`: node to visit, stack pointer, stack, nodes counted.
    struct Walk {
        node: u32,
        sp: u32,
        stack: Vector<u32, 8>,
        count: u32,
    }
}

fn declare() -> KernelBuilder {
    let mut b = KernelBuilder::new("dfs", 1);
    b.output::<u32>("count");
    b
}

/// Counts the nodes of the implicit binary tree `0 .. NODES` below `global_id.x`, with nested closures and
/// positional projections.
fn dfs_with_closures() -> Kernel {
    let mut b = declare();
    let x = b.global_id_x();
    let n = b.lit(NODES);
    let root = b.rem(x, n);
    let r = b.let_("root", root, |b, root| {
        let zero = b.lit(0u32);
        let stack = b.vec_fill::<u32, 8>(zero);
        let init = b.tuple((root, zero, stack, zero));
        let w = b.while_(
            "s",
            init,
            |b, s| {
                let node = b.get::<0, _>(s);
                let none = b.lit(NONE);
                b.ne(node, none)
            },
            |b, s| {
                let node = b.get::<0, _>(s);
                let two = b.lit(2u32);
                let one = b.lit(1u32);
                let l = b.mul(node, two);
                let l = b.add(l, one);
                b.let_("left", l, |b, left| {
                    let one = b.lit(1u32);
                    let right = b.add(left, one);
                    b.let_("right", right, |b, right| {
                        let n = b.lit(NODES);
                        let has_left = b.lt(left, n);
                        let has_right = b.lt(right, n);
                        let both = b.and(has_left, has_right);
                        b.let_("both", both, |b, both| {
                            let sp = b.get::<1, _>(s);
                            let stack = b.if_(
                                both,
                                |b| {
                                    let stack = b.get::<2, _>(s);
                                    b.vec_write(stack, sp, right)
                                },
                                |b| b.get::<2, _>(s),
                            );
                            let one = b.lit(1u32);
                            let sp1 = b.add(sp, one);
                            let sp = b.select(both, sp1, sp);
                            let none = b.lit(NONE);
                            let next = b.select(has_left, left, none);
                            let count = b.get::<3, _>(s);
                            let count = b.add(count, one);
                            let pushed = b.tuple((next, sp, stack, count));
                            b.let_("pushed", pushed, |b, p| {
                                // Pop when there is no left child.
                                let next = b.get::<0, _>(p);
                                let none = b.lit(NONE);
                                let stuck = b.eq(next, none);
                                let sp = b.get::<1, _>(p);
                                let zero = b.lit(0u32);
                                let any = b.gt(sp, zero);
                                let pop = b.and(stuck, any);
                                b.if_(
                                    pop,
                                    |b| {
                                        let one = b.lit(1u32);
                                        let top = b.sub(sp, one);
                                        b.let_("top", top, |b, top| {
                                            let stack = b.get::<2, _>(p);
                                            let n = b.vec_index(stack, top);
                                            let stack = b.get::<2, _>(p);
                                            let count = b.get::<3, _>(p);
                                            b.tuple((n, top, stack, count))
                                        })
                                    },
                                    |_| p,
                                )
                            })
                        })
                    })
                })
            },
        );
        b.let_("fin", w, |b, fin| b.get::<3, _>(fin))
    });
    b.finish(r)
}

/// The same kernel with `bind` and named fields.
fn dfs_with_bind() -> Kernel {
    let mut b = declare();
    let x = b.global_id_x();
    let n = b.lit(NODES);
    let root = b.rem(x, n);
    let root = b.bind("root", root);
    let zero = b.lit(0u32);
    let stack = b.vec_fill::<u32, 8>(zero);
    let init = Walk {
        node: root,
        sp: zero,
        stack,
        count: zero,
    };
    let w = b.while_fields(
        "s",
        init,
        |b, s| {
            let none = b.lit(NONE);
            b.ne(s.node, none)
        },
        |b, s| {
            let two = b.lit(2u32);
            let one = b.lit(1u32);
            let l = b.mul(s.node, two);
            let l = b.add(l, one);
            let left = b.bind("left", l);
            let right = b.add(left, one);
            let right = b.bind("right", right);
            let n = b.lit(NODES);
            let has_left = b.lt(left, n);
            let has_right = b.lt(right, n);
            let both = b.and(has_left, has_right);
            let both = b.bind("both", both);
            let stack = b.if_(both, |b| b.vec_write(s.stack, s.sp, right), |_| s.stack);
            let sp1 = b.add(s.sp, one);
            let none = b.lit(NONE);
            let pushed = Walk {
                node: b.select(has_left, left, none),
                sp: b.select(both, sp1, s.sp),
                stack,
                count: b.add(s.count, one),
            }
            .pack(b);
            let pv = b.bind("pushed", pushed);
            let p = Walk::unpack(b, pv);
            let stuck = b.eq(p.node, none);
            let zero = b.lit(0u32);
            let any = b.gt(p.sp, zero);
            let pop = b.and(stuck, any);
            b.if_(
                pop,
                |b| {
                    let top = b.sub(p.sp, one);
                    let top = b.bind("top", top);
                    Walk {
                        node: b.vec_index(p.stack, top),
                        sp: top,
                        ..p
                    }
                    .pack(b)
                },
                |_| pv,
            )
        },
    );
    let fin: Walk = b.bind_fields("fin", w);
    b.finish(fin.count)
}

fn assert_verifies(k: &Kernel) {
    if let Err(es) = verify_kernel(k, &VerifyOptions::default()) {
        panic!("{es:#?}\n{}", print_kernel(k));
    }
}

/// Checks that `k` verifies and that its printed body, line by line and trimmed, is `want`.
fn assert_body(k: &Kernel, want: &[&str]) {
    assert_verifies(k);
    let text = print_kernel(k);
    let body: Vec<&str> = text.lines().skip(3).map(str::trim).collect();
    assert_eq!(body, want, "{text}");
}

#[test]
fn bind_and_fields_build_what_closures_build() {
    let a = dfs_with_closures();
    let b = dfs_with_bind();
    assert_verifies(&a);
    assert_verifies(&b);
    assert_eq!(print_kernel(&a), print_kernel(&b));
    assert!(kernels_equal(&a, &b));
}

#[test]
fn a_bind_in_an_arm_or_loop_stays_there() {
    let mut b = declare();
    let x = b.global_id_x();
    let x = b.bind("x", x);
    let ten = b.lit(10u32);
    let small = b.lt(x, ten);
    let r = b.if_(
        small,
        |b| {
            let d = b.add(x, x);
            let d = b.bind("double", d);
            b.mul(d, d)
        },
        |b| {
            let w = b.while_(
                "n",
                x,
                |b, n| b.gt(n, ten),
                |b, n| {
                    let two = b.lit(2u32);
                    let half = b.div(n, two);
                    let half = b.bind("half", half);
                    b.sub(half, two)
                },
            );
            b.bind("w", w)
        },
    );
    let k = b.finish(r);
    assert_body(
        &k,
        &[
            "let x = global_id.x;",
            "if lt(x, 10u) {",
            "let double = add(x, x);",
            "mul(double, double)",
            "} else {",
            "let w = while n = x {",
            "gt(n, 10u)",
            "} do {",
            "let half = div(n, 2u);",
            "sub(half, 2u)",
            "};",
            "w",
            "}",
            "}",
        ],
    );
}

#[test]
fn binds_nest_in_the_order_they_are_made() {
    // A long chain without recursion: each bind encloses the ones made after it.
    const LEN: usize = 10_000;
    let mut b = declare();
    let mut y = b.global_id_x();
    for _ in 0..LEN {
        let one = b.lit(1u32);
        let next = b.add(y, one);
        y = b.bind("y", next);
    }
    let k = b.finish(y);
    assert_verifies(&k);
    let mut e = k.body;
    let mut lets = 0;
    while let Expr::Let { value, body, .. } = &k.exprs[e] {
        if lets > 0 {
            // The value uses the variable of the enclosing `let`.
            assert!(matches!(k.exprs[*value], Expr::Prim { .. }));
        }
        lets += 1;
        e = *body;
    }
    assert_eq!(lets, LEN);
    assert!(matches!(k.exprs[e], Expr::Var(_)));
}

#[test]
fn fields_pack_and_unpack_in_declaration_order() {
    let mut b = declare();
    let (x, zero) = (b.global_id_x(), b.lit(0u32));
    let stack = b.vec_fill::<u32, 8>(zero);
    let w = Walk {
        node: x,
        sp: zero,
        stack,
        count: x,
    }
    .pack(&mut b);
    let s: Walk = b.bind_fields("s", w);
    let top = b.vec_index(s.stack, s.sp);
    let sum = b.add(top, s.count);
    let k = b.finish(sum);
    assert_verifies(&k);
    let text = print_kernel(&k);
    assert!(
        text.contains("let s = (global_id.x, 0u, vec_fill<8>(0u), global_id.x);"),
        "{text}"
    );
    assert!(text.contains("add(vec_index(s.2, s.1), s.3)"), "{text}");
}

#[test]
#[should_panic(
    expected = "uses a variable bound in the then arm of an `if` after that scope ended"
)]
fn a_variable_used_after_its_scope_ended_is_caught() {
    let mut b = declare();
    let x = b.global_id_x();
    let t = b.lit(true);
    let mut leaked = None;
    let r = b.if_(
        t,
        |b| {
            let y = b.bind("y", x);
            let one = b.lit(1u32);
            let z = b.add(y, one);
            leaked = Some(z);
            z
        },
        |_| x,
    );
    let _ = b.add(r, leaked.unwrap());
}

#[test]
#[should_panic(expected = "bound in the body of `let y` after that scope ended")]
fn a_closure_variable_leaked_into_a_sibling_scope_is_caught() {
    let mut b = declare();
    let x = b.global_id_x();
    let mut leaked: Option<Ex<u32>> = None;
    let a = b.let_("y", x, |_, y| {
        leaked = Some(y);
        y
    });
    let _ = b.let_("z", a, |b, z| b.add(z, leaked.unwrap()));
}

#[test]
fn a_value_made_in_a_scope_from_outer_variables_may_leave_it() {
    let mut b = declare();
    let x = b.global_id_x();
    let x = b.bind("x", x);
    let t = b.lit(true);
    let mut kept = None;
    let r = b.if_(
        t,
        |b| {
            let one = b.lit(1u32);
            let y = b.add(x, one);
            kept = Some(y);
            y
        },
        |_| x,
    );
    let s = b.add(r, kept.unwrap());
    let k = b.finish(s);
    assert_verifies(&k);
}

#[test]
fn a_block_keeps_its_binds_to_itself() {
    let mut b = declare();
    let x = b.global_id_x();
    let x = b.bind("x", x);
    let inner = b.block(|b| {
        let one = b.lit(1u32);
        let y = b.add(x, one);
        let y = b.bind("y", y);
        let pair = b.tuple((y, y));
        b.get::<0, _>(pair)
    });
    let z = b.mul(inner, x);
    let z = b.bind("z", z);
    let k = b.finish(z);
    assert_body(
        &k,
        &[
            "let x = global_id.x;",
            "let z = mul({",
            "let y = add(x, 1u);",
            "(y, y).0",
            "}, x);",
            "z",
            "}",
        ],
    );
}

/// `x * 3 + 1 < 7` over the invocation's x, with each constant given to an operator or built by `lit`.
fn with_constants(literal_operands: bool) -> Kernel {
    let mut b = KernelBuilder::new("k", 1);
    b.output::<u32>("o");
    let x = b.global_id_x();
    let small = if literal_operands {
        let m = b.mul_lit(x, 3u32);
        let s = b.add_lit(m, 1u32);
        b.lt_lit(s, 7u32)
    } else {
        let three = b.lit(3u32);
        let m = b.mul(x, three);
        let one = b.lit(1u32);
        let s = b.add(m, one);
        let seven = b.lit(7u32);
        b.lt(s, seven)
    };
    let (yes, no) = (b.lit(1u32), b.lit(0u32));
    let o = b.select(small, yes, no);
    b.finish(o)
}

#[test]
fn literal_operands_build_what_lit_and_the_operator_build() {
    let (short, long) = (with_constants(true), with_constants(false));
    assert_verifies(&short);
    assert_eq!(print_kernel(&short), print_kernel(&long));
    assert!(
        print_kernel(&short).contains("lt(add(mul(global_id.x, 3u), 1u), 7u)"),
        "{}",
        print_kernel(&short)
    );
}
