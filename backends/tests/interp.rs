//! Tests of the reference interpreter and its inputs. Expected values are computed here, independently
//! of the interpreter: by hand for edge cases, in f64 or i64 arithmetic for sweeps, by plain Rust loops
//! for whole kernels.

use lalo_backends::inputs::{
    check_inputs, fnv1a, parse_literal, random_inputs, BufferData, InputError, Inputs,
};
use lalo_backends::interp::{run_kernel, InterpError, InterpOptions, DEFAULT_FUEL};
use lalo_ir::builder::{Ex, KernelBuilder};
use lalo_ir::{BoundsPolicy, Expr, ExprId, Kernel, Literal, PrimOp, Scalar, Scratch, Span};

// ---------------------------------------------------------------------------------------------
// Helpers

fn run(k: &Kernel, inputs: &Inputs) -> Vec<BufferData> {
    run_kernel(k, inputs, &InterpOptions::default()).unwrap_or_else(|e| panic!("{e}"))
}

fn run_with(
    k: &Kernel,
    inputs: &Inputs,
    opts: InterpOptions,
) -> Result<Vec<BufferData>, InterpError> {
    run_kernel(k, inputs, &opts)
}

fn inputs(grid: (u32, u32), params: Vec<Literal>, buffers: Vec<BufferData>) -> Inputs {
    Inputs {
        grid,
        params,
        buffers,
    }
}

fn param_of(b: &mut KernelBuilder, name: &str, ty: Scalar) -> ExprId {
    match ty {
        Scalar::Bool => b.param::<bool>(name).id(),
        Scalar::I32 => b.param::<i32>(name).id(),
        Scalar::U32 => b.param::<u32>(name).id(),
        Scalar::F32 => b.param::<f32>(name).id(),
    }
}

fn output_of(b: &mut KernelBuilder, ty: Scalar) {
    match ty {
        Scalar::I32 => b.output::<i32>("out"),
        Scalar::U32 | Scalar::Bool => b.output::<u32>("out"),
        Scalar::F32 => b.output::<f32>("out"),
    };
}

/// Runs one node built by `node` from parameters holding `args` (so nothing is constant) and returns
/// its value. A `bool` result goes through `cast<u32>`, since outputs are 32-bit.
fn eval_node(args: &[Literal], result: Scalar, node: impl FnOnce(Vec<ExprId>) -> Expr) -> Literal {
    let mut b = KernelBuilder::new("op", 1);
    let ids: Vec<ExprId> = args
        .iter()
        .enumerate()
        .map(|(i, a)| param_of(&mut b, &format!("p{i}"), a.scalar()))
        .collect();
    let mut body = b.raw(node(ids));
    if result == Scalar::Bool {
        body = b.raw(Expr::Cast {
            to: Scalar::U32,
            arg: body,
        });
    }
    output_of(&mut b, result);
    let k = b.finish(Ex::<()>::from_id(body));
    let out = run(&k, &inputs((1, 1), args.to_vec(), vec![]));
    let w = out[0].words[0];
    match result {
        Scalar::Bool => {
            assert!(w <= 1, "a cast bool is 0 or 1, got {w}");
            Literal::Bool(w == 1)
        }
        Scalar::I32 => Literal::I32(w as i32),
        Scalar::U32 => Literal::U32(w),
        Scalar::F32 => Literal::F32(w),
    }
}

fn result_type(op: PrimOp, args: &[Literal]) -> Scalar {
    use PrimOp::*;
    match op {
        Eq | Ne | Lt | Le | Gt | Ge => Scalar::Bool,
        Select => args[1].scalar(),
        _ => args[0].scalar(),
    }
}

fn prim(op: PrimOp, args: &[Literal]) -> Literal {
    eval_node(args, result_type(op, args), |ids| Expr::Prim {
        op,
        args: ids,
    })
}

fn cast(to: Scalar, a: Literal) -> Literal {
    eval_node(&[a], to, |ids| Expr::Cast { to, arg: ids[0] })
}

fn bitcast(to: Scalar, a: Literal) -> Literal {
    eval_node(&[a], to, |ids| Expr::Bitcast { to, arg: ids[0] })
}

use Literal::{Bool as B, I32 as I, U32 as U};
fn f(v: f32) -> Literal {
    Literal::f32(v)
}
fn fbits(l: Literal) -> u32 {
    match l {
        Literal::F32(b) => b,
        other => panic!("expected an f32, got {other:?}"),
    }
}

const F_EDGE: [f32; 16] = [
    0.0,
    -0.0,
    1.0,
    -1.0,
    0.5,
    1.5,
    -2.5,
    f32::INFINITY,
    f32::NEG_INFINITY,
    f32::NAN,
    1e-45,          // smallest subnormal
    -1.1754942e-38, // largest subnormal, negative
    f32::MIN_POSITIVE,
    f32::MAX,
    f32::MIN,
    3e9,
];
const I_EDGE: [i32; 9] = [0, 1, -1, 2, -7, 7, i32::MIN, i32::MAX, i32::MIN + 1];
const U_EDGE: [u32; 8] = [0, 1, 2, 7, 31, 0x8000_0000, 0x7fff_ffff, u32::MAX];

/// Two f32 results agree: same bits, or both NaN (a computed NaN's payload is the host's).
fn same_f32(got: u32, want: f32) -> bool {
    got == want.to_bits() || (f32::from_bits(got).is_nan() && want.is_nan())
}

// ---------------------------------------------------------------------------------------------
// Integer operations

#[test]
fn i32_arithmetic_sweep_matches_i64_reference() {
    for &a in &I_EDGE {
        for &b in &I_EDGE {
            let (wa, wb) = (i64::from(a), i64::from(b));
            let wrap = |v: i64| v as i32; // truncation to 32 bits is wrapping
            assert_eq!(
                prim(PrimOp::Add, &[I(a), I(b)]),
                I(wrap(wa + wb)),
                "{a} + {b}"
            );
            assert_eq!(
                prim(PrimOp::Sub, &[I(a), I(b)]),
                I(wrap(wa - wb)),
                "{a} - {b}"
            );
            assert_eq!(
                prim(PrimOp::Mul, &[I(a), I(b)]),
                I(wrap(wa * wb)),
                "{a} * {b}"
            );
            let div = if b == 0 { a } else { wrap(wa / wb) };
            assert_eq!(prim(PrimOp::Div, &[I(a), I(b)]), I(div), "{a} / {b}");
            let rem = if b == 0 { 0 } else { wrap(wa % wb) };
            assert_eq!(prim(PrimOp::Rem, &[I(a), I(b)]), I(rem), "{a} % {b}");
            assert_eq!(
                prim(PrimOp::Min, &[I(a), I(b)]),
                I(if wa < wb { a } else { b })
            );
            assert_eq!(
                prim(PrimOp::Max, &[I(a), I(b)]),
                I(if wa > wb { a } else { b })
            );
            assert_eq!(prim(PrimOp::Lt, &[I(a), I(b)]), B(wa < wb));
            assert_eq!(prim(PrimOp::Le, &[I(a), I(b)]), B(wa <= wb));
            assert_eq!(prim(PrimOp::Gt, &[I(a), I(b)]), B(wa > wb));
            assert_eq!(prim(PrimOp::Ge, &[I(a), I(b)]), B(wa >= wb));
            assert_eq!(prim(PrimOp::Eq, &[I(a), I(b)]), B(wa == wb));
            assert_eq!(prim(PrimOp::Ne, &[I(a), I(b)]), B(wa != wb));
        }
    }
}

#[test]
fn u32_arithmetic_sweep_matches_u64_reference() {
    for &a in &U_EDGE {
        for &b in &U_EDGE {
            let (wa, wb) = (u64::from(a), u64::from(b));
            let wrap = |v: u64| v as u32;
            assert_eq!(prim(PrimOp::Add, &[U(a), U(b)]), U(wrap(wa + wb)));
            assert_eq!(
                prim(PrimOp::Sub, &[U(a), U(b)]),
                U(wrap(wa.wrapping_sub(wb)))
            );
            assert_eq!(prim(PrimOp::Mul, &[U(a), U(b)]), U(wrap(wa * wb)));
            assert_eq!(
                prim(PrimOp::Div, &[U(a), U(b)]),
                U(if b == 0 { a } else { wrap(wa / wb) })
            );
            assert_eq!(
                prim(PrimOp::Rem, &[U(a), U(b)]),
                U(if b == 0 { 0 } else { wrap(wa % wb) })
            );
            assert_eq!(
                prim(PrimOp::Min, &[U(a), U(b)]),
                U(if wa < wb { a } else { b })
            );
            assert_eq!(
                prim(PrimOp::Max, &[U(a), U(b)]),
                U(if wa > wb { a } else { b })
            );
            assert_eq!(prim(PrimOp::Lt, &[U(a), U(b)]), B(wa < wb));
            assert_eq!(prim(PrimOp::Ge, &[U(a), U(b)]), B(wa >= wb));
            assert_eq!(prim(PrimOp::And, &[U(a), U(b)]), U(a & b));
            assert_eq!(prim(PrimOp::Or, &[U(a), U(b)]), U(a | b));
            assert_eq!(prim(PrimOp::Xor, &[U(a), U(b)]), U(a ^ b));
        }
    }
}

