//! Interned types of the nodes the simplifier builds.
//!
//! The simplifier needs a node's type to decide what it may share (never a vector or a token) and to fold
//! casts, for every node it creates. Interning makes that constant time per node: a projection's type is a
//! component id, not a clone of a possibly large tuple type.

use lalo_ir::Scalar;
use std::collections::HashMap;

/// A handle to an interned type.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub(crate) struct TyId(u32);

#[derive(Clone, Debug, PartialEq, Eq, Hash)]
enum TyNode {
    Scalar(Scalar),
    Tuple(Vec<TyId>),
    Vec {
        elem: Scalar,
        len: u32,
    },
    Token,
    /// The type of a node the simplifier could not type (ill-typed input); treated like a vector: never
    /// shared, never folded.
    Unknown,
}

/// The type table of one simplifier round.
pub(crate) struct Types {
    nodes: Vec<TyNode>,
    /// Whether the type contains a vector, a token or an unknown part: values that must not be shared.
    linear: Vec<bool>,
    ids: HashMap<TyNode, TyId>,
}

impl Types {
    pub(crate) fn new() -> Types {
        Types {
            nodes: Vec::new(),
            linear: Vec::new(),
            ids: HashMap::new(),
        }
    }

    fn intern(&mut self, n: TyNode) -> TyId {
        if let Some(&id) = self.ids.get(&n) {
            return id;
        }
        let linear = match &n {
            TyNode::Scalar(_) => false,
            TyNode::Tuple(ts) => ts.iter().any(|t| self.linear[t.0 as usize]),
            TyNode::Vec { .. } | TyNode::Token | TyNode::Unknown => true,
        };
        let id = TyId(self.nodes.len() as u32);
        self.nodes.push(n.clone());
        self.linear.push(linear);
        self.ids.insert(n, id);
        id
    }

    pub(crate) fn scalar(&mut self, s: Scalar) -> TyId {
        self.intern(TyNode::Scalar(s))
    }

    pub(crate) fn tuple(&mut self, ts: Vec<TyId>) -> TyId {
        if ts.contains(&self.unknown()) {
            return self.unknown();
        }
        self.intern(TyNode::Tuple(ts))
    }

    pub(crate) fn vec(&mut self, elem: TyId, len: u32) -> TyId {
        match self.as_scalar(elem) {
            Some(elem) => self.intern(TyNode::Vec { elem, len }),
            None => self.unknown(),
        }
    }

    pub(crate) fn token(&mut self) -> TyId {
        self.intern(TyNode::Token)
    }

    pub(crate) fn unknown(&mut self) -> TyId {
        self.intern(TyNode::Unknown)
    }

    pub(crate) fn as_scalar(&self, t: TyId) -> Option<Scalar> {
        match self.nodes[t.0 as usize] {
            TyNode::Scalar(s) => Some(s),
            _ => None,
        }
    }

    /// Component `i` of a tuple type (unknown if `t` is not a tuple of more than `i` components).
    pub(crate) fn component(&mut self, t: TyId, i: u32) -> TyId {
        match &self.nodes[t.0 as usize] {
            TyNode::Tuple(ts) => match ts.get(i as usize) {
                Some(&c) => c,
                None => self.unknown(),
            },
            _ => self.unknown(),
        }
    }

    /// The element type of a vector type (unknown if `t` is not one).
    pub(crate) fn elem(&mut self, t: TyId) -> TyId {
        match self.nodes[t.0 as usize] {
            TyNode::Vec { elem, .. } => self.scalar(elem),
            _ => self.unknown(),
        }
    }

    /// Whether values of this type must never be shared by hash-consing (vectors, tokens, unknown).
    pub(crate) fn is_linear(&self, t: TyId) -> bool {
        self.linear[t.0 as usize]
    }
}
