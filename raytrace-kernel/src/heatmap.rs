//! Heatmaps of a per-pixel counter (nodes visited, restarts, stack depth): the viridis colour map over the
//! counter's range, with a legend bar below the image and the range's two ends written under it; and the
//! mismatch overlay, which marks on the shaded image the pixels whose triangle differs from the f64
//! reference's.

use anyhow::{ensure, Result};
use serde::Serialize;

use crate::reference::MISS;
use crate::scene::Scene;

/// What `--shade` draws.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Shade {
    /// The shaded image (grey by the surface's facing, the default).
    Normal,
    /// Nodes the kernel visited per pixel (internal nodes whose children it tested, leaves whose triangles
    /// it tested).
    Nodes,
    /// Triangles the kernel tested per pixel.
    Triangles,
    /// Short-stack restarts per pixel.
    Restarts,
    /// The deepest stack the f64 reference's walk of the pixel's ray reached, in the kernel's push order
    /// (what `--stack auto` bounds).
    Stack,
    /// The shaded image with the pixels whose triangle differs from the f64 reference's marked.
    Mismatch,
    /// The active-lane fraction, in percent, of the pixel's warp under the SIMT model (backend `simt`).
    SimtEfficiency,
}

impl Shade {
    /// Every shade, in the order of the command line's list.
    pub const ALL: [Shade; 7] = [
        Shade::Normal,
        Shade::Nodes,
        Shade::Triangles,
        Shade::Restarts,
        Shade::Stack,
        Shade::Mismatch,
        Shade::SimtEfficiency,
    ];

    /// The shade's name on the command line.
    pub const fn name(self) -> &'static str {
        match self {
            Shade::Normal => "normal",
            Shade::Nodes => "nodes",
            Shade::Triangles => "triangles",
            Shade::Restarts => "restarts",
            Shade::Stack => "stack",
            Shade::Mismatch => "mismatch",
            Shade::SimtEfficiency => "simt-efficiency",
        }
    }

    /// Whether it draws one of the instrumented kernel's counters.
    pub const fn is_counter(self) -> bool {
        matches!(self, Shade::Nodes | Shade::Triangles | Shade::Restarts)
    }

    /// The counter of `c` it draws, for a counter shade.
    pub fn counter_of(self, c: &crate::kernel::PixelCounters) -> Option<&[u32]> {
        match self {
            Shade::Nodes => Some(&c.visits),
            Shade::Triangles => Some(&c.triangles),
            Shade::Restarts => Some(&c.restarts),
            _ => None,
        }
    }

    /// The shade named `s`, if any.
    pub fn from_name(s: &str) -> Option<Shade> {
        Shade::ALL.into_iter().find(|x| x.name() == s)
    }
}

/// The counter's range and median, as the report gives them.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct CounterStats {
    /// Smallest value.
    pub min: u32,
    /// Median (the lower middle value for an even count).
    pub median: u32,
    /// Largest value.
    pub max: u32,
}

/// A heatmap image: the counter's pixels above, the legend below.
#[derive(Clone, Debug, PartialEq)]
pub struct Heatmap {
    /// RGBA8, `width * height * 4` bytes, top row first.
    pub rgba: Vec<u8>,
    /// Width of the image (the render's).
    pub width: u32,
    /// Height: the render's plus [`legend_height`] rows.
    pub height: u32,
    /// The counter's range and median.
    pub stats: CounterStats,
}

/// Scale of the digits under the legend bar (each 3x5 pixels at scale 1).
const DIGIT_SCALE: usize = 2;
/// Rows of the legend: a gap, the bar, a gap, the digits, a gap.
const GAP: usize = 2;
const BAR: usize = 8;
const DIGIT_ROWS: usize = 5 * DIGIT_SCALE;

/// Rows the legend adds below the image.
pub const fn legend_height() -> u32 {
    (GAP + BAR + GAP + DIGIT_ROWS + GAP) as u32
}