#[test]
fn integer_division_follows_wgsl() {
    assert_eq!(prim(PrimOp::Div, &[I(i32::MIN), I(-1)]), I(i32::MIN));
    assert_eq!(prim(PrimOp::Rem, &[I(i32::MIN), I(-1)]), I(0));
    assert_eq!(prim(PrimOp::Div, &[I(7), I(0)]), I(7));
    assert_eq!(prim(PrimOp::Div, &[I(-7), I(0)]), I(-7));
    assert_eq!(prim(PrimOp::Rem, &[I(7), I(0)]), I(0));
    assert_eq!(prim(PrimOp::Div, &[U(7), U(0)]), U(7));
    assert_eq!(prim(PrimOp::Rem, &[U(7), U(0)]), U(0));
    // Truncation toward zero; the remainder has the sign of the dividend.
    assert_eq!(prim(PrimOp::Div, &[I(-7), I(2)]), I(-3));
    assert_eq!(prim(PrimOp::Rem, &[I(-7), I(2)]), I(-1));
    assert_eq!(prim(PrimOp::Rem, &[I(7), I(-2)]), I(1));
    assert_eq!(prim(PrimOp::Div, &[U(u32::MAX), U(2)]), U(0x7fff_ffff));
}

#[test]
fn integer_unary_ops() {
    assert_eq!(prim(PrimOp::Neg, &[I(i32::MIN)]), I(i32::MIN));
    assert_eq!(prim(PrimOp::Neg, &[I(5)]), I(-5));
    assert_eq!(prim(PrimOp::Neg, &[U(1)]), U(u32::MAX));
    assert_eq!(prim(PrimOp::Neg, &[U(0)]), U(0));
    assert_eq!(prim(PrimOp::Abs, &[I(i32::MIN)]), I(i32::MIN));
    assert_eq!(prim(PrimOp::Abs, &[I(-3)]), I(3));
    assert_eq!(prim(PrimOp::Abs, &[U(u32::MAX)]), U(u32::MAX));
    assert_eq!(prim(PrimOp::Not, &[I(0)]), I(-1));
    assert_eq!(prim(PrimOp::Not, &[U(0x0f0f_0f0f)]), U(0xf0f0_f0f0));
    assert_eq!(prim(PrimOp::Not, &[B(true)]), B(false));
    assert_eq!(prim(PrimOp::And, &[I(-1), I(0x55)]), I(0x55));
    assert_eq!(prim(PrimOp::Or, &[I(i32::MIN), I(1)]), I(i32::MIN + 1));
    assert_eq!(prim(PrimOp::Xor, &[I(-1), I(1)]), I(-2));
}

#[test]
fn shifts_take_the_amount_modulo_32() {
    assert_eq!(prim(PrimOp::Shl, &[U(1), U(31)]), U(0x8000_0000));
    assert_eq!(prim(PrimOp::Shl, &[U(1), U(32)]), U(1));
    assert_eq!(prim(PrimOp::Shl, &[U(1), U(33)]), U(2));
    assert_eq!(prim(PrimOp::Shr, &[U(0x8000_0000), U(31)]), U(1));
    assert_eq!(prim(PrimOp::Shr, &[U(0x8000_0000), U(32)]), U(0x8000_0000));
    assert_eq!(prim(PrimOp::Shr, &[U(0x8000_0000), U(33)]), U(0x4000_0000));
    // Arithmetic on i32.
    assert_eq!(prim(PrimOp::Shr, &[I(-8), U(1)]), I(-4));
    assert_eq!(prim(PrimOp::Shr, &[I(-8), U(33)]), I(-4));
    assert_eq!(prim(PrimOp::Shr, &[I(i32::MIN), U(31)]), I(-1));
    assert_eq!(prim(PrimOp::Shr, &[I(-8), U(32)]), I(-8));
    assert_eq!(prim(PrimOp::Shl, &[I(-1), U(31)]), I(i32::MIN));
    assert_eq!(prim(PrimOp::Shl, &[I(3), U(32)]), I(3));
    assert_eq!(prim(PrimOp::Shl, &[I(3), U(33)]), I(6));
}

#[test]
fn bool_logic_and_comparisons() {
    for a in [false, true] {
        for b in [false, true] {
            assert_eq!(prim(PrimOp::And, &[B(a), B(b)]), B(a && b));
            assert_eq!(prim(PrimOp::Or, &[B(a), B(b)]), B(a || b));
            assert_eq!(prim(PrimOp::Xor, &[B(a), B(b)]), B(a != b));
            assert_eq!(prim(PrimOp::Eq, &[B(a), B(b)]), B(a == b));
            assert_eq!(prim(PrimOp::Ne, &[B(a), B(b)]), B(a != b));
            // false < true
            assert_eq!(prim(PrimOp::Lt, &[B(a), B(b)]), B(!a && b));
            assert_eq!(prim(PrimOp::Ge, &[B(a), B(b)]), B(a || !b));
        }
    }
}

#[test]
fn select_picks_by_the_condition_at_every_type() {
    for (x, y) in [
        (I(1), I(2)),
        (U(3), U(4)),
        (f(-0.0), f(0.0)),
        (B(true), B(false)),
    ] {
        assert_eq!(prim(PrimOp::Select, &[B(true), x, y]), x);
        assert_eq!(prim(PrimOp::Select, &[B(false), x, y]), y);
    }
    let nan = Literal::F32(0x7fc0_0123);
    assert_eq!(
        prim(PrimOp::Select, &[B(true), nan, f(1.0)]),
        nan,
        "NaN payload kept"
    );
}

// ---------------------------------------------------------------------------------------------
// Float operations

#[test]
fn f32_arithmetic_is_correctly_rounded() {
    // Rounding the exact f64 result to f32 is correct rounding for + - * / (f64 has > 2*24+2 bits).
    for &a in &F_EDGE {
        for &b in &F_EDGE {
            let (da, db) = (f64::from(a), f64::from(b));
            let cases = [
                (PrimOp::Add, (da + db) as f32),
                (PrimOp::Sub, (da - db) as f32),
                (PrimOp::Mul, (da * db) as f32),
                (PrimOp::Div, (da / db) as f32),
            ];
            for (op, want) in cases {
                let got = fbits(prim(op, &[f(a), f(b)]));
                assert!(
                    same_f32(got, want),
                    "{op:?}({a:e}, {b:e}) = {:e}, want {want:e}",
                    f32::from_bits(got)
                );
            }
        }
    }
    // Subnormal results are kept, not flushed.
    assert_eq!(fbits(prim(PrimOp::Mul, &[f(1e-45), f(3.0)])), 3);
    assert_eq!(
        fbits(prim(PrimOp::Sub, &[f(f32::MIN_POSITIVE), f(1e-45)])),
        0x007f_ffff
    );
    assert_eq!(
        fbits(prim(PrimOp::Div, &[f(1.0), f(-0.0)])),
        f32::NEG_INFINITY.to_bits()
    );
    assert_eq!(fbits(prim(PrimOp::Add, &[f(-0.0), f(-0.0)])), 0x8000_0000);
    assert_eq!(fbits(prim(PrimOp::Add, &[f(-0.0), f(0.0)])), 0);
}

#[test]
fn f32_comparisons_are_ordered() {
    for &a in &F_EDGE {
        for &b in &F_EDGE {
            let unordered = a.is_nan() || b.is_nan();
            let (da, db) = (f64::from(a), f64::from(b));
            assert_eq!(prim(PrimOp::Eq, &[f(a), f(b)]), B(!unordered && da == db));
            assert_eq!(prim(PrimOp::Ne, &[f(a), f(b)]), B(unordered || da != db));
            assert_eq!(prim(PrimOp::Lt, &[f(a), f(b)]), B(!unordered && da < db));
            assert_eq!(prim(PrimOp::Le, &[f(a), f(b)]), B(!unordered && da <= db));
            assert_eq!(prim(PrimOp::Gt, &[f(a), f(b)]), B(!unordered && da > db));
            assert_eq!(prim(PrimOp::Ge, &[f(a), f(b)]), B(!unordered && da >= db));
        }
    }
    assert_eq!(prim(PrimOp::Eq, &[f(-0.0), f(0.0)]), B(true));
}

