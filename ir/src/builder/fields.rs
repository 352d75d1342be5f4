//! Structs of named handles standing for tuples: the [`Fields`] trait and the [`fields!`](crate::fields)
//! macro that declares them.

use super::{Ex, KernelBuilder};

/// A struct of named handles that stands for a tuple: declare one with [`fields!`](crate::fields).
pub trait Fields: Copy {
    /// The tuple type, components in field order.
    type Tuple;
    /// The fields as one tuple expression.
    fn pack(self, b: &mut KernelBuilder) -> Ex<Self::Tuple>;
    /// The components of `t`, by name (one projection node each).
    ///
    /// Each field used is a projection of `t`, evaluated once per use: `t` should be a variable (see
    /// [`KernelBuilder::bind_fields`]) unless at most one field is used.
    fn unpack(b: &mut KernelBuilder, t: Ex<Self::Tuple>) -> Self;
}

/// Declares a struct of named [`Ex`] fields standing for a tuple, and its [`Fields`] impl.
///
/// ```
/// use lalo_ir::builder::{DynVector, Fields, KernelBuilder};
/// lalo_ir::fields! {
///     /// A loop state.
///     #[derive(Debug)]
///     pub struct Walk {
///         /// The node to visit.
///         pub node: u32,
///         stack: DynVector<u32>,
///     }
/// }
/// let mut b = KernelBuilder::new("k", 1);
/// b.output::<u32>("o");
/// let (node, zero) = (b.global_id_x(), b.lit(0u32));
/// let stack = b.vec_fill_n(4, zero);
/// let w = b.while_fields(
///     "walk",
///     Walk { node, stack },
///     |b, s| b.lt(s.node, zero),
///     |b, s| Walk { node: b.vec_index_n(s.stack, zero), ..s }.pack(b),
/// );
/// let fin: Walk = b.bind_fields("fin", w);
/// let k = b.finish(fin.node);
/// assert!(lalo_ir::verify::verify_kernel(&k, &Default::default()).is_ok());
/// ```
#[macro_export]
macro_rules! fields {
    ($(#[$m:meta])* $vis:vis struct $name:ident {
        $($(#[$fm:meta])* $fvis:vis $field:ident : $ty:ty),* $(,)?
    }) => {
        $(#[$m])*
        #[derive(Clone, Copy)]
        $vis struct $name {
            $($(#[$fm])* $fvis $field: $crate::builder::Ex<$ty>,)*
        }
        impl $crate::builder::Fields for $name {
            type Tuple = ($($ty,)*);
            fn pack(
                self,
                b: &mut $crate::builder::KernelBuilder,
            ) -> $crate::builder::Ex<Self::Tuple> {
                let parts = ::std::vec![$(self.$field.id()),*];
                $crate::builder::Ex::from_id(b.raw($crate::Expr::Tuple(parts)))
            }
            fn unpack(
                b: &mut $crate::builder::KernelBuilder,
                t: $crate::builder::Ex<Self::Tuple>,
            ) -> Self {
                let mut index = 0u32;
                $(
                    let $field = $crate::builder::Ex::from_id(
                        b.raw($crate::Expr::Proj { tuple: t.id(), index }),
                    );
                    index += 1;
                )*
                let _ = index;
                $name { $($field),* }
            }
        }
    };
}
