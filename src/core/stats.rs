//! Error statistics as the paper reports them: per axis the absolute error, and the 3D
//! Euclidean error; each as mean, standard deviation and maximum.

use nalgebra::Vector3;
use serde::Serialize;

/// Running mean / standard deviation / maximum (Welford), O(1) memory.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Running {
    n: u64,
    mean: f64,
    m2: f64,
    max: f64,
}

impl Running {
    pub fn push(&mut self, x: f64) {
        self.n += 1;
        let d = x - self.mean;
        self.mean += d / self.n as f64;
        self.m2 += d * (x - self.mean);
        self.max = self.max.max(x);
    }
    pub fn count(&self) -> u64 {
        self.n
    }
    /// `None` before any sample.
    pub fn summary(&self, scale: f64) -> Option<Stat> {
        (self.n > 0).then(|| Stat {
            mean: self.mean * scale,
            // sample standard deviation (n − 1), 0 for a single sample
            std: if self.n > 1 {
                (self.m2 / (self.n - 1) as f64).sqrt() * scale
            } else {
                0.0
            },
            max: self.max * scale,
        })
    }
}

/// Mean, standard deviation and maximum of one error.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Stat {
    pub mean: f64,
    pub std: f64,
    pub max: f64,
}

/// The Table I accumulator: |Δx|, |Δy|, |Δz| and ‖Δ‖.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ErrorAccumulator {
    pub x: Running,
    pub y: Running,
    pub z: Running,
    pub d3: Running,
}

impl ErrorAccumulator {
    pub fn push(&mut self, estimate: &Vector3<f64>, reference: &Vector3<f64>) {
        let d = estimate - reference;
        self.x.push(d.x.abs());
        self.y.push(d.y.abs());
        self.z.push(d.z.abs());
        self.d3.push(d.norm());
    }
    pub fn count(&self) -> u64 {
        self.d3.count()
    }
    pub fn merge_from(&mut self, other: &ErrorAccumulator) {
        for (a, b) in [
            (&mut self.x, &other.x),
            (&mut self.y, &other.y),
            (&mut self.z, &other.z),
            (&mut self.d3, &other.d3),
        ] {
            a.merge(b);
        }
    }
    /// Summary in millimetres.
    pub fn summary_mm(&self) -> Option<AxisErrors> {
        Some(AxisErrors {
            x: self.x.summary(1e3)?,
            y: self.y.summary(1e3)?,
            z: self.z.summary(1e3)?,
            d3: self.d3.summary(1e3)?,
            samples: self.count(),
        })
    }
}

impl Running {
    /// Combines two accumulators (Chan et al.'s parallel update).
    pub fn merge(&mut self, o: &Running) {
        if o.n == 0 {
            return;
        }
        if self.n == 0 {
            *self = *o;
            return;
        }
        let n = self.n + o.n;
        let d = o.mean - self.mean;
        self.m2 += o.m2 + d * d * (self.n as f64 * o.n as f64) / n as f64;
        self.mean += d * o.n as f64 / n as f64;
        self.n = n;
        self.max = self.max.max(o.max);
    }
}

/// Errors in mm, as in Table I.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct AxisErrors {
    pub x: Stat,
    pub y: Stat,
    pub z: Stat,
    #[serde(rename = "3d")]
    pub d3: Stat,
    pub samples: u64,
}

/// The `q`-quantile of sorted values by nearest rank (0 for none).
pub fn quantile(sorted: &[f64], q: f64) -> f64 {
    match sorted.len() {
        0 => 0.0,
        n => sorted[(((n - 1) as f64 * q).round() as usize).min(n - 1)],
    }
}

/// The tail of a latency or error sample: what a real-time report states, never a mean.
#[derive(Debug, Clone, Copy, Serialize, PartialEq, Default)]
pub struct Percentiles {
    pub p50: f64,
    pub p99: f64,
    pub p999: f64,
    pub max: f64,
    pub count: usize,
}

/// Sorts `v` and reads its percentiles.
pub fn percentiles(v: &mut [f64]) -> Percentiles {
    v.sort_by(f64::total_cmp);
    Percentiles {
        p50: quantile(v, 0.5),
        p99: quantile(v, 0.99),
        p999: quantile(v, 0.999),
        max: v.last().copied().unwrap_or(0.0),
        count: v.len(),
    }
}

/// A latency distribution recorded per sample in nanoseconds, 1 ns to 100 s at three
/// significant figures (an HDR histogram, preallocated): recording never allocates, so it
/// may sit in a real-time path, and memory does not grow with the length of a run. A value
/// over 100 s is recorded as 100 s.
#[derive(Debug, Clone)]
pub struct Latency(hdrhistogram::Histogram<u64>);

impl Default for Latency {
    fn default() -> Self {
        Self::new()
    }
}

impl Latency {
    pub const MAX_NS: u64 = 100_000_000_000;

    pub fn new() -> Self {
        // both bounds and the precision are constants inside the library's accepted ranges
        match hdrhistogram::Histogram::new_with_bounds(1, Self::MAX_NS, 3) {
            Ok(h) => Self(h),
            Err(e) => unreachable!("constant histogram bounds: {e:?}"),
        }
    }