#[test]
fn f32_min_max_are_compare_and_select() {
    let nan = f32::NAN;
    // min(a, b) = a < b ? a : b, so a NaN anywhere gives b, and ties of zeros give b.
    assert_eq!(
        fbits(prim(PrimOp::Min, &[f(nan), f(1.0)])),
        1.0f32.to_bits()
    );
    assert!(f32::from_bits(fbits(prim(PrimOp::Min, &[f(1.0), f(nan)]))).is_nan());
    assert_eq!(
        fbits(prim(PrimOp::Max, &[f(nan), f(1.0)])),
        1.0f32.to_bits()
    );
    assert!(f32::from_bits(fbits(prim(PrimOp::Max, &[f(1.0), f(nan)]))).is_nan());
    assert_eq!(fbits(prim(PrimOp::Min, &[f(-0.0), f(0.0)])), 0);
    assert_eq!(fbits(prim(PrimOp::Min, &[f(0.0), f(-0.0)])), 0x8000_0000);
    assert_eq!(fbits(prim(PrimOp::Max, &[f(-0.0), f(0.0)])), 0);
    assert_eq!(fbits(prim(PrimOp::Max, &[f(0.0), f(-0.0)])), 0x8000_0000);
    assert_eq!(
        fbits(prim(PrimOp::Min, &[f(-1.0), f(2.0)])),
        (-1.0f32).to_bits()
    );
    assert_eq!(
        fbits(prim(PrimOp::Max, &[f(f32::NEG_INFINITY), f(f32::MIN)])),
        f32::MIN.to_bits()
    );
}

#[test]
fn f32_unary_ops_work_on_bits() {
    // neg flips and abs clears the sign bit, also of NaN, exactly.
    assert_eq!(
        fbits(prim(PrimOp::Neg, &[Literal::F32(0x7fc0_0001)])),
        0xffc0_0001
    );
    assert_eq!(fbits(prim(PrimOp::Neg, &[f(0.0)])), 0x8000_0000);
    assert_eq!(
        fbits(prim(PrimOp::Abs, &[Literal::F32(0xffc0_0001)])),
        0x7fc0_0001
    );
    assert_eq!(fbits(prim(PrimOp::Abs, &[f(-0.0)])), 0);
    assert_eq!(
        fbits(prim(PrimOp::Abs, &[f(f32::NEG_INFINITY)])),
        f32::INFINITY.to_bits()
    );
    assert_eq!(fbits(prim(PrimOp::Neg, &[f(1e-45)])), 0x8000_0001);
}

#[test]
fn floor_and_sqrt() {
    let cases = [
        (1.5, 1.0),
        (-1.5, -2.0),
        (-0.5, -1.0),
        (0.5, 0.0),
        (-0.0, -0.0),
        (0.0, 0.0),
        (1e-45, 0.0),
        (-1e-45, -1.0),
        (f32::INFINITY, f32::INFINITY),
        (f32::NEG_INFINITY, f32::NEG_INFINITY),
        (8388607.5, 8388607.0),
    ];
    for (x, want) in cases {
        assert_eq!(
            fbits(prim(PrimOp::Floor, &[f(x)])),
            f32::to_bits(want),
            "floor({x:e})"
        );
    }
    assert!(f32::from_bits(fbits(prim(PrimOp::Floor, &[f(f32::NAN)]))).is_nan());

    assert_eq!(fbits(prim(PrimOp::Sqrt, &[f(-0.0)])), 0x8000_0000);
    assert_eq!(
        fbits(prim(PrimOp::Sqrt, &[f(f32::INFINITY)])),
        f32::INFINITY.to_bits()
    );
    assert!(f32::from_bits(fbits(prim(PrimOp::Sqrt, &[f(-1.0)]))).is_nan());
    for x in [2.0f32, 3.0, 1e-45, 0.1, 1e38, 12345.678] {
        // sqrt of an f32 rounded once in f64 and again to f32 is correctly rounded (2*24+2 <= 53).
        let want = f64::from(x).sqrt() as f32;
        assert_eq!(
            fbits(prim(PrimOp::Sqrt, &[f(x)])),
            want.to_bits(),
            "sqrt({x:e})"
        );
    }
}

#[test]
fn fma_rounds_once() {
    let e = f32::EPSILON; // 2^-23
                          // (1 + e)(1 - e) - 1 = -e^2 exactly; rounding the product first would give 0.
    let got = fbits(prim(PrimOp::Fma, &[f(1.0 + e), f(1.0 - e), f(-1.0)]));
    assert_eq!(got, (-(e * e)).to_bits());
    assert_eq!(
        fbits(prim(PrimOp::Fma, &[f(2.0), f(3.0), f(4.0)])),
        10.0f32.to_bits()
    );
    assert_eq!(
        fbits(prim(PrimOp::Fma, &[f(-0.0), f(1.0), f(-0.0)])),
        0x8000_0000
    );
    assert!(f32::from_bits(fbits(prim(
        PrimOp::Fma,
        &[f(f32::INFINITY), f(0.0), f(1.0)]
    )))
    .is_nan());
}

// ---------------------------------------------------------------------------------------------
// Casts and bitcasts

#[test]
fn float_to_int_casts_truncate_and_saturate() {
    let to_i = [
        (f32::NAN, 0),
        (f32::INFINITY, i32::MAX),
        (f32::NEG_INFINITY, i32::MIN),
        (-1.0, -1),
        (3e9, i32::MAX),
        (-3e9, i32::MIN),
        (-2.9, -2),
        (2.9, 2),
        (-0.0, 0),
        (1e-45, 0),
    ];
    for (x, want) in to_i {
        assert_eq!(cast(Scalar::I32, f(x)), I(want), "cast<i32>({x:e})");
    }
    let to_u = [
        (f32::NAN, 0),
        (f32::INFINITY, u32::MAX),
        (f32::NEG_INFINITY, 0),
        (-1.0, 0),
        (3e9, 3_000_000_000),
        (1e10, u32::MAX),
        (-0.5, 0),
        (2.9, 2),
    ];
    for (x, want) in to_u {
        assert_eq!(cast(Scalar::U32, f(x)), U(want), "cast<u32>({x:e})");
    }
}

#[test]
fn int_to_float_casts_round_to_nearest_even() {
    assert_eq!(cast(Scalar::F32, I(16_777_217)), f(16_777_216.0));
    assert_eq!(cast(Scalar::F32, I(16_777_219)), f(16_777_220.0));
    assert_eq!(cast(Scalar::F32, I(i32::MAX)), f(2_147_483_648.0));
    assert_eq!(cast(Scalar::F32, I(i32::MIN)), f(-2_147_483_648.0));
    assert_eq!(cast(Scalar::F32, I(-1)), f(-1.0));
    assert_eq!(cast(Scalar::F32, U(u32::MAX)), f(4_294_967_296.0));
    assert_eq!(cast(Scalar::F32, U(0)), f(0.0));
}

#[test]
fn casts_between_ints_and_bool() {
    assert_eq!(cast(Scalar::U32, I(-1)), U(u32::MAX));
    assert_eq!(cast(Scalar::I32, U(0x8000_0000)), I(i32::MIN));
    assert_eq!(cast(Scalar::I32, I(-5)), I(-5));
    assert_eq!(cast(Scalar::Bool, I(0)), B(false));
    assert_eq!(cast(Scalar::Bool, I(-5)), B(true));
    assert_eq!(cast(Scalar::Bool, U(0x8000_0000)), B(true));
    assert_eq!(cast(Scalar::Bool, f(-0.0)), B(false));
    assert_eq!(cast(Scalar::Bool, f(f32::NAN)), B(true));
    assert_eq!(cast(Scalar::Bool, f(1e-45)), B(true));
    assert_eq!(cast(Scalar::I32, B(true)), I(1));
    assert_eq!(cast(Scalar::U32, B(false)), U(0));
    assert_eq!(cast(Scalar::F32, B(true)), f(1.0));
    assert_eq!(cast(Scalar::F32, B(false)), f(0.0));
    assert_eq!(cast(Scalar::Bool, B(true)), B(true));
}

