//! Splitting a grid into dispatches that respect the adapter's workgroup-count limit and, for thread-major
//! scratch, its storage-binding limit.
//!
//! Thread-major scratch puts invocation `tid = y * width + x` at elements `tid * P .. (tid + 1) * P`. A
//! dispatch whose invocations have tids in `first ..= last` therefore touches only that window of the buffer,
//! so it can bind a buffer of `(last - first + 1) * P` elements with `scratch_base = first * P`. Slabs live only
//! during an invocation, so every dispatch reuses one buffer of the largest window. A dispatch's window must
//! hold no invocation it does not run besides ones that other dispatches run, which holds when its tiles are
//! whole workgroups: bands of whole rows (a multiple of the workgroup height, so no workgroup straddles two
//! bands), or, when one workgroup row of the grid is too big, pieces of such a row (a multiple of the
//! workgroup width).

/// One dispatch: the grid offset and scratch base written to the uniform block, and the workgroup counts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Tile {
    /// Grid coordinate of the tile's first invocation, `(x, y)`.
    pub offset: (u32, u32),
    /// Workgroups dispatched along x and y.
    pub groups: (u32, u32),
    /// Scratch element that the dispatch's binding starts at (modulo 2^32, like the shader's offsets).
    pub scratch_base: u32,
}

/// The dispatches of one run and the scratch buffer they share.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Plan {
    /// The dispatches, in order.
    pub tiles: Vec<Tile>,
    /// Invocations whose slabs the shared scratch buffer holds (the largest dispatch window).
    pub scratch_invocations: u64,
}

/// The dispatches that cover `grid` with workgroups of `wg` invocations, at most `max_groups` per dimension.
///
/// Tiles are in row-major order and cover every invocation exactly once, except that the last tile of a row
/// or column may reach past the grid (the shader returns at once for those invocations). All scratch bases
/// are 0.
pub fn plan(grid: (u32, u32), wg: (u32, u32), max_groups: u32) -> Vec<Tile> {
    let max_groups = max_groups.max(1);
    let axis = |n: u32, w: u32| -> Vec<(u32, u32)> {
        let total = u64::from(n).div_ceil(u64::from(w));
        let mut out = Vec::new();
        let mut first = 0u64;
        while first < total {
            let count = (total - first).min(u64::from(max_groups));
            // `first * w < n <= u32::MAX`, so the offset fits.
            out.push(((first * u64::from(w)) as u32, count as u32));
            first += count;
        }
        out
    };
    let xs = axis(grid.0, wg.0);
    let ys = axis(grid.1, wg.1);
    ys.iter()
        .flat_map(|&(oy, gy)| {
            xs.iter().map(move |&(ox, gx)| Tile {
                offset: (ox, oy),
                groups: (gx, gy),
                scratch_base: 0,
            })
        })
        .collect()
}

/// Why thread-major scratch cannot be split to fit.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct NoFit {
    /// Invocations in the smallest window the workgroup shape allows.
    pub invocations: u64,
    /// What that window is, for messages.
    pub what: String,
}