    #[inline]
    pub fn record_ns(&mut self, ns: u64) {
        self.0.saturating_record(ns);
    }

    pub fn count(&self) -> u64 {
        self.0.len()
    }

    /// The value (µs) at quantile `q` (0 for an empty histogram).
    pub fn quantile_us(&self, q: f64) -> f64 {
        if self.0.is_empty() {
            return 0.0;
        }
        self.0.value_at_quantile(q) as f64 * 1e-3
    }

    pub fn figures(&self) -> LatencyFigures {
        LatencyFigures {
            p50_us: self.quantile_us(0.5),
            p99_us: self.quantile_us(0.99),
            p999_us: self.quantile_us(0.999),
            max_us: if self.0.is_empty() {
                0.0
            } else {
                self.0.max() as f64 * 1e-3
            },
            samples: self.count(),
        }
    }

    /// The distribution as (quantile, µs) points from the median out to the largest
    /// sample, for a percentile plot; the last point is the maximum at 1 − 1/n.
    pub fn curve(&self) -> Vec<[f64; 2]> {
        let n = self.count();
        if n == 0 {
            return Vec::new();
        }
        let last = 1.0 - 1.0 / n as f64;
        let mut c: Vec<[f64; 2]> = [
            0.5, 0.75, 0.9, 0.95, 0.99, 0.995, 0.999, 0.9995, 0.9999, 0.99999,
        ]
        .into_iter()
        .filter(|q| *q < last)
        .map(|q| [q, self.quantile_us(q)])
        .collect();
        c.push([last.max(0.5), self.figures().max_us]);
        c
    }

    /// Adds `other`'s samples (same bounds, so it cannot fail).
    pub fn merge(&mut self, other: &Latency) {
        let _ = self.0.add(&other.0);
    }
}

/// A latency's tail as reported (µs); the names are those of `robcap bench latency`'s JSON.
#[derive(Debug, Clone, Copy, Serialize, serde::Deserialize, PartialEq, Default)]
pub struct LatencyFigures {
    pub p50_us: f64,
    pub p99_us: f64,
    pub p999_us: f64,
    pub max_us: f64,
    pub samples: u64,
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn known_values() {
        let mut r = Running::default();
        for x in [2.0, 4.0, 4.0, 4.0, 5.0, 5.0, 7.0, 9.0] {
            r.push(x);
        }
        let s = r.summary(1.0).unwrap();
        assert_eq!(s.mean, 5.0);
        assert!((s.std - (32.0f64 / 7.0).sqrt()).abs() < 1e-12);
        assert_eq!(s.max, 9.0);
        assert!(Running::default().summary(1.0).is_none());
    }

    #[test]
    fn latency_histogram_reads_known_quantiles_within_its_precision() {
        let mut h = Latency::new();
        assert_eq!(h.figures(), LatencyFigures::default());
        // 1..=10 000 µs once each: p50 5000 µs, p99 9900 µs, p99.9 9990 µs, max 10 000 µs
        for us in 1..=10_000u64 {
            h.record_ns(us * 1000);
        }
        let f = h.figures();
        for (got, want) in [
            (f.p50_us, 5000.0),
            (f.p99_us, 9900.0),
            (f.p999_us, 9990.0),
            (f.max_us, 10_000.0),
        ] {
            assert!((got - want).abs() <= want * 1e-3 + 1e-9, "{got} vs {want}");
        }
        assert_eq!(f.samples, 10_000);
        h.record_ns(u64::MAX);
        assert!((h.figures().max_us - Latency::MAX_NS as f64 * 1e-3).abs() < 1e5);
        let mut g = Latency::new();
        g.merge(&h);
        assert_eq!(g.count(), 10_001);
    }

    #[test]
    fn percentiles_by_nearest_rank() {
        let mut v: Vec<f64> = (1..=1000).rev().map(f64::from).collect();
        let p = percentiles(&mut v);
        assert_eq!(
            (p.p50, p.p99, p.p999, p.max, p.count),
            (501.0, 990.0, 999.0, 1000.0, 1000)
        );
        assert_eq!(percentiles(&mut []), Percentiles::default());
    }

    proptest! {
        // seeded: the same cases on every run
        #![proptest_config(ProptestConfig { rng_seed: proptest::test_runner::RngSeed::Fixed(1), ..ProptestConfig::default() })]
        #[test]
        fn merge_equals_sequential(xs in proptest::collection::vec(0.0..10.0f64, 1..50), split in 0usize..50) {
            let split = split.min(xs.len());
            let mut all = Running::default();
            xs.iter().for_each(|&x| all.push(x));
            let (mut a, mut b) = (Running::default(), Running::default());
            xs[..split].iter().for_each(|&x| a.push(x));
            xs[split..].iter().for_each(|&x| b.push(x));
            a.merge(&b);
            let (s, t) = (all.summary(1.0).unwrap(), a.summary(1.0).unwrap());
            prop_assert!((s.mean - t.mean).abs() < 1e-9 && (s.std - t.std).abs() < 1e-9 && s.max == t.max);
        }
    }
}
