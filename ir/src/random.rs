//! Deterministic random well-typed modules, for property tests across the workspace.
//!
//! Generation is type-directed: `gen(ty, depth)` builds an expression of type `ty` from the operations
//! that can produce it, so every kernel verifies (at `Stage::Source`, or `Stage::Lowered` when
//! [`RandomConfig::lowered`] is set). Every `while` has a state `(counter: u32, ...)`, a condition
//! `lt(counter, K)` with `K <= 8` (possibly and-ed with more), and a body that increments the counter,
//! so loops run at most 8 iterations. The same seed and configuration always give the same kernel.

use crate::expr::{Axis, Expr, ExprId, Literal, PrimOp, VarId};
use crate::module::{Grid, Input, Kernel, Module, Output, Param, Scratch, ScratchLayout};
use crate::types::{Scalar, Type};

/// What the generator may build.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RandomConfig {
    /// Deepest operand nesting below a kernel's top-level lets.
    pub max_depth: u32,
    /// Largest `N` of a generated `vec<T, N>` (at least 1).
    pub max_vec_len: u32,
    /// Number of kernels [`random_module`] generates.
    pub kernels: usize,
    /// Whether to emit lowered-only nodes (`token_start`, `scratch_load`, `scratch_store`) and a `scratch`
    /// declaration.
    pub lowered: bool,
    /// Soft limit on a kernel's nodes: once reached, only leaves are generated.
    pub max_nodes: usize,
}

impl Default for RandomConfig {
    fn default() -> Self {
        RandomConfig {
            max_depth: 5,
            max_vec_len: 8,
            kernels: 2,
            lowered: false,
            max_nodes: 200,
        }
    }
}

/// A module of `cfg.kernels` random kernels named `k0`, `k1`, ...
pub fn random_module(seed: u64, cfg: &RandomConfig) -> Module {
    let mut rng = SplitMix64::new(seed);
    let kernels = (0..cfg.kernels)
        .map(|i| {
            let mut k = random_kernel(rng.next_u64(), cfg);
            k.name = format!("k{i}");
            k
        })
        .collect();
    Module { kernels }
}

/// One random well-typed kernel named `random`.
pub fn random_kernel(seed: u64, cfg: &RandomConfig) -> Kernel {
    let mut g = Generator {
        rng: SplitMix64::new(seed ^ 0x6c61_6c6f_5f69_7221),
        cfg,
        k: Kernel::default(),
        env: Vec::new(),
        while_depth: 0,
        limit: cfg.max_nodes,
    };
    g.interface();
    let body_ty = match g.k.outputs.as_slice() {
        [o] => Type::Scalar(o.elem),
        os => Type::Tuple(os.iter().map(|o| Type::Scalar(o.elem)).collect()),
    };
    // A chain of top-level lets over the interface, then the outputs; each gets a share of the nodes.
    let lets = 2 + g.rng.below(4);
    let mut bound = Vec::new();
    for i in 0..lets {
        g.limit = cfg.max_nodes * (i + 1) / (lets + 1);
        let ty = g.random_type(0);
        let value = g.gen(&ty, cfg.max_depth);
        let var = g.fresh_var();
        g.env.push((var, ty));
        bound.push((var, value));
    }
    g.limit = cfg.max_nodes;
    let mut body = g.gen(&body_ty, cfg.max_depth);
    for (var, value) in bound.into_iter().rev() {
        body = g.k.add(Expr::Let { var, value, body });
    }
    g.k.body = body;
    g.k
}

/// SplitMix64 (Steele, Lea, Flood 2014): the workspace's one small deterministic generator.
///
/// Random modules, random inputs and procedural scenes all draw from it, so their output depends on a seed
/// and never on a crate's RNG algorithm.
#[derive(Clone, Debug)]
pub struct SplitMix64(u64);

