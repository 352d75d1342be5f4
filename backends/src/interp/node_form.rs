//! Compiles a kernel into the evaluator's node form and finds the last use of each variable.
//!
//! The node form differs from the IR in three ways that matter for speed:
//! - parameters and the grid size are folded into constants (they are fixed for one run);
//! - a variable use with its projections (`s.0.1`) is one node that copies only the component it needs;
//! - each such use is a separate node per parent, so it can carry a `mov` flag: when set, the use is the
//!   last one of its binding (or of the top-level tuple component it reads) on every path, and the
//!   evaluator moves the value out of the environment instead of cloning it. A linear `vec_write` then sees a uniquely owned vector and updates it in place.
//!
//! Other shared nodes stay shared; variable uses inside them are never moves.

use super::Fault;
use lalo_ir::{Axis, Expr, ExprId, Kernel, Literal, PrimOp, Scalar, VarId};

/// Index of a node in [`Program::nodes`].
pub(crate) type NodeId = u32;

/// One operation of the node form; operands are [`NodeId`]s.
#[derive(Debug)]
pub(crate) enum Op {
    Const(Literal),
    /// A variable use followed by tuple projections, innermost first.
    Var {
        var: u32,
        path: Box<[u32]>,
        mov: bool,
    },
    Let {
        var: u32,
        value: NodeId,
        body: NodeId,
    },
    Tuple(Box<[NodeId]>),
    Proj {
        tuple: NodeId,
        index: u32,
    },
    Prim1(PrimOp, NodeId),
    Prim2(PrimOp, NodeId, NodeId),
    Prim3(PrimOp, NodeId, NodeId, NodeId),
    Cast(Scalar, NodeId),
    Bitcast(Scalar, NodeId),
    Cond {
        cond: NodeId,
        then: NodeId,
        els: NodeId,
    },
    While {
        state: u32,
        init: NodeId,
        cond: NodeId,
        body: NodeId,
    },
    Load {
        buffer: u32,
        index: NodeId,
    },
    GlobalId(Axis),
    VecFill {
        len: u32,
        value: NodeId,
    },
    VecIndex {
        vec: NodeId,
        index: NodeId,
    },
    VecWrite {
        vec: NodeId,
        index: NodeId,
        value: NodeId,
    },
    TokenStart,
    ScratchLoad {
        elem: Scalar,
        token: NodeId,
        offset: NodeId,
    },
    ScratchStore {
        token: NodeId,
        offset: NodeId,
        value: NodeId,
    },
}

impl Op {
    /// Calls `f` on each operand, in evaluation order.
    fn for_each_child(&self, mut f: impl FnMut(NodeId)) {
        match self {
            Op::Const(_) | Op::Var { .. } | Op::GlobalId(_) | Op::TokenStart => {}
            Op::Let { value, body, .. } => {
                f(*value);
                f(*body);
            }
            Op::Tuple(xs) => xs.iter().copied().for_each(f),
            Op::Proj { tuple: a, .. }
            | Op::Prim1(_, a)
            | Op::Cast(_, a)
            | Op::Bitcast(_, a)
            | Op::Load { index: a, .. }
            | Op::VecFill { value: a, .. } => f(*a),
            Op::Prim2(_, a, b)
            | Op::VecIndex { vec: a, index: b }
            | Op::ScratchLoad {
                token: a,
                offset: b,
                ..
            } => {
                f(*a);
                f(*b);
            }
            Op::Prim3(_, a, b, c)
            | Op::Cond {
                cond: a,
                then: b,
                els: c,
            }
            | Op::While {
                init: a,
                cond: b,
                body: c,
                ..
            }
            | Op::VecWrite {
                vec: a,
                index: b,
                value: c,
            }
            | Op::ScratchStore {
                token: a,
                offset: b,
                value: c,
            } => {
                f(*a);
                f(*b);
                f(*c);
            }
        }
    }
}

/// A node and the IR expression it came from (for spans in messages).
#[derive(Debug)]
pub(crate) struct Node {
    pub op: Op,
    pub src: ExprId,
}

/// A kernel body in node form. Operands always precede their users in `nodes`.
#[derive(Debug)]
pub(crate) struct Program {
    pub nodes: Vec<Node>,
    pub root: NodeId,
    pub num_vars: usize,
    /// For a shared node whose value is worth keeping: its free variables. The evaluator computes
    /// such a node once and reuses the value until one of these variables is rebound.
    pub cache_vars: Vec<Option<Box<[u32]>>>,
}

