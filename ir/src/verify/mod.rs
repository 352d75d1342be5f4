//! The verifier: type checking and structural checks of kernels.
//!
//! [`verify_kernel`] types every node reachable from a kernel's body against the rules of docs/ir.md and
//! returns a [`KernelInfo`] with those types, the information later passes and backends rely on (as naga's
//! validator returns a `ModuleInfo`). It reports every independent error it finds, but a node whose operand
//! failed gets no error of its own, so one mistake gives one message.
//!
//! Scoping is checked exactly on the expression DAG: a node may be shared between parents, so instead of
//! remembering "bound here" during one walk, every node gets its set of free variables, and a variable that
//! is free in the body is unbound on some path from the root.

mod check;
mod rules;
mod varset;

use crate::expr::ExprId;
use crate::module::{Kernel, Module};
use crate::span::{render_snippet, Span};
use crate::types::Type;
use check::Checker;
use rules::count;
use std::collections::HashSet;

/// Deepest tuple nesting the verifier accepts, so that no later recursive walk over a type can overflow.
pub const MAX_TYPE_DEPTH: usize = 256;

/// One verification failure, located at a node or at the kernel as a whole.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{span}: {}", self.headline())]
pub struct VerifyError {
    /// Name of the kernel the error is in.
    pub kernel: String,
    /// What is wrong; for a node without a source span it starts with its enclosing binder (`in \`while s\`: `).
    pub message: String,
    /// Where: the node's span, or the kernel header's for errors about declarations.
    pub span: Span,
    /// The offending node, if the error is about one.
    pub node: Option<ExprId>,
}

impl VerifyError {
    /// Renders the error as `file:line:col: message` with the source line and a caret under the span.
    pub fn render(&self, file: &str, source: &str) -> String {
        render_snippet(file, source, self.span, &self.headline())
    }

    /// The message prefixed by the kernel (and, already in `message`, the binder) it occurs in.
    fn headline(&self) -> String {
        let sep = if self.message.starts_with("in `") {
            ", "
        } else {
            ": "
        };
        format!("in kernel `{}`{sep}{}", self.kernel, self.message)
    }
}

/// Which invariants hold at a point of the pipeline.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum Stage {
    /// A program as written: vectors allowed; no tokens, scratch nodes or `scratch` declaration.
    #[default]
    Source,
    /// After expand-tuples or global-stack: no vector anywhere; tokens and scratch nodes need a `scratch` decl.
    NoVecs,
    /// Any lowered program: every node kind is allowed.
    Lowered,
}

/// Options of [`verify_kernel`] and [`verify_module`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct VerifyOptions {
    /// The invariants to check beyond typing.
    pub stage: Stage,
}

/// What verification learned about a kernel: the type of every node reachable from its body.
#[derive(Clone, Debug, PartialEq)]
pub struct KernelInfo {
    types: Vec<Option<Type>>,
}

impl KernelInfo {
    /// The type of node `e`.
    ///
    /// # Panics
    ///
    /// If `e` is not reachable from the verified kernel's body.
    pub fn ty(&self, e: ExprId) -> &Type {
        self.get(e)
            .unwrap_or_else(|| panic!("node {e:?} is not reachable from the kernel's body"))
    }

    /// The type of node `e`, or `None` if it is not reachable from the body.
    pub fn get(&self, e: ExprId) -> Option<&Type> {
        self.types.get(e.index()).and_then(Option::as_ref)
    }
}

/// Verifies one kernel; on success returns the type of every node reachable from its body.
pub fn verify_kernel(k: &Kernel, opts: &VerifyOptions) -> Result<KernelInfo, Vec<VerifyError>> {
    let mut c = Checker::new(k, opts.stage);
    c.check_interface();
    if k.body.index() >= k.exprs.len() {
        c.kernel_error(format!(
            "the body is node [{}], but the kernel has {}",
            k.body.index(),
            count(k.exprs.len(), "node")
        ));
    } else {
        c.visit(k.body);
        c.report_unbound(k.body);
        c.check_result();
    }
    if c.errors.is_empty() {
        Ok(KernelInfo { types: c.types })
    } else {
        // Source order where spans are known; built nodes keep the order in which they were found.
        c.errors
            .sort_by_key(|e| (e.span.is_unknown(), e.span.line, e.span.col));
        Err(c.errors)
    }
}

/// Verifies every kernel of a module and that kernel names are unique; returns one info per kernel.
pub fn verify_module(
    m: &Module,
    opts: &VerifyOptions,
) -> Result<Vec<KernelInfo>, Vec<VerifyError>> {
    let mut infos = Vec::with_capacity(m.kernels.len());
    let mut errors = Vec::new();
    let mut names = HashSet::new();
    for k in &m.kernels {
        if !names.insert(k.name.as_str()) {
            errors.push(VerifyError {
                kernel: k.name.clone(),
                message: format!("kernel `{}` is declared twice", k.name),
                span: k.span,
                node: None,
            });
        }
        match verify_kernel(k, opts) {
            Ok(info) => infos.push(info),
            Err(es) => errors.extend(es),
        }
    }
    if errors.is_empty() {
        Ok(infos)
    } else {
        Err(errors)
    }
}