impl SplitMix64 {
    /// A generator whose state starts at `seed`.
    pub fn new(seed: u64) -> SplitMix64 {
        SplitMix64(seed)
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// The high 32 bits of the next draw.
    pub fn next_u32(&mut self) -> u32 {
        (self.next_u64() >> 32) as u32
    }

    /// A value in `0..n` (`n > 0`; the tiny modulo bias does not matter here).
    pub fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n as u64) as usize
    }

    /// True with probability `p` percent.
    pub fn percent(&mut self, p: usize) -> bool {
        self.below(100) < p
    }

    /// A uniformly chosen element of `items` (non-empty).
    pub fn pick<T: Copy>(&mut self, items: &[T]) -> T {
        items[self.below(items.len())]
    }

    /// Uniform in `[0, 1)`, from the top 53 bits of the next draw.
    pub fn unit_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// Variable names, few and overlapping on purpose: shadowing and `x` / `x_1` clashes for the printer, and
/// `in0` is also an input's name.
const NAMES: &[&str] = &["x", "x", "s", "acc", "t", "v", "x_1", "in0", "i"];

const BUFFER_ELEMS: [Scalar; 3] = [Scalar::I32, Scalar::U32, Scalar::F32];

const F32_EDGES: &[u32] = &[
    0x0000_0000, // 0.0
    0x8000_0000, // -0.0
    0x3f80_0000, // 1.0
    0xbf80_0000, // -1.0
    0x3f00_0000, // 0.5
    0x3dcc_cccd, // 0.1
    0x4b80_0000, // 2^24
    0x7f80_0000, // inf
    0xff80_0000, // -inf
    0x7fc0_0000, // the canonical quiet NaN
    0x7fc0_0001, // a quiet NaN with a payload
    0xffc0_0000, // a negative quiet NaN
    0x7f80_0001, // a signalling NaN
    0x0000_0001, // the smallest subnormal
    0x007f_ffff, // the largest subnormal
    0x8000_0001, // the negative smallest subnormal
    0x0080_0000, // f32::MIN_POSITIVE
    0x7f7f_ffff, // f32::MAX
    0xff7f_ffff, // f32::MIN
];

const I32_EDGES: &[i32] = &[0, 1, -1, 2, -7, 31, i32::MIN, i32::MAX, i32::MIN + 1];
const U32_EDGES: &[u32] = &[0, 1, 2, 3, 31, 32, u32::MAX, u32::MAX - 1, 0x8000_0000];

/// The state of one random kernel being generated: its nodes, the scope and the size budget.
struct Generator<'c> {
    rng: SplitMix64,
    cfg: &'c RandomConfig,
    k: Kernel,
    /// Variables in scope and their types, innermost last.
    env: Vec<(VarId, Type)>,
    /// Number of enclosing `while` loops (bounded, so nested loops stay short).
    while_depth: u32,
    /// Node count past which only leaves are generated.
    limit: usize,
}