/// Compiles `k`'s body with the parameter values, grid size and input lengths of one run.
pub(crate) fn compile(
    k: &Kernel,
    params: &[Literal],
    grid: (u32, u32),
    lens: &[u32],
) -> Result<Program, Fault> {
    let mut c = Compiler {
        k,
        params,
        grid,
        lens,
        memo: vec![UNSEEN; k.exprs.len()],
        nodes: Vec::with_capacity(k.exprs.len()),
    };
    let root = c.compile(k.body)?;
    let mut prog = Program {
        nodes: c.nodes,
        root,
        num_vars: k.vars.len(),
        cache_vars: Vec::new(),
    };
    LastUse::run(&mut prog);
    Ok(prog)
}

/// A variable and the projections applied to it, innermost first.
type VarPath = (u32, Box<[u32]>);

const UNSEEN: u32 = u32::MAX;
const IN_PROGRESS: u32 = u32::MAX - 1;

struct Compiler<'a> {
    k: &'a Kernel,
    params: &'a [Literal],
    grid: (u32, u32),
    /// Each input buffer's length.
    lens: &'a [u32],
    /// Node of each already compiled expression (not for variable uses), or a marker.
    memo: Vec<u32>,
    nodes: Vec<Node>,
}

impl Compiler<'_> {
    /// The environment slot of `var`, bound at node `e`, checked against the variable table.
    fn var_slot(&self, e: ExprId, var: VarId) -> Result<u32, Fault> {
        if var.index() >= self.k.vars.len() {
            return Err(Fault::internal(
                e,
                format!("variable {var:?} is not in the kernel's variable table"),
            ));
        }
        Ok(var.index() as u32)
    }

    fn compile(&mut self, e: ExprId) -> Result<NodeId, Fault> {
        lalo_ir::stack::with_room(|| self.compile_inner(e))
    }

    fn push(&mut self, op: Op, src: ExprId) -> NodeId {
        self.nodes.push(Node { op, src });
        (self.nodes.len() - 1) as NodeId
    }

    fn expr(&self, e: ExprId, parent: ExprId) -> Result<&Expr, Fault> {
        self.k.exprs.get(e).ok_or_else(|| {
            Fault::internal(
                parent,
                format!("operand {e:?} is not in the kernel's expression arena"),
            )
        })
    }

    /// `Some((var, path))` if `e` is a variable under zero or more projections.
    fn var_path(&self, e: ExprId) -> Result<Option<VarPath>, Fault> {
        let mut path = Vec::new();
        let mut cur = e;
        loop {
            match self.expr(cur, e)? {
                Expr::Var(v) => {
                    if v.index() >= self.k.vars.len() {
                        return Err(Fault::internal(
                            e,
                            format!("variable {v:?} is not in the kernel's variable table"),
                        ));
                    }
                    path.reverse();
                    return Ok(Some((v.index() as u32, path.into())));
                }
                Expr::Proj { tuple, index } => {
                    if path.len() > self.k.exprs.len() {
                        return Err(Fault::internal(e, "a cycle of projections".into()));
                    }
                    path.push(*index);
                    cur = *tuple;
                }
                _ => return Ok(None),
            }
        }
    }

    fn compile_inner(&mut self, e: ExprId) -> Result<NodeId, Fault> {
        if let Some((var, path)) = self.var_path(e)? {
            return Ok(self.push(
                Op::Var {
                    var,
                    path,
                    mov: false,
                },
                e,
            ));
        }
        match self.memo[e.index()] {
            UNSEEN => {}
            IN_PROGRESS => {
                return Err(Fault::internal(
                    e,
                    "the expression graph has a cycle".into(),
                ))
            }
            done => return Ok(done),
        }
        self.memo[e.index()] = IN_PROGRESS;
        let k = self.k;
        let op = match k.exprs.get(e).expect("checked by var_path") {
            Expr::Const(l) => Op::Const(*l),
            Expr::Var(_) => unreachable!("handled by var_path"),
            Expr::Let { var, value, body } => Op::Let {
                var: self.var_slot(e, *var)?,
                value: self.compile(*value)?,
                body: self.compile(*body)?,
            },
            Expr::Tuple(xs) => Op::Tuple(
                xs.iter()
                    .map(|x| self.compile(*x))
                    .collect::<Result<_, _>>()?,
            ),
            Expr::Proj { tuple, index } => Op::Proj {
                tuple: self.compile(*tuple)?,
                index: *index,
            },
            Expr::Prim { op, args } => {
                if args.len() != op.arity() {
                    return Err(Fault::internal(
                        e,
                        format!(
                            "`{}` takes {} operand(s), but has {}",
                            op.name(),
                            op.arity(),
                            args.len()
                        ),
                    ));
                }
                let a: Vec<NodeId> = args
                    .iter()
                    .map(|x| self.compile(*x))
                    .collect::<Result<_, _>>()?;
                match a[..] {
                    [x] => Op::Prim1(*op, x),
                    [x, y] => Op::Prim2(*op, x, y),
                    [x, y, z] => Op::Prim3(*op, x, y, z),
                    _ => unreachable!("every operation takes 1 to 3 operands"),
                }
            }
            Expr::Cast { to, arg } => Op::Cast(*to, self.compile(*arg)?),
            Expr::Bitcast { to, arg } => Op::Bitcast(*to, self.compile(*arg)?),
            Expr::Cond { cond, then, els } => Op::Cond {
                cond: self.compile(*cond)?,
                then: self.compile(*then)?,
                els: self.compile(*els)?,
            },
            Expr::While {
                state,
                init,
                cond,
                body,
            } => Op::While {
                state: self.var_slot(e, *state)?,
                init: self.compile(*init)?,
                cond: self.compile(*cond)?,
                body: self.compile(*body)?,
            },
            Expr::Load { buffer, index } => {
                if *buffer as usize >= k.inputs.len() {
                    return Err(Fault::internal(
                        e,
                        format!(
                            "read of input buffer {buffer}, but the kernel declares {}",
                            k.inputs.len()
                        ),
                    ));
                }
                Op::Load {
                    buffer: *buffer,
                    index: self.compile(*index)?,
                }
            }
            Expr::Param(i) => match self.params.get(*i as usize) {
                Some(l) => Op::Const(*l),
                None => {
                    return Err(Fault::internal(
                        e,
                        format!(
                            "use of parameter {i}, but the kernel declares {}",
                            self.params.len()
                        ),
                    ))
                }
            },
            Expr::GlobalId(axis) => Op::GlobalId(*axis),
            Expr::GridSize(Axis::X) => Op::Const(Literal::U32(self.grid.0)),
            Expr::GridSize(Axis::Y) => Op::Const(Literal::U32(self.grid.1)),
            Expr::Len(buffer) => match self.lens.get(*buffer as usize) {
                Some(&n) => Op::Const(Literal::U32(n)),
                None => {
                    return Err(Fault::internal(
                        e,
                        format!(
                            "`len` of input buffer {buffer}, but the run has {}",
                            self.lens.len()
                        ),
                    ))
                }
            },
            Expr::VecFill { len, value } => Op::VecFill {
                len: *len,
                value: self.compile(*value)?,
            },
            Expr::VecIndex { vec, index } => Op::VecIndex {
                vec: self.compile(*vec)?,
                index: self.compile(*index)?,
            },
            Expr::VecWrite { vec, index, value } => Op::VecWrite {
                vec: self.compile(*vec)?,
                index: self.compile(*index)?,
                value: self.compile(*value)?,
            },
            Expr::TokenStart => Op::TokenStart,
            Expr::ScratchLoad {
                elem,
                token,
                offset,
            } => Op::ScratchLoad {
                elem: *elem,
                token: self.compile(*token)?,
                offset: self.compile(*offset)?,
            },
            Expr::ScratchStore {
                token,
                offset,
                value,
            } => Op::ScratchStore {
                token: self.compile(*token)?,
                offset: self.compile(*offset)?,
                value: self.compile(*value)?,
            },
        };
        let id = self.push(op, e);
        self.memo[e.index()] = id;
        Ok(id)
    }
}

