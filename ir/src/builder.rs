//! An embedded DSL for writing kernels in Rust.
//!
//! Handles are typed (`Ex<u32>`, `Ex<Vector<u32, 16>>`, `Ex<(f32, u32)>`), so most type errors are Rust
//! compile errors; what Rust's types cannot express (e.g. output types against the body) is left to the
//! verifier. Binders are closures, in the spirit of Accelerate's HOAS `let` and `while`.

use crate::expr::{Axis, Expr, ExprId, Literal, PrimOp};
use crate::module::{Grid, Input, Kernel, Output, Param};
use crate::types::{Scalar, Type};
use std::marker::PhantomData;

/// A typed handle to an expression being built.
pub struct Ex<T> {
    id: ExprId,
    marker: PhantomData<fn() -> T>,
}

impl<T> Clone for Ex<T> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<T> Copy for Ex<T> {}
impl<T> std::fmt::Debug for Ex<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Ex{:?}", self.id)
    }
}

impl<T> Ex<T> {
    /// The untyped node handle.
    pub fn id(self) -> ExprId {
        self.id
    }

    /// Wraps an untyped handle; the caller vouches for the type (the verifier checks it).
    pub fn from_id(id: ExprId) -> Ex<T> {
        Ex {
            id,
            marker: PhantomData,
        }
    }
}

/// A Rust type that stands for an IR type.
pub trait IrType {
    /// The IR type.
    fn ir_type() -> Type;
}

/// A Rust scalar type that stands for an IR scalar.
pub trait ScalarType: IrType + Copy {
    /// The IR scalar.
    const SCALAR: Scalar;
    /// The literal of a Rust value.
    fn literal(self) -> Literal;
}

/// Scalars with arithmetic: `i32`, `u32`, `f32`.
pub trait Numeric: ScalarType {}
/// Integer scalars: `i32`, `u32`.
pub trait Integer: Numeric {}
/// Scalars with and/or/xor/not: `bool`, `i32`, `u32`.
pub trait Logic: ScalarType {}

macro_rules! scalar_type {
    ($t:ty, $s:ident, $lit:expr) => {
        impl IrType for $t {
            fn ir_type() -> Type {
                Type::Scalar(Scalar::$s)
            }
        }
        impl ScalarType for $t {
            const SCALAR: Scalar = Scalar::$s;
            fn literal(self) -> Literal {
                ($lit)(self)
            }
        }
    };
}
scalar_type!(bool, Bool, Literal::Bool);
scalar_type!(i32, I32, Literal::I32);
scalar_type!(u32, U32, Literal::U32);
scalar_type!(f32, F32, Literal::f32);
impl Numeric for i32 {}
impl Numeric for u32 {}
impl Numeric for f32 {}
impl Integer for i32 {}
impl Integer for u32 {}
impl Logic for bool {}
impl Logic for i32 {}
impl Logic for u32 {}

/// The type-level `vec<T, N>`.
pub struct Vector<T, const N: u32>(PhantomData<T>);

impl<T: ScalarType, const N: u32> IrType for Vector<T, N> {
    fn ir_type() -> Type {
        Type::Vec {
            elem: T::SCALAR,
            len: N,
        }
    }
}

/// A `vec<T, N>` whose length is chosen at run time of the builder (e.g. a stack sized to a scene).
pub struct DynVector<T>(PhantomData<T>);

/// A tuple type whose component `I` has type `Out`.
pub trait Component<const I: u32> {
    /// The component's type.
    type Out;
}

/// Tuples of typed handles that can be packed into one tuple expression.
pub trait TupleOf {
    /// The tuple type built.
    type Out;
    /// The component handles in order.
    fn ids(self) -> Vec<ExprId>;
}

