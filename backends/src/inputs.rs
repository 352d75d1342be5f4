//! Kernel inputs and outputs: buffers of 32-bit words, parameters, generated inputs, checksums.

use lalo_ir::random::SplitMix64;
use lalo_ir::{Kernel, Literal, Scalar};
use std::fmt;

/// A buffer of 32-bit elements; `f32` elements are stored as their IEEE bits.
#[derive(Clone, PartialEq, Eq, Hash)]
pub struct BufferData {
    /// Element type (`i32`, `u32` or `f32`).
    pub elem: Scalar,
    /// The elements' bits, in order.
    pub words: Vec<u32>,
}

impl BufferData {
    /// A `u32` buffer.
    pub fn from_u32(values: &[u32]) -> BufferData {
        BufferData {
            elem: Scalar::U32,
            words: values.to_vec(),
        }
    }

    /// An `i32` buffer.
    pub fn from_i32(values: &[i32]) -> BufferData {
        BufferData {
            elem: Scalar::I32,
            words: values.iter().map(|&v| v as u32).collect(),
        }
    }

    /// An `f32` buffer (bits kept exactly, NaN payloads included).
    pub fn from_f32(values: &[f32]) -> BufferData {
        BufferData {
            elem: Scalar::F32,
            words: values.iter().map(|v| v.to_bits()).collect(),
        }
    }

    /// A buffer of `len` zero elements.
    pub fn zeroed(elem: Scalar, len: usize) -> BufferData {
        BufferData {
            elem,
            words: vec![0; len],
        }
    }

    /// Number of elements.
    pub fn len(&self) -> usize {
        self.words.len()
    }

    /// Whether the buffer has no elements.
    pub fn is_empty(&self) -> bool {
        self.words.is_empty()
    }

    /// Element `i` as a literal of the buffer's type.
    pub fn get(&self, i: usize) -> Option<Literal> {
        self.words.get(i).map(|&w| literal_from_word(self.elem, w))
    }

    /// The elements reinterpreted as `u32`.
    pub fn as_u32(&self) -> &[u32] {
        &self.words
    }

    /// The elements reinterpreted as `i32`.
    pub fn to_i32(&self) -> Vec<i32> {
        self.words.iter().map(|&w| w as i32).collect()
    }

    /// The elements reinterpreted as `f32`.
    pub fn to_f32(&self) -> Vec<f32> {
        self.words.iter().map(|&w| f32::from_bits(w)).collect()
    }

    /// The elements as little-endian bytes (the layout of a GPU storage buffer).
    pub fn to_le_bytes(&self) -> Vec<u8> {
        self.words.iter().flat_map(|w| w.to_le_bytes()).collect()
    }

    /// A buffer from little-endian bytes; the length must be a multiple of 4.
    pub fn from_le_bytes(elem: Scalar, bytes: &[u8]) -> Result<BufferData, BufferError> {
        if elem == Scalar::Bool {
            return Err(BufferError::BoolElements);
        }
        if bytes.len() & 3 != 0 {
            return Err(BufferError::Length { len: bytes.len() });
        }
        let words = bytes
            .chunks_exact(4)
            .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        Ok(BufferData { elem, words })
    }

    /// The 64-bit FNV-1a hash of [`BufferData::to_le_bytes`].
    pub fn checksum(&self) -> u64 {
        self.words
            .iter()
            .flat_map(|w| w.to_le_bytes())
            .fold(FNV_OFFSET, fnv1a_step)
    }
}

impl fmt::Debug for BufferData {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "BufferData<{}>", self.elem)?;
        f.debug_list()
            .entries(self.words.iter().map(|&w| literal_from_word(self.elem, w)))
            .finish()
    }
}

/// Why bytes could not be read as a buffer.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum BufferError {
    /// The byte count is not a whole number of 32-bit elements.
    #[error("a buffer of 32-bit elements cannot be {len} bytes long (not a multiple of 4)")]
    Length {
        /// The byte count given.
        len: usize,
    },
    /// Buffers hold `i32`, `u32` or `f32`.
    #[error("buffers hold i32, u32 or f32 elements, not bool")]
    BoolElements,
}

/// The literal that a 32-bit buffer word of type `elem` stands for (`bool`: nonzero is true).
pub fn literal_from_word(elem: Scalar, w: u32) -> Literal {
    match elem {
        Scalar::Bool => Literal::Bool(w != 0),
        Scalar::I32 => Literal::I32(w as i32),
        Scalar::U32 => Literal::U32(w),
        Scalar::F32 => Literal::F32(w),
    }
}

/// Everything a kernel run reads besides the kernel: grid size, parameters and input buffers.
#[derive(Clone, Debug, PartialEq)]
pub struct Inputs {
    /// `(width, height)`; height is 1 for a 1D kernel.
    pub grid: (u32, u32),
    /// One value per parameter, in the kernel's declaration order.
    pub params: Vec<Literal>,
    /// One buffer per input, in the kernel's declaration order.
    pub buffers: Vec<BufferData>,
}

