//! Malformed structured forms, built by hand, each rejected by the check it breaks.

use super::*;
use crate::layout::SCRATCH_BASE_WORD;
use crate::structured::{build, BinOp, Local, ValueDef};
use lalo_ir::Axis;

/// A function under construction: values and locals are added, statements written by the test.
struct Form(Function);

impl Form {
    fn new() -> Self {
        Form(Function {
            name: "t".into(),
            values: Vec::new(),
            locals: Vec::new(),
            body: Block::new(),
        })
    }

    fn value(&mut self, inst: Inst, ty: Ty) -> ValueId {
        self.0.values.push(ValueDef {
            inst,
            ty,
            name: None,
        });
        ValueId(self.0.values.len() as u32 - 1)
    }

    fn konst(&mut self, l: Literal) -> ValueId {
        self.value(Inst::Const(l), Ty::Scalar(l.scalar()))
    }

    fn u(&mut self, inst: Inst) -> ValueId {
        self.value(inst, Ty::Scalar(Scalar::U32))
    }

    fn local(&mut self, ty: Ty) -> LocalId {
        self.0.locals.push(Local {
            ty,
            name: "x".into(),
        });
        LocalId(self.0.locals.len() as u32 - 1)
    }

    fn check(mut self, body: Block, bounds: BoundsPolicy) -> Result<()> {
        self.0.body = body;
        validate(&self.0, bounds)
    }
}

fn out(value: ValueId, index: ValueId) -> Stmt {
    Stmt::Output {
        output: 0,
        index,
        value,
    }
}

const R: BoundsPolicy = BoundsPolicy::Restrict;

#[test]
fn a_built_form_is_valid_under_every_policy() {
    let src = "kernel k dims(1) grid(8) {
  input xs: [f32; 8];
  output o: f32;
  let i = global_id.x;
  let v = vec_write(vec_fill<6>(0.0), rem(i, 7u), xs[i]);
  let w = vec_write(vec_fill<3>(1.0), i, vec_index(v, 2u));
  let n = while s = (0u, 0.0) { lt(s.0, shr(i, 1u)) } do { (add(s.0, 1u), add(s.1, vec_index(w, s.0))) };
  if lt(i, 3u) { add(n.1, vec_index(v, i)) } else { cast<f32>(div(cast<i32>(n.1), -3i)) }
}";
    let k = &lalo_ir::text::parse_module(src).expect("parses").kernels[0];
    for bounds in BoundsPolicy::ALL {
        let f = build(k, bounds).expect("builds");
        assert_eq!(validate(&f, bounds), Ok(()), "{bounds:?}:\n{f}");
    }
    // The restrict form clamps its dynamic indices; unchecked promises nothing and is refused under it.
    let f = build(k, BoundsPolicy::Unchecked).unwrap();
    assert!(matches!(
        validate(&f, R),
        Err(ValidateError::OutOfBounds { .. })
    ));
}

#[test]
fn ids_must_name_values_and_locals() {
    let mut f = Form::new();
    let zero = f.konst(Literal::U32(0));
    let e = f.check(vec![out(ValueId(7), zero)], R).unwrap_err();
    assert!(
        matches!(
            e,
            ValidateError::NoSuchValue {
                value: ValueId(7),
                count: 1,
                ..
            }
        ),
        "{e}"
    );
    let mut f = Form::new();
    let zero = f.konst(Literal::U32(0));
    let e = f.check(vec![Stmt::Store(LocalId(2), zero)], R).unwrap_err();
    assert!(
        matches!(
            e,
            ValidateError::NoSuchLocal {
                local: LocalId(2),
                ..
            }
        ),
        "{e}"
    );
}

#[test]
fn a_value_is_used_after_its_definition_and_in_its_block_only() {
    let mut f = Form::new();
    let x = f.u(Inst::InvocationId(Axis::X));
    let e = f.check(vec![out(x, x), Stmt::Def(x)], R).unwrap_err();
    assert_eq!(
        e,
        ValidateError::NotInScope {
            value: x,
            at: "body[0]".into()
        }
    );
    assert_eq!(e.to_string(), "body[0]: %0 is used where it is not defined (before its definition, or outside the block that defines it)");

    // Defined in an arm, used after the `if`.
    let mut f = Form::new();
    let (c, zero) = (f.konst(Literal::Bool(true)), f.konst(Literal::U32(0)));
    let x = f.u(Inst::InvocationId(Axis::X));
    let arm = |x| Stmt::If {
        cond: c,
        then: vec![Stmt::Def(x)],
        els: vec![],
    };
    let e = f.check(vec![arm(x), out(x, zero)], R).unwrap_err();
    assert!(matches!(e, ValidateError::NotInScope { at, .. } if at == "body[1]"));

    // Defined in a loop's body, used after the loop; a header's value is visible in the body.
    let mut f = Form::new();
    let zero = f.konst(Literal::U32(0));
    let c = f.value(Inst::InvocationId(Axis::Y), Ty::Scalar(Scalar::U32));
    let b = f.value(Inst::Bin(BinOp::Eq, c, zero), Ty::Scalar(Scalar::Bool));
    let x = f.u(Inst::Bin(BinOp::Add, c, c));
    let lp = Stmt::While {
        header: vec![Stmt::Def(c), Stmt::Def(b)],
        cond: b,
        body: vec![Stmt::Def(x)],
    };
    let e = f.check(vec![lp, out(x, zero)], R).unwrap_err();
    assert!(matches!(e, ValidateError::NotInScope { value, .. } if value == x));
}