/// The colour of `t` in `[0, 1]` on the viridis map.
pub fn viridis(t: f64) -> [u8; 3] {
    let c = colorous::VIRIDIS.eval_continuous(t.clamp(0.0, 1.0));
    [c.r, c.g, c.b]
}

/// Where `v` falls in `stats`'s range, `[0, 1]` (0 when the range is one value).
pub fn position(v: u32, stats: &CounterStats) -> f64 {
    if stats.max == stats.min {
        return 0.0;
    }
    f64::from(v.saturating_sub(stats.min)) / f64::from(stats.max - stats.min)
}

/// Fractions in `[0, 1]` as whole percentages, rounded to nearest.
pub fn percent(fractions: &[f32]) -> Vec<u32> {
    fractions
        .iter()
        .map(|&f| (f64::from(f.clamp(0.0, 1.0)) * 100.0).round() as u32)
        .collect()
}

/// The counter's min, median and max.
pub fn counter_stats(values: &[u32]) -> Option<CounterStats> {
    let mut sorted = values.to_vec();
    sorted.sort_unstable();
    Some(CounterStats {
        min: *sorted.first()?,
        median: sorted[(sorted.len() - 1) / 2],
        max: *sorted.last()?,
    })
}

/// The heatmap of `values`, one per pixel of a `width` x `height` image (top row first), coloured over
/// their own range.
pub fn heatmap(values: &[u32], width: u32, height: u32) -> Result<Heatmap> {
    heatmap_over(values, width, height, None)
}

/// As [`heatmap`], coloured over `range` (`min`, `max`: the legend's ends) where given, e.g. 0 to 100
/// for a percentage, so that two images compare by colour; values outside it take the end colours.
pub fn heatmap_over(
    values: &[u32],
    width: u32,
    height: u32,
    range: Option<(u32, u32)>,
) -> Result<Heatmap> {
    let (w, h) = (width as usize, height as usize);
    ensure!(
        values.len() == w * h && !values.is_empty(),
        "a heatmap needs one value per pixel of the {width}x{height} image, got {}",
        values.len()
    );
    let stats = counter_stats(values).expect("values is not empty");
    let scale = match range {
        Some((min, max)) => CounterStats {
            min,
            median: min,
            max,
        },
        None => stats,
    };
    let total_h = h + legend_height() as usize;
    let mut rgba = vec![0u8; w * total_h * 4];
    let mut put = |x: usize, y: usize, c: [u8; 3]| {
        if x < w && y < total_h {
            let i = 4 * (y * w + x);
            rgba[i..i + 4].copy_from_slice(&[c[0], c[1], c[2], 255]);
        }
    };
    for (i, &v) in values.iter().enumerate() {
        put(i % w, i / w, viridis(position(v, &scale)));
    }
    // The legend's background is black; the bar runs the colour map from left (min) to right (max).
    for y in h..total_h {
        for x in 0..w {
            put(x, y, [0, 0, 0]);
        }
    }
    let bar_top = h + GAP;
    for x in 0..w {
        let t = if w > 1 {
            x as f64 / (w - 1) as f64
        } else {
            0.0
        };
        for y in bar_top..bar_top + BAR {
            put(x, y, viridis(t));
        }
    }
    let digits_top = bar_top + BAR + GAP;
    let min_text = scale.min.to_string();
    let max_text = scale.max.to_string();
    // One pixel in from each edge; the max only where it does not run into the min.
    draw_text(&mut put, &min_text, 1, digits_top);
    let max_w = text_width(&max_text);
    if w >= 2 + text_width(&min_text) + DIGIT_SCALE * 4 + max_w {
        draw_text(&mut put, &max_text, w - 1 - max_w, digits_top);
    }
    Ok(Heatmap {
        rgba,
        width,
        height: total_h as u32,
        stats,
    })
}

