//! Kernel inputs and outputs: buffers of 32-bit words, parameters, generated inputs, checksums.
