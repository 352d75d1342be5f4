//! The evaluator: one invocation at a time over the node form.

use super::node_form::{NodeId, Op, Program};
use super::value::{self, Value};
use super::{Fault, FaultKind};
use crate::inputs::BufferData;
use lalo_ir::{Axis, BoundsPolicy, Scalar, MAX_VEC_LEN};
use std::rc::Rc;

/// The result of evaluating in one invocation: a value, or the fault that ended the invocation.
type EvalResult<T> = Result<T, Box<Fault>>;

/// Evaluation state for a sequence of invocations on one thread.
pub(crate) struct Machine<'p> {
    prog: &'p Program,
    var_names: &'p [String],
    buffers: &'p [BufferData],
    policy: BoundsPolicy,
    fuel: u64,
    fuel_used: u64,
    gid: (u32, u32),
    /// The value of each variable's current binding, indexed by `VarId`.
    env: Vec<Option<Value>>,
    /// Outer bindings hidden by the `let`s being evaluated, restored on scope exit.
    shadowed: Vec<(u32, Option<Value>)>,
    scratch: Vec<u32>,
    depth: u32,
    /// Counts bindings; `bound_at[v]` is the count when `v`'s current binding was made.
    epoch: u64,
    bound_at: Vec<u64>,
    /// The epoch at which the current invocation started.
    invocation_epoch: u64,
    /// Values of cacheable shared nodes, with the epoch at which each was computed.
    cache: Vec<Option<(Value, u64)>>,
}

