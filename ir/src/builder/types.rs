//! The Rust types that stand for IR types: typed handles, scalars, vectors and tuples.

use crate::expr::{ExprId, Literal};
use crate::types::{Scalar, Type};
use std::marker::PhantomData;

/// A typed handle to an expression being built.
pub struct Ex<T> {
    pub(super) id: ExprId,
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