#[test]
fn a_value_is_defined_once_and_a_constant_never() {
    let mut f = Form::new();
    let one = f.konst(Literal::U32(1));
    let e = f.check(vec![Stmt::Def(one)], R).unwrap_err();
    assert!(matches!(e, ValidateError::BadDef { value, .. } if value == one));
    let mut f = Form::new();
    let x = f.u(Inst::InvocationId(Axis::X));
    let e = f.check(vec![Stmt::Def(x), Stmt::Def(x)], R).unwrap_err();
    assert!(
        matches!(e, ValidateError::BadDef { why: "is defined a second time", ref at, .. } if at == "body[1]")
    );
}

#[test]
fn operands_and_results_have_the_types_the_operation_takes() {
    // add of a u32 and an i32.
    let mut f = Form::new();
    let (a, b) = (f.konst(Literal::U32(1)), f.konst(Literal::I32(1)));
    let x = f.u(Inst::Bin(BinOp::Add, a, b));
    let e = f.check(vec![Stmt::Def(x)], R).unwrap_err();
    assert!(
        matches!(e, ValidateError::Type { ref what, .. } if what.contains("add's second operand")),
        "{e}"
    );
    // A comparison declared as a u32.
    let mut f = Form::new();
    let a = f.konst(Literal::U32(1));
    let x = f.u(Inst::Bin(BinOp::Lt, a, a));
    assert!(matches!(
        f.check(vec![Stmt::Def(x)], R),
        Err(ValidateError::Type { .. })
    ));
    // A store of an f32 into a u32 local.
    let mut f = Form::new();
    let a = f.konst(Literal::f32(1.0));
    let l = f.local(Ty::Scalar(Scalar::U32));
    assert!(matches!(
        f.check(vec![Stmt::Store(l, a)], R),
        Err(ValidateError::Type { .. })
    ));
    // A fill of a register vector local.
    let mut f = Form::new();
    let a = f.konst(Literal::U32(1));
    let l = f.local(Ty::Vector(Scalar::U32, 3));
    assert!(matches!(
        f.check(vec![Stmt::Fill(l, a)], R),
        Err(ValidateError::Type { .. })
    ));
    // An if on a u32.
    let mut f = Form::new();
    let a = f.konst(Literal::U32(1));
    let e = f.check(
        vec![Stmt::If {
            cond: a,
            then: vec![],
            els: vec![],
        }],
        R,
    );
    assert!(matches!(e, Err(ValidateError::Type { ref what, .. }) if what.contains("condition")));
    // xor of bools (a printer maps it to a bitwise op).
    let mut f = Form::new();
    let t = f.konst(Literal::Bool(true));
    let x = f.value(Inst::Bin(BinOp::Xor, t, t), Ty::Scalar(Scalar::Bool));
    assert!(matches!(
        f.check(vec![Stmt::Def(x)], R),
        Err(ValidateError::Type { .. })
    ));
    // A constant declared with another type than its literal's.
    let mut f = Form::new();
    f.value(Inst::Const(Literal::U32(1)), Ty::Scalar(Scalar::I32));
    assert!(
        matches!(f.check(vec![], R), Err(ValidateError::Type { at, .. }) if at == "values[%0]")
    );
}

#[test]
fn types_have_storage() {
    let mut f = Form::new();
    f.local(Ty::Vector(Scalar::F32, 5));
    assert!(matches!(
        f.check(vec![], R),
        Err(ValidateError::BadShape { .. })
    ));
    let mut f = Form::new();
    f.local(Ty::Array(Scalar::F32, 4));
    assert!(matches!(
        f.check(vec![], R),
        Err(ValidateError::BadShape { .. })
    ));
}