impl<'p> Machine<'p> {
    pub(crate) fn new(
        prog: &'p Program,
        var_names: &'p [String],
        buffers: &'p [BufferData],
        policy: BoundsPolicy,
        fuel: u64,
        scratch_words: usize,
    ) -> Machine<'p> {
        Machine {
            prog,
            var_names,
            buffers,
            policy,
            fuel,
            fuel_used: 0,
            gid: (0, 0),
            env: vec![None; prog.num_vars],
            shadowed: Vec::new(),
            scratch: vec![0; scratch_words],
            depth: 0,
            epoch: 0,
            bound_at: vec![0; prog.num_vars],
            invocation_epoch: 0,
            cache: vec![None; prog.nodes.len()],
        }
    }

    /// Evaluates the body for the invocation at `gid`.
    pub(crate) fn invoke(&mut self, gid: (u32, u32)) -> EvalResult<Value> {
        self.gid = gid;
        self.fuel_used = 0;
        self.epoch += 1;
        self.invocation_epoch = self.epoch;
        self.eval(self.prog.root)
    }

    /// Sets `var`'s binding, returning the previous one.
    fn bind(&mut self, var: u32, v: Option<Value>) -> Option<Value> {
        self.epoch += 1;
        self.bound_at[var as usize] = self.epoch;
        std::mem::replace(&mut self.env[var as usize], v)
    }

    fn fault(&self, n: NodeId, kind: FaultKind) -> Box<Fault> {
        Box::new(Fault {
            src: self.prog.nodes[n as usize].src,
            kind,
        })
    }

    fn internal(&self, n: NodeId, message: String) -> Box<Fault> {
        self.fault(n, FaultKind::Internal(message))
    }

    fn eval(&mut self, n: NodeId) -> EvalResult<Value> {
        let prog = self.prog;
        let Some(vars) = &prog.cache_vars[n as usize] else {
            return self.eval_deep(n);
        };
        if let Some((v, at)) = &self.cache[n as usize] {
            let at = *at;
            if at >= self.invocation_epoch && vars.iter().all(|&x| self.bound_at[x as usize] <= at)
            {
                return Ok(v.clone());
            }
        }
        let v = self.eval_deep(n)?;
        self.cache[n as usize] = Some((v.clone(), self.epoch));
        Ok(v)
    }

    fn eval_deep(&mut self, n: NodeId) -> EvalResult<Value> {
        // Checking the stack every few levels is enough: a frame is far smaller than the red zone / 8.
        self.depth += 1;
        let r = if self.depth & 7 == 0 {
            lalo_ir::stack::with_room(|| self.eval_scoped(n))
        } else {
            self.eval_scoped(n)
        };
        self.depth -= 1;
        r
    }

    /// Evaluates a chain of `let`s iteratively, so that long chains do not deepen the recursion.
    fn eval_scoped(&mut self, mut n: NodeId) -> EvalResult<Value> {
        let prog = self.prog;
        let mark = self.shadowed.len();
        while let Op::Let { var, value, body } = &prog.nodes[n as usize].op {
            let v = self.eval(*value)?;
            let outer = self.bind(*var, Some(v));
            self.shadowed.push((*var, outer));
            n = *body;
        }
        let r = self.eval_node(n);
        while self.shadowed.len() > mark {
            let (var, outer) = self.shadowed.pop().expect("longer than mark");
            self.bind(var, outer);
        }
        r
    }

    fn eval_u32(&mut self, n: NodeId, what: &str) -> EvalResult<u32> {
        match self.eval(n)? {
            Value::U32(x) => Ok(x),
            v => Err(self.internal(n, format!("{what} must be a u32, not a {}", v.type_name()))),
        }
    }

    fn eval_token(&mut self, n: NodeId) -> EvalResult<()> {
        match self.eval(n)? {
            Value::Token => Ok(()),
            v => Err(self.internal(n, format!("expected a token, not a {}", v.type_name()))),
        }
    }

    fn unbound(&self, n: NodeId, var: u32) -> Box<Fault> {
        let name = self.var_names.get(var as usize).map_or("?", |s| s.as_str());
        self.internal(n, format!("variable `{name}` is used outside its scope"))
    }

    fn eval_node(&mut self, n: NodeId) -> EvalResult<Value> {
        let prog = self.prog;
        let at = |this: &Self, r: Result<Value, String>| r.map_err(|m| this.internal(n, m));
        match &prog.nodes[n as usize].op {
            Op::Const(l) => Ok(Value::from_literal(*l)),
            Op::Var { var, path, mov } => {
                let slot = &mut self.env[*var as usize];
                let r = if *mov {
                    match (slot, path.split_first()) {
                        (None, _) => return Err(self.unbound(n, *var)),
                        (slot, None) => Ok(slot.take().expect("checked above")),
                        // Move one component out, leaving the rest of the tuple bound.
                        (Some(Value::Tuple(xs)), Some((&i, rest))) if (i as usize) < xs.len() => {
                            let c = match Rc::get_mut(xs) {
                                Some(items) => std::mem::take(&mut items[i as usize]),
                                None => xs[i as usize].clone(),
                            };
                            project_owned(c, rest)
                        }
                        (Some(v), Some(_)) => project_ref(v, path).cloned(),
                    }
                } else {
                    match slot {
                        Some(v) => project_ref(v, path).cloned(),
                        None => return Err(self.unbound(n, *var)),
                    }
                };
                at(self, r)
            }
            Op::Let { .. } => self.eval_scoped(n),
            Op::Tuple(items) => {
                let mut out = Vec::with_capacity(items.len());
                for &c in items.iter() {
                    out.push(self.eval(c)?);
                }
                Ok(Value::Tuple(out.into()))
            }
            Op::Proj { tuple, index } => {
                let t = self.eval(*tuple)?;
                at(self, project_owned(t, &[*index]))
            }
            Op::Prim1(op, a) => {
                let a = self.eval(*a)?;
                at(self, value::unary(*op, a))
            }
            Op::Prim2(op, a, b) => {
                let a = self.eval(*a)?;
                let b = self.eval(*b)?;
                at(self, value::binary(*op, a, b))
            }
            Op::Prim3(op, a, b, c) => {
                let a = self.eval(*a)?;
                let b = self.eval(*b)?;
                let c = self.eval(*c)?;
                at(self, value::ternary(*op, a, b, c))
            }
            Op::Cast(to, a) => {
                let a = self.eval(*a)?;
                at(self, value::cast(*to, a))
            }
            Op::Bitcast(to, a) => {
                let a = self.eval(*a)?;
                at(self, value::bitcast(*to, a))
            }
            Op::Cond { cond, then, els } => match self.eval(*cond)? {
                Value::Bool(true) => self.eval(*then),
                Value::Bool(false) => self.eval(*els),
                v => Err(self.internal(
                    n,
                    format!(
                        "the condition of `if` must be a bool, not a {}",
                        v.type_name()
                    ),
                )),
            },
            Op::While {
                state,
                init,
                cond,
                body,
            } => {
                let mut current = self.eval(*init)?;
                let outer = self.env[*state as usize].take();
                loop {
                    self.bind(*state, Some(current));
                    match self.eval(*cond)? {
                        Value::Bool(true) => {}
                        Value::Bool(false) => break,
                        v => {
                            return Err(self.internal(
                                n,
                                format!(
                                    "the condition of `while` must be a bool, not a {}",
                                    v.type_name()
                                ),
                            ))
                        }
                    }
                    if self.fuel_used >= self.fuel {
                        return Err(self.fault(n, FaultKind::Fuel { state: *state }));
                    }
                    self.fuel_used += 1;
                    current = self.eval(*body)?;
                }
                let last = self.bind(*state, outer);
                last.ok_or_else(|| self.unbound(n, *state))
            }
            Op::Load { buffer, index } => {
                let i = self.eval_u32(*index, "a buffer index")?;
                let buf = &self.buffers[*buffer as usize];
                let w = buf.words.get(i as usize).copied().unwrap_or(0);
                Ok(Value::from_word(buf.elem, w))
            }
            Op::GlobalId(Axis::X) => Ok(Value::U32(self.gid.0)),
            Op::GlobalId(Axis::Y) => Ok(Value::U32(self.gid.1)),
            Op::VecFill { len, value } => {
                if *len == 0 || *len > MAX_VEC_LEN {
                    return Err(self.internal(
                        n,
                        format!("vec_fill<{len}>: a vec holds 1 to {MAX_VEC_LEN} elements"),
                    ));
                }
                let v = self.eval(*value)?;
                let Some((elem, w)) = v.to_word() else {
                    return Err(self.internal(
                        n,
                        format!("vec_fill needs a scalar, not a {}", v.type_name()),
                    ));
                };
                Ok(Value::Vec(
                    elem,
                    std::iter::repeat_n(w, *len as usize).collect(),
                ))
            }
            Op::VecIndex { vec, index } => {
                let v = self.eval(*vec)?;
                let i = self.eval_u32(*index, "a vector index")?;
                let Value::Vec(elem, data) = v else {
                    return Err(
                        self.internal(n, format!("vec_index needs a vec, not a {}", v.type_name()))
                    );
                };
                let len = data.len();
                let w = match data.get(i as usize) {
                    Some(&w) => w,
                    None => match self.policy {
                        BoundsPolicy::Restrict => data[len - 1],
                        BoundsPolicy::ReadZeroSkipWrite => 0,
                        BoundsPolicy::Unchecked => {
                            return Err(self.out_of_range(n, "vec_index", i, len))
                        }
                    },
                };
                Ok(Value::from_word(elem, w))
            }
            Op::VecWrite { vec, index, value } => {
                let v = self.eval(*vec)?;
                let i = self.eval_u32(*index, "a vector index")?;
                let x = self.eval(*value)?;
                let Value::Vec(elem, mut data) = v else {
                    return Err(
                        self.internal(n, format!("vec_write needs a vec, not a {}", v.type_name()))
                    );
                };
                let w = match x.to_word() {
                    Some((t, w)) if t == elem => w,
                    _ => {
                        return Err(self.internal(
                            n,
                            format!(
                                "vec_write of a {} into a vec<{elem}, {}>",
                                x.type_name(),
                                data.len()
                            ),
                        ))
                    }
                };
                let len = data.len();
                let slot = if (i as usize) < len {
                    Some(i as usize)
                } else {
                    match self.policy {
                        BoundsPolicy::Restrict => Some(len - 1),
                        BoundsPolicy::ReadZeroSkipWrite => None,
                        BoundsPolicy::Unchecked => {
                            return Err(self.out_of_range(n, "vec_write", i, len))
                        }
                    }
                };
                if let Some(slot) = slot {
                    // In place when this is the vector's only owner, which the last-use moves arrange.
                    Rc::make_mut(&mut data)[slot] = w;
                }
                Ok(Value::Vec(elem, data))
            }
            Op::TokenStart => Ok(Value::Token),
            Op::ScratchLoad {
                elem,
                token,
                offset,
            } => {
                self.eval_token(*token)?;
                let off = self.eval_u32(*offset, "a scratch offset")?;
                match self.scratch.get(off as usize) {
                    Some(&w) => Ok(Value::from_word(*elem, w)),
                    None => Err(self.scratch_range(n, "scratch_load", off)),
                }
            }
            Op::ScratchStore {
                token,
                offset,
                value,
            } => {
                self.eval_token(*token)?;
                let off = self.eval_u32(*offset, "a scratch offset")?;
                let x = self.eval(*value)?;
                let Some((_, w)) = x.to_word() else {
                    return Err(self.internal(
                        n,
                        format!("scratch_store of a {}, not a scalar", x.type_name()),
                    ));
                };
                match self.scratch.get_mut(off as usize) {
                    Some(slot) => {
                        *slot = w;
                        Ok(Value::Token)
                    }
                    None => Err(self.scratch_range(n, "scratch_store", off)),
                }
            }
        }
    }

    fn out_of_range(&self, n: NodeId, op: &'static str, index: u32, len: usize) -> Box<Fault> {
        self.fault(
            n,
            FaultKind::VecOutOfRange {
                op,
                index,
                len: len as u32,
            },
        )
    }

    fn scratch_range(&self, n: NodeId, op: &'static str, offset: u32) -> Box<Fault> {
        self.fault(
            n,
            FaultKind::ScratchOutOfRange {
                op,
                offset,
                len: self.scratch.len() as u64,
            },
        )
    }
}

