//! Image metrics of a candidate render against the reference, and the hit checksum.

use anyhow::{ensure, Result};

use crate::reference::{Frame, MISS};

/// One render's per-pixel results, borrowed (so GPU results need not become a [`Frame`]).
#[derive(Clone, Copy, Debug)]
pub struct Pixels<'a> {
    /// Triangle id per pixel, [`MISS`] for none.
    pub ids: &'a [u32],
    /// Hit distance per pixel (ignored where the id is [`MISS`]).
    pub depth: &'a [f64],
    /// RGBA8 per pixel.
    pub rgba: &'a [u8],
}

impl Frame {
    /// The frame's per-pixel results as [`Pixels`].
    pub fn pixels(&self) -> Pixels<'_> {
        Pixels {
            ids: &self.ids,
            depth: &self.depth,
            rgba: &self.rgba,
        }
    }
}

/// How a candidate render differs from the reference.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Comparison {
    /// Pixels whose triangle id differs (a hit against a miss included).
    pub mismatch_pixels: usize,
    /// `mismatch_pixels` over all pixels.
    pub mismatch_fraction: f64,
    /// Pixels the reference hits and the candidate misses.
    pub holes: usize,
    /// Root-mean-square depth difference over the pixels both hit; `None` if there are none.
    pub depth_rmse: Option<f64>,
    /// PSNR in dB of the RGB channels (peak 255); +inf for identical images.
    pub psnr_db: f64,
}

/// Compares `candidate` against `reference`; both must have the same number of pixels.
pub fn compare(reference: Pixels, candidate: Pixels) -> Result<Comparison> {
    let n = reference.ids.len();
    for (what, len, want) in [
        ("reference depths", reference.depth.len(), n),
        ("reference RGBA bytes", reference.rgba.len(), 4 * n),
        ("candidate ids", candidate.ids.len(), n),
        ("candidate depths", candidate.depth.len(), n),
        ("candidate RGBA bytes", candidate.rgba.len(), 4 * n),
    ] {
        ensure!(
            len == want,
            "{what}: {len} entries, expected {want} for {n} pixels"
        );
    }
    ensure!(n > 0, "cannot compare empty images");
    let (mut mismatch, mut holes, mut both, mut sq) = (0usize, 0usize, 0usize, 0.0f64);
    for i in 0..n {
        let (r, c) = (reference.ids[i], candidate.ids[i]);
        mismatch += usize::from(r != c);
        holes += usize::from(r != MISS && c == MISS);
        if r != MISS && c != MISS {
            both += 1;
            let d = reference.depth[i] - candidate.depth[i];
            sq += d * d;
        }
    }
    let mut err = 0.0f64;
    for (p, q) in reference
        .rgba
        .chunks_exact(4)
        .zip(candidate.rgba.chunks_exact(4))
    {
        for k in 0..3 {
            let d = f64::from(p[k]) - f64::from(q[k]);
            err += d * d;
        }
    }
    let mse = err / (3 * n) as f64;
    Ok(Comparison {
        mismatch_pixels: mismatch,
        mismatch_fraction: mismatch as f64 / n as f64,
        holes,
        depth_rmse: (both > 0).then(|| (sq / both as f64).sqrt()),
        psnr_db: 10.0 * (255.0f64 * 255.0 / mse).log10(),
    })
}

/// FNV-1a (32-bit) of the per-pixel triangle ids as little-endian u32 (a miss is 0xFFFFFFFF).
pub fn hit_checksum(ids: &[u32]) -> u32 {
    fnv1a(ids.iter().flat_map(|id| id.to_le_bytes()))
}

/// FNV-1a (32-bit) of a kernel's outputs: per pixel its id, its distance's bits, its RGBA and its overflow
/// flag, as little-endian words.
pub fn outputs_checksum(ids: &[u32], depth: &[f64], rgba: &[u8], overflow: &[bool]) -> u32 {
    let words = ids
        .iter()
        .copied()
        .chain(depth.iter().map(|&t| (t as f32).to_bits()))
        .chain(overflow.iter().map(|&o| u32::from(o)));
    fnv1a(words.flat_map(u32::to_le_bytes).chain(rgba.iter().copied()))
}

fn fnv1a(bytes: impl Iterator<Item = u8>) -> u32 {
    let mut h: u32 = 0x811c_9dc5;
    for byte in bytes {
        h ^= u32::from(byte);
        h = h.wrapping_mul(0x0100_0193);
    }
    h
}