macro_rules! tuple_impls {
    ($(($($T:ident $i:tt),*)),*) => {$(
        impl<$($T: IrType),*> IrType for ($($T,)*) {
            fn ir_type() -> Type {
                Type::Tuple(vec![$($T::ir_type()),*])
            }
        }
        impl<$($T),*> TupleOf for ($(Ex<$T>,)*) {
            type Out = ($($T,)*);
            #[allow(clippy::unused_unit)]
            fn ids(self) -> Vec<ExprId> {
                vec![$(self.$i.id),*]
            }
        }
        tuple_impls!(@component ($($T),*) $($T $i),*);
    )*};
    (@component $all:tt $($T:ident $i:tt),*) => {$(
        tuple_impls!(@one $all $T $i);
    )*};
    (@one ($($A:ident),*) $T:ident $i:tt) => {
        impl<$($A),*> Component<$i> for ($($A,)*) {
            type Out = $T;
        }
    };
}
tuple_impls!(
    (A 0),
    (A 0, B 1),
    (A 0, B 1, C 2),
    (A 0, B 1, C 2, D 3),
    (A 0, B 1, C 2, D 3, E 4),
    (A 0, B 1, C 2, D 3, E 4, F 5),
    (A 0, B 1, C 2, D 3, E 4, F 5, G 6),
    (A 0, B 1, C 2, D 3, E 4, F 5, G 6, H 7)
);

impl IrType for () {
    fn ir_type() -> Type {
        Type::unit()
    }
}

/// A typed handle to an input buffer.
pub struct Buf<T> {
    index: u32,
    marker: PhantomData<fn() -> T>,
}
impl<T> Clone for Buf<T> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<T> Copy for Buf<T> {}

/// Builds one kernel: declare parameters, inputs and outputs, then [`KernelBuilder::finish`] with a body.
pub struct KernelBuilder {
    kernel: Kernel,
}

impl KernelBuilder {
    /// A builder for a kernel over a grid of `dims` (1 or 2) dimensions.
    pub fn new(name: impl Into<String>, dims: u8) -> KernelBuilder {
        KernelBuilder {
            kernel: Kernel::new(
                name,
                Grid {
                    dims,
                    default: None,
                },
            ),
        }
    }

    /// Sets the grid size used when the user gives none.
    pub fn default_grid(&mut self, width: u32, height: u32) -> &mut Self {
        self.kernel.grid.default = Some((width, height));
        self
    }

    /// Declares a uniform parameter and returns its value.
    pub fn param<T: ScalarType>(&mut self, name: impl Into<String>) -> Ex<T> {
        let index = self.kernel.params.len() as u32;
        self.kernel.params.push(Param {
            name: name.into(),
            ty: T::SCALAR,
        });
        self.node(Expr::Param(index))
    }

    /// Declares a read-only input buffer.
    pub fn input<T: ScalarType>(
        &mut self,
        name: impl Into<String>,
        default_len: Option<u32>,
    ) -> Buf<T> {
        let index = self.kernel.inputs.len() as u32;
        self.kernel.inputs.push(Input {
            name: name.into(),
            elem: T::SCALAR,
            default_len,
        });
        Buf {
            index,
            marker: PhantomData,
        }
    }

    /// Declares the next output buffer.
    pub fn output<T: ScalarType>(&mut self, name: impl Into<String>) -> &mut Self {
        self.kernel.outputs.push(Output {
            name: name.into(),
            elem: T::SCALAR,
        });
        self
    }

    /// Finishes the kernel with `body` as the per-invocation result (not yet verified).
    pub fn finish<T>(mut self, body: Ex<T>) -> Kernel {
        self.kernel.body = body.id;
        self.kernel
    }

    /// Adds an untyped node.
    pub fn raw(&mut self, e: Expr) -> ExprId {
        self.kernel.add(e)
    }

    /// The kernel built so far.
    pub fn kernel(&self) -> &Kernel {
        &self.kernel
    }

    fn node<T>(&mut self, e: Expr) -> Ex<T> {
        Ex::from_id(self.kernel.add(e))
    }

    fn prim<T>(&mut self, op: PrimOp, args: &[ExprId]) -> Ex<T> {
        self.node(Expr::Prim {
            op,
            args: args.to_vec(),
        })
    }

    /// A constant.
    pub fn lit<T: ScalarType>(&mut self, v: T) -> Ex<T> {
        self.node(Expr::Const(v.literal()))
    }

    /// `let name = value; body(name)`.
    pub fn let_<T, R>(
        &mut self,
        name: &str,
        value: Ex<T>,
        body: impl FnOnce(&mut Self, Ex<T>) -> Ex<R>,
    ) -> Ex<R> {
        let var = self.kernel.add_var(name);
        let x = self.node(Expr::Var(var));
        let body = body(self, x);
        self.node(Expr::Let {
            var,
            value: value.id,
            body: body.id,
        })
    }

