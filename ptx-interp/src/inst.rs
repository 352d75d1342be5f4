//! The decoded instructions of the subset: opcodes with their type and modifiers, and operands.

/// A type of a register or of an instruction.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Ty {
    /// Bytes, for loads and stores only (held in a 16-bit register, as LLVM's NVPTX writes them).
    B8,
    U8,
    S8,
    B16,
    U16,
    S16,
    B32,
    U32,
    S32,
    F32,
    B64,
    U64,
    S64,
    Pred,
}

impl Ty {
    /// The type called `s` (without its dot).
    pub(crate) fn parse(s: &str) -> Option<Ty> {
        Some(match s {
            "b8" => Ty::B8,
            "u8" => Ty::U8,
            "s8" => Ty::S8,
            "b16" => Ty::B16,
            "u16" => Ty::U16,
            "s16" => Ty::S16,
            "b32" => Ty::B32,
            "u32" => Ty::U32,
            "s32" => Ty::S32,
            "f32" => Ty::F32,
            "b64" => Ty::B64,
            "u64" => Ty::U64,
            "s64" => Ty::S64,
            "pred" => Ty::Pred,
            _ => return None,
        })
    }

    /// The register width that holds a value of this type.
    pub(crate) fn width(self) -> Width {
        match self {
            Ty::B8 | Ty::U8 | Ty::S8 | Ty::B16 | Ty::U16 | Ty::S16 => Width::W16,
            Ty::B32 | Ty::U32 | Ty::S32 | Ty::F32 => Width::W32,
            Ty::B64 | Ty::U64 | Ty::S64 => Width::W64,
            Ty::Pred => Width::Pred,
        }
    }

    /// Whether arithmetic on this type is signed.
    pub(crate) fn signed(self) -> bool {
        matches!(self, Ty::S8 | Ty::S16 | Ty::S32 | Ty::S64)
    }

    /// Bytes a load or store of this type moves.
    pub(crate) fn bytes(self) -> u64 {
        match self {
            Ty::B8 | Ty::U8 | Ty::S8 => 1,
            t => u64::from(t.width().bits() / 8),
        }
    }

    /// Whether this is an integer (or untyped bits) type.
    pub(crate) fn integer(self) -> bool {
        !matches!(self, Ty::F32 | Ty::Pred)
    }
}

/// What a register holds: 32 or 64 bits, or a predicate.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Width {
    W16,
    W32,
    W64,
    Pred,
}

impl Width {
    /// Bits of a value of this width (1 for a predicate).
    pub(crate) fn bits(self) -> u32 {
        match self {
            Width::W16 => 16,
            Width::W32 => 32,
            Width::W64 => 64,
            Width::Pred => 1,
        }
    }

    /// The mask of a value's bits.
    pub(crate) fn mask(self) -> u64 {
        match self {
            Width::W64 => u64::MAX,
            w => (1u64 << w.bits()) - 1,
        }
    }
}

/// A state space of `ld`/`st`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Space {
    Param,
    Global,
    Local,
    /// The CTA's shared memory (addresses are offsets in it).
    Shared,
    /// A generic address: global or local, told apart by its value.
    Generic,
}

/// An integer operation on two operands of one type.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum IntOp {
    Add,
    Sub,
    MulLo,
    MulHi,
    Div,
    Rem,
    And,
    Or,
    Xor,
    Shl,
    Shr,
    Min,
    Max,
}

/// A correctly rounded (`.rn`) f32 operation on two operands.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FloatOp {
    Add,
    Sub,
    Mul,
    Div,
}

/// A comparison of `setp`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Cmp {
    Eq,
    Ne,
    Lt,
    Le,
    Gt,
    Ge,
    /// The unordered float comparisons: true when either operand is NaN.
    Equ,
    Neu,
    Ltu,
    Leu,
    Gtu,
    Geu,
    /// Neither operand is NaN.
    Num,
    /// Either operand is NaN.
    Nan,
    /// Unsigned `lo`, `ls`, `hi`, `hs`.
    Lo,
    Ls,
    Hi,
    Hs,
}