/// `extract v[index]` of a splat of 4, with `index` built by `make`.
fn extract_with(
    bounds: BoundsPolicy,
    make: impl FnOnce(&mut Form) -> (Vec<Stmt>, ValueId),
) -> Result<()> {
    let mut f = Form::new();
    let one = f.konst(Literal::f32(1.0));
    let v = f.value(Inst::Splat(4, one), Ty::Vector(Scalar::F32, 4));
    let (mut body, i) = make(&mut f);
    let x = f.value(Inst::Extract(v, i), Ty::Scalar(Scalar::F32));
    body.splice(0..0, [Stmt::Def(v)]);
    body.push(Stmt::Def(x));
    f.check(body, bounds)
}

#[test]
fn vector_accesses_are_kept_in_range_as_the_policy_promises() {
    let raw = |f: &mut Form| {
        let i = f.u(Inst::InvocationId(Axis::X));
        (vec![Stmt::Def(i)], i)
    };
    let clamped = |c: u32| {
        move |f: &mut Form| {
            let i = f.u(Inst::InvocationId(Axis::X));
            let last = f.konst(Literal::U32(c));
            let at = f.u(Inst::UMin(i, last));
            (vec![Stmt::Def(i), Stmt::Def(at)], at)
        }
    };
    let konst = |c: u32| move |f: &mut Form| (vec![], f.konst(Literal::U32(c)));
    for bounds in [R, BoundsPolicy::ReadZeroSkipWrite] {
        assert!(matches!(
            extract_with(bounds, raw),
            Err(ValidateError::OutOfBounds { len: 4, .. })
        ));
        assert_eq!(extract_with(bounds, clamped(3)), Ok(()));
        assert!(matches!(
            extract_with(bounds, clamped(4)),
            Err(ValidateError::OutOfBounds { .. })
        ));
    }
    assert_eq!(extract_with(BoundsPolicy::Unchecked, raw), Ok(()));
    assert_eq!(extract_with(BoundsPolicy::Unchecked, konst(3)), Ok(()));
    let e = extract_with(BoundsPolicy::Unchecked, konst(4)).unwrap_err();
    assert!(
        matches!(e, ValidateError::OutOfBounds { ref index, .. } if index == "4u"),
        "{e}"
    );
}

#[test]
fn input_and_scratch_indices_are_clamped_and_relative() {
    let mut f = Form::new();
    let i = f.u(Inst::InvocationId(Axis::X));
    let x = f.value(Inst::InputLoad(0, i), Ty::Scalar(Scalar::F32));
    let e = f.check(vec![Stmt::Def(i), Stmt::Def(x)], R).unwrap_err();
    assert!(matches!(e, ValidateError::InputIndex { buffer: 0, .. }));

    let mut f = Form::new();
    let i = f.u(Inst::InvocationId(Axis::X));
    let len = f.u(Inst::InputLen(0));
    let one = f.konst(Literal::U32(1));
    let last = f.u(Inst::Bin(BinOp::Sub, len, one));
    let at = f.u(Inst::UMin(i, last));
    let x = f.value(Inst::InputLoad(0, at), Ty::Scalar(Scalar::F32));
    let defs = [i, len, last, at, x].map(Stmt::Def).to_vec();
    assert_eq!(f.check(defs, R), Ok(()));

    let mut f = Form::new();
    let i = f.u(Inst::InvocationId(Axis::X));
    let w = f.u(Inst::ScratchLoad(i));
    let e = f.check(vec![Stmt::Def(i), Stmt::Def(w)], R).unwrap_err();
    assert!(matches!(e, ValidateError::ScratchIndex { index, .. } if index == i));
    let mut f = Form::new();
    let i = f.u(Inst::InvocationId(Axis::X));
    let base = f.u(Inst::Uniform(SCRATCH_BASE_WORD));
    let at = f.u(Inst::Bin(BinOp::Sub, i, base));
    let defs = [i, base, at].map(Stmt::Def).into_iter();
    assert_eq!(
        f.check(defs.chain([Stmt::ScratchStore(at, i)]).collect(), R),
        Ok(())
    );
}

