//! Running an entry: each thread of the grid in turn, its registers and local frame its own, its CTA's
//! shared memory shared with the CTA's other threads, global memory with all. The subset has no barriers or
//! atomics, so threads that touch disjoint words (as every lalo kernel's invocations do) give the same
//! result in any order.

use crate::inst::{
    Base, Cmp, FloatOp, Inst, IntOp, Op, Operand, Rounding, Space, Special, Ty, Width,
};
use crate::parse::Entry;
use crate::ExecError;

/// Global memory: buffers of bytes, each at an address of its own (`(index + 1) << 40`).
#[derive(Clone, Debug, Default)]
pub struct Memory {
    pub buffers: Vec<Buffer>,
}

/// One global allocation.
#[derive(Clone, Debug)]
pub struct Buffer {
    pub name: String,
    pub bytes: Vec<u8>,
}

impl Buffer {
    /// A buffer holding `words`, little-endian.
    pub fn from_words(name: &str, words: &[u32]) -> Buffer {
        Buffer {
            name: name.to_string(),
            bytes: words.iter().flat_map(|w| w.to_le_bytes()).collect(),
        }
    }

    /// The buffer's contents as 32-bit words (a trailing partial word dropped).
    pub fn words(&self) -> Vec<u32> {
        self.bytes
            .chunks_exact(4)
            .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect()
    }
}

const GLOBAL_SHIFT: u32 = 40;
/// Local addresses start here, so that a zero or small integer used as an address is caught.
const LOCAL_BASE: u64 = 0x1_0000;
/// Where the local window sits in the generic address space (`cvta.local`).
const LOCAL_GENERIC: u64 = 0xff << GLOBAL_SHIFT;

impl Memory {
    /// Adds a buffer and returns its index (what [`Arg::Buffer`] names).
    pub fn add(&mut self, b: Buffer) -> usize {
        self.buffers.push(b);
        self.buffers.len() - 1
    }

    /// The address of buffer `i`'s first byte.
    pub fn address(i: usize) -> u64 {
        (i as u64 + 1) << GLOBAL_SHIFT
    }
}

/// A kernel argument, by the parameter's position.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Arg {
    /// The address of a buffer of [`Memory`].
    Buffer(usize),
    U32(u32),
    U64(u64),
}

/// A launch: grid and block sizes, and the instruction budget of each thread.
#[derive(Clone, Copy, Debug)]
pub struct Launch {
    pub grid: [u32; 3],
    pub block: [u32; 3],
    /// Instructions one thread may execute before the run fails (a loop that never ends).
    pub fuel: u64,
    /// Whether reading a local byte before it is written fails the run (else it reads as 0 and is counted
    /// in [`RunStats::unwritten_local_reads`]): LLVM's code may read a stack slot's bytes it never wrote and
    /// then discard them, lalo's printer never does.
    pub strict_local: bool,
}

/// What a run did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RunStats {
    pub threads: u64,
    /// Instructions executed over all threads (a guarded-off instruction counts).
    pub instructions: u64,
    /// Local loads that read a byte nothing had written (only without [`Launch::strict_local`]).
    pub unwritten_local_reads: u64,
}

struct Thread<'a> {
    e: &'a Entry,
    args: &'a [u64],
    regs: Vec<u64>,
    written: Vec<bool>,
    local: Vec<u8>,
    local_written: Vec<bool>,
    /// The CTA's shared memory, lent to each of its threads in turn.
    shared: Vec<u8>,
    tid: [u32; 3],
    ctaid: [u32; 3],
    launch: &'a Launch,
    unwritten_local_reads: u64,
}

