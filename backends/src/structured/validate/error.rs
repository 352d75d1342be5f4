//! The validator's error: which invariant of the structured form is broken, and where.

use crate::layout::SCRATCH_BASE_WORD;
use crate::structured::{LocalId, Ty, ValueId};
use lalo_ir::BoundsPolicy;

/// Why a structured form breaks an invariant of the form; `at` is the statement's path, e.g.
/// `body[7].else[2]`.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum ValidateError {
    /// An operand or a statement names a value the function does not have.
    #[error("{at}: %{} names no value (the function has {count})", value.0)]
    NoSuchValue {
        /// The value named.
        value: ValueId,
        /// How many values the function has.
        count: usize,
        /// Where.
        at: String,
    },
    /// A statement or an instruction names a local the function does not have.
    #[error("{at}: %l{} names no local (the function has {count})", local.0)]
    NoSuchLocal {
        /// The local named.
        local: LocalId,
        /// How many locals the function has.
        count: usize,
        /// Where.
        at: String,
    },
    /// A value used where no definition of it is visible: before its `Def`, or outside the block that
    /// defines it and the blocks nested there.
    #[error("{at}: %{} is used where it is not defined (before its definition, or outside the block that defines it)", value.0)]
    NotInScope {
        /// The value used.
        value: ValueId,
        /// Where.
        at: String,
    },
    /// A `Def` of a value already defined, or of a constant (constants are visible everywhere).
    #[error("{at}: %{}: {why}", value.0)]
    BadDef {
        /// The value.
        value: ValueId,
        /// What is wrong.
        why: &'static str,
        /// Where.
        at: String,
    },
    /// An operand, a result or a stored value of a type the instruction or statement does not take.
    #[error("{at}: {what}")]
    Type {
        /// The operand and the types involved.
        what: String,
        /// Where (`values` or `locals` for a declaration).
        at: String,
    },
    /// A type with no storage in the form: a vector of other than 2..=4 elements, an array of at most 4.
    #[error("{at}: {ty} is not a type of the structured form ({why})")]
    BadShape {
        /// The type.
        ty: Ty,
        /// Why not.
        why: &'static str,
        /// The value or local declared with it.
        at: String,
    },
    /// A vector or array access whose index the bounds policy does not keep in range.
    #[error("{at}: {what} of {len} elements at index {index} is not kept in range under the {} bounds policy", policy.name())]
    OutOfBounds {
        /// The access (`extract`, `insert`, `load`, `store`).
        what: &'static str,
        /// The index: a constant, or the value.
        index: String,
        /// The element count.
        len: u32,
        /// The policy the form was built under.
        policy: BoundsPolicy,
        /// Where.
        at: String,
    },
    /// An input buffer read whose index is not clamped below the buffer's length.
    #[error("{at}: input {buffer}[%{}] is not clamped to the buffer's last element (umin of the index and input_len - 1)", index.0)]
    InputIndex {
        /// The buffer.
        buffer: u32,
        /// The index value.
        index: ValueId,
        /// Where.
        at: String,
    },
    /// A scratch access whose index is not made relative to the dispatch's scratch base.
    #[error("{at}: scratch index %{} is not relative to the dispatch's scratch base (sub of an offset and uniform {SCRATCH_BASE_WORD})", index.0)]
    ScratchIndex {
        /// The index value.
        index: ValueId,
        /// Where.
        at: String,
    },
    /// A local read before every path to the read has written it whole (a SPIR-V local starts undefined).
    #[error("{at}: %l{} ({name}) is read before every path to here has written it", local.0)]
    Uninitialized {
        /// The local.
        local: LocalId,
        /// Its name.
        name: String,
        /// Where.
        at: String,
    },
    /// A `return` that is not the last statement of its block, or that is directly in a loop's header or
    /// body, where a printer appends the loop's branch after it.
    #[error("{at}: return {why}")]
    MisplacedReturn {
        /// What is wrong.
        why: &'static str,
        /// Where.
        at: String,
    },
    /// An operation left with an operand a numeric rule of the form excludes: an unmasked shift amount, a
    /// divisor that may be 0 (or -1), a float-to-int conversion of a value not replaced when out of range.
    #[error("{at}: {what}")]
    Numeric {
        /// The rule broken.
        what: String,
        /// Where.
        at: String,
    },
}