#[test]
fn a_local_is_written_on_every_path_before_it_is_read() {
    // Read, never written.
    let mut f = Form::new();
    let l = f.local(Ty::Scalar(Scalar::U32));
    let x = f.u(Inst::Load(l));
    let e = f.check(vec![Stmt::Def(x)], R).unwrap_err();
    assert!(matches!(e, ValidateError::Uninitialized { local, .. } if local == l));

    // Written by one arm of an `if` only; by both; by one whose other arm returns.
    let arms = |then_stores: bool, else_stores: bool, else_returns: bool| {
        let mut f = Form::new();
        let (c, zero) = (f.konst(Literal::Bool(true)), f.konst(Literal::U32(0)));
        let l = f.local(Ty::Scalar(Scalar::U32));
        let x = f.u(Inst::Load(l));
        let arm = |stores: bool| {
            if stores {
                vec![Stmt::Store(l, zero)]
            } else {
                vec![]
            }
        };
        let mut els = arm(else_stores);
        if else_returns {
            els.push(Stmt::Return);
        }
        let body = vec![
            Stmt::If {
                cond: c,
                then: arm(then_stores),
                els,
            },
            Stmt::Def(x),
        ];
        f.check(body, R)
    };
    assert!(matches!(
        arms(true, false, false),
        Err(ValidateError::Uninitialized { .. })
    ));
    assert!(matches!(
        arms(false, true, false),
        Err(ValidateError::Uninitialized { .. })
    ));
    assert_eq!(arms(true, true, false), Ok(()));
    assert_eq!(arms(true, false, true), Ok(()));

    // Written in a loop's body only, read after the loop.
    let mut f = Form::new();
    let (c, zero) = (f.konst(Literal::Bool(false)), f.konst(Literal::U32(0)));
    let l = f.local(Ty::Array(Scalar::U32, 8));
    let x = f.u(Inst::LoadElem(l, zero));
    let lp = Stmt::While {
        header: vec![],
        cond: c,
        body: vec![Stmt::Fill(l, zero)],
    };
    let e = f.check(vec![lp, Stmt::Def(x)], R).unwrap_err();
    assert!(
        matches!(e, ValidateError::Uninitialized { ref at, .. } if at == "body[1]"),
        "{e}"
    );
}

#[test]
fn a_return_ends_a_block_outside_a_loop() {
    let mut f = Form::new();
    let zero = f.konst(Literal::U32(0));
    let e = f.check(vec![Stmt::Return, out(zero, zero)], R).unwrap_err();
    assert!(matches!(e, ValidateError::MisplacedReturn { why, .. } if why.contains("last")));

    let mut f = Form::new();
    let t = f.konst(Literal::Bool(true));
    let lp = |body| Stmt::While {
        header: vec![],
        cond: t,
        body,
    };
    let nested = Stmt::If {
        cond: t,
        then: vec![Stmt::Return],
        els: vec![],
    };
    let e = f.check(vec![lp(vec![Stmt::Return])], R).unwrap_err();
    assert!(
        matches!(e, ValidateError::MisplacedReturn { ref at, .. } if at == "body[0].loop[0]"),
        "{e}"
    );
    let mut f = Form::new();
    f.konst(Literal::Bool(true));
    assert_eq!(f.check(vec![lp(vec![nested])], R), Ok(()));
}

#[test]
fn the_numeric_rules_are_expanded() {
    let binary = |op: BinOp, s: Scalar, by: Literal| {
        let mut f = Form::new();
        let x = f.value(Inst::Uniform(5), Ty::Scalar(s));
        let b = f.konst(by);
        let r = f.value(Inst::Bin(op, x, b), Ty::Scalar(s));
        f.check(vec![Stmt::Def(x), Stmt::Def(r)], R)
    };
    assert!(matches!(
        binary(BinOp::Shl, Scalar::U32, Literal::U32(32)),
        Err(ValidateError::Numeric { .. })
    ));
    assert_eq!(binary(BinOp::Shl, Scalar::U32, Literal::U32(31)), Ok(()));
    assert!(matches!(
        binary(BinOp::Div, Scalar::U32, Literal::U32(0)),
        Err(ValidateError::Numeric { .. })
    ));
    assert!(matches!(
        binary(BinOp::Rem, Scalar::I32, Literal::I32(-1)),
        Err(ValidateError::Numeric { .. })
    ));
    assert_eq!(binary(BinOp::Div, Scalar::I32, Literal::I32(-3)), Ok(()));

    // A dynamic divisor must be a select of 1.
    let mut f = Form::new();
    let x = f.value(Inst::Uniform(5), Ty::Scalar(Scalar::U32));
    let r = f.u(Inst::Bin(BinOp::Div, x, x));
    assert!(matches!(
        f.check(vec![Stmt::Def(x), Stmt::Def(r)], R),
        Err(ValidateError::Numeric { .. })
    ));

    // A float-to-int conversion of a value not replaced when out of range.
    let mut f = Form::new();
    let x = f.value(Inst::Uniform(5), Ty::Scalar(Scalar::F32));
    let r = f.value(Inst::Convert(Scalar::I32, x), Ty::Scalar(Scalar::I32));
    assert!(matches!(
        f.check(vec![Stmt::Def(x), Stmt::Def(r)], R),
        Err(ValidateError::Numeric { .. })
    ));
}
