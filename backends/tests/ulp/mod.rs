//! Float distance for the GPU tests of the backends and the command line.

/// Distance in units in the last place between two non-NaN floats' bits (0 for -0.0 and +0.0).
pub fn ulp_distance(a: u32, b: u32) -> u64 {
    // Map the bits to integers that are ordered like the floats.
    let key = |w: u32| -> i64 {
        if w & 0x8000_0000 != 0 {
            -i64::from(w & 0x7fff_ffff)
        } else {
            i64::from(w)
        }
    };
    key(a).abs_diff(key(b))
}