#[test]
fn bitcasts_keep_the_bits() {
    assert_eq!(bitcast(Scalar::U32, f(-0.0)), U(0x8000_0000));
    assert_eq!(
        bitcast(Scalar::F32, U(0x7fc0_0001)),
        Literal::F32(0x7fc0_0001)
    );
    assert_eq!(bitcast(Scalar::F32, U(1)), Literal::F32(1));
    assert_eq!(bitcast(Scalar::U32, I(-1)), U(u32::MAX));
    assert_eq!(bitcast(Scalar::I32, f(1.0)), I(0x3f80_0000));
    assert_eq!(
        bitcast(Scalar::I32, Literal::F32(0xff80_0000)),
        I(0xff80_0000u32 as i32)
    );
}

// ---------------------------------------------------------------------------------------------
// Control flow, loops and fuel

/// A loop that never ends: `while s = 0u { true } do { s + 1 }`.
fn endless(b: &mut KernelBuilder, name: &str) -> Ex<u32> {
    let zero = b.lit(0u32);
    b.while_(
        name,
        zero,
        |b, _| b.lit(true),
        |b, s| {
            let one = b.lit(1u32);
            b.add(s, one)
        },
    )
}

/// `for k in 0..n { acc = body(acc, k) }`: a `while` named `name` over `(acc, k)`, evaluating to the
/// last `acc`.
fn counted_loop<T>(
    b: &mut KernelBuilder,
    name: &str,
    acc: Ex<T>,
    n: u32,
    body: impl FnOnce(&mut KernelBuilder, Ex<T>, Ex<u32>) -> Ex<T>,
) -> Ex<T> {
    let zero = b.lit(0u32);
    let init = b.tuple((acc, zero));
    let r = b.while_(
        name,
        init,
        |b, s| {
            let k = b.get::<1, _>(s);
            let n = b.lit(n);
            b.lt(k, n)
        },
        |b, s| {
            let acc = b.get::<0, _>(s);
            let k = b.get::<1, _>(s);
            let next = body(b, acc, k);
            let one = b.lit(1u32);
            let k1 = b.add(k, one);
            b.tuple((next, k1))
        },
    );
    b.get::<0, _>(r)
}

fn opts_with_fuel(fuel: u64) -> InterpOptions {
    InterpOptions {
        fuel,
        ..InterpOptions::default()
    }
}

#[test]
fn if_evaluates_only_the_taken_arm() {
    let mut b = KernelBuilder::new("lazy_if", 1);
    let c = b.param::<bool>("c");
    let r = b.if_(c, |b| endless(b, "spin"), |b| b.lit(7u32));
    b.output::<u32>("out");
    let k = b.finish(r);
    let out = run_with(
        &k,
        &inputs((4, 1), vec![B(false)], vec![]),
        opts_with_fuel(100),
    )
    .unwrap();
    assert_eq!(out[0].words, vec![7; 4]);
    let err = run_with(
        &k,
        &inputs((4, 1), vec![B(true)], vec![]),
        opts_with_fuel(100),
    )
    .unwrap_err();
    assert!(matches!(err, InterpError::FuelExhausted { ref loop_var, .. } if loop_var == "spin"));
}

#[test]
fn and_or_select_evaluate_every_operand() {
    for op in [PrimOp::And, PrimOp::Or] {
        let mut b = KernelBuilder::new("strict", 1);
        let f_ = b.lit(false);
        let spin = endless(&mut b, "spin");
        let zero = b.lit(0u32);
        let never = b.eq(spin, zero);
        let both = b.raw(Expr::Prim {
            op,
            args: vec![f_.id(), never.id()],
        });
        let r = b.raw(Expr::Cast {
            to: Scalar::U32,
            arg: both,
        });
        b.output::<u32>("out");
        let k = b.finish(Ex::<u32>::from_id(r));
        let err = run_with(&k, &inputs((1, 1), vec![], vec![]), opts_with_fuel(50)).unwrap_err();
        assert!(
            matches!(err, InterpError::FuelExhausted { .. }),
            "{op:?}: {err}"
        );
    }
    let mut b = KernelBuilder::new("strict_select", 1);
    let t = b.lit(true);
    let one = b.lit(1u32);
    let spin = endless(&mut b, "spin");
    let r = b.select(t, one, spin);
    b.output::<u32>("out");
    let k = b.finish(r);
    let err = run_with(&k, &inputs((1, 1), vec![], vec![]), opts_with_fuel(50)).unwrap_err();
    assert!(matches!(err, InterpError::FuelExhausted { .. }));
}

fn collatz_kernel() -> Kernel {
    let mut b = KernelBuilder::new("collatz", 1);
    let starts = b.input::<u32>("starts", None);
    let limit = b.param::<u32>("limit");
    b.output::<u32>("steps");
    let x = b.global_id_x();
    let n0 = b.load(starts, x);
    let zero = b.lit(0u32);
    let init = b.tuple((n0, zero));
    let r = b.while_(
        "s",
        init,
        |b, s| {
            let n = b.get::<0, _>(s);
            let i = b.get::<1, _>(s);
            let one = b.lit(1u32);
            let not_one = b.ne(n, one);
            let below = b.lt(i, limit);
            b.and(not_one, below)
        },
        |b, s| {
            let n = b.get::<0, _>(s);
            let i = b.get::<1, _>(s);
            let one = b.lit(1u32);
            let three = b.lit(3u32);
            let zero = b.lit(0u32);
            let low = b.and(n, one);
            let even = b.eq(low, zero);
            let half = b.shr(n, one);
            let tripled = b.mul(three, n);
            let odd = b.add(tripled, one);
            let next = b.select(even, half, odd);
            let i1 = b.add(i, one);
            b.tuple((next, i1))
        },
    );
    let steps = b.get::<1, _>(r);
    b.finish(steps)
}

fn collatz_reference(n0: u32, limit: u32) -> u32 {
    let (mut n, mut i) = (n0, 0u32);
    while n != 1 && i < limit {
        n = if n % 2 == 0 {
            n / 2
        } else {
            n.wrapping_mul(3).wrapping_add(1)
        };
        i += 1;
    }
    i
}

#[test]
fn collatz_matches_a_rust_loop() {
    let k = collatz_kernel();
    let starts: Vec<u32> = (0..2000)
        .map(|i| i * 7 + 1)
        .chain([0, 27, u32::MAX])
        .collect();
    let n = starts.len() as u32;
    let limit = 500;
    let inp = inputs((n, 1), vec![U(limit)], vec![BufferData::from_u32(&starts)]);
    let out = run(&k, &inp);
    let want: Vec<u32> = starts
        .iter()
        .map(|&s| collatz_reference(s, limit))
        .collect();
    assert_eq!(out.len(), 1);
    assert_eq!(out[0].elem, Scalar::U32);
    assert_eq!(out[0].words, want);
    assert_eq!(want[(n - 2) as usize], 111, "27 takes 111 steps");
}

#[test]
fn parallel_and_sequential_runs_agree() {
    let k = collatz_kernel();
    let starts: Vec<u32> = (0..2500u32)
        .map(|i| i.wrapping_mul(2_654_435_761))
        .collect();
    let inp = inputs((2500, 1), vec![U(60)], vec![BufferData::from_u32(&starts)]);
    let seq = run_with(
        &k,
        &inp,
        InterpOptions {
            threads: 1,
            ..Default::default()
        },
    )
    .unwrap();
    for threads in [0, 3] {
        let par = run_with(
            &k,
            &inp,
            InterpOptions {
                threads,
                ..Default::default()
            },
        )
        .unwrap();
        assert_eq!(par, seq, "threads = {threads}");
    }
}

/// Loops `gid.x % 64` times (forever at x = `spin_at` or beyond).
fn counting_kernel(spin_at: u32) -> Kernel {
    let mut b = KernelBuilder::new("count", 1);
    b.output::<u32>("out");
    let gx = b.global_id_x();
    let mask = b.lit(63u32);
    let x = b.and(gx, mask);
    let stop = b.lit(spin_at);
    let zero = b.lit(0u32);
    let r = b.while_(
        "s",
        zero,
        |b, s| {
            let not_yet = b.lt(s, x);
            let spinning = b.ge(gx, stop);
            b.or(not_yet, spinning)
        },
        |b, s| {
            let one = b.lit(1u32);
            b.add(s, one)
        },
    );
    b.finish(r)
}