    /// `while s = init { cond(s) } { body(s) }`, evaluating to the final state.
    pub fn while_<S>(
        &mut self,
        name: &str,
        init: Ex<S>,
        cond: impl FnOnce(&mut Self, Ex<S>) -> Ex<bool>,
        body: impl FnOnce(&mut Self, Ex<S>) -> Ex<S>,
    ) -> Ex<S> {
        let state = self.kernel.add_var(name);
        let s = self.node(Expr::Var(state));
        let c = cond(self, s);
        let s2 = self.node(Expr::Var(state));
        let b = body(self, s2);
        self.node(Expr::While {
            state,
            init: init.id,
            cond: c.id,
            body: b.id,
        })
    }

    /// `if c { then } else { els }`; only the taken arm is evaluated.
    pub fn if_<T>(
        &mut self,
        c: Ex<bool>,
        then: impl FnOnce(&mut Self) -> Ex<T>,
        els: impl FnOnce(&mut Self) -> Ex<T>,
    ) -> Ex<T> {
        let then = then(self);
        let els = els(self);
        self.node(Expr::Cond {
            cond: c.id,
            then: then.id,
            els: els.id,
        })
    }

    /// A tuple of handles: `b.tuple((x, y))`.
    pub fn tuple<T: TupleOf>(&mut self, parts: T) -> Ex<T::Out> {
        let ids = parts.ids();
        self.node(Expr::Tuple(ids))
    }

    /// Component `I` of a tuple: `b.get::<0, _>(t)`.
    pub fn get<const I: u32, T: Component<I>>(&mut self, t: Ex<T>) -> Ex<T::Out> {
        self.node(Expr::Proj {
            tuple: t.id,
            index: I,
        })
    }

    /// Element `i` of an input buffer (0 when out of range).
    pub fn load<T>(&mut self, buf: Buf<T>, i: Ex<u32>) -> Ex<T> {
        self.node(Expr::Load {
            buffer: buf.index,
            index: i.id,
        })
    }

    /// The invocation's x coordinate.
    pub fn global_id_x(&mut self) -> Ex<u32> {
        self.node(Expr::GlobalId(Axis::X))
    }

    /// The invocation's y coordinate.
    pub fn global_id_y(&mut self) -> Ex<u32> {
        self.node(Expr::GlobalId(Axis::Y))
    }

    /// The grid's width.
    pub fn grid_width(&mut self) -> Ex<u32> {
        self.node(Expr::GridSize(Axis::X))
    }

    /// The grid's height.
    pub fn grid_height(&mut self) -> Ex<u32> {
        self.node(Expr::GridSize(Axis::Y))
    }

    /// A vector of `N` copies of `v`.
    pub fn vec_fill<T: ScalarType, const N: u32>(&mut self, v: Ex<T>) -> Ex<Vector<T, N>> {
        self.node(Expr::VecFill {
            len: N,
            value: v.id,
        })
    }

    /// Element `i` of a vector.
    pub fn vec_index<T: ScalarType, const N: u32>(
        &mut self,
        v: Ex<Vector<T, N>>,
        i: Ex<u32>,
    ) -> Ex<T> {
        self.node(Expr::VecIndex {
            vec: v.id,
            index: i.id,
        })
    }

    /// A copy of `v` with element `i` set to `x`.
    pub fn vec_write<T: ScalarType, const N: u32>(
        &mut self,
        v: Ex<Vector<T, N>>,
        i: Ex<u32>,
        x: Ex<T>,
    ) -> Ex<Vector<T, N>> {
        self.node(Expr::VecWrite {
            vec: v.id,
            index: i.id,
            value: x.id,
        })
    }

    /// A vector of `len` copies of `v`, with `len` known only when the kernel is built.
    pub fn vec_fill_n<T: ScalarType>(&mut self, len: u32, v: Ex<T>) -> Ex<DynVector<T>> {
        self.node(Expr::VecFill { len, value: v.id })
    }

    /// Element `i` of a vector of run-time length.
    pub fn vec_index_n<T: ScalarType>(&mut self, v: Ex<DynVector<T>>, i: Ex<u32>) -> Ex<T> {
        self.node(Expr::VecIndex {
            vec: v.id,
            index: i.id,
        })
    }

    /// A copy of a vector of run-time length with element `i` set to `x`.
    pub fn vec_write_n<T: ScalarType>(
        &mut self,
        v: Ex<DynVector<T>>,
        i: Ex<u32>,
        x: Ex<T>,
    ) -> Ex<DynVector<T>> {
        self.node(Expr::VecWrite {
            vec: v.id,
            index: i.id,
            value: x.id,
        })
    }