/// The rounding of a `cvt`: to nearest even, toward zero, down, up; integer (`.rni` ...) or float (`.rn` ...).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Rounding {
    Nearest,
    Zero,
    Down,
    Up,
}

/// A decoded opcode.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Op {
    Mov(Ty),
    Ld(Space, Ty),
    St(Space, Ty),
    /// `cvta.to.SPACE.u64` (generic to SPACE) when `to`, else `cvta.SPACE.u64` (SPACE to generic).
    Cvta {
        to: bool,
        space: Space,
    },
    Int(IntOp, Ty),
    Neg(Ty),
    /// `abs`: of a two's-complement integer (the most negative one is its own), or an f32's sign cleared.
    Abs(Ty),
    Not(Ty),
    /// `mul.wide.{u32,s32}`: the full 64-bit product.
    MulWide(Ty),
    /// `mad.lo`: `a * b + c`, low bits.
    MadLo(Ty),
    /// `bfe`: `len = c & 0xff` bits of `a` from bit `pos = b & 0xff`, zero- or sign-extended.
    Bfe(Ty),
    Float(FloatOp),
    /// `min.f32`/`max.f32`: a NaN operand yields the other, two NaNs the canonical NaN; with `.NaN`, any NaN
    /// operand yields the canonical NaN.
    FMinMax {
        max: bool,
        nan: bool,
    },
    Fma,
    Sqrt,
    /// `rcp.rn.f32`: the correctly rounded `1 / x`.
    Rcp,
    Setp(Cmp, Ty),
    Selp(Ty),
    Cvt {
        to: Ty,
        from: Ty,
        rounding: Option<Rounding>,
        /// `.rni` style: round a float to an integral float.
        integral: bool,
    },
    Bra,
    Ret,
}

/// A special register readable by `mov`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Special {
    Tid(usize),
    Ntid(usize),
    Ctaid(usize),
    Nctaid(usize),
}

/// The base of a memory operand `[base+offset]`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Base {
    Reg(u32),
    /// A `.local` array of the entry.
    Local(u32),
    /// A `.shared` array of the entry.
    Shared(u32),
    /// A kernel parameter.
    Param(u32),
    /// An absolute address.
    None,
}

/// An operand.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Operand {
    Reg(u32),
    /// An integer immediate, as two's-complement bits.
    Imm(u64),
    /// A float immediate `0fXXXXXXXX`.
    F32(u32),
    Special(Special),
    /// The address of a `.local` array.
    LocalSym(u32),
    /// The address of a `.shared` array (its offset in the CTA's shared memory).
    SharedSym(u32),
    Addr {
        base: Base,
        offset: i64,
    },
    /// An instruction index.
    Label(usize),
}

/// One instruction: an opcode, an optional guard predicate (`@%p` or `@!%p`) and its operands.
#[derive(Clone, Debug)]
pub struct Inst {
    pub op: Op,
    /// `(register, negated)`.
    pub guard: Option<(u32, bool)>,
    pub operands: Vec<Operand>,
    /// The source line and the opcode as written, for messages.
    pub line: u32,
    pub opcode: String,
}

