//! The reference interpreter: runs a kernel over its grid, bit-exact IEEE binary32.
