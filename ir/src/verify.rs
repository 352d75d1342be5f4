//! The verifier: type checking and structural checks of kernels.
