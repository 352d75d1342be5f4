//! Median and range of repeated measurements.

/// Median, minimum and maximum of a set of samples, in milliseconds.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Summary {
    /// The median (the mean of the middle two for an even count).
    pub median: f64,
    /// The smallest sample.
    pub min: f64,
    /// The largest sample.
    pub max: f64,
    /// How many samples there were.
    pub runs: usize,
}

impl Summary {
    /// The summary of `samples`; `None` when there are none.
    pub fn of(samples: &[f64]) -> Option<Summary> {
        if samples.is_empty() {
            return None;
        }
        let s = lalo_backends::gpu::Stats::of(samples);
        Some(Summary {
            median: s.median,
            min: s.min,
            max: s.max,
            runs: samples.len(),
        })
    }
}