/// Runs `e` over `launch` with `args` (one per parameter) on `mem`.
pub fn run(
    e: &Entry,
    launch: &Launch,
    args: &[Arg],
    mem: &mut Memory,
) -> Result<RunStats, ExecError> {
    if args.len() != e.params.len() {
        return Err(ExecError::setup(format!(
            "entry `{}` takes {} parameters, {} arguments given",
            e.name,
            e.params.len(),
            args.len()
        )));
    }
    let mut words = Vec::new();
    for (a, p) in args.iter().zip(&e.params) {
        let (v, bits) = match *a {
            Arg::Buffer(i) if i < mem.buffers.len() => (Memory::address(i), 64),
            Arg::Buffer(i) => {
                return Err(ExecError::setup(format!("no buffer {i} for `{}`", p.name)))
            }
            Arg::U32(v) => (u64::from(v), 32),
            Arg::U64(v) => (v, 64),
        };
        if p.ty.width().bits() != bits {
            return Err(ExecError::setup(format!(
                "parameter `{}` is {:?}, the argument {a:?}",
                p.name, p.ty
            )));
        }
        words.push(v);
    }
    let mut stats = RunStats::default();
    for cz in 0..launch.grid[2] {
        for cy in 0..launch.grid[1] {
            for cx in 0..launch.grid[0] {
                // Each CTA's shared memory starts as zeros (the hardware's is undefined; lalo's kernels
                // write every word before they read it).
                let mut shared = vec![0u8; e.shared_bytes as usize];
                for tz in 0..launch.block[2] {
                    for ty in 0..launch.block[1] {
                        for tx in 0..launch.block[0] {
                            let mut t = Thread {
                                e,
                                args: &words,
                                regs: vec![0; e.regs.len()],
                                written: vec![false; e.regs.len()],
                                local: vec![0; e.local_bytes as usize],
                                local_written: vec![false; e.local_bytes as usize],
                                shared: std::mem::take(&mut shared),
                                tid: [tx, ty, tz],
                                ctaid: [cx, cy, cz],
                                launch,
                                unwritten_local_reads: 0,
                            };
                            stats.instructions += t.run(mem)?;
                            shared = std::mem::take(&mut t.shared);
                            stats.unwritten_local_reads += t.unwritten_local_reads;
                            stats.threads += 1;
                        }
                    }
                }
            }
        }
    }
    Ok(stats)
}

fn f(bits: u64) -> f32 {
    f32::from_bits(bits as u32)
}

fn bits(x: f32) -> u64 {
    u64::from(x.to_bits())
}

/// Sign-extends the low `w` bits of `v`.
fn sext(v: u64, w: Width) -> i64 {
    match w {
        Width::W16 => v as u16 as i16 as i64,
        Width::W32 => v as u32 as i32 as i64,
        _ => v as i64,
    }
}