/// How a pixel differs from the f64 reference's.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PixelError {
    /// Both hit, on two triangles that share an edge: a tie along it.
    Tie,
    /// Both hit, on triangles that share no edge, or this pixel hits where the reference misses.
    Mismatch,
    /// The reference hits and this pixel misses.
    Hole,
}

impl PixelError {
    /// The overlay's colour: blue for a tie, red for a mismatch, magenta for a hole.
    pub const fn rgb(self) -> [u8; 3] {
        match self {
            PixelError::Tie => [0, 150, 255],
            PixelError::Mismatch => [255, 40, 40],
            PixelError::Hole => [255, 0, 255],
        }
    }
}

/// How the pixel whose reference triangle is `want` and whose own is `got` differs, if it does.
pub fn classify(scene: &Scene, want: u32, got: u32) -> Option<PixelError> {
    if want == got {
        return None;
    }
    if got == MISS {
        return Some(PixelError::Hole);
    }
    if want == MISS {
        return Some(PixelError::Mismatch);
    }
    let bits = |v: [f64; 3]| v.map(f64::to_bits);
    let a = scene.triangle_f64(want).map(bits);
    let b = scene.triangle_f64(got).map(bits);
    let shared = a.iter().filter(|v| b.contains(v)).count();
    Some(if shared >= 2 {
        PixelError::Tie
    } else {
        PixelError::Mismatch
    })
}

/// Pixels of each kind the overlay marked.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct Marked {
    /// Ties along a shared edge.
    pub ties: usize,
    /// Other mismatches.
    pub mismatches: usize,
    /// Holes.
    pub holes: usize,
}

/// `rgba` (one pixel per id) with every pixel whose id in `ids` differs from `reference`'s painted in its
/// [`PixelError`]'s colour, and the counts.
pub fn mismatch_overlay(
    scene: &Scene,
    rgba: &[u8],
    reference: &[u32],
    ids: &[u32],
) -> Result<(Vec<u8>, Marked)> {
    ensure!(
        reference.len() == ids.len() && rgba.len() == 4 * ids.len(),
        "the overlay needs one reference id and one RGBA pixel per pixel: {} ids, {} reference ids, {} bytes",
        ids.len(),
        reference.len(),
        rgba.len()
    );
    let mut out = rgba.to_vec();
    let mut marked = Marked::default();
    for (i, (&want, &got)) in reference.iter().zip(ids).enumerate() {
        let Some(e) = classify(scene, want, got) else {
            continue;
        };
        match e {
            PixelError::Tie => marked.ties += 1,
            PixelError::Mismatch => marked.mismatches += 1,
            PixelError::Hole => marked.holes += 1,
        }
        let [r, g, b] = e.rgb();
        out[4 * i..4 * i + 4].copy_from_slice(&[r, g, b, 255]);
    }
    Ok((out, marked))
}

/// What a shade is drawn from: one render's pixels and what the shade needs beside them.
#[derive(Clone, Copy)]
pub struct ShadeSource<'a> {
    /// The scene (the mismatch overlay compares triangles' vertices).
    pub scene: &'a Scene,
    /// The render's size.
    pub width: u32,
    /// See `width`.
    pub height: u32,
    /// Its image, RGBA8.
    pub rgba: &'a [u8],
    /// Its triangle id per pixel.
    pub ids: &'a [u32],
    /// The instrumented kernel's counters, for the counter shades.
    pub counters: Option<&'a crate::kernel::PixelCounters>,
    /// The f64 reference's pixels, for `stack` and `mismatch`.
    pub reference: Option<&'a crate::pipeline::ReferencePixels>,
    /// The SIMT model's warp efficiency per pixel, for `simt-efficiency`.
    pub warp_efficiency: Option<&'a [f32]>,
}

/// A drawn shade: the image (a heatmap is the render's height plus [`legend_height`]) and what the report
/// says of it (`None` for `normal`).
pub struct Drawn {
    /// Width of the image.
    pub width: u32,
    /// Height of the image.
    pub height: u32,
    /// RGBA8, top row first.
    pub rgba: Vec<u8>,
    /// The report's `shade`.
    pub report: Option<crate::pipeline::ShadeReport>,
}