#[test]
fn fuel_exhaustion_names_the_loop_and_the_invocation() {
    let k = counting_kernel(3);
    let err = run_with(&k, &inputs((8, 1), vec![], vec![]), opts_with_fuel(1000)).unwrap_err();
    match &err {
        InterpError::FuelExhausted {
            kernel,
            loop_var,
            invocation,
            fuel,
            ..
        } => {
            assert_eq!(kernel, "count");
            assert_eq!(loop_var, "s");
            assert_eq!(*invocation, (3, 0));
            assert_eq!(*fuel, 1000);
        }
        other => panic!("expected fuel exhaustion, got {other}"),
    }
    let msg = err.to_string();
    assert!(
        msg.starts_with("loop fuel (1000 iterations) exhausted in `while s`"),
        "{msg}"
    );
    assert!(msg.contains("invocation (3, 0)"), "{msg}");

    // A parsed-like span shows as line:column.
    let mut k = counting_kernel(3);
    let w = k.body;
    k.spans[w.index()] = Span {
        start: 10,
        end: 20,
        line: 12,
        col: 5,
    };
    let msg = run_with(&k, &inputs((8, 1), vec![], vec![]), opts_with_fuel(1000))
        .unwrap_err()
        .to_string();
    assert!(
        msg.starts_with(
            "loop fuel (1000 iterations) exhausted in `while s` at 12:5, invocation (3, 0)"
        ),
        "{msg}"
    );
}

#[test]
fn fuel_counts_iterations_exactly() {
    // Invocation x runs x iterations; with fuel 5 invocations 0..=5 pass and 6 fails.
    let k = counting_kernel(u32::MAX);
    let out = run_with(&k, &inputs((6, 1), vec![], vec![]), opts_with_fuel(5)).unwrap();
    assert_eq!(out[0].words, vec![0, 1, 2, 3, 4, 5]);
    let err = run_with(&k, &inputs((7, 1), vec![], vec![]), opts_with_fuel(5)).unwrap_err();
    assert!(
        matches!(
            err,
            InterpError::FuelExhausted {
                invocation: (6, 0),
                ..
            }
        ),
        "{err}"
    );
    assert_eq!(DEFAULT_FUEL, 16_777_216);
    assert_eq!(InterpOptions::default().fuel, 16_777_216);
    assert_eq!(InterpOptions::default().bounds, BoundsPolicy::Restrict);
}

#[test]
fn the_first_failing_invocation_is_reported_in_parallel_runs() {
    let k = counting_kernel(3000);
    for threads in [0, 1, 4] {
        let err = run_with(
            &k,
            &inputs((4096, 1), vec![], vec![]),
            InterpOptions {
                fuel: 100,
                threads,
                ..Default::default()
            },
        )
        .unwrap_err();
        assert!(
            matches!(
                err,
                InterpError::FuelExhausted {
                    invocation: (3000, 0),
                    ..
                }
            ),
            "{threads}: {err}"
        );
    }
}

// ---------------------------------------------------------------------------------------------
// Vectors

/// Pushes `gid.x + 10*i` for i in 0..n onto a `vec<u32, 16>` stack, then pops everything, hashing
/// the popped values in order: `h = h * 31 + v`.
fn stack_kernel() -> Kernel {
    let mut b = KernelBuilder::new("stack", 1);
    let n = b.param::<u32>("n");
    b.output::<u32>("hash");
    b.output::<u32>("depth");
    let x = b.global_id_x();
    let zero = b.lit(0u32);
    let stack = b.vec_fill::<u32, 16>(zero);
    // (stack, sp, i, hash, max depth)
    let init = b.tuple((stack, zero, zero, zero, zero));
    let r = b.while_(
        "st",
        init,
        |b, s| {
            let i = b.get::<2, _>(s);
            let two = b.lit(2u32);
            let end = b.mul(n, two);
            b.lt(i, end)
        },
        |b, s| {
            let v = b.get::<0, _>(s);
            let sp = b.get::<1, _>(s);
            let i = b.get::<2, _>(s);
            let h = b.get::<3, _>(s);
            let d = b.get::<4, _>(s);
            let one = b.lit(1u32);
            let i1 = b.add(i, one);
            let pushing = b.lt(i, n);
            b.if_(
                pushing,
                |b| {
                    let ten = b.lit(10u32);
                    let ti = b.mul(ten, i);
                    let item = b.add(x, ti);
                    let v2 = b.vec_write(v, sp, item);
                    let sp1 = b.add(sp, one);
                    let d2 = b.max(d, sp1);
                    b.tuple((v2, sp1, i1, h, d2))
                },
                |b| {
                    let sp1 = b.sub(sp, one);
                    let top = b.vec_index(v, sp1);
                    let thirty_one = b.lit(31u32);
                    let h31 = b.mul(h, thirty_one);
                    let h2 = b.add(h31, top);
                    b.tuple((v, sp1, i1, h2, d))
                },
            )
        },
    );
    let h = b.get::<3, _>(r);
    let d = b.get::<4, _>(r);
    let out = b.tuple((h, d));
    b.finish(out)
}

#[test]
fn vec_stack_push_pop_matches_a_rust_stack() {
    let k = stack_kernel();
    for n in [0u32, 1, 5, 16] {
        let out = run(&k, &inputs((33, 1), vec![U(n)], vec![]));
        for x in 0..33u32 {
            let mut stack = Vec::new();
            for i in 0..n {
                stack.push(x + 10 * i);
            }
            let depth = stack.len() as u32;
            let mut h = 0u32;
            while let Some(v) = stack.pop() {
                h = h.wrapping_mul(31).wrapping_add(v);
            }
            assert_eq!(out[0].words[x as usize], h, "n = {n}, x = {x}");
            assert_eq!(out[1].words[x as usize], depth);
        }
    }
}

/// `(vec_index(w, i), vec_index(v, 3))` where `w = vec_write(v, j, 99)` and `v = [x, x+1, ..., x+15]`.
fn access_kernel() -> Kernel {
    let mut b = KernelBuilder::new("access", 1);
    let i = b.param::<u32>("i");
    let j = b.param::<u32>("j");
    b.output::<u32>("read");
    b.output::<u32>("old");
    let x = b.global_id_x();
    let zero = b.lit(0u32);
    let v0 = b.vec_fill::<u32, 16>(zero);
    // Fill element k with x + k.
    let v = counted_loop(&mut b, "f", v0, 16, |b, v, k| {
        let xk = b.add(x, k);
        b.vec_write(v, k, xk)
    });
    let r = b.let_("v", v, |b, v| {
        let ninety_nine = b.lit(99u32);
        let w = b.vec_write(v, j, ninety_nine);
        let read = b.vec_index(w, i);
        let three = b.lit(3u32);
        // `v` is used after the write: the write must not have changed it.
        let old = b.vec_index(v, three);
        b.tuple((read, old))
    });
    b.finish(r)
}

fn access(policy: BoundsPolicy, i: u32, j: u32) -> Result<(u32, u32), InterpError> {
    let k = access_kernel();
    let out = run_with(
        &k,
        &inputs((2, 1), vec![U(i), U(j)], vec![]),
        InterpOptions {
            bounds: policy,
            ..Default::default()
        },
    )?;
    // Invocation 1, so that a wrong index or a shared write would show.
    Ok((out[0].words[1], out[1].words[1]))
}

#[test]
fn in_range_accesses_agree_under_every_policy() {
    for policy in BoundsPolicy::ALL {
        assert_eq!(access(policy, 5, 5).unwrap(), (99, 4));
        assert_eq!(access(policy, 5, 6).unwrap(), (6, 4));
        assert_eq!(
            access(policy, 3, 3).unwrap(),
            (99, 4),
            "the old vector is unchanged"
        );
    }
}

#[test]
fn restrict_clamps_the_index() {
    // Read at 20 reads element 15 (x + 15 = 16); a write at 20 writes element 15.
    assert_eq!(access(BoundsPolicy::Restrict, 20, 0).unwrap(), (16, 4));
    assert_eq!(access(BoundsPolicy::Restrict, 15, 20).unwrap(), (99, 4));
    assert_eq!(
        access(BoundsPolicy::Restrict, u32::MAX, u32::MAX).unwrap(),
        (99, 4)
    );
}

#[test]
fn read_zero_skip_write() {
    assert_eq!(
        access(BoundsPolicy::ReadZeroSkipWrite, 20, 0).unwrap(),
        (0, 4)
    );
    // The write at 20 is skipped: element 15 keeps x + 15.
    assert_eq!(
        access(BoundsPolicy::ReadZeroSkipWrite, 15, 20).unwrap(),
        (16, 4)
    );
}

