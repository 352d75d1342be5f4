//! Deterministic random well-typed modules, for property tests across the workspace.
