//! lalo's backends: code generation plus execution. For now the reference interpreter.

pub mod gpu;
pub mod inputs;
pub mod interp;
pub mod layout;
pub mod spirv;
pub mod wgsl;