#[test]
fn unchecked_out_of_range_is_an_error() {
    let err = access(BoundsPolicy::Unchecked, 20, 0).unwrap_err();
    assert!(
        matches!(
            err,
            InterpError::VecOutOfRange {
                op: "vec_index",
                index: 20,
                len: 16,
                invocation: (0, 0),
                ..
            }
        ),
        "{err}"
    );
    let err = access(BoundsPolicy::Unchecked, 0, 16).unwrap_err();
    assert!(
        matches!(
            err,
            InterpError::VecOutOfRange {
                op: "vec_write",
                index: 16,
                len: 16,
                invocation: (0, 0),
                ..
            }
        ),
        "{err}"
    );
    let msg = err.to_string();
    assert!(
        msg.contains("vec_write") && msg.contains("16") && msg.contains("invocation (0, 0)"),
        "{msg}"
    );
}

#[test]
fn a_vector_used_in_both_arms_and_after_a_loop_keeps_its_value() {
    // let v = vec_fill<4>(1); let w = if c { vec_write(v, 0, 5) } else { vec_write(v, 1, 6) };
    // then read v[0] + v[1] (the originals) and w[0] + w[1] * 10 — every write must copy.
    let mut b = KernelBuilder::new("arms", 1);
    let c = b.param::<bool>("c");
    b.output::<u32>("orig");
    b.output::<u32>("new");
    let one = b.lit(1u32);
    let v0 = b.vec_fill::<u32, 4>(one);
    let r = b.let_("v", v0, |b, v| {
        let zero = b.lit(0u32);
        let one = b.lit(1u32);
        let w = b.if_(
            c,
            |b| {
                let five = b.lit(5u32);
                b.vec_write(v, zero, five)
            },
            |b| {
                let six = b.lit(6u32);
                b.vec_write(v, one, six)
            },
        );
        // A loop that rewrites a copy of `v` three times without touching `v`.
        let w = counted_loop(b, "l", w, 3, |b, u, _| {
            let two = b.lit(2u32);
            let old = b.vec_index(v, two);
            b.vec_write(u, two, old)
        });
        let a = b.vec_index(v, zero);
        let bb = b.vec_index(v, one);
        let orig = b.add(a, bb);
        let w0 = b.vec_index(w, zero);
        let w1 = b.vec_index(w, one);
        let ten = b.lit(10u32);
        let w1t = b.mul(w1, ten);
        let new = b.add(w0, w1t);
        b.tuple((orig, new))
    });
    let k = b.finish(r);
    let out = run(&k, &inputs((1, 1), vec![B(true)], vec![]));
    assert_eq!((out[0].words[0], out[1].words[0]), (2, 5 + 10));
    let out = run(&k, &inputs((1, 1), vec![B(false)], vec![]));
    assert_eq!((out[0].words[0], out[1].words[0]), (2, 1 + 60));
}

#[test]
fn a_reused_var_id_is_restored_on_scope_exit() {
    // let x = 1; (let x = 2; x) + x, with one VarId for both binders: 2 + 1.
    let mut k = Kernel::new(
        "reuse",
        lalo_ir::Grid {
            dims: 1,
            default: None,
        },
    );
    let x = k.add_var("x");
    let one = k.add(Expr::Const(U(1)));
    let two = k.add(Expr::Const(U(2)));
    let use_inner = k.add(Expr::Var(x));
    let inner = k.add(Expr::Let {
        var: x,
        value: two,
        body: use_inner,
    });
    let use_outer = k.add(Expr::Var(x));
    let sum = k.add(Expr::Prim {
        op: PrimOp::Add,
        args: vec![inner, use_outer],
    });
    k.body = k.add(Expr::Let {
        var: x,
        value: one,
        body: sum,
    });
    k.outputs.push(lalo_ir::Output {
        name: "out".into(),
        elem: Scalar::U32,
    });
    assert_eq!(run(&k, &inputs((1, 1), vec![], vec![]))[0].words, vec![3]);
}

// ---------------------------------------------------------------------------------------------
// Buffers, parameters, 2D grids

#[test]
fn two_d_grid_reads_float_buffers_and_params() {
    // out[y*w + x] = fma(a[y*w + x], $scale, b[x]) + cast<f32>(y) ; an index past b's end reads 0.
    let (w, h) = (7u32, 5u32);
    let mut bld = KernelBuilder::new("grid2d", 2);
    let a = bld.input::<f32>("a", None);
    let bb = bld.input::<f32>("b", Some(6));
    let scale = bld.param::<f32>("scale");
    bld.output::<f32>("out");
    bld.output::<u32>("index");
    let x = bld.global_id_x();
    let y = bld.global_id_y();
    let width = bld.grid_width();
    let height = bld.grid_height();
    let yw = bld.mul(y, width);
    let i = bld.add(yw, x);
    let ai = bld.load(a, i);
    let bx = bld.load(bb, x);
    let m = bld.fma(ai, scale, bx);
    let yf = bld.cast::<f32, u32>(y);
    let v = bld.add(m, yf);
    let hw = bld.mul(height, width);
    let check = bld.add(i, hw);
    let out = bld.tuple((v, check));
    let k = bld.finish(out);

    let av: Vec<f32> = (0..w * h).map(|i| i as f32 * 0.25 - 3.0).collect();
    let mut bv: Vec<f32> = vec![1.5, -0.0, f32::INFINITY, 1e-45, -2.0, 0.1];
    let scale_v = -1.25f32;
    let inp = inputs(
        (w, h),
        vec![f(scale_v)],
        vec![BufferData::from_f32(&av), BufferData::from_f32(&bv)],
    );
    let out = run(&k, &inp);
    bv.push(0.0); // x = 6 reads past the end of b: 0
    for yy in 0..h {
        for xx in 0..w {
            let i = (yy * w + xx) as usize;
            let fused = (f64::from(av[i]) * f64::from(scale_v) + f64::from(bv[xx as usize])) as f32;
            let want = fused + yy as f32;
            assert!(same_f32(out[0].words[i], want), "({xx}, {yy})");
            assert_eq!(out[1].words[i], i as u32 + w * h);
        }
    }
    assert_eq!(out[0].elem, Scalar::F32);
    assert_eq!(out[0].len(), (w * h) as usize);
}

// ---------------------------------------------------------------------------------------------
// Scratch memory (lowered code)

/// Thread-major scratch of 4 u32s per invocation: store x*10 + j at tid*4 + j for j in 0..4, then
/// load them back in reverse order and return sum_j (j+1) * value_j.
fn scratch_kernel(per_invocation: u32) -> Kernel {
    let mut b = KernelBuilder::new("scratch", 1);
    b.output::<u32>("out");
    let x = b.global_id_x().id();
    let four = b.raw(Expr::Const(U(4)));
    let base = b.raw(Expr::Prim {
        op: PrimOp::Mul,
        args: vec![x, four],
    });
    let ten = b.raw(Expr::Const(U(10)));
    let x10 = b.raw(Expr::Prim {
        op: PrimOp::Mul,
        args: vec![x, ten],
    });
    let mut token = b.raw(Expr::TokenStart);
    let mut offsets = Vec::new();
    for j in 0..4 {
        let jj = b.raw(Expr::Const(U(j)));
        let off = b.raw(Expr::Prim {
            op: PrimOp::Add,
            args: vec![base, jj],
        });
        let val = b.raw(Expr::Prim {
            op: PrimOp::Add,
            args: vec![x10, jj],
        });
        token = b.raw(Expr::ScratchStore {
            token,
            offset: off,
            value: val,
        });
        offsets.push(off);
    }
    let mut sum = b.raw(Expr::Const(U(0)));
    for (j, off) in offsets.iter().enumerate().rev() {
        let v = b.raw(Expr::ScratchLoad {
            elem: Scalar::U32,
            token,
            offset: *off,
        });
        let w = b.raw(Expr::Const(U(j as u32 + 1)));
        let wv = b.raw(Expr::Prim {
            op: PrimOp::Mul,
            args: vec![v, w],
        });
        sum = b.raw(Expr::Prim {
            op: PrimOp::Add,
            args: vec![sum, wv],
        });
    }
    let mut k = b.finish(Ex::<u32>::from_id(sum));
    k.scratch = Some(Scratch {
        elem: Scalar::U32,
        per_invocation,
        layout: lalo_ir::ScratchLayout::ThreadMajor,
    });
    k
}

#[test]
fn scratch_store_then_load() {
    let k = scratch_kernel(4);
    let out = run(&k, &inputs((2000, 1), vec![], vec![]));
    for x in 0..2000u32 {
        let want: u32 = (0..4).map(|j| (j + 1) * (x * 10 + j)).sum();
        assert_eq!(out[0].words[x as usize], want, "x = {x}");
    }
}

