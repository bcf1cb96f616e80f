//! The paper's detection filter and gap filling.

use nalgebra::Vector3;

/// Fraction of frames in which a track is present (0 for an empty track).
pub fn presence(track: &[Option<Vector3<f64>>]) -> f64 {
    if track.is_empty() {
        return 0.0;
    }
    track.iter().filter(|p| p.is_some()).count() as f64 / track.len() as f64
}

/// A track with every gap filled: linear interpolation between the samples around an interior
/// gap, the nearest sample held before the first and after the last. `None` when the track
/// has no sample at all.
pub fn fill_linear(track: &[Option<Vector3<f64>>]) -> Option<Vec<Vector3<f64>>> {
    let first = track.iter().position(Option::is_some)?;
    let mut out = Vec::with_capacity(track.len());
    let mut prev = (first, track[first]?);
    for (i, p) in track.iter().enumerate() {
        match p {
            Some(v) => {
                // fill the gap (prev.0, i) now that its right end is known
                let gap = i - prev.0;
                for k in 1..gap {
                    let s = k as f64 / gap as f64;
                    out.push(prev.1 + (v - prev.1) * s);
                }
                out.push(*v);
                prev = (i, *v);
            }
            None if i < first => out.push(prev.1),
            None => {}
        }
    }
    out.resize(track.len(), prev.1);
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn s(x: f64) -> Option<Vector3<f64>> {
        Some(Vector3::new(x, 2.0 * x, -x))
    }

    #[test]
    fn fills_interior_and_ends() {
        let t = vec![None, s(1.0), None, None, s(4.0), None];
        let f = fill_linear(&t).unwrap();
        let xs: Vec<f64> = f.iter().map(|v| v.x).collect();
        assert_eq!(xs, vec![1.0, 1.0, 2.0, 3.0, 4.0, 4.0]);
        assert_eq!(f[2].y, 4.0);
        assert!(fill_linear(&[None, None]).is_none());
        assert_eq!(presence(&t), 2.0 / 6.0);
    }

    proptest! {
        // seeded: the same cases on every run
        #![proptest_config(ProptestConfig { rng_seed: proptest::test_runner::RngSeed::Fixed(1), ..ProptestConfig::default() })]
        #[test]
        fn filled_tracks_keep_samples_and_length(mask in proptest::collection::vec(any::<bool>(), 1..80)) {
            let t: Vec<_> = mask.iter().enumerate().map(|(i, &m)| if m { s(i as f64) } else { None }).collect();
            match fill_linear(&t) {
                None => prop_assert!(mask.iter().all(|m| !m)),
                Some(f) => {
                    prop_assert_eq!(f.len(), t.len());
                    for (a, b) in t.iter().zip(&f) {
                        if let Some(a) = a { prop_assert_eq!(a, b); }
                    }
                    // a line sampled with gaps is restored exactly between its first and last sample
                    let first = mask.iter().position(|&m| m).unwrap();
                    let last = mask.iter().rposition(|&m| m).unwrap();
                    for (i, v) in f.iter().enumerate().take(last + 1).skip(first) {
                        prop_assert!((v.x - i as f64).abs() < 1e-9);
                    }
                }
            }
        }
    }
}
