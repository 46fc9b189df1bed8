//! Value statistics of a volume (`ctmesh info`): range and histogram. Pure functions over
//! brick samples and merged histograms; the driver (`pipeline::info`) runs them in bounded
//! memory. The materials they and the edges suggest are [`crate::suggest`]'s.

/// Range of a brick's (or the volume's) finite values.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Range {
    pub min: f64,
    pub max: f64,
    pub finite: u64,
    pub non_finite: u64,
    pub sum: f64,
}

impl Default for Range {
    fn default() -> Self {
        Range {
            min: f64::INFINITY,
            max: f64::NEG_INFINITY,
            finite: 0,
            non_finite: 0,
            sum: 0.0,
        }
    }
}

impl Range {
    pub fn of(values: &[f32]) -> Range {
        let mut r = Range::default();
        let (mut lo, mut hi) = (f32::INFINITY, f32::NEG_INFINITY);
        let mut sum = 0.0f64;
        for &v in values {
            if v.is_finite() {
                lo = lo.min(v);
                hi = hi.max(v);
                sum += v as f64;
                r.finite += 1;
            } else {
                r.non_finite += 1;
            }
        }
        r.min = lo as f64;
        r.max = hi as f64;
        r.sum = sum;
        r
    }

    pub fn merge(&mut self, o: &Range) {
        self.min = self.min.min(o.min);
        self.max = self.max.max(o.max);
        self.finite += o.finite;
        self.non_finite += o.non_finite;
        self.sum += o.sum;
    }

    pub fn mean(&self) -> f64 {
        if self.finite == 0 {
            f64::NAN
        } else {
            self.sum / self.finite as f64
        }
    }
}

/// A histogram of `counts.len()` equal bins over `[lo, hi]`.
#[derive(Clone, Debug, PartialEq)]
pub struct Histogram {
    pub lo: f64,
    pub hi: f64,
    pub counts: Vec<u64>,
}

impl Histogram {
    /// Bins for a range: one per integer value for integer data with a small range, else 4096.
    pub fn for_range(r: &Range, integer: bool) -> Histogram {
        let (lo, hi) = if r.finite == 0 {
            (0.0, 1.0)
        } else {
            (r.min, r.max)
        };
        let span = hi - lo;
        let n = if integer && span < 4096.0 {
            span as usize + 1
        } else {
            4096
        };
        let (lo, hi) = if integer && span < 4096.0 {
            (lo - 0.5, hi + 0.5)
        } else if span > 0.0 {
            (lo, hi)
        } else {
            (lo - 0.5, hi + 0.5)
        };
        Histogram {
            lo,
            hi,
            counts: vec![0; n],
        }
    }

    pub fn empty_like(&self) -> Histogram {
        Histogram {
            lo: self.lo,
            hi: self.hi,
            counts: vec![0; self.counts.len()],
        }
    }

    pub fn bin_width(&self) -> f64 {
        (self.hi - self.lo) / self.counts.len() as f64
    }

    pub fn centre(&self, bin: usize) -> f64 {
        self.lo + (bin as f64 + 0.5) * self.bin_width()
    }

    pub fn add(&mut self, values: &[f32]) {
        let n = self.counts.len();
        let scale = n as f64 / (self.hi - self.lo);
        for &v in values {
            if v.is_finite() {
                let b = ((v as f64 - self.lo) * scale) as i64;
                self.counts[b.clamp(0, n as i64 - 1) as usize] += 1;
            }
        }
    }

    pub fn merge(&mut self, o: &Histogram) {
        for (a, b) in self.counts.iter_mut().zip(&o.counts) {
            *a += b;
        }
    }

    pub fn total(&self) -> u64 {
        self.counts.iter().sum()
    }

    /// The value below which a fraction `q` of the counts lie.
    pub fn quantile(&self, q: f64) -> f64 {
        let target = (q * self.total() as f64).ceil().max(1.0) as u64;
        let mut acc = 0;
        for (i, &c) in self.counts.iter().enumerate() {
            acc += c;
            if acc >= target {
                return self.centre(i);
            }
        }
        self.hi
    }
}

/// Rounds to a readable number of significant digits for a flag.
/// `v` as [`fmt_num`] prints it (four significant digits, whole numbers from 1000).
pub fn round_num(v: f64) -> f64 {
    fmt_num(v).parse().unwrap_or(v)
}

/// `v` with four significant digits (whole numbers from 1000), trailing zeros trimmed.
pub fn fmt_num(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return format!("{v}");
    }
    let digits = (4 - v.abs().log10().floor() as i32 - 1).max(0) as usize;
    let s = format!("{v:.digits$}");
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn integer_data_gets_one_bin_per_value() {
        let values: Vec<f32> = (0..=255).map(|v| v as f32).collect();
        let r = Range::of(&values);
        let mut h = Histogram::for_range(&r, true);
        h.add(&values);
        assert_eq!(h.counts.len(), 256);
        assert!(h.counts.iter().all(|&c| c == 1));
        assert_eq!(h.quantile(0.5), 127.0);
    }

    #[test]
    fn numbers_print_with_four_significant_digits() {
        assert_eq!(fmt_num(12003.7), "12004");
        assert_eq!(fmt_num(0.012345), "0.01235");
        assert_eq!(fmt_num(150.0), "150");
    }
}