/// Decodes `opcode` (`setp.ne.u32`, `ld.global.b32`, ...) or says why it is outside the subset.
pub(crate) fn decode(opcode: &str) -> Result<Op, String> {
    let parts: Vec<&str> = opcode.split('.').collect();
    let ty = |s: &str| Ty::parse(s).ok_or_else(|| format!("unknown type `.{s}` in `{opcode}`"));
    let int_ty = |s: &str| match ty(s)? {
        t if t.integer() => Ok(t),
        _ => Err(format!("`{opcode}` needs an integer type")),
    };
    let unrounded = || {
        Err(format!(
            "`{opcode}`: an f32 add, sub or mul without `.rn` may be contracted into an fma by ptxas, so its \
             result is not defined bit for bit; the subset takes `.rn` only"
        ))
    };
    let space = |s: &str| match s {
        "param" => Some(Space::Param),
        "global" => Some(Space::Global),
        "local" => Some(Space::Local),
        "shared" => Some(Space::Shared),
        _ => None,
    };
    Ok(match parts.as_slice() {
        ["mov", t] => Op::Mov(ty(t)?),
        ["ld", s, t] if space(s).is_some() => Op::Ld(space(s).unwrap(), ty(t)?),
        ["ld", t] => Op::Ld(Space::Generic, ty(t)?),
        ["st", s, t] if space(s).is_some() && *s != "param" => Op::St(space(s).unwrap(), ty(t)?),
        ["st", t] => Op::St(Space::Generic, ty(t)?),
        ["cvta", "to", s, "u64"] if matches!(*s, "global" | "local") => Op::Cvta {
            to: true,
            space: space(s).unwrap(),
        },
        ["cvta", s, "u64"] if matches!(*s, "global" | "local") => Op::Cvta {
            to: false,
            space: space(s).unwrap(),
        },
        ["add", "rn", "f32"] => Op::Float(FloatOp::Add),
        ["sub", "rn", "f32"] => Op::Float(FloatOp::Sub),
        ["mul", "rn", "f32"] => Op::Float(FloatOp::Mul),
        ["div", "rn", "f32"] => Op::Float(FloatOp::Div),
        ["add" | "sub" | "mul", "f32"] => return unrounded(),
        ["add", t] => Op::Int(IntOp::Add, int_ty(t)?),
        ["sub", t] => Op::Int(IntOp::Sub, int_ty(t)?),
        ["mul", "lo", t] => Op::Int(IntOp::MulLo, int_ty(t)?),
        ["mul", "hi", t] => Op::Int(IntOp::MulHi, int_ty(t)?),
        ["mul", "wide", t] if matches!(*t, "u32" | "s32") => Op::MulWide(ty(t)?),
        ["mad", "lo", t] => Op::MadLo(int_ty(t)?),
        ["bfe", t] if matches!(*t, "u32" | "s32" | "u64" | "s64") => Op::Bfe(ty(t)?),
        ["div", t] => Op::Int(IntOp::Div, int_ty(t)?),
        ["rem", t] => Op::Int(IntOp::Rem, int_ty(t)?),
        ["and", t] => Op::Int(IntOp::And, ty(t)?),
        ["or", t] => Op::Int(IntOp::Or, ty(t)?),
        ["xor", t] => Op::Int(IntOp::Xor, ty(t)?),
        ["shl", t] => Op::Int(IntOp::Shl, int_ty(t)?),
        ["shr", t] => Op::Int(IntOp::Shr, int_ty(t)?),
        ["min", "f32"] => Op::FMinMax {
            max: false,
            nan: false,
        },
        ["max", "f32"] => Op::FMinMax {
            max: true,
            nan: false,
        },
        ["min", "NaN", "f32"] => Op::FMinMax {
            max: false,
            nan: true,
        },
        ["max", "NaN", "f32"] => Op::FMinMax {
            max: true,
            nan: true,
        },
        ["min", t] => Op::Int(IntOp::Min, int_ty(t)?),
        ["max", t] => Op::Int(IntOp::Max, int_ty(t)?),
        ["neg", t] if matches!(*t, "s32" | "s64" | "f32") => Op::Neg(ty(t)?),
        ["abs", t] if matches!(*t, "s32" | "s64" | "f32") => Op::Abs(ty(t)?),
        ["not", t] => Op::Not(ty(t)?),
        ["fma", "rn", "f32"] => Op::Fma,
        ["sqrt", "rn", "f32"] => Op::Sqrt,
        ["rcp", "rn", "f32"] => Op::Rcp,
        ["setp", c, t] => Op::Setp(
            cmp(c).ok_or_else(|| format!("unknown comparison in `{opcode}`"))?,
            ty(t)?,
        ),
        ["selp", t] => Op::Selp(ty(t)?),
        ["cvt", rest @ ..] => cvt(opcode, rest)?,
        ["bra"] | ["bra", "uni"] => Op::Bra,
        ["ret"] | ["exit"] => Op::Ret,
        _ => {
            return Err(format!(
                "`{opcode}` is outside the PTX subset this interpreter implements"
            ))
        }
    })
}

