//! The pixel's colour: a headlight shade of the closest hit, the background, or the overflow mark.

use lalo_ir::builder::{Ex, KernelBuilder};

use super::host::pack_rgba;
use super::{bind_n, cross, dot, sub3, v3, RayVars, Tracer, OVERFLOW_RGBA};
use crate::reference::{BACKGROUND, MISS};

impl Tracer {
    /// The packed colour: grey `round(255 |n . d|)` for a hit, the background for a miss, magenta on
    /// overflow.
    pub(super) fn shade(
        &self,
        b: &mut KernelBuilder,
        r: &RayVars,
        id: Ex<u32>,
        slot: Ex<u32>,
        overflow: Ex<u32>,
    ) -> Ex<u32> {
        b.block(|b| {
            let [va, vb, vc] = self.vertices(b, slot);
            let e1 = sub3(b, vb, va);
            let e2 = sub3(b, vc, va);
            let e = bind_n(b, "edge", [e1[0], e1[1], e1[2], e2[0], e2[1], e2[2]]);
            let n = cross(b, v3(&e, 0), v3(&e, 1));
            let n = bind_n(b, "normal", n);
            let len2 = dot(b, n, n);
            let len = b.sqrt(len2);
            let nd = dot(b, n, r.dir);
            let nd = b.abs(nd);
            let [len, nd] = bind_n(b, "len", [len, nd]);
            let shade = b.div(nd, len);
            let one = b.lit(1.0f32);
            let shade = b.min(shade, one);
            let shade = b.bind("shade", shade);
            // As `normalize_or_zero`: a zero or overflowing normal shades 0; NaN is rejected.
            let zero = b.lit(0.0f32);
            let inf = b.lit(f32::INFINITY);
            let len_ok = b.gt(len, zero);
            let len_finite = b.lt(len, inf);
            let ok = b.and(len_ok, len_finite);
            let not_nan = b.eq(shade, shade);
            let ok = b.and(ok, not_nan);
            let shade = b.select(ok, shade, zero);
            let s255 = b.lit(255.0f32);
            let q = b.mul(s255, shade);
            let half = b.lit(0.5f32);
            let q = b.add(q, half);
            let q = b.floor(q);
            let q = b.min(q, s255);
            let q = b.cast::<u32, f32>(q);
            let q = b.bind("grey", q);
            let (s8, s16) = (b.lit(8u32), b.lit(16u32));
            let g8 = b.shl(q, s8);
            let g16 = b.shl(q, s16);
            let alpha = b.lit(0xff00_0000u32);
            let grey = b.or(q, g8);
            let grey = b.or(grey, g16);
            let grey = b.or(grey, alpha);
            let miss = b.lit(MISS);
            let is_hit = b.ne(id, miss);
            let bg = b.lit(pack_rgba(BACKGROUND));
            let colour = b.select(is_hit, grey, bg);
            let z = b.lit(0u32);
            let ov = b.ne(overflow, z);
            let mark = b.lit(OVERFLOW_RGBA);
            b.select(ov, mark, colour)
        })
    }
}