#[test]
fn scratch_offset_out_of_the_buffer_is_an_error() {
    // 3 elements per invocation, but the kernel uses 4: the last invocation's offsets run past the end.
    let k = scratch_kernel(3);
    let err = run_with(
        &k,
        &inputs((4, 1), vec![], vec![]),
        InterpOptions::default(),
    )
    .unwrap_err();
    match err {
        InterpError::ScratchOutOfRange {
            op,
            offset,
            len,
            invocation,
            ..
        } => {
            assert_eq!(op, "scratch_store");
            assert_eq!(len, 12);
            // Invocations 0..=2 store below 12; invocation 3 stores from 12 on.
            assert_eq!(invocation, (3, 0));
            assert_eq!(offset, 12);
        }
        other => panic!("expected a scratch error, got {other}"),
    }
    // Without a scratch declaration every access is out of range.
    let mut k = scratch_kernel(4);
    k.scratch = None;
    let err = run_with(
        &k,
        &inputs((1, 1), vec![], vec![]),
        InterpOptions::default(),
    )
    .unwrap_err();
    assert!(
        matches!(
            err,
            InterpError::ScratchOutOfRange {
                len: 0,
                invocation: (0, 0),
                ..
            }
        ),
        "{err}"
    );
}

// ---------------------------------------------------------------------------------------------
// Malformed kernels and deep nesting

#[test]
fn type_errors_are_internal_errors_not_panics() {
    type Case = Box<dyn Fn(&mut KernelBuilder) -> ExprId>;
    let cases: Vec<Case> = vec![
        Box::new(|b| {
            let i = b.lit(1i32).id();
            let x = b.lit(1.0f32).id();
            b.raw(Expr::Prim {
                op: PrimOp::Add,
                args: vec![i, x],
            })
        }),
        Box::new(|b| {
            let x = b.lit(1.0f32).id();
            b.raw(Expr::Prim {
                op: PrimOp::Shl,
                args: vec![x, x],
            })
        }),
        Box::new(|b| {
            let t = b.lit(true).id();
            b.raw(Expr::Bitcast {
                to: Scalar::U32,
                arg: t,
            })
        }),
        Box::new(|b| {
            let x = b.lit(1u32).id();
            b.raw(Expr::Proj { tuple: x, index: 0 })
        }),
        Box::new(|b| {
            let x = b.lit(1u32).id();
            let t = b.raw(Expr::Tuple(vec![x]));
            b.raw(Expr::Proj { tuple: t, index: 1 })
        }),
        Box::new(|b| {
            let x = b.lit(1u32).id();
            b.raw(Expr::Cond {
                cond: x,
                then: x,
                els: x,
            })
        }),
        Box::new(|b| {
            let x = b.lit(1u32).id();
            b.raw(Expr::VecIndex { vec: x, index: x })
        }),
        Box::new(|b| {
            let x = b.lit(1u32).id();
            b.raw(Expr::Load {
                buffer: 3,
                index: x,
            })
        }),
        Box::new(|b| b.raw(Expr::Param(2))),
        Box::new(|b| {
            b.raw(Expr::Prim {
                op: PrimOp::Add,
                args: vec![],
            })
        }),
        Box::new(|b| b.lit(1.0f32).id()), // an f32 for a u32 output
        Box::new(|b| {
            // A variable used outside its scope.
            let one = b.lit(1u32);
            let v = b.let_("v", one, |_, v| v);
            let Expr::Let { var, .. } = b.kernel().expr(v.id()).clone() else {
                unreachable!()
            };
            b.raw(Expr::Var(var))
        }),
        Box::new(|_| ExprId::from_index(1_000_000)),
    ];
    for (i, case) in cases.iter().enumerate() {
        let mut b = KernelBuilder::new("bad", 1);
        b.output::<u32>("out");
        let body = case(&mut b);
        let k = b.finish(Ex::<u32>::from_id(body));
        let err = run_with(
            &k,
            &inputs((1, 1), vec![], vec![]),
            InterpOptions::default(),
        )
        .unwrap_err();
        assert!(
            matches!(err, InterpError::Internal { .. }),
            "case {i}: {err}"
        );
        assert!(
            err.to_string().starts_with("malformed kernel `bad`"),
            "case {i}: {err}"
        );
    }
}

#[test]
fn deep_nesting_does_not_overflow_the_stack() {
    const DEPTH: u32 = 100_000;
    // add(add(add(x, 1), 1), ...) and a chain of lets, each DEPTH deep.
    let mut b = KernelBuilder::new("deep", 1);
    b.output::<u32>("a");
    b.output::<u32>("b");
    let mut e = b.global_id_x();
    for _ in 0..DEPTH {
        let one = b.lit(1u32);
        e = b.add(e, one);
    }
    fn lets(b: &mut KernelBuilder, acc: Ex<u32>, left: u32) -> Ex<u32> {
        if left == 0 {
            return acc;
        }
        let two = b.lit(2u32);
        let next = b.add(acc, two);
        b.let_("v", next, |b, v| lets(b, v, left - 1))
    }
    let zero = b.lit(0u32);
    // Builder recursion is the test's own: grow its stack too.
    let l = stacker::grow(256 << 20, || lets(&mut b, zero, DEPTH));
    let out = b.tuple((e, l));
    let k = b.finish(out);
    let res = run(&k, &inputs((3, 1), vec![], vec![]));
    assert_eq!(res[0].words, vec![DEPTH, DEPTH + 1, DEPTH + 2]);
    assert_eq!(res[1].words, vec![2 * DEPTH; 3]);
}

// ---------------------------------------------------------------------------------------------
// Inputs

fn declared_kernel() -> Kernel {
    let mut b = KernelBuilder::new("decl", 1);
    let limit = b.param::<u32>("limit");
    let _scale = b.param::<f32>("scale");
    let data = b.input::<f32>("data", Some(16));
    let _idx = b.input::<i32>("idx", None);
    b.output::<f32>("out");
    let _ = limit;
    let x = b.global_id_x();
    let v = b.load(data, x);
    b.finish(v)
}

#[test]
fn check_inputs_names_what_is_wrong() {
    let k = declared_kernel();
    let good = inputs(
        (4, 1),
        vec![U(1), f(2.0)],
        vec![BufferData::from_f32(&[1.0]), BufferData::from_i32(&[1])],
    );
    assert_eq!(check_inputs(&k, &good), Ok(()));
    // The error for `good` with one thing changed.
    let refused = |change: fn(&mut Inputs)| {
        let mut bad = good.clone();
        change(&mut bad);
        check_inputs(&k, &bad).unwrap_err()
    };

    let e = refused(|i| {
        i.params.pop();
    });
    assert!(matches!(
        e,
        InputError::ParamCount {
            expected: 2,
            found: 1,
            ..
        }
    ));
    assert!(e.to_string().contains("`scale`"), "{e}");

    let e = refused(|i| i.params[1] = I(2));
    assert!(
        matches!(e, InputError::ParamType { ref name, expected: Scalar::F32, found: Scalar::I32, .. } if name == "scale")
    );
    assert!(e.to_string().contains("`scale`"), "{e}");

    let e = refused(|i| {
        i.buffers.pop();
    });
    assert!(matches!(
        e,
        InputError::BufferCount {
            expected: 2,
            found: 1,
            ..
        }
    ));
    assert!(e.to_string().contains("`idx`"), "{e}");

    let e = refused(|i| i.buffers[0] = BufferData::from_u32(&[1]));
    assert!(matches!(e, InputError::BufferType { ref name, .. } if name == "data"));
    assert!(e.to_string().contains("`data`"), "{e}");

    assert!(matches!(
        refused(|i| i.grid = (0, 1)),
        InputError::ZeroGrid { .. }
    ));

    let mut bad = good.clone();
    bad.grid = (4, 2);
    let e = check_inputs(&k, &bad).unwrap_err();
    assert!(matches!(e, InputError::Height1D { height: 2, .. }));

    // run_kernel checks too.
    let err = run_kernel(&k, &bad, &InterpOptions::default()).unwrap_err();
    assert_eq!(err, InterpError::Inputs(e));
}