/// The free variables of a node, or `Many` past a small bound.
#[derive(Clone)]
enum VarSet {
    Few(Vec<u32>),
    Many,
}

const MAX_SET: usize = 64;

/// The component of a use that reads the whole variable.
const WHOLE: u32 = u32::MAX;

impl VarSet {
    fn remove(&mut self, v: u32) {
        if let VarSet::Few(a) = self {
            a.retain(|&x| x != v);
        }
    }

    fn union(&mut self, other: &VarSet) {
        match (&mut *self, other) {
            (VarSet::Many, _) => {}
            (_, VarSet::Many) => *self = VarSet::Many,
            (VarSet::Few(a), VarSet::Few(b)) => {
                for v in b {
                    if !a.contains(v) {
                        a.push(*v);
                    }
                }
                if a.len() > MAX_SET {
                    *self = VarSet::Many;
                }
            }
        }
    }
}

/// Marks each variable use that is the last use of its binding on every path through the program.
///
/// A forward walk in evaluation order keeps, per variable, the *frontier*: the uses that are the last
/// so far on some path. A new use removes the frontier uses that overlap it (they were not last after
/// all). Uses are told apart by the top-level tuple component they read, so the last use of `s.0` can
/// move the vector out of a loop state `s` while `s.1` is still to be read. The two arms
/// of an `if` are alternatives: the walk undoes the then-arm's changes to the frontier (from a log)
/// before the else-arm and takes the union afterwards. Uses inside a `while`'s condition, uses of a
/// variable bound outside the innermost loop, and uses inside shared nodes are never moves; a revisit of
/// a shared node clears the frontier of each of its free variables.
struct LastUse<'p> {
    prog: &'p Program,
    shared: Vec<bool>,
    visited: Vec<bool>,
    sets: Vec<Option<VarSet>>,
    mov: Vec<bool>,
    /// Per variable: the candidate last uses, each with the component it reads (`WHOLE` for all).
    frontier: Vec<Vec<(u32, NodeId)>>,
    /// Loop depth of each variable's current binding; `u32::MAX` where no use may move it.
    bind_depth: Vec<u32>,
    loop_depth: u32,
    /// `if` arms being walked; the undo log is kept only inside one.
    arm_depth: u32,
    log: Vec<(u32, Vec<(u32, NodeId)>)>,
    stamp: Vec<u32>,
    epoch: u32,
    /// A shared node with many variables was revisited: give up on moves altogether.
    poisoned: bool,
}

