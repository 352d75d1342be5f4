//! The builder's operations that add one node each: tuples, loads, the grid, vectors, conversions and
//! primitive operators, and the same operators with a literal operand.

use super::Component;
use super::{
    Buf, DynVector, Ex, Integer, KernelBuilder, Logic, Numeric, ScalarType, TupleOf, Vector,
};
use crate::expr::{Axis, Expr, PrimOp};

impl KernelBuilder {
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

macro_rules! literal_ops {
    ($bound:ident, $out:ty => $($(#[$doc:meta])* $name:ident = $op:ident),*) => {
        impl KernelBuilder {$(
            $(#[$doc])*
            pub fn $name<T: $bound>(&mut self, a: Ex<T>, v: T) -> Ex<$out> {
                let v = self.lit(v);
                self.$op(a, v)
            }
        )*}
    };
}
// An operand that is a constant is the commonest case in kernel code: one call instead of a `lit` and
// the operation (the constant is a node of its own either way).
literal_ops!(Numeric, T =>
    /// `a + v` for a constant `v`
    add_lit = add, /// `a - v` for a constant `v`
    sub_lit = sub, /// `a * v` for a constant `v`
    mul_lit = mul, /// `min(a, v)` for a constant `v`
    min_lit = min);
literal_ops!(Logic, T =>
    /// `a & v` for a constant `v`
    and_lit = and);
literal_ops!(ScalarType, bool =>
    /// `a == v` for a constant `v`
    eq_lit = eq, /// `a != v` for a constant `v`
    ne_lit = ne, /// `a < v` for a constant `v`
    lt_lit = lt, /// `a <= v` for a constant `v`
    le_lit = le, /// `a > v` for a constant `v`
    gt_lit = gt, /// `a >= v` for a constant `v`
    ge_lit = ge);