/// Follows `path` through nested tuples by reference.
fn project_ref<'v>(mut v: &'v Value, path: &[u32]) -> Result<&'v Value, String> {
    for &i in path {
        v = match v {
            Value::Tuple(xs) => xs.get(i as usize).ok_or_else(|| bad_proj(v, i))?,
            _ => return Err(bad_proj(v, i)),
        };
    }
    Ok(v)
}

/// Follows `path` through nested tuples, moving the component out where a tuple has one owner.
fn project_owned(mut v: Value, path: &[u32]) -> Result<Value, String> {
    for &i in path {
        let Value::Tuple(mut xs) = v else {
            return Err(bad_proj(&v, i));
        };
        let i = i as usize;
        if i >= xs.len() {
            return Err(bad_proj(&Value::Tuple(xs), i as u32));
        }
        v = match Rc::get_mut(&mut xs) {
            Some(items) => std::mem::take(&mut items[i]),
            None => xs[i].clone(),
        };
    }
    Ok(v)
}

fn bad_proj(v: &Value, i: u32) -> String {
    format!("projection .{i} of a {}", v.type_name())
}

/// Checks an output value against its declared type and returns its word.
pub(crate) fn output_word(v: &Value, elem: Scalar) -> Option<u32> {
    match v.to_word() {
        Some((t, w)) if t == elem => Some(w),
        _ => None,
    }
}