/// Like [`plan`], but no dispatch's thread-major scratch window exceeds `max_window` invocations.
///
/// `per_invocation` is the slab size `P` in elements. When the whole grid fits, this is [`plan`] and the
/// buffer holds the whole grid. Otherwise the grid is cut into bands of whole rows, each band split by
/// [`plan`] and all its dispatches sharing the band's base; if not even one workgroup row of the grid fits,
/// each workgroup row is cut into pieces of whole workgroups.
pub fn plan_scratch(
    grid: (u32, u32),
    wg: (u32, u32),
    max_groups: u32,
    per_invocation: u32,
    max_window: u64,
) -> Result<Plan, NoFit> {
    let (width, height) = (u64::from(grid.0), u64::from(grid.1));
    let (wx, wy) = (u64::from(wg.0.max(1)), u64::from(wg.1.max(1)));
    if width * height <= max_window {
        return Ok(Plan {
            tiles: plan(grid, wg, max_groups),
            scratch_invocations: width * height,
        });
    }
    // The shader's offsets are u32 and wrap; so does the base, and `offset - base` is still the right index.
    let base = |first_tid: u64| (first_tid * u64::from(per_invocation)) as u32;
    let band_rows = max_window / width / wy * wy;
    let mut tiles = Vec::new();
    let mut window = 0;
    if band_rows > 0 {
        let mut y0 = 0;
        while y0 < height {
            let rows = band_rows.min(height - y0);
            let scratch_base = base(y0 * width);
            // `y0 < height <= u32::MAX` and `rows <= height`.
            for t in plan((grid.0, rows as u32), wg, max_groups) {
                tiles.push(Tile {
                    offset: (t.offset.0, t.offset.1 + y0 as u32),
                    scratch_base,
                    ..t
                });
            }
            window = window.max(rows * width);
            y0 += rows;
        }
    } else {
        let max_cols = u64::from(max_groups.max(1)) * wx;
        let mut y0 = 0;
        while y0 < height {
            // One workgroup row: its window runs from (x0, y0) to (x0 + cols - 1, y0 + rows - 1).
            let rows = wy.min(height - y0);
            let above = (rows - 1) * width;
            let cols = (max_window.saturating_sub(above) / wx * wx).min(max_cols);
            if cols == 0 {
                return Err(NoFit {
                    invocations: above + wx,
                    what: format!(
                        "one workgroup of {}x{} on a grid {width} wide spans {} invocations of the scratch \
                         buffer",
                        wg.0,
                        wg.1,
                        above + wx
                    ),
                });
            }
            let mut x0 = 0;
            while x0 < width {
                let c = cols.min(width - x0);
                tiles.push(Tile {
                    offset: (x0 as u32, y0 as u32),
                    groups: (c.div_ceil(wx) as u32, 1),
                    scratch_base: base(y0 * width + x0),
                });
                window = window.max(above + c);
                x0 += c;
            }
            y0 += rows;
        }
    }
    Ok(Plan {
        tiles,
        scratch_invocations: window,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Counts how often each invocation of `grid` is covered.
    fn coverage(grid: (u32, u32), wg: (u32, u32), tiles: &[Tile]) -> Vec<u32> {
        let mut seen = vec![0u32; (grid.0 * grid.1) as usize];
        for t in tiles {
            for y in t.offset.1..t.offset.1 + t.groups.1 * wg.1 {
                for x in t.offset.0..t.offset.0 + t.groups.0 * wg.0 {
                    if x < grid.0 && y < grid.1 {
                        seen[(y * grid.0 + x) as usize] += 1;
                    }
                }
            }
        }
        seen
    }

    #[test]
    fn one_tile_when_the_grid_fits() {
        assert_eq!(
            plan((100, 30), (8, 8), 65535),
            vec![Tile {
                offset: (0, 0),
                groups: (13, 4),
                scratch_base: 0,
            }]
        );
    }

    #[test]
    fn tiles_cover_every_invocation_once() {
        for (grid, wg, max) in [
            ((100, 30), (8, 8), 3),
            ((17, 1), (4, 1), 2),
            ((64, 64), (8, 8), 8),
            ((1, 1), (64, 1), 1),
            ((33, 7), (1, 1), 5),
        ] {
            let tiles = plan(grid, wg, max);
            assert!(tiles.iter().all(|t| t.groups.0 <= max && t.groups.1 <= max));
            assert!(
                coverage(grid, wg, &tiles).iter().all(|&c| c == 1),
                "{grid:?} {wg:?} {max}"
            );
        }
    }

    #[test]
    fn offsets_step_by_whole_tiles() {
        let tiles = plan((10, 1), (2, 1), 2);
        let offsets: Vec<_> = tiles.iter().map(|t| t.offset).collect();
        assert_eq!(offsets, vec![(0, 0), (4, 0), (8, 0)]);
        assert_eq!(tiles[2].groups, (1, 1));
    }

    /// Checks `p` against `grid`: every invocation covered once, and each invocation's slab inside its
    /// dispatch's window, which is at most `max_window` invocations.
    fn check_windows(grid: (u32, u32), wg: (u32, u32), per: u32, max_window: u64, p: &Plan) {
        assert!(p.scratch_invocations <= max_window.max(u64::from(grid.0 * grid.1)));
        let mut seen = vec![0u32; (grid.0 * grid.1) as usize];
        let mut widest = 0;
        for t in &p.tiles {
            let first = u64::from(t.scratch_base) / u64::from(per);
            assert_eq!(first * u64::from(per), u64::from(t.scratch_base), "{t:?}");
            for y in t.offset.1..t.offset.1 + t.groups.1 * wg.1 {
                for x in t.offset.0..t.offset.0 + t.groups.0 * wg.0 {
                    if x < grid.0 && y < grid.1 {
                        let tid = u64::from(y * grid.0 + x);
                        seen[tid as usize] += 1;
                        assert!(tid >= first, "{t:?} runs tid {tid} below its base");
                        let rel = tid - first;
                        assert!(
                            rel < p.scratch_invocations,
                            "{t:?}: tid {tid} past the buffer"
                        );
                        widest = widest.max(rel + 1);
                    }
                }
            }
        }
        assert!(seen.iter().all(|&c| c == 1), "{grid:?} {wg:?}: {seen:?}");
        assert_eq!(
            widest, p.scratch_invocations,
            "the buffer is as large as needed"
        );
    }

    #[test]
    fn scratch_that_fits_is_one_plain_plan() {
        let p = plan_scratch((100, 30), (8, 8), 65535, 16, 3000).expect("fits");
        assert_eq!(p.tiles, plan((100, 30), (8, 8), 65535));
        assert_eq!(p.scratch_invocations, 3000);
    }

    #[test]
    fn scratch_bands_are_whole_workgroup_rows() {
        // 20 rows of 10 fit 3 whole rows, but workgroups are 2 tall: bands of 2 rows, 20 invocations each.
        let p = plan_scratch((10, 20), (4, 2), 65535, 3, 35).expect("fits");
        assert_eq!(p.tiles.len(), 10);
        assert_eq!(p.scratch_invocations, 20);
        for (i, t) in p.tiles.iter().enumerate() {
            let y0 = 2 * i as u32;
            assert_eq!(
                *t,
                Tile {
                    offset: (0, y0),
                    groups: (3, 1),
                    scratch_base: y0 * 10 * 3,
                }
            );
        }
        check_windows((10, 20), (4, 2), 3, 35, &p);
    }

    #[test]
    fn a_row_too_big_is_cut_into_pieces_of_whole_workgroups() {
        // A 1D grid of 100 with room for 30 invocations and workgroups of 8: pieces of 24, the last of 4.
        let p = plan_scratch((100, 1), (8, 1), 65535, 5, 30).expect("fits");
        let got: Vec<_> = p
            .tiles
            .iter()
            .map(|t| (t.offset, t.groups, t.scratch_base))
            .collect();
        assert_eq!(
            got,
            vec![
                ((0, 0), (3, 1), 0),
                ((24, 0), (3, 1), 24 * 5),
                ((48, 0), (3, 1), 48 * 5),
                ((72, 0), (3, 1), 72 * 5),
                ((96, 0), (1, 1), 96 * 5),
            ]
        );
        assert_eq!(p.scratch_invocations, 24);
        check_windows((100, 1), (8, 1), 5, 30, &p);
    }

    #[test]
    fn pieces_of_a_tall_workgroup_row_span_the_rows_above() {
        // Workgroups 2x3 on a grid 10 wide: a piece of c columns spans 2 * 10 + c invocations.
        let p = plan_scratch((10, 7), (2, 3), 65535, 1, 25).expect("fits");
        check_windows((10, 7), (2, 3), 1, 25, &p);
        // Rows 0-2 and 3-5: pieces of 4 columns (20 + 4 <= 25); row 6 alone fits whole.
        let got: Vec<_> = p
            .tiles
            .iter()
            .map(|t| (t.offset, t.groups.0, t.scratch_base))
            .collect();
        assert_eq!(
            got,
            vec![
                ((0, 0), 2, 0),
                ((4, 0), 2, 4),
                ((8, 0), 1, 8),
                ((0, 3), 2, 30),
                ((4, 3), 2, 34),
                ((8, 3), 1, 38),
                ((0, 6), 5, 60),
            ]
        );
        assert_eq!(p.scratch_invocations, 24);
    }

    #[test]
    fn scratch_windows_hold_for_many_shapes() {
        for grid in [(1, 1), (7, 5), (33, 4), (16, 16), (100, 1), (5, 40)] {
            for wg in [(1, 1), (4, 1), (8, 8), (3, 2), (64, 1)] {
                for max_groups in [1, 2, 65535] {
                    for max_window in [1, 7, 50, 200, 10_000] {
                        let per = 3;
                        match plan_scratch(grid, wg, max_groups, per, max_window) {
                            Ok(p) => {
                                assert!(p
                                    .tiles
                                    .iter()
                                    .all(|t| t.groups.0 <= max_groups && t.groups.1 <= max_groups));
                                assert!(
                                    p.scratch_invocations <= max_window
                                        || u64::from(grid.0 * grid.1) <= max_window
                                );
                                check_windows(grid, wg, per, max_window, &p);
                            }
                            Err(e) => {
                                // Only when one workgroup's span is itself too large.
                                let rows = u64::from(wg.1.min(grid.1));
                                let span = (rows - 1) * u64::from(grid.0) + u64::from(wg.0);
                                assert!(span > max_window, "{grid:?} {wg:?} {max_window}: {e:?}");
                                assert_eq!(e.invocations, span);
                            }
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn scratch_bases_wrap_like_the_shader() {
        // 2^20 invocations of 8192 elements: the slab of row 512 starts at 2^32, i.e. base 0 again.
        let p = plan_scratch((1024, 1024), (8, 8), 65535, 8192, 512 * 1024).expect("fits");
        let bases: Vec<_> = p.tiles.iter().map(|t| t.scratch_base).collect();
        assert_eq!(bases, vec![0, 0]);
        assert_eq!(p.tiles[1].offset, (0, 512));
    }
}