fn cmp(s: &str) -> Option<Cmp> {
    use Cmp::*;
    Some(match s {
        "eq" => Eq,
        "ne" => Ne,
        "lt" => Lt,
        "le" => Le,
        "gt" => Gt,
        "ge" => Ge,
        "equ" => Equ,
        "neu" => Neu,
        "ltu" => Ltu,
        "leu" => Leu,
        "gtu" => Gtu,
        "geu" => Geu,
        "num" => Num,
        "nan" => Nan,
        "lo" => Lo,
        "ls" => Ls,
        "hi" => Hi,
        "hs" => Hs,
        _ => return None,
    })
}

/// `cvt[.rnd][.sat].to.from`, with the manual's rules on which rounding each pair takes.
fn cvt(opcode: &str, rest: &[&str]) -> Result<Op, String> {
    let (rnd, tys) = match rest {
        [r, a, b] => (Some(*r), [*a, *b]),
        [a, b] => (None, [*a, *b]),
        _ => {
            return Err(format!(
                "`{opcode}`: the subset takes `cvt[.rnd].to.from` (no `.ftz`, no `.sat`)"
            ))
        }
    };
    let (to, from) = match (Ty::parse(tys[0]), Ty::parse(tys[1])) {
        (Some(t), Some(f)) if t != Ty::Pred && f != Ty::Pred => (t, f),
        _ => return Err(format!("`{opcode}`: unknown types")),
    };
    let (rounding, integral) = match rnd {
        None => (None, false),
        Some("rn") => (Some(Rounding::Nearest), false),
        Some("rz") => (Some(Rounding::Zero), false),
        Some("rm") => (Some(Rounding::Down), false),
        Some("rp") => (Some(Rounding::Up), false),
        Some("rni") => (Some(Rounding::Nearest), true),
        Some("rzi") => (Some(Rounding::Zero), true),
        Some("rmi") => (Some(Rounding::Down), true),
        Some("rpi") => (Some(Rounding::Up), true),
        Some(m) => return Err(format!("`{opcode}`: modifier `.{m}` is outside the subset")),
    };
    let float = |t: Ty| t == Ty::F32;
    match (float(to), float(from), rounding, integral) {
        // Float to integer and float to integral float take an integer rounding; integer to float a float one.
        (false, true, Some(_), true) | (true, true, Some(_), true) => {}
        (true, false, Some(Rounding::Nearest), false) => {}
        // Integer to integer takes none; a same-type f32 cvt without rounding is a copy.
        (false, false, None, _) | (true, true, None, _) => {}
        _ => {
            return Err(format!(
                "`{opcode}`: this rounding modifier does not go with these types"
            ))
        }
    }
    Ok(Op::Cvt {
        to,
        from,
        rounding,
        integral,
    })
}

impl Op {
    /// The widths of the register operands, destination first; `None` for an operand that is not a register
    /// of a fixed width (an address, a label).
    pub(crate) fn widths(self) -> Vec<Option<Width>> {
        use Width::*;
        let w = |t: Ty| Some(t.width());
        match self {
            Op::Mov(t) | Op::Neg(t) | Op::Abs(t) | Op::Not(t) => vec![w(t), w(t)],
            Op::Ld(_, t) => vec![w(t), None],
            Op::St(_, t) => vec![None, w(t)],
            Op::Cvta { .. } => vec![Some(W64), Some(W64)],
            Op::Int(IntOp::Shl | IntOp::Shr, t) => vec![w(t), w(t), Some(W32)],
            Op::Int(_, t) => vec![w(t), w(t), w(t)],
            Op::MulWide(_) => vec![Some(W64), Some(W32), Some(W32)],
            Op::MadLo(t) => vec![w(t), w(t), w(t), w(t)],
            Op::Bfe(t) => vec![w(t), w(t), Some(W32), Some(W32)],
            Op::Float(_) | Op::FMinMax { .. } => vec![Some(W32); 3],
            Op::Fma => vec![Some(W32); 4],
            Op::Sqrt | Op::Rcp => vec![Some(W32); 2],
            Op::Setp(_, t) => vec![Some(Pred), w(t), w(t)],
            Op::Selp(t) => vec![w(t), w(t), w(t), Some(Pred)],
            Op::Cvt { to, from, .. } => vec![w(to), w(from)],
            Op::Bra => vec![None],
            Op::Ret => vec![],
        }
    }
}