impl Thread<'_> {
    fn fail(&self, inst: &Inst, msg: impl Into<String>) -> ExecError {
        ExecError::at(self.ctaid, self.tid, inst.line, &inst.opcode, msg)
    }

    fn run(&mut self, mem: &mut Memory) -> Result<u64, ExecError> {
        let insts = &self.e.insts;
        let (mut pc, mut steps) = (0usize, 0u64);
        while pc < insts.len() {
            let inst = &insts[pc];
            steps += 1;
            if steps > self.launch.fuel {
                return Err(self.fail(
                    inst,
                    format!(
                        "the thread ran {} instructions (the launch's fuel)",
                        self.launch.fuel
                    ),
                ));
            }
            pc += 1;
            if let Some((p, negated)) = inst.guard {
                if (self.read_reg(inst, p)? != 0) == negated {
                    continue;
                }
            }
            match inst.op {
                Op::Bra => match inst.operands[0] {
                    Operand::Label(l) => pc = l,
                    _ => unreachable!("the parser checks bra's operand"),
                },
                Op::Ret => return Ok(steps),
                _ => self.exec(inst, mem)?,
            }
        }
        Err(self.fail(
            &insts[insts.len() - 1],
            "the thread ran past the last instruction without `ret`",
        ))
    }

    fn read_reg(&self, inst: &Inst, r: u32) -> Result<u64, ExecError> {
        if !self.written[r as usize] {
            return Err(self.fail(
                inst,
                format!(
                    "reads `{}` before anything wrote it",
                    self.e.regs[r as usize].0
                ),
            ));
        }
        Ok(self.regs[r as usize])
    }

    /// Source operand `i`, `w` bits wide.
    fn src(&self, inst: &Inst, i: usize, w: Width) -> Result<u64, ExecError> {
        let axis = |a: [u32; 3], i: usize| u64::from(a[i]);
        Ok(match inst.operands[i] {
            Operand::Reg(r) => self.read_reg(inst, r)?,
            Operand::Imm(v) => v & w.mask(),
            Operand::F32(v) => u64::from(v),
            Operand::Special(s) => match s {
                Special::Tid(a) => axis(self.tid, a),
                Special::Ntid(a) => axis(self.launch.block, a),
                Special::Ctaid(a) => axis(self.ctaid, a),
                Special::Nctaid(a) => axis(self.launch.grid, a),
            },
            Operand::LocalSym(l) => LOCAL_BASE + self.e.locals[l as usize].offset,
            Operand::SharedSym(l) => self.e.shared[l as usize].offset,
            ref o => return Err(self.fail(inst, format!("operand {o:?} is not a value"))),
        })
    }

    fn write(&mut self, inst: &Inst, v: u64) {
        let Operand::Reg(r) = inst.operands[0] else {
            unreachable!("the parser checks that destinations are registers")
        };
        let w = self.e.regs[r as usize].1;
        self.regs[r as usize] = v & w.mask();
        self.written[r as usize] = true;
    }

    fn address(&self, inst: &Inst, i: usize) -> Result<(Base, u64), ExecError> {
        let Operand::Addr { base, offset } = inst.operands[i] else {
            unreachable!("the parser checks memory operands")
        };
        let b = match base {
            Base::Reg(r) => self.read_reg(inst, r)?,
            Base::Local(l) => LOCAL_BASE + self.e.locals[l as usize].offset,
            Base::Shared(l) => self.e.shared[l as usize].offset,
            Base::Param(_) | Base::None => 0,
        };
        Ok((base, b.wrapping_add(offset as u64)))
    }

    fn exec(&mut self, inst: &Inst, mem: &mut Memory) -> Result<(), ExecError> {
        match inst.op {
            Op::Mov(t) => {
                let v = self.src(inst, 1, t.width())?;
                self.write(inst, v);
            }
            Op::Ld(space, t) => {
                let v = self.load(inst, space, t, mem)?;
                self.write(inst, v);
            }
            Op::St(space, t) => {
                let v = self.src(inst, 1, t.width())?;
                let (_, addr) = self.address(inst, 0)?;
                self.store(inst, space, addr, t, v, mem)?;
            }
            Op::Cvta { to, space } => {
                let a = self.src(inst, 1, Width::W64)?;
                let v = match (to, space) {
                    // Global addresses are generic addresses.
                    (_, Space::Global) => a,
                    (false, _) => a.wrapping_add(LOCAL_GENERIC),
                    (true, _) => a.wrapping_sub(LOCAL_GENERIC),
                };
                self.write(inst, v);
            }
            Op::Int(op, t) => {
                let w = t.width();
                let a = self.src(inst, 1, w)?;
                let b = self.src(
                    inst,
                    2,
                    if matches!(op, IntOp::Shl | IntOp::Shr) {
                        Width::W32
                    } else {
                        w
                    },
                )?;
                let v = self.int(inst, op, t, a, b)?;
                self.write(inst, v);
            }
            Op::Neg(t) => {
                let a = self.src(inst, 1, t.width())?;
                let v = match t {
                    Ty::F32 => a ^ 0x8000_0000,
                    _ => a.wrapping_neg(),
                };
                self.write(inst, v);
            }
            Op::Abs(t) => {
                let a = self.src(inst, 1, t.width())?;
                let v = match t {
                    Ty::F32 => a & 0x7fff_ffff,
                    _ => sext(a, t.width()).wrapping_abs() as u64,
                };
                self.write(inst, v);
            }
            Op::Not(t) => {
                let a = self.src(inst, 1, t.width())?;
                self.write(inst, if t == Ty::Pred { u64::from(a == 0) } else { !a });
            }
            Op::MulWide(t) => {
                let (a, b) = (
                    self.src(inst, 1, Width::W32)?,
                    self.src(inst, 2, Width::W32)?,
                );
                let v = if t.signed() {
                    (sext(a, Width::W32) * sext(b, Width::W32)) as u64
                } else {
                    a * b
                };
                self.write(inst, v);
            }
            Op::MadLo(t) => {
                let w = t.width();
                let (a, b, c) = (
                    self.src(inst, 1, w)?,
                    self.src(inst, 2, w)?,
                    self.src(inst, 3, w)?,
                );
                self.write(inst, a.wrapping_mul(b).wrapping_add(c));
            }
            Op::Bfe(t) => {
                let w = t.width();
                let (a, pos, len) = (
                    self.src(inst, 1, w)?,
                    self.src(inst, 2, Width::W32)? & 0xff,
                    self.src(inst, 3, Width::W32)? & 0xff,
                );
                let msb = u64::from(w.bits() - 1);
                let bit = |i: u64| (a >> i) & 1;
                // The manual's definition, bit by bit: bits past the field (or past the msb) are the sign bit
                // of the field for a signed type, else zero.
                let sbit = if t.signed() && len > 0 {
                    bit((pos + len - 1).min(msb))
                } else {
                    0
                };
                let mut d = 0u64;
                for i in 0..=msb {
                    let b = if i < len && pos + i <= msb {
                        bit(pos + i)
                    } else {
                        sbit
                    };
                    d |= b << i;
                }
                self.write(inst, d);
            }
            Op::Float(op) => {
                let (a, b) = (
                    f(self.src(inst, 1, Width::W32)?),
                    f(self.src(inst, 2, Width::W32)?),
                );
                // Rust's f32 operations are IEEE 754 binary32 with round-to-nearest-even, subnormals kept:
                // what `.rn` without `.ftz` is.
                let v = match op {
                    FloatOp::Add => a + b,
                    FloatOp::Sub => a - b,
                    FloatOp::Mul => a * b,
                    FloatOp::Div => a / b,
                };
                self.write(inst, bits(v));
            }
            Op::FMinMax { max, nan } => {
                let (a, b) = (
                    f(self.src(inst, 1, Width::W32)?),
                    f(self.src(inst, 2, Width::W32)?),
                );
                let v = match (a.is_nan(), b.is_nan()) {
                    (true, true) => 0x7fff_ffff,
                    (true, false) | (false, true) if nan => 0x7fff_ffff,
                    (true, false) => bits(b),
                    (false, true) => bits(a),
                    // Equal values: the same bits, or zeros of both signs, where -0 is taken as the smaller (IEEE
                    // 754-2019's minimumNumber/maximumNumber; the manual does not say which zero comes out).
                    _ if a == b => {
                        let (na, nb) = (a.is_sign_negative(), b.is_sign_negative());
                        match (max, na && nb, na || nb) {
                            (true, false, _) => bits(a.abs()),
                            (false, _, true) => bits(-a.abs()),
                            _ => bits(a),
                        }
                    }
                    _ if (a < b) != max => bits(a),
                    _ => bits(b),
                };
                self.write(inst, v);
            }
            Op::Fma => {
                let w = Width::W32;
                let (a, b, c) = (
                    f(self.src(inst, 1, w)?),
                    f(self.src(inst, 2, w)?),
                    f(self.src(inst, 3, w)?),
                );
                self.write(inst, bits(a.mul_add(b, c)));
            }
            Op::Rcp => {
                let a = f(self.src(inst, 1, Width::W32)?);
                self.write(inst, bits(1.0 / a));
            }
            Op::Sqrt => {
                let a = f(self.src(inst, 1, Width::W32)?);
                self.write(inst, bits(a.sqrt()));
            }
            Op::Setp(c, t) => {
                let (a, b) = (self.src(inst, 1, t.width())?, self.src(inst, 2, t.width())?);
                let v = self.compare(inst, c, t, a, b)?;
                self.write(inst, u64::from(v));
            }
            Op::Selp(t) => {
                let w = t.width();
                let (a, b, p) = (
                    self.src(inst, 1, w)?,
                    self.src(inst, 2, w)?,
                    self.src(inst, 3, Width::Pred)?,
                );
                self.write(inst, if p != 0 { a } else { b });
            }
            Op::Cvt {
                to,
                from,
                rounding,
                integral,
            } => {
                let a = self.src(inst, 1, from.width())?;
                self.write(inst, convert(to, from, rounding, integral, a));
            }
            Op::Bra | Op::Ret => unreachable!("control flow is handled by run"),
        }
        Ok(())
    }

    fn int(&self, inst: &Inst, op: IntOp, t: Ty, a: u64, b: u64) -> Result<u64, ExecError> {
        let w = t.width();
        let n = w.bits();
        let (sa, sb) = (sext(a, w), sext(b, w));
        let signed = t.signed();
        let min = 1u64 << (n - 1);
        Ok(match op {
            IntOp::Add => a.wrapping_add(b),
            IntOp::Sub => a.wrapping_sub(b),
            IntOp::MulLo => a.wrapping_mul(b),
            IntOp::MulHi => {
                let full = if signed {
                    (i128::from(sa) * i128::from(sb)) as u128
                } else {
                    u128::from(a) * u128::from(b)
                };
                (full >> n) as u64
            }
            IntOp::Div | IntOp::Rem => {
                // The manual leaves division by zero machine-specific; INT_MIN / -1 overflows.
                if b == 0 {
                    return Err(self.fail(
                        inst,
                        "divides by zero (the PTX ISA leaves the result unspecified)",
                    ));
                }
                if signed && a == min && b & w.mask() == w.mask() {
                    return Err(
                        self.fail(inst, "divides the most negative integer by -1 (overflow)")
                    );
                }
                match (op, signed) {
                    (IntOp::Div, true) => (sa / sb) as u64,
                    (IntOp::Rem, true) => (sa % sb) as u64,
                    (IntOp::Div, false) => a / b,
                    _ => a % b,
                }
            }
            IntOp::And => a & b,
            IntOp::Or => a | b,
            IntOp::Xor => a ^ b,
            // Shift amounts above the width are clamped to the width.
            IntOp::Shl => {
                if b >= u64::from(n) {
                    0
                } else {
                    a << b
                }
            }
            IntOp::Shr if signed => (sa >> b.min(u64::from(n) - 1)) as u64,
            IntOp::Shr => {
                if b >= u64::from(n) {
                    0
                } else {
                    a >> b
                }
            }
            IntOp::Min | IntOp::Max => {
                let less = if signed { sa < sb } else { a < b };
                if less == (op == IntOp::Min) {
                    a
                } else {
                    b
                }
            }
        })
    }

    fn compare(&self, inst: &Inst, c: Cmp, t: Ty, a: u64, b: u64) -> Result<bool, ExecError> {
        use Cmp::*;
        if t == Ty::F32 {
            let (x, y) = (f(a), f(b));
            let unordered = x.is_nan() || y.is_nan();
            return Ok(match c {
                Eq => x == y,
                Ne => !unordered && x != y,
                Lt => x < y,
                Le => x <= y,
                Gt => x > y,
                Ge => x >= y,
                Equ => unordered || x == y,
                Neu => x != y,
                Ltu => unordered || x < y,
                Leu => unordered || x <= y,
                Gtu => unordered || x > y,
                Geu => unordered || x >= y,
                Num => !unordered,
                Nan => unordered,
                Lo | Ls | Hi | Hs => {
                    return Err(self.fail(inst, "unsigned comparisons take integer types"))
                }
            });
        }
        let w = t.width();
        let (sa, sb) = (sext(a, w), sext(b, w));
        let ordered_kind = matches!(c, Lt | Le | Gt | Ge);
        if ordered_kind && matches!(t, Ty::B32 | Ty::B64) {
            return Err(self.fail(inst, "`.b` types take eq and ne only"));
        }
        let signed = t.signed();
        let lt = if signed { sa < sb } else { a < b };
        Ok(match c {
            Eq => a == b,
            Ne => a != b,
            Lt => lt,
            Le => lt || a == b,
            Gt => !lt && a != b,
            Ge => !lt,
            Lo if !signed => a < b,
            Ls if !signed => a <= b,
            Hi if !signed => a > b,
            Hs if !signed => a >= b,
            _ => return Err(self.fail(inst, "this comparison does not take this type")),
        })
    }

    fn load(&mut self, inst: &Inst, space: Space, t: Ty, mem: &Memory) -> Result<u64, ExecError> {
        let (base, addr) = self.address(inst, 1)?;
        let size = t.bytes();
        if space == Space::Param {
            let (Base::Param(p), 0) = (base, addr) else {
                return Err(self.fail(inst, "the subset reads a parameter whole, as `[name]`"));
            };
            let param = &self.e.params[p as usize];
            if param.ty.width() != t.width() {
                return Err(self.fail(
                    inst,
                    format!("reads parameter `{}` ({:?}) as {t:?}", param.name, param.ty),
                ));
            }
            return Ok(self.args[p as usize]);
        }
        let bytes = match self.resolve(inst, space, addr, size, mem)? {
            Place::Local(o) => {
                let o = o as usize;
                if let Some(i) = (o..o + size as usize).find(|&i| !self.local_written[i]) {
                    if self.launch.strict_local {
                        return Err(self.fail(
                            inst,
                            format!("reads local byte {i} before anything wrote it"),
                        ));
                    }
                    self.unwritten_local_reads += 1;
                }
                self.local[o..o + size as usize].to_vec()
            }
            Place::Global(b, o) => mem.buffers[b].bytes[o as usize..(o + size) as usize].to_vec(),
            Place::Shared(o) => self.shared[o as usize..(o + size) as usize].to_vec(),
        };
        let mut v = [0u8; 8];
        v[..bytes.len()].copy_from_slice(&bytes);
        let v = u64::from_le_bytes(v);
        // A signed byte is sign-extended into its 16-bit register.
        Ok(if t == Ty::S8 {
            (v as u8 as i8 as i16 as u16).into()
        } else {
            v
        })
    }

    fn store(
        &mut self,
        inst: &Inst,
        space: Space,
        addr: u64,
        t: Ty,
        v: u64,
        mem: &mut Memory,
    ) -> Result<(), ExecError> {
        let size = t.bytes();
        let bytes = v.to_le_bytes();
        match self.resolve(inst, space, addr, size, mem)? {
            Place::Local(o) => {
                let o = o as usize;
                self.local[o..o + size as usize].copy_from_slice(&bytes[..size as usize]);
                self.local_written[o..o + size as usize].fill(true);
            }
            Place::Global(b, o) => mem.buffers[b].bytes[o as usize..(o + size) as usize]
                .copy_from_slice(&bytes[..size as usize]),
            Place::Shared(o) => self.shared[o as usize..(o + size) as usize]
                .copy_from_slice(&bytes[..size as usize]),
        }
        Ok(())
    }

    /// Where `size` bytes at `addr` in `space` are, or why nowhere: outside every buffer or `.local` array, or
    /// misaligned.
    fn resolve(
        &self,
        inst: &Inst,
        space: Space,
        addr: u64,
        size: u64,
        mem: &Memory,
    ) -> Result<Place, ExecError> {
        if !addr.is_multiple_of(size) {
            return Err(self.fail(
                inst,
                format!("address 0x{addr:x} is not {size}-byte aligned"),
            ));
        }
        let local = |a: u64| -> Result<Place, ExecError> {
            let o = a.wrapping_sub(LOCAL_BASE);
            let inside = self
                .e
                .locals
                .iter()
                .any(|l| o >= l.offset && o + size <= l.offset + l.bytes);
            if inside {
                Ok(Place::Local(o))
            } else {
                Err(self.fail(
                    inst,
                    format!("local address 0x{a:x} is outside every `.local` array"),
                ))
            }
        };
        let global = |a: u64| -> Result<Place, ExecError> {
            let o = a & ((1 << GLOBAL_SHIFT) - 1);
            let b = ((a >> GLOBAL_SHIFT) as usize).wrapping_sub(1);
            match mem.buffers.get(b) {
                Some(buf) if o + size <= buf.bytes.len() as u64 => Ok(Place::Global(b, o)),
                Some(buf) => Err(self.fail(
                    inst,
                    format!(
                        "reads or writes byte {o} of buffer `{}`, which has {} bytes",
                        buf.name,
                        buf.bytes.len()
                    ),
                )),
                None => Err(self.fail(inst, format!("address 0x{a:x} is in no global buffer"))),
            }
        };
        let shared = |o: u64| -> Result<Place, ExecError> {
            if o + size <= self.shared.len() as u64 {
                Ok(Place::Shared(o))
            } else {
                Err(self.fail(
                    inst,
                    format!(
                        "shared address 0x{o:x} is outside the CTA's {} bytes of `.shared` arrays",
                        self.shared.len()
                    ),
                ))
            }
        };
        match space {
            Space::Shared => shared(addr),
            Space::Local => local(addr),
            Space::Generic if addr >= LOCAL_GENERIC => local(addr - LOCAL_GENERIC),
            Space::Global | Space::Generic => global(addr),
            Space::Param => unreachable!("parameters are read by load"),
        }
    }
}