#[test]
fn random_inputs_are_deterministic_and_rich_in_edge_cases() {
    let k = declared_kernel();
    let a = random_inputs(&k, 42, (4096, 1));
    assert_eq!(a, random_inputs(&k, 42, (4096, 1)));
    assert_ne!(a, random_inputs(&k, 43, (4096, 1)));
    assert_eq!(check_inputs(&k, &a), Ok(()));
    assert_eq!(a.buffers[0].len(), 16, "default_len");
    assert_eq!(a.buffers[1].len(), 4096, "one per invocation");
    assert_eq!(a.params[0].scalar(), Scalar::U32);
    assert_eq!(a.params[1].scalar(), Scalar::F32);

    let mut b = KernelBuilder::new("many", 1);
    let fl = b.input::<f32>("f", None);
    let _i = b.input::<i32>("i", None);
    let _u = b.input::<u32>("u", None);
    b.output::<f32>("out");
    let zero = b.lit(0u32);
    let v = b.load(fl, zero);
    let k = b.finish(v);
    let inp = random_inputs(&k, 7, (64, 64));
    let fs = inp.buffers[0].to_f32();
    assert!(fs.iter().any(|v| v.to_bits() == 0x8000_0000), "-0.0");
    assert!(fs.contains(&f32::INFINITY) && fs.contains(&f32::NEG_INFINITY));
    assert!(fs.iter().any(|v| v.is_nan()));
    assert!(fs.iter().any(|v| v.is_subnormal()));
    assert!(fs.iter().any(|v| v.abs() > 1e30 && v.is_finite()));
    assert!(fs
        .iter()
        .any(|v| v.abs() < 1e-30 && *v != 0.0 && v.is_normal()));
    assert!(
        fs.iter()
            .any(|v| v.abs() > 0.5 && v.abs() < 100.0 && v.fract() != 0.0),
        "ordinary"
    );
    let is = inp.buffers[1].to_i32();
    for want in [0, 1, -1, i32::MIN, i32::MAX] {
        assert!(is.contains(&want), "{want}");
    }
    assert!(is.iter().any(|v| (2..100).contains(v)), "small values");
    let us = inp.buffers[2].as_u32();
    for want in [0, 1, u32::MAX] {
        assert!(us.contains(&want), "{want}");
    }
}

#[test]
fn buffer_bytes_and_checksums() {
    // Published FNV-1a 64 test vectors.
    assert_eq!(fnv1a(b""), 0xcbf2_9ce4_8422_2325);
    assert_eq!(fnv1a(b"a"), 0xaf63_dc4c_8601_ec8c);
    assert_eq!(fnv1a(b"foobar"), 0x8594_4171_f739_67e8);

    let buf = BufferData::from_f32(&[1.0, -0.0]);
    assert_eq!(buf.to_le_bytes(), vec![0, 0, 0x80, 0x3f, 0, 0, 0, 0x80]);
    assert_eq!(buf.checksum(), fnv1a(&[0, 0, 0x80, 0x3f, 0, 0, 0, 0x80]));
    assert_eq!(
        BufferData::from_le_bytes(Scalar::F32, &buf.to_le_bytes()),
        Ok(buf.clone())
    );
    let e = BufferData::from_le_bytes(Scalar::U32, &[1, 2, 3, 4, 5, 6]).unwrap_err();
    assert!(e.to_string().contains("6 bytes"), "{e}");
    assert!(BufferData::from_le_bytes(Scalar::Bool, &[0; 4]).is_err());
    assert_eq!(BufferData::from_i32(&[-1]).words, vec![u32::MAX]);
    assert_eq!(BufferData::from_i32(&[-1]).get(0), Some(I(-1)));
    assert_eq!(BufferData::from_u32(&[5]).get(1), None);
}

#[test]
fn parse_literal_reads_command_line_values() {
    assert_eq!(parse_literal("5", Scalar::U32), Ok(U(5)));
    assert_eq!(parse_literal("0x1f", Scalar::U32), Ok(U(31)));
    assert_eq!(parse_literal("7u", Scalar::U32), Ok(U(7)));
    assert_eq!(parse_literal("-3", Scalar::I32), Ok(I(-3)));
    assert_eq!(parse_literal("0x1f", Scalar::I32), Ok(I(31)));
    assert_eq!(parse_literal("0xffffffff", Scalar::I32), Ok(I(-1)));
    assert_eq!(parse_literal("-2147483648", Scalar::I32), Ok(I(i32::MIN)));
    assert_eq!(parse_literal("1.5", Scalar::F32), Ok(f(1.5)));
    assert_eq!(parse_literal("5", Scalar::F32), Ok(f(5.0)));
    assert_eq!(
        parse_literal("-0.0", Scalar::F32),
        Ok(Literal::F32(0x8000_0000))
    );
    assert_eq!(parse_literal("inf", Scalar::F32), Ok(f(f32::INFINITY)));
    assert_eq!(parse_literal("-inf", Scalar::F32), Ok(f(f32::NEG_INFINITY)));
    assert_eq!(
        parse_literal("nan", Scalar::F32),
        Ok(Literal::F32(0x7fc0_0000))
    );
    assert_eq!(parse_literal("1e-45", Scalar::F32), Ok(Literal::F32(1)));
    assert_eq!(
        parse_literal("f32_bits(0x7fc00001)", Scalar::F32),
        Ok(Literal::F32(0x7fc0_0001))
    );
    assert_eq!(parse_literal("true", Scalar::Bool), Ok(B(true)));
    assert_eq!(parse_literal("false", Scalar::Bool), Ok(B(false)));
    for (s, ty) in [
        ("-1", Scalar::U32),
        ("4294967296", Scalar::U32),
        ("2147483648", Scalar::I32),
        ("0x1ffffffff", Scalar::I32),
        ("1.5", Scalar::I32),
        ("abc", Scalar::F32),
        ("0x1f", Scalar::F32),
        ("yes", Scalar::Bool),
        ("", Scalar::U32),
        ("0x", Scalar::U32),
    ] {
        let e = parse_literal(s, ty).unwrap_err();
        assert!(
            e.contains(&format!("`{s}`")) && e.contains(ty.name()),
            "{s}: {e}"
        );
    }
}

// ---------------------------------------------------------------------------------------------
// Sharing

#[test]
fn a_shared_node_is_evaluated_once_per_binding() {
    // x_{i+1} = x_i + x_i, 200 levels of sharing: 2^200 evaluations without memoization.
    let mut b = KernelBuilder::new("dag", 1);
    b.output::<u32>("out");
    let mut x = b.global_id_x();
    for _ in 0..200 {
        x = b.add(x, x);
    }
    let k = b.finish(x);
    let out = run(&k, &inputs((3, 1), vec![], vec![]));
    // x * 2^200 wraps to 0 for every x.
    assert_eq!(out[0].words, vec![0, 0, 0]);

    // A shared node over the loop state is recomputed in each iteration: s' = (s + 1) * (s + 1) % 1000.
    let mut b = KernelBuilder::new("loop_dag", 1);
    b.output::<u32>("out");
    let zero = b.lit(0u32);
    let v = counted_loop(&mut b, "s", zero, 10, |b, v, _| {
        let one = b.lit(1u32);
        let v1 = b.add(v, one);
        let sq = b.mul(v1, v1);
        let m = b.lit(1000u32);
        b.rem(sq, m)
    });
    let k = b.finish(v);
    let mut want = 0u32;
    for _ in 0..10 {
        want = (want + 1) * (want + 1) % 1000;
    }
    assert_eq!(
        run(&k, &inputs((1, 1), vec![], vec![]))[0].words,
        vec![want]
    );
}

#[test]
fn a_shared_scratch_store_stores_once() {
    // t1 = store(t0, 0, 1); t2 = store(t1, 0, 2); t3 = store(t1, 1, 7);
    // (load(t2, 0), load(t3, 0)): evaluating t3 after t2 must not store 1 at 0 again.
    let mut b = KernelBuilder::new("once", 1);
    b.output::<u32>("a");
    b.output::<u32>("b");
    let t0 = b.raw(Expr::TokenStart);
    let (zero, one, two, seven) = (
        b.lit(0u32).id(),
        b.lit(1u32).id(),
        b.lit(2u32).id(),
        b.lit(7u32).id(),
    );
    let t1 = b.raw(Expr::ScratchStore {
        token: t0,
        offset: zero,
        value: one,
    });
    let t2 = b.raw(Expr::ScratchStore {
        token: t1,
        offset: zero,
        value: two,
    });
    let t3 = b.raw(Expr::ScratchStore {
        token: t1,
        offset: one,
        value: seven,
    });
    let a = b.raw(Expr::ScratchLoad {
        elem: Scalar::U32,
        token: t2,
        offset: zero,
    });
    let c = b.raw(Expr::ScratchLoad {
        elem: Scalar::U32,
        token: t3,
        offset: zero,
    });
    let body = b.raw(Expr::Tuple(vec![a, c]));
    let mut k = b.finish(Ex::<(u32, u32)>::from_id(body));
    k.scratch = Some(Scratch {
        elem: Scalar::U32,
        per_invocation: 2,
        layout: lalo_ir::ScratchLayout::ThreadMajor,
    });
    let out = run(&k, &inputs((1, 1), vec![], vec![]));
    assert_eq!((out[0].words[0], out[1].words[0]), (2, 2));
}