impl Inputs {
    /// Number of invocations, `width * height`.
    pub fn invocations(&self) -> u64 {
        u64::from(self.grid.0) * u64::from(self.grid.1)
    }
}

/// Why inputs do not fit a kernel.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum InputError {
    /// The kernel's grid dimensionality is not 1 or 2.
    #[error("kernel `{kernel}` has dims({dims}); only 1 and 2 are supported")]
    Dims {
        /// The kernel.
        kernel: String,
        /// Its dimensionality.
        dims: u8,
    },
    /// A grid with no invocations.
    #[error("kernel `{kernel}`: the grid {width}x{height} is empty")]
    ZeroGrid {
        /// The kernel.
        kernel: String,
        /// Width given.
        width: u32,
        /// Height given.
        height: u32,
    },
    /// A 1D kernel run with a height other than 1.
    #[error("kernel `{kernel}` is 1D, so its grid height must be 1, not {height}")]
    Height1D {
        /// The kernel.
        kernel: String,
        /// Height given.
        height: u32,
    },
    /// More invocations (or scratch elements) than 32-bit indices address.
    #[error("kernel `{kernel}`: {what} ({count}) exceed 2^32")]
    TooLarge {
        /// The kernel.
        kernel: String,
        /// What is too large.
        what: &'static str,
        /// How many there would be.
        count: u64,
    },
    /// Wrong number of parameters.
    #[error("kernel `{kernel}` takes {expected} parameter(s), got {found}{}", missing_note(.missing))]
    ParamCount {
        /// The kernel.
        kernel: String,
        /// Declared count.
        expected: usize,
        /// Given count.
        found: usize,
        /// The first declared parameter that has no value, if any.
        missing: Option<String>,
    },
    /// A parameter value of the wrong type.
    #[error("kernel `{kernel}`: parameter `{name}` is {expected}, but the value given is {found}")]
    ParamType {
        /// The kernel.
        kernel: String,
        /// The parameter.
        name: String,
        /// Declared type.
        expected: Scalar,
        /// Type of the value given.
        found: Scalar,
    },
    /// Wrong number of input buffers.
    #[error("kernel `{kernel}` reads {expected} input buffer(s), got {found}{}", missing_note(.missing))]
    BufferCount {
        /// The kernel.
        kernel: String,
        /// Declared count.
        expected: usize,
        /// Given count.
        found: usize,
        /// The first declared input that has no buffer, if any.
        missing: Option<String>,
    },
    /// A buffer shorter than its declaration's `min_len`, a fact the kernel's code relies on.
    #[error(
        "kernel `{kernel}`: input `{name}` has {len} elements, but the kernel declares at least {min_len} \
         (`min_len`: its reads rely on it and are not bounds-checked)"
    )]
    TooShort {
        /// The kernel.
        kernel: String,
        /// The input.
        name: String,
        /// Elements of the buffer given.
        len: usize,
        /// The declared minimum.
        min_len: u32,
    },
    /// A buffer of the wrong element type.
    #[error(
        "kernel `{kernel}`: input `{name}` holds {expected}, but the buffer given holds {found}"
    )]
    BufferType {
        /// The kernel.
        kernel: String,
        /// The input.
        name: String,
        /// Declared element type.
        expected: Scalar,
        /// Element type of the buffer given.
        found: Scalar,
    },
}

fn missing_note(missing: &Option<String>) -> String {
    match missing {
        Some(name) => format!(" (no value for `{name}`)"),
        None => String::new(),
    }
}