impl Generator<'_> {
    /// A new variable with one of the few [`NAMES`].
    fn fresh_var(&mut self) -> VarId {
        let name = self.rng.pick(NAMES);
        self.k.add_var(name)
    }

    fn add(&mut self, e: Expr) -> ExprId {
        self.k.add(e)
    }

    fn interface(&mut self) {
        let dims = 1 + self.rng.below(2) as u8;
        let default = match self.rng.below(3) {
            0 => None,
            _ => {
                let w = 1 + self.rng.below(64) as u32;
                let h = if dims == 1 {
                    1
                } else {
                    1 + self.rng.below(8) as u32
                };
                Some((w, h))
            }
        };
        self.k = Kernel::new("random", Grid { dims, default });
        for i in 0..self.rng.below(5) {
            let ty = self.rng.pick(&Scalar::ALL);
            self.k.params.push(Param {
                name: format!("p{i}"),
                ty,
            });
        }
        for i in 0..self.rng.below(4) {
            let elem = self.rng.pick(&BUFFER_ELEMS);
            let default_len = self.rng.percent(50).then(|| 1 + self.rng.below(64) as u32);
            self.k.inputs.push(Input {
                min_len: 0,
                name: format!("in{i}"),
                elem,
                default_len,
            });
        }
        for i in 0..1 + self.rng.below(3) {
            let elem = self.rng.pick(&BUFFER_ELEMS);
            self.k.outputs.push(Output {
                name: format!("out{i}"),
                elem,
            });
        }
        if self.cfg.lowered {
            self.k.scratch = Some(Scratch {
                elem: self.rng.pick(&BUFFER_ELEMS),
                per_invocation: 1 + self.rng.below(16) as u32,
                layout: ScratchLayout::ThreadMajor,
            });
        }
    }

    fn vec_len(&mut self) -> u32 {
        1 + self.rng.below(self.cfg.max_vec_len.max(1) as usize) as u32
    }

    /// A random value type: mostly scalars, some tuples (nested up to two levels) and vectors.
    fn random_type(&mut self, nesting: u32) -> Type {
        match self.rng.below(100) {
            0..=59 => Type::Scalar(self.rng.pick(&Scalar::ALL)),
            60..=79 if nesting < 2 => {
                let n = self.rng.below(4);
                Type::Tuple((0..n).map(|_| self.random_type(nesting + 1)).collect())
            }
            80..=84 if self.cfg.lowered => Type::Token,
            _ => Type::Vec {
                elem: self.rng.pick(&Scalar::ALL),
                len: self.vec_len(),
            },
        }
    }

    fn literal(&mut self, s: Scalar) -> Literal {
        match s {
            Scalar::Bool => Literal::Bool(self.rng.percent(50)),
            Scalar::I32 => Literal::I32(match self.rng.below(3) {
                0 => self.rng.pick(I32_EDGES),
                1 => self.rng.below(200) as i32 - 100,
                _ => self.rng.next_u32() as i32,
            }),
            Scalar::U32 => Literal::U32(match self.rng.below(3) {
                0 => self.rng.pick(U32_EDGES),
                1 => self.rng.below(20) as u32,
                _ => self.rng.next_u32(),
            }),
            Scalar::F32 => Literal::F32(match self.rng.below(4) {
                0 | 1 => self.rng.pick(F32_EDGES),
                2 => (self.rng.below(2000) as f32 / 8.0 - 125.0).to_bits(),
                _ => self.rng.next_u32(),
            }),
        }
    }

    fn constant(&mut self, s: Scalar) -> ExprId {
        let l = self.literal(s);
        self.add(Expr::Const(l))
    }

    fn u32_const(&mut self, v: u32) -> ExprId {
        self.add(Expr::Const(Literal::U32(v)))
    }

    /// A `u32` constant uniform in `0..n`.
    fn u32_below(&mut self, n: usize) -> ExprId {
        let v = self.rng.below(n) as u32;
        self.u32_const(v)
    }

    /// Projection paths from in-scope variables to a component of type `ty`: `(env index, path)`.
    fn paths_to(&self, ty: &Type) -> Vec<(usize, Vec<u32>)> {
        fn walk(t: &Type, target: &Type, path: &mut Vec<u32>, out: &mut Vec<Vec<u32>>) {
            if t == target {
                out.push(path.clone());
            }
            if let Type::Tuple(ts) = t {
                for (i, c) in ts.iter().enumerate() {
                    path.push(i as u32);
                    walk(c, target, path, out);
                    path.pop();
                }
            }
        }
        let mut found = Vec::new();
        for (i, (_, t)) in self.env.iter().enumerate() {
            let mut paths = Vec::new();
            walk(t, ty, &mut Vec::new(), &mut paths);
            found.extend(paths.into_iter().map(|p| (i, p)));
        }
        found
    }

    /// Paths to any vector of element type `elem`.
    fn vec_paths(&self, elem: Scalar, max_len: u32) -> Vec<(usize, Vec<u32>)> {
        (1..=max_len)
            .flat_map(|len| self.paths_to(&Type::Vec { elem, len }))
            .collect()
    }

    fn read_path(&mut self, (i, path): (usize, Vec<u32>)) -> ExprId {
        let mut e = self.add(Expr::Var(self.env[i].0));
        for index in path {
            e = self.add(Expr::Proj { tuple: e, index });
        }
        e
    }

    /// An expression of type `ty` with no operand nesting beyond projections and constant indices.
    fn leaf(&mut self, ty: &Type) -> ExprId {
        let paths = self.paths_to(ty);
        if !paths.is_empty()
            && self
                .rng
                .percent(if ty.as_scalar().is_some() { 40 } else { 70 })
        {
            let p = paths[self.rng.below(paths.len())].clone();
            return self.read_path(p);
        }
        match ty {
            Type::Scalar(s) => self.scalar_leaf(*s),
            Type::Tuple(ts) => {
                let items = ts.iter().map(|t| self.leaf(t)).collect();
                self.add(Expr::Tuple(items))
            }
            Type::Vec { elem, len } => {
                let value = self.scalar_leaf(*elem);
                self.add(Expr::VecFill { len: *len, value })
            }
            Type::Token => self.add(Expr::TokenStart),
        }
    }

    fn scalar_leaf(&mut self, s: Scalar) -> ExprId {
        let params: Vec<u32> = (0..self.k.params.len() as u32)
            .filter(|&i| self.k.params[i as usize].ty == s)
            .collect();
        let inputs: Vec<u32> = (0..self.k.inputs.len() as u32)
            .filter(|&i| self.k.inputs[i as usize].elem == s)
            .collect();
        let vecs = self.vec_paths(s, self.cfg.max_vec_len);
        match self.rng.below(10) {
            0 if !params.is_empty() => {
                let p = self.rng.pick(&params);
                self.add(Expr::Param(p))
            }
            1 if !inputs.is_empty() => {
                let buffer = self.rng.pick(&inputs);
                let index = self.add(Expr::GlobalId(Axis::X));
                self.add(Expr::Load { buffer, index })
            }
            2 if !vecs.is_empty() => {
                let p = vecs[self.rng.below(vecs.len())].clone();
                let vec = self.read_path(p);
                let index = self.u32_below(self.cfg.max_vec_len as usize + 1);
                self.add(Expr::VecIndex { vec, index })
            }
            3 | 4 if s == Scalar::U32 => {
                let axis = self.rng.pick(&[Axis::X, Axis::Y]);
                if self.rng.percent(50) {
                    self.add(Expr::GlobalId(axis))
                } else {
                    self.add(Expr::GridSize(axis))
                }
            }
            _ => self.constant(s),
        }
    }

    /// An expression of type `ty` of operand depth at most `depth`.
    fn gen(&mut self, ty: &Type, depth: u32) -> ExprId {
        crate::stack::with_room(|| self.gen_inner(ty, depth))
    }

    fn gen_inner(&mut self, ty: &Type, depth: u32) -> ExprId {
        if depth == 0 || self.k.exprs.len() >= self.limit {
            return self.leaf(ty);
        }
        let d = depth - 1;
        match self.rng.below(100) {
            0..=9 => self.gen_let(ty, d),
            10..=16 => {
                let cond = self.gen(&Type::BOOL, d);
                let then = self.gen(ty, d);
                let els = self.gen(ty, d);
                self.add(Expr::Cond { cond, then, els })
            }
            17..=21 if self.while_depth < 2 => self.gen_while(ty, d),
            22..=27 => {
                // A component of a bigger tuple.
                let mut parts: Vec<Type> = (0..self.rng.below(3))
                    .map(|_| self.random_type(1))
                    .collect();
                let index = self.rng.below(parts.len() + 1);
                parts.insert(index, ty.clone());
                let tuple = self.gen(&Type::Tuple(parts), d);
                self.add(Expr::Proj {
                    tuple,
                    index: index as u32,
                })
            }
            28..=35 => self.leaf(ty),
            _ => match ty {
                Type::Scalar(s) => self.gen_scalar(*s, d),
                Type::Tuple(ts) => {
                    let items = ts.iter().map(|t| self.gen(t, d)).collect();
                    self.add(Expr::Tuple(items))
                }
                Type::Vec { elem, len } => {
                    if self.rng.percent(40) {
                        let value = self.gen(&Type::Scalar(*elem), d);
                        self.add(Expr::VecFill { len: *len, value })
                    } else {
                        let vec = self.gen(ty, d);
                        let index = self.gen_index(*len, d);
                        let value = self.gen(&Type::Scalar(*elem), d);
                        self.add(Expr::VecWrite { vec, index, value })
                    }
                }
                Type::Token => match self.k.scratch {
                    Some(s) if self.rng.percent(70) => {
                        let token = self.gen(&Type::Token, d);
                        let offset = self.gen(&Type::U32, d);
                        let value = self.gen(&Type::Scalar(s.elem), d);
                        self.add(Expr::ScratchStore {
                            token,
                            offset,
                            value,
                        })
                    }
                    _ => self.add(Expr::TokenStart),
                },
            },
        }
    }

    /// A `u32` index into a vector of `len`, mostly in range.
    fn gen_index(&mut self, len: u32, depth: u32) -> ExprId {
        if self.rng.percent(60) {
            self.u32_below(len as usize + 1)
        } else {
            self.gen(&Type::U32, depth)
        }
    }

    fn gen_let(&mut self, ty: &Type, d: u32) -> ExprId {
        let vty = self.random_type(0);
        let value = self.gen(&vty, d);
        let var = self.fresh_var();
        self.env.push((var, vty));
        let body = self.gen(ty, d);
        self.env.pop();
        self.add(Expr::Let { var, value, body })
    }

    /// `while s = (0u, init, extras...) { lt(s.0, K) [and ...] } do { (add(s.0, 1u), ...) }` projected on
    /// the component of type `ty`. Extras are often vectors or tuples holding one.
    fn gen_while(&mut self, ty: &Type, d: u32) -> ExprId {
        self.while_depth += 1;
        let mut parts = vec![Type::U32, ty.clone()];
        for _ in 0..self.rng.below(3) {
            let extra = match self.rng.below(3) {
                0 => Type::Vec {
                    elem: self.rng.pick(&Scalar::ALL),
                    len: self.vec_len(),
                },
                1 => Type::Tuple(vec![
                    Type::Vec {
                        elem: self.rng.pick(&Scalar::ALL),
                        len: self.vec_len(),
                    },
                    self.random_type(1),
                ]),
                _ => self.random_type(0),
            };
            parts.push(extra);
        }
        let mut init = vec![self.u32_below(3)];
        for t in &parts[1..] {
            init.push(self.gen(t, d));
        }
        let init = self.add(Expr::Tuple(init));

        let state_ty = Type::Tuple(parts.clone());
        let state = self.fresh_var();
        self.env.push((state, state_ty));
        let counter = |g: &mut Self| {
            let s = g.add(Expr::Var(state));
            g.add(Expr::Proj { tuple: s, index: 0 })
        };
        let c = counter(self);
        let max_iterations = 1 + self.rng.below(8) as u32;
        let limit = self.u32_const(max_iterations);
        let mut cond = self.add(Expr::Prim {
            op: PrimOp::Lt,
            args: vec![c, limit],
        });
        if self.rng.percent(50) {
            let more = self.gen(&Type::BOOL, d);
            cond = self.add(Expr::Prim {
                op: PrimOp::And,
                args: vec![cond, more],
            });
        }
        let c = counter(self);
        let one = self.u32_const(1);
        let mut next = vec![self.add(Expr::Prim {
            op: PrimOp::Add,
            args: vec![c, one],
        })];
        for t in &parts[1..] {
            next.push(self.gen(t, d));
        }
        let body = self.add(Expr::Tuple(next));
        self.env.pop();
        self.while_depth -= 1;

        let w = self.add(Expr::While {
            state,
            init,
            cond,
            body,
        });
        self.add(Expr::Proj { tuple: w, index: 1 })
    }

    fn prim(&mut self, op: PrimOp, arg_tys: &[Type], d: u32) -> ExprId {
        let args = arg_tys.iter().map(|t| self.gen(t, d)).collect();
        self.add(Expr::Prim { op, args })
    }

    fn gen_scalar(&mut self, s: Scalar, d: u32) -> ExprId {
        use PrimOp::*;
        let t = Type::Scalar(s);
        let mut ops: Vec<PrimOp> = vec![Select];
        if s.is_numeric() {
            ops.extend([Add, Sub, Mul, Div, Neg, Abs, Min, Max]);
        }
        if s == Scalar::F32 {
            ops.extend([Floor, Sqrt, Fma]);
        }
        if s.is_int() {
            ops.extend([Rem, Shl, Shr]);
        }
        if s != Scalar::F32 {
            ops.extend([And, Or, Xor, Not]);
        }
        if s == Scalar::Bool {
            ops.extend([Eq, Ne, Lt, Le, Gt, Ge]);
        }
        let inputs: Vec<u32> = (0..self.k.inputs.len() as u32)
            .filter(|&i| self.k.inputs[i as usize].elem == s)
            .collect();
        let scratch = self.k.scratch.filter(|sc| sc.elem == s);
        match self.rng.below(100) {
            0..=9 => {
                let from = Type::Scalar(self.rng.pick(&Scalar::ALL));
                let arg = self.gen(&from, d);
                self.add(Expr::Cast { to: s, arg })
            }
            10..=15 if s.is_numeric() => {
                let from = Type::Scalar(self.rng.pick(&BUFFER_ELEMS));
                let arg = self.gen(&from, d);
                self.add(Expr::Bitcast { to: s, arg })
            }
            16..=23 => {
                let len = self.vec_len();
                let vec = self.gen(&Type::Vec { elem: s, len }, d);
                let index = self.gen_index(len, d);
                self.add(Expr::VecIndex { vec, index })
            }
            24..=29 if !inputs.is_empty() => {
                let buffer = self.rng.pick(&inputs);
                let index = self.gen(&Type::U32, d);
                self.add(Expr::Load { buffer, index })
            }
            30..=35 if scratch.is_some() => {
                let token = self.gen(&Type::Token, d);
                let offset = self.gen(&Type::U32, d);
                self.add(Expr::ScratchLoad {
                    elem: s,
                    token,
                    offset,
                })
            }
            _ => {
                let op = self.rng.pick(&ops);
                match op {
                    Eq | Ne | Lt | Le | Gt | Ge => {
                        let operand = Type::Scalar(self.rng.pick(&Scalar::ALL));
                        self.prim(op, &[operand.clone(), operand], d)
                    }
                    Select => self.prim(op, &[Type::BOOL, t.clone(), t], d),
                    Shl | Shr => self.prim(op, &[t, Type::U32], d),
                    _ => self.prim(op, &vec![t; op.arity()], d),
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::SplitMix64;

    /// The reference outputs of SplitMix64 from seed 0: seeds keep giving the same modules, inputs and scenes.
    #[test]
    fn splitmix64_matches_the_reference_sequence() {
        let mut rng = SplitMix64::new(0);
        let got: Vec<u64> = (0..3).map(|_| rng.next_u64()).collect();
        assert_eq!(
            got,
            [
                0xe220_a839_7b1d_cdaf,
                0x6e78_9e6a_a1b9_65f4,
                0x06c4_5d18_8009_454f
            ]
        );
    }
}