    /// Numeric conversion.
    pub fn cast<T: ScalarType, U: ScalarType>(&mut self, x: Ex<U>) -> Ex<T> {
        self.node(Expr::Cast {
            to: T::SCALAR,
            arg: x.id,
        })
    }

    /// Bit reinterpretation between 32-bit scalars.
    pub fn bitcast<T: Numeric, U: Numeric>(&mut self, x: Ex<U>) -> Ex<T> {
        self.node(Expr::Bitcast {
            to: T::SCALAR,
            arg: x.id,
        })
    }

    /// `select(c, a, b)`.
    pub fn select<T: ScalarType>(&mut self, c: Ex<bool>, a: Ex<T>, b: Ex<T>) -> Ex<T> {
        self.prim(PrimOp::Select, &[c.id, a.id, b.id])
    }

    /// `fma(a, b, c)`.
    pub fn fma(&mut self, a: Ex<f32>, b: Ex<f32>, c: Ex<f32>) -> Ex<f32> {
        self.prim(PrimOp::Fma, &[a.id, b.id, c.id])
    }
}

macro_rules! binary_ops {
    ($bound:ident => $($(#[$doc:meta])* $name:ident = $op:ident),*) => {
        impl KernelBuilder {$(
            $(#[$doc])*
            pub fn $name<T: $bound>(&mut self, a: Ex<T>, b: Ex<T>) -> Ex<T> {
                self.prim(PrimOp::$op, &[a.id, b.id])
            }
        )*}
    };
}
binary_ops!(Numeric =>
    /// `a + b`
    add = Add, /// `a - b`
    sub = Sub, /// `a * b`
    mul = Mul, /// `a / b`
    div = Div, /// `min(a, b)` as `a < b ? a : b`
    min = Min, /// `max(a, b)` as `a > b ? a : b`
    max = Max);
binary_ops!(Integer =>
    /// `a % b`
    rem = Rem);
binary_ops!(Logic =>
    /// `a & b`
    and = And, /// `a | b`
    or = Or, /// `a ^ b`
    xor = Xor);

macro_rules! compare_ops {
    ($($(#[$doc:meta])* $name:ident = $op:ident),*) => {
        impl KernelBuilder {$(
            $(#[$doc])*
            pub fn $name<T: ScalarType>(&mut self, a: Ex<T>, b: Ex<T>) -> Ex<bool> {
                self.prim(PrimOp::$op, &[a.id, b.id])
            }
        )*}
    };
}
compare_ops!(
    /// `a == b`
    eq = Eq, /// `a != b`
    ne = Ne, /// `a < b`
    lt = Lt, /// `a <= b`
    le = Le, /// `a > b`
    gt = Gt, /// `a >= b`
    ge = Ge);

impl KernelBuilder {
    /// `-a`
    pub fn neg<T: Numeric>(&mut self, a: Ex<T>) -> Ex<T> {
        self.prim(PrimOp::Neg, &[a.id])
    }
    /// `|a|`
    pub fn abs<T: Numeric>(&mut self, a: Ex<T>) -> Ex<T> {
        self.prim(PrimOp::Abs, &[a.id])
    }
    /// `!a`
    pub fn not<T: Logic>(&mut self, a: Ex<T>) -> Ex<T> {
        self.prim(PrimOp::Not, &[a.id])
    }
    /// `floor(a)`
    pub fn floor(&mut self, a: Ex<f32>) -> Ex<f32> {
        self.prim(PrimOp::Floor, &[a.id])
    }
    /// `sqrt(a)`
    pub fn sqrt(&mut self, a: Ex<f32>) -> Ex<f32> {
        self.prim(PrimOp::Sqrt, &[a.id])
    }
    /// `a << (s mod 32)`
    pub fn shl<T: Integer>(&mut self, a: Ex<T>, s: Ex<u32>) -> Ex<T> {
        self.prim(PrimOp::Shl, &[a.id, s.id])
    }
    /// `a >> (s mod 32)`
    pub fn shr<T: Integer>(&mut self, a: Ex<T>, s: Ex<u32>) -> Ex<T> {
        self.prim(PrimOp::Shr, &[a.id, s.id])
    }
}