/// Checks that `inp` matches `k`'s declarations and grid shape.
pub fn check_inputs(k: &Kernel, inp: &Inputs) -> Result<(), InputError> {
    let kernel = || k.name.clone();
    if !matches!(k.grid.dims, 1 | 2) {
        return Err(InputError::Dims {
            kernel: kernel(),
            dims: k.grid.dims,
        });
    }
    let (width, height) = inp.grid;
    if width == 0 || height == 0 {
        return Err(InputError::ZeroGrid {
            kernel: kernel(),
            width,
            height,
        });
    }
    if k.grid.dims == 1 && height != 1 {
        return Err(InputError::Height1D {
            kernel: kernel(),
            height,
        });
    }
    let invocations = inp.invocations();
    if invocations > 1 << 32 {
        return Err(InputError::TooLarge {
            kernel: kernel(),
            what: "invocations",
            count: invocations,
        });
    }
    if let Some(s) = &k.scratch {
        let words = invocations * u64::from(s.per_invocation);
        if words > 1 << 32 {
            return Err(InputError::TooLarge {
                kernel: kernel(),
                what: "scratch elements",
                count: words,
            });
        }
    }
    if inp.params.len() != k.params.len() {
        return Err(InputError::ParamCount {
            kernel: kernel(),
            expected: k.params.len(),
            found: inp.params.len(),
            missing: k.params.get(inp.params.len()).map(|p| p.name.clone()),
        });
    }
    for (p, v) in k.params.iter().zip(&inp.params) {
        if p.ty != v.scalar() {
            return Err(InputError::ParamType {
                kernel: kernel(),
                name: p.name.clone(),
                expected: p.ty,
                found: v.scalar(),
            });
        }
    }
    if inp.buffers.len() != k.inputs.len() {
        return Err(InputError::BufferCount {
            kernel: kernel(),
            expected: k.inputs.len(),
            found: inp.buffers.len(),
            missing: k.inputs.get(inp.buffers.len()).map(|b| b.name.clone()),
        });
    }
    for (decl, buf) in k.inputs.iter().zip(&inp.buffers) {
        if decl.elem != buf.elem {
            return Err(InputError::BufferType {
                kernel: kernel(),
                name: decl.name.clone(),
                expected: decl.elem,
                found: buf.elem,
            });
        }
        if (buf.len() as u64) < u64::from(decl.min_len) {
            return Err(InputError::TooShort {
                kernel: kernel(),
                name: decl.name.clone(),
                len: buf.len(),
                min_len: decl.min_len,
            });
        }
    }
    Ok(())
}

/// f32 values that exercise IEEE corner cases.
const SPECIAL_F32: [u32; 18] = [
    0x0000_0000, // 0.0
    0x8000_0000, // -0.0
    0x7f80_0000, // inf
    0xff80_0000, // -inf
    0x7fc0_0000, // NaN
    0x0000_0001, // smallest subnormal
    0x807f_ffff, // largest subnormal, negative
    0x0040_0000, // a subnormal
    0x0080_0000, // f32::MIN_POSITIVE
    0x7f7f_ffff, // f32::MAX
    0xff7f_ffff, // f32::MIN
    0x3f80_0000, // 1.0
    0xbf80_0000, // -1.0
    0x3f00_0000, // 0.5
    0x0da2_4260, // 1e-30
    0x7149_f2ca, // 1e30
    0x4f80_0000, // 2^32, past u32's range
    0xcf00_0000, // -2^31
];

/// i32 values at and near the edges.
const SPECIAL_I32: [i32; 8] = [0, 1, -1, i32::MIN, i32::MAX, 2, -2, i32::MIN + 1];
/// u32 values at and near the edges.
const SPECIAL_U32: [u32; 8] = [0, 1, u32::MAX, 0x8000_0000, 0x7fff_ffff, 2, 31, 32];

fn random_word(rng: &mut SplitMix64, ty: Scalar) -> u32 {
    let r = rng.below(8);
    match ty {
        Scalar::Bool => u32::from(rng.next_u64() & 1 == 1),
        Scalar::F32 => match r {
            0 | 1 => SPECIAL_F32[rng.below(SPECIAL_F32.len())],
            // Arbitrary bits: every exponent, NaN payloads included.
            2 => rng.next_u64() as u32,
            // Small integers, which make exact arithmetic likely.
            3 => (rng.below(33) as f32 - 16.0).to_bits(),
            // Ordinary values in (-100, 100).
            _ => {
                let unit = (rng.next_u64() >> 40) as f32 / (1u64 << 24) as f32;
                (unit * 200.0 - 100.0).to_bits()
            }
        },
        Scalar::I32 => match r {
            0 | 1 => SPECIAL_I32[rng.below(SPECIAL_I32.len())] as u32,
            2 => rng.next_u64() as u32,
            _ => (rng.below(201) as i32 - 100) as u32,
        },
        Scalar::U32 => match r {
            0 | 1 => SPECIAL_U32[rng.below(SPECIAL_U32.len())],
            2 => rng.next_u64() as u32,
            _ => rng.below(100) as u32,
        },
    }
}

/// Deterministic inputs for `k` over `grid`, rich in edge-case values.
///
/// A buffer's length is its input's `default_len`, else the number of invocations.
pub fn random_inputs(k: &Kernel, seed: u64, grid: (u32, u32)) -> Inputs {
    let mut rng = SplitMix64::new(seed);
    let params = k
        .params
        .iter()
        .map(|p| literal_from_word(p.ty, random_word(&mut rng, p.ty)))
        .collect();
    let invocations = u64::from(grid.0) * u64::from(grid.1);
    let buffers = k
        .inputs
        .iter()
        .map(|input| {
            let len = input.default_len.map_or(invocations, u64::from) as usize;
            BufferData {
                elem: input.elem,
                words: (0..len)
                    .map(|_| random_word(&mut rng, input.elem))
                    .collect(),
            }
        })
        .collect();
    Inputs {
        grid,
        params,
        buffers,
    }
}