impl<'p> LastUse<'p> {
    fn run(prog: &'p mut Program) {
        let n = prog.nodes.len();
        let mut parents = vec![0u32; n];
        for node in &prog.nodes {
            node.op
                .for_each_child(|c| parents[c as usize] = parents[c as usize].saturating_add(1));
        }
        let shared: Vec<bool> = parents.iter().map(|&p| p > 1).collect();
        // Operands precede users, so one pass in index order builds each node's free variables from
        // its operands'. Only shared nodes keep theirs; a node with one user hands its set over.
        let mut sets: Vec<Option<VarSet>> = Vec::with_capacity(n);
        let take = |sets: &mut Vec<Option<VarSet>>, c: NodeId| {
            let c = c as usize;
            let s = if shared[c] {
                sets[c].clone()
            } else {
                sets[c].take()
            };
            s.unwrap_or(VarSet::Few(Vec::new()))
        };
        for (i, node) in prog.nodes.iter().enumerate() {
            let set = match &node.op {
                Op::Var { var, .. } => VarSet::Few(vec![*var]),
                Op::Let { var, value, body } => {
                    let mut inner = take(&mut sets, *body);
                    inner.remove(*var);
                    let mut set = take(&mut sets, *value);
                    set.union(&inner);
                    set
                }
                Op::While {
                    state,
                    init,
                    cond,
                    body,
                } => {
                    let mut inner = take(&mut sets, *cond);
                    inner.union(&take(&mut sets, *body));
                    inner.remove(*state);
                    let mut set = take(&mut sets, *init);
                    set.union(&inner);
                    set
                }
                op => {
                    let mut set = VarSet::Few(Vec::new());
                    op.for_each_child(|c| set.union(&take(&mut sets, c)));
                    set
                }
            };
            debug_assert_eq!(sets.len(), i);
            sets.push(Some(set));
        }
        prog.cache_vars = (0..n)
            .map(|i| match (&sets[i], &prog.nodes[i].op) {
                (_, Op::Const(_) | Op::GlobalId(_) | Op::TokenStart) => None,
                (Some(VarSet::Few(vars)), _) if shared[i] => Some(vars.clone().into()),
                _ => None,
            })
            .collect();
        let num_vars = prog.num_vars;
        let mut lu = LastUse {
            prog,
            shared,
            visited: vec![false; n],
            sets,
            mov: vec![false; n],
            frontier: vec![Vec::new(); num_vars],
            bind_depth: vec![u32::MAX; num_vars],
            loop_depth: 0,
            arm_depth: 0,
            log: Vec::new(),
            stamp: vec![0; num_vars],
            epoch: 0,
            poisoned: false,
        };
        lu.walk(lu.prog.root, false);
        let (mov, poisoned) = (lu.mov, lu.poisoned);
        if poisoned {
            return;
        }
        for (node, m) in prog.nodes.iter_mut().zip(mov) {
            if let Op::Var { mov, .. } = &mut node.op {
                *mov = m;
            }
        }
    }

