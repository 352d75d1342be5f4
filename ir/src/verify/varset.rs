//! Sorted, shared sets of free variables.

use crate::expr::VarId;
use std::rc::Rc;

/// A sorted set of variables, shared between nodes whose sets are equal.
pub(super) type VarSet = Rc<[VarId]>;

/// `a ∪ b`, reusing either input when it already is the union.
pub(super) fn union(a: &VarSet, b: &VarSet) -> VarSet {
    if b.is_empty() || Rc::ptr_eq(a, b) {
        return a.clone();
    }
    if a.is_empty() {
        return b.clone();
    }
    let mut out = Vec::with_capacity(a.len() + b.len());
    let (mut i, mut j) = (0, 0);
    while i < a.len() && j < b.len() {
        match a[i].cmp(&b[j]) {
            std::cmp::Ordering::Less => {
                out.push(a[i]);
                i += 1;
            }
            std::cmp::Ordering::Greater => {
                out.push(b[j]);
                j += 1;
            }
            std::cmp::Ordering::Equal => {
                out.push(a[i]);
                i += 1;
                j += 1;
            }
        }
    }
    out.extend_from_slice(&a[i..]);
    out.extend_from_slice(&b[j..]);
    if out.len() == a.len() {
        a.clone()
    } else if out.len() == b.len() {
        b.clone()
    } else {
        Rc::from(out)
    }
}

/// `a \ {v}`, reusing `a` when `v` is not in it.
pub(super) fn without(a: &VarSet, v: VarId) -> VarSet {
    match a.binary_search(&v) {
        Ok(i) => {
            let mut out = a.to_vec();
            out.remove(i);
            Rc::from(out)
        }
        Err(_) => a.clone(),
    }
}