const FNV_OFFSET: u64 = 0xcbf2_9ce4_8422_2325;
const FNV_PRIME: u64 = 0x0000_0100_0000_01b3;

fn fnv1a_step(h: u64, b: u8) -> u64 {
    (h ^ u64::from(b)).wrapping_mul(FNV_PRIME)
}

/// The 64-bit FNV-1a hash of `bytes`.
pub fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().copied().fold(FNV_OFFSET, fnv1a_step)
}

/// Parses a command-line value (`5`, `-3`, `0x1f`, `1.5`, `-0.0`, `inf`, `nan`, `true`) as a `ty` literal.
///
/// Integers accept an optional `i`/`u` suffix matching `ty`; a hex `i32` gives those bits (`0xffffffff` is -1).
/// Floats accept any decimal Rust reads (correctly rounded), `inf`, `-inf`, `nan` and `f32_bits(0x...)`.
pub fn parse_literal(s: &str, ty: Scalar) -> Result<Literal, String> {
    let t = s.trim();
    let bad = |why: &str| format!("`{s}` is not a valid {ty} value: {why}");
    match ty {
        Scalar::Bool => match t {
            "true" | "1" => Ok(Literal::Bool(true)),
            "false" | "0" => Ok(Literal::Bool(false)),
            _ => Err(bad("expected `true` or `false`")),
        },
        Scalar::I32 => {
            let t = t.strip_suffix('i').unwrap_or(t);
            let (neg, digits) = split_sign(t);
            let magnitude = parse_int_magnitude(digits).map_err(|e| bad(&e))?;
            let hex = is_hex(digits);
            let value: i64 = if neg {
                -(magnitude as i64)
            } else {
                magnitude as i64
            };
            if hex && !neg && magnitude <= u64::from(u32::MAX) {
                Ok(Literal::I32(magnitude as u32 as i32))
            } else if let Ok(v) = i32::try_from(value) {
                Ok(Literal::I32(v))
            } else {
                Err(bad("out of the range of i32"))
            }
        }
        Scalar::U32 => {
            let t = t.strip_suffix('u').unwrap_or(t);
            let (neg, digits) = split_sign(t);
            let magnitude = parse_int_magnitude(digits).map_err(|e| bad(&e))?;
            match u32::try_from(magnitude) {
                Ok(0) => Ok(Literal::U32(0)),
                Ok(_) if neg => Err(bad("u32 values cannot be negative")),
                Ok(v) => Ok(Literal::U32(v)),
                Err(_) => Err(bad("out of the range of u32")),
            }
        }
        Scalar::F32 => {
            if let Some(hex) = t
                .strip_prefix("f32_bits(")
                .and_then(|r| r.strip_suffix(')'))
            {
                let bits = hex
                    .trim()
                    .strip_prefix("0x")
                    .and_then(|h| u32::from_str_radix(h, 16).ok())
                    .ok_or_else(|| bad("expected f32_bits(0x followed by 1 to 8 hex digits)"))?;
                return Ok(Literal::F32(bits));
            }
            if is_hex(split_sign(t).1) {
                return Err(bad("write float bits as f32_bits(0x...)"));
            }
            let lower = t.to_ascii_lowercase();
            // Rust also reads `infinity`; accept only the text format's spellings of the specials.
            if lower.contains("inf") && !matches!(lower.as_str(), "inf" | "-inf" | "+inf") {
                return Err(bad("expected `inf` or `-inf`"));
            }
            t.parse::<f32>()
                .map(|v| {
                    if v.is_nan() && lower.trim_start_matches('+') == "nan" {
                        Literal::F32(f32::NAN.to_bits())
                    } else {
                        Literal::f32(v)
                    }
                })
                .map_err(|_| {
                    bad("expected a decimal number, `inf`, `-inf`, `nan` or f32_bits(0x...)")
                })
        }
    }
}

fn split_sign(t: &str) -> (bool, &str) {
    match t.strip_prefix('-') {
        Some(rest) => (true, rest),
        None => (false, t.strip_prefix('+').unwrap_or(t)),
    }
}

fn is_hex(digits: &str) -> bool {
    digits.starts_with("0x") || digits.starts_with("0X")
}

fn parse_int_magnitude(digits: &str) -> Result<u64, String> {
    let (radix, body) = if is_hex(digits) {
        (16, &digits[2..])
    } else {
        (10, digits)
    };
    if body.is_empty() || !body.chars().all(|c| c.is_digit(radix)) {
        return Err(if radix == 16 {
            "expected hex digits after 0x".to_owned()
        } else {
            "expected an integer".to_owned()
        });
    }
    u64::from_str_radix(body, radix).map_err(|_| "too large".to_owned())
}