enum Place {
    /// A byte offset in the thread's local frame.
    Local(u64),
    /// A buffer and a byte offset in it.
    Global(usize, u64),
    /// A byte offset in the CTA's shared memory.
    Shared(u64),
}

/// `cvt.rnd.to.from` of `a`: float-to-integer conversions saturate (NaN gives 0), integer-to-integer ones
/// truncate or extend by the source's signedness.
fn convert(to: Ty, from: Ty, rounding: Option<Rounding>, integral: bool, a: u64) -> u64 {
    let round = |x: f32| match rounding {
        Some(Rounding::Nearest) => x.round_ties_even(),
        Some(Rounding::Zero) => x.trunc(),
        Some(Rounding::Down) => x.floor(),
        Some(Rounding::Up) => x.ceil(),
        None => x,
    };
    match (to, from) {
        (Ty::F32, Ty::F32) if integral => bits(round(f(a))),
        (Ty::F32, Ty::F32) => a,
        // Integer to f32 (`.rn`, the one rounding the subset takes there): Rust's `as` rounds to nearest even.
        (Ty::F32, _) if from.signed() => bits(sext(a, from.width()) as f32),
        (Ty::F32, _) => bits(a as f32),
        (_, Ty::F32) => {
            let x = round(f(a));
            // Rust's float-to-integer `as` saturates and maps NaN to 0, as the manual's cvt does.
            match to {
                Ty::S32 => x as i32 as u32 as u64,
                Ty::S64 => x as i64 as u64,
                Ty::U64 => x as u64,
                _ => u64::from(x as u32),
            }
        }
        _ => {
            let v = if from.signed() {
                sext(a, from.width()) as u64
            } else {
                a
            };
            v & to.width().mask()
        }
    }
}
