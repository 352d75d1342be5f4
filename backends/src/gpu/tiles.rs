//! Splitting a grid into dispatches that respect the adapter's workgroup-count limit.

/// One dispatch: the grid offset written to the uniform block and the workgroup counts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Tile {
    /// Grid coordinate of the tile's first invocation, `(x, y)`.
    pub offset: (u32, u32),
    /// Workgroups dispatched along x and y.
    pub groups: (u32, u32),
}

/// The dispatches that cover `grid` with workgroups of `wg` invocations, at most `max_groups` per dimension.
///
/// Tiles are in row-major order and cover every invocation exactly once, except that the last tile of a row
/// or column may reach past the grid (the shader returns at once for those invocations).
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
            })
        })
        .collect()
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
                groups: (13, 4)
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
}