/// Draws `shade` of `src`, or says what the render lacks for it.
pub fn draw(shade: Shade, src: &ShadeSource) -> Result<Drawn> {
    let (w, h) = (src.width, src.height);
    let name = shade.name();
    let reference = || {
        src.reference.ok_or_else(|| {
            anyhow::anyhow!("--shade {name}: the render has no f64 reference pixels")
        })
    };
    let map = match shade {
        Shade::Normal => {
            return Ok(Drawn {
                width: w,
                height: h,
                rgba: src.rgba.to_vec(),
                report: None,
            })
        }
        Shade::Mismatch => {
            let (rgba, marked) = mismatch_overlay(src.scene, src.rgba, &reference()?.ids, src.ids)?;
            return Ok(Drawn {
                width: w,
                height: h,
                rgba,
                report: Some(crate::pipeline::ShadeReport {
                    counter: name,
                    stats: None,
                    marked: Some(marked),
                }),
            });
        }
        Shade::Stack => heatmap(&reference()?.stack_depth, w, h)?,
        Shade::SimtEfficiency => {
            let e = src.warp_efficiency.ok_or_else(|| {
                anyhow::anyhow!("--shade {name}: the render has no SIMT model run")
            })?;
            heatmap_over(&percent(e), w, h, Some((0, 100)))?
        }
        Shade::Nodes | Shade::Triangles | Shade::Restarts => {
            let values = src
                .counters
                .and_then(|c| shade.counter_of(c))
                .ok_or_else(|| {
                    anyhow::anyhow!("--shade {name}: the render has no per-pixel counters")
                })?;
            heatmap(values, w, h)?
        }
    };
    Ok(Drawn {
        width: map.width,
        height: map.height,
        rgba: map.rgba,
        report: Some(crate::pipeline::ShadeReport {
            counter: name,
            stats: Some(map.stats),
            marked: None,
        }),
    })
}

/// Each digit's five rows of three pixels, the top row first, the leftmost pixel the highest bit.
const DIGITS: [[u8; 5]; 10] = [
    [0b111, 0b101, 0b101, 0b101, 0b111],
    [0b010, 0b110, 0b010, 0b010, 0b111],
    [0b111, 0b001, 0b111, 0b100, 0b111],
    [0b111, 0b001, 0b111, 0b001, 0b111],
    [0b101, 0b101, 0b111, 0b001, 0b001],
    [0b111, 0b100, 0b111, 0b001, 0b111],
    [0b111, 0b100, 0b111, 0b101, 0b111],
    [0b111, 0b001, 0b010, 0b010, 0b010],
    [0b111, 0b101, 0b111, 0b101, 0b111],
    [0b111, 0b101, 0b111, 0b001, 0b111],
];

/// Pixels `text` (decimal digits) takes across: 3 per digit and 1 between, times the scale.
fn text_width(text: &str) -> usize {
    (4 * text.len()).saturating_sub(1) * DIGIT_SCALE
}