    /// Replaces `v`'s frontier, logging the old one inside an `if` arm.
    fn set_frontier(&mut self, v: u32, new: Vec<(u32, NodeId)>) {
        let old = std::mem::replace(&mut self.frontier[v as usize], new);
        if self.arm_depth > 0 {
            self.log.push((v, old));
        }
    }

    /// A use of component `comp` of `v` (`WHOLE`: all of it): the earlier uses that read an overlapping
    /// part were not last; `candidate` may be.
    fn use_var(&mut self, v: u32, comp: u32, candidate: Option<NodeId>) {
        let mut kept = Vec::with_capacity(self.frontier[v as usize].len() + 1);
        for &(c, node) in &self.frontier[v as usize] {
            if c == comp || c == WHOLE || comp == WHOLE {
                self.mov[node as usize] = false;
            } else {
                kept.push((c, node));
            }
        }
        if let Some(node) = candidate {
            self.mov[node as usize] = true;
            kept.push((comp, node));
        }
        self.set_frontier(v, kept);
    }

    fn walk(&mut self, n: NodeId, multi: bool) {
        lalo_ir::stack::with_room(|| self.walk_inner(n, multi))
    }

    fn walk_inner(&mut self, n: NodeId, mut multi: bool) {
        let i = n as usize;
        if self.shared[i] {
            if self.visited[i] {
                match self.sets[i].clone() {
                    Some(VarSet::Few(vars)) => {
                        vars.into_iter().for_each(|v| self.use_var(v, WHOLE, None))
                    }
                    Some(VarSet::Many) | None => self.poisoned = true,
                }
                return;
            }
            self.visited[i] = true;
            multi = true;
        }
        let prog = self.prog;
        match &prog.nodes[i].op {
            Op::Var { var, path, .. } => {
                let movable = !multi && self.bind_depth[*var as usize] == self.loop_depth;
                let comp = path.first().copied().unwrap_or(WHOLE);
                self.use_var(*var, comp, movable.then_some(n));
            }
            Op::Let { var, value, body } => {
                self.walk(*value, multi);
                self.scoped(*var, self.loop_depth, |lu| lu.walk(*body, multi));
            }
            Op::While {
                state,
                init,
                cond,
                body,
            } => {
                self.walk(*init, multi);
                self.loop_depth += 1;
                self.scoped(*state, u32::MAX, |lu| {
                    // The state outlives the condition (it is the loop's value when the condition fails).
                    lu.walk(*cond, multi);
                    lu.bind_depth[*state as usize] = lu.loop_depth;
                    lu.walk(*body, multi);
                });
                self.loop_depth -= 1;
            }
            Op::Cond { cond, then, els } => {
                self.walk(*cond, multi);
                self.arm_depth += 1;
                let mark = self.log.len();
                self.walk(*then, multi);
                self.epoch += 1;
                let mut then_frontiers = Vec::new();
                for &(v, _) in &self.log[mark..] {
                    if self.stamp[v as usize] != self.epoch {
                        self.stamp[v as usize] = self.epoch;
                        then_frontiers.push((v, self.frontier[v as usize].clone()));
                    }
                }
                while self.log.len() > mark {
                    let (v, old) = self.log.pop().expect("log is longer than mark");
                    self.frontier[v as usize] = old;
                }
                self.walk(*els, multi);
                self.arm_depth -= 1;
                for (v, then_uses) in then_frontiers {
                    if !then_uses.is_empty() {
                        let mut both = self.frontier[v as usize].clone();
                        both.extend(then_uses);
                        self.set_frontier(v, both);
                    }
                }
            }
            op => op.for_each_child(|c| self.walk(c, multi)),
        }
    }

    /// Walks `inner` with `v` freshly bound at `depth`, then restores the outer binding's state.
    fn scoped(&mut self, v: u32, depth: u32, inner: impl FnOnce(&mut Self)) {
        let vi = v as usize;
        let saved_depth = std::mem::replace(&mut self.bind_depth[vi], depth);
        let outer = self.frontier[vi].clone();
        self.set_frontier(v, Vec::new());
        inner(self);
        // The inner binding's frontier uses stay moves: nothing of that binding follows them.
        self.set_frontier(v, outer);
        self.bind_depth[vi] = saved_depth;
    }
}