/// Draws the decimal digits of `text` in white with its top-left corner at `(x0, y0)`.
fn draw_text(put: &mut impl FnMut(usize, usize, [u8; 3]), text: &str, x0: usize, y0: usize) {
    for (k, d) in text.bytes().filter(u8::is_ascii_digit).enumerate() {
        let glyph = DIGITS[usize::from(d - b'0')];
        for (row, bits) in glyph.iter().enumerate() {
            for col in 0..3 {
                if bits & (0b100 >> col) != 0 {
                    for dy in 0..DIGIT_SCALE {
                        for dx in 0..DIGIT_SCALE {
                            let x = x0 + (4 * k + col) * DIGIT_SCALE + dx;
                            put(x, y0 + row * DIGIT_SCALE + dy, [255, 255, 255]);
                        }
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_pixel_takes_its_values_place_on_the_map_and_the_legend_follows() {
        let values = [0, 5, 10, 10, 2, 7];
        let m = heatmap(&values, 3, 2).unwrap();
        assert_eq!((m.width, m.height), (3, 2 + legend_height()));
        assert_eq!(
            m.stats,
            CounterStats {
                min: 0,
                median: 5,
                max: 10
            }
        );
        for (i, &v) in values.iter().enumerate() {
            let want = viridis(f64::from(v) / 10.0);
            assert_eq!(m.rgba[4 * i..4 * i + 3], want, "pixel {i}");
            assert_eq!(m.rgba[4 * i + 3], 255);
        }
        // The bar's left end is the map's start, its right end the map's end.
        let bar = (2 + GAP) * 3;
        assert_eq!(m.rgba[4 * bar..4 * bar + 3], viridis(0.0));
        assert_eq!(m.rgba[4 * (bar + 2)..4 * (bar + 2) + 3], viridis(1.0));
        assert_ne!(viridis(0.0), viridis(1.0));
    }

    #[test]
    fn a_constant_counter_is_the_maps_start_and_the_min_is_written() {
        let m = heatmap(&[4; 40 * 10], 40, 10).unwrap();
        assert!(m.rgba[..40 * 10 * 4]
            .chunks(4)
            .all(|p| p[..3] == viridis(0.0)));
        // The digit 4's top-left pixel is lit (white), under the bar, one pixel in from the left edge.
        let y = 10 + GAP + BAR + GAP;
        assert_eq!(
            m.rgba[4 * (y * 40 + 1)..4 * (y * 40 + 1) + 3],
            [255, 255, 255]
        );
        assert_eq!(m.rgba[4 * (y * 40)..4 * (y * 40) + 3], [0, 0, 0]);
    }

    #[test]
    fn a_wrong_number_of_values_is_an_error() {
        let e = heatmap(&[1, 2, 3], 2, 2).unwrap_err().to_string();
        assert!(e.contains("2x2") && e.contains("got 3"), "{e}");
        assert!(heatmap(&[], 0, 0).is_err());
    }

    #[test]
    fn a_tie_is_two_triangles_sharing_an_edge() {
        // Triangles 0 and 1 share the edge (1, 2); triangle 2 touches them at a vertex only.
        let positions = vec![
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [1.0, 1.0, 0.0],
            [2.0, 1.0, 0.0],
            [2.0, 2.0, 0.0],
        ];
        let faces = vec![[0, 1, 2], [1, 3, 2], [3, 4, 5]];
        let (scene, _) = Scene::from_mesh("tie", positions, faces).unwrap();
        assert_eq!(classify(&scene, 0, 0), None);
        assert_eq!(classify(&scene, 0, 1), Some(PixelError::Tie));
        assert_eq!(classify(&scene, 1, 2), Some(PixelError::Mismatch));
        assert_eq!(classify(&scene, 0, MISS), Some(PixelError::Hole));
        assert_eq!(classify(&scene, MISS, 0), Some(PixelError::Mismatch));
        let rgba = vec![9u8; 4 * 4];
        let (out, marked) =
            mismatch_overlay(&scene, &rgba, &[0, 0, 1, 2], &[0, 1, MISS, 2]).unwrap();
        assert_eq!(
            marked,
            Marked {
                ties: 1,
                mismatches: 0,
                holes: 1
            }
        );
        assert_eq!(out[..4], [9; 4]);
        assert_eq!(out[4..7], PixelError::Tie.rgb());
        assert_eq!(out[8..11], PixelError::Hole.rgb());
        assert_eq!(out[12..], [9; 4]);
    }

    #[test]
    fn shades_round_trip_their_names() {
        for s in Shade::ALL {
            assert_eq!(Shade::from_name(s.name()), Some(s));
        }
        assert_eq!(Shade::from_name("heat"), None);
    }
}
