//! SVG plots (plotters): the Fig. 3 overlay and the Fig. 4 NC sweep.

use std::path::Path;

use plotters::prelude::*;

use super::evaluate::{Overlay, SweepPoint};

/// The legend of every plot: the series' labels in a white box with a black border.
pub fn legend<'a, DB: DrawingBackend + 'a, CT: plotters::coord::CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
) -> Result<(), String> {
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(|e| e.to_string())
}

/// DejaVu Sans (see data/README.md), so that bitmap plots draw text on any machine.
const FONT: &[u8] = include_bytes!("../../data/fonts/DejaVuSans.ttf");

/// Registers the embedded font as "sans-serif" for the bitmap backend (once).
pub fn register_font() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        if plotters::style::register_font("sans-serif", FontStyle::Normal, FONT).is_err() {
            tracing::warn!("the embedded font could not be loaded; PNG plots will lack text");
        }
    });
}

/// An axis range plotters can draw, from bounds computed from data: finite, ordered, not
/// empty and within ±1e12. plotters looks for tick positions for ever on an infinite or NaN
/// range (a replay whose centring error had overflowed to infinity hung writing its plot), so
/// every chart built from data takes its ranges from here; data beyond are drawn clipped.
pub fn axis_range(lo: f64, hi: f64) -> std::ops::Range<f64> {
    const LIMIT: f64 = 1e12;
    let bound = |v: f64, otherwise: f64| {
        if v.is_nan() {
            otherwise
        } else {
            v.clamp(-LIMIT, LIMIT)
        }
    };
    let (a, b) = (bound(lo, 0.0), bound(hi, 1.0));
    let (lo, hi) = (a.min(b), a.max(b));
    let least = 1e-9 * lo.abs().max(hi.abs()).max(1.0);
    if hi - lo < least {
        lo..lo + least
    } else {
        lo..hi
    }
}

fn range(vals: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = vals
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let pad = ((hi - lo) * 0.05).max(1.0);
    (lo - pad, hi + pad)
}

/// Fig. 3: one marker's x, y, z (mm) over time, fixed Mocap vs RobCap before and after
/// calibration.
pub fn overlay(path: &Path, o: &Overlay, marker: &str) -> Result<(), crate::io::OutputError> {
    crate::io::draw_atomically(path, |tmp| overlay_inner(tmp, o, marker))
}

fn overlay_inner(path: &Path, o: &Overlay, marker: &str) -> Result<(), String> {
    register_font();
    let root = SVGBackend::new(path, (1000, 900)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let root = root
        .titled(
            &format!(
                "Fig. 3 — {marker} in {} (fixed Mocap vs RobCap)",
                o.acquisition
            ),
            ("sans-serif", 22),
        )
        .map_err(|e| e.to_string())?;
    let panels = root.split_evenly((3, 1));
    let t_max = o.time_s.last().copied().unwrap_or(1.0).max(1e-3);
    for (axis, panel) in panels.iter().enumerate() {
        let series = |v: &Vec<nalgebra::Vector3<f64>>| -> Vec<(f64, f64)> {
            o.time_s
                .iter()
                .zip(v)
                .map(|(t, p)| (*t, p[axis] * 1e3))
                .collect()
        };
        let fixed = series(&o.fixed);
        let unc = series(&o.uncalibrated);
        let cal = series(&o.calibrated);
        let (lo, hi) = range(fixed.iter().chain(&unc).chain(&cal).map(|p| p.1));
        let name = ["x", "y", "z"][axis];
        let mut chart = ChartBuilder::on(panel)
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(70)
            .build_cartesian_2d(axis_range(0.0, t_max), axis_range(lo, hi))
            .map_err(|e| e.to_string())?;
        chart
            .configure_mesh()
            .x_desc("time (s)")
            .y_desc(format!("{name} (mm)"))
            .draw()
            .map_err(|e| e.to_string())?;
        chart
            .draw_series(LineSeries::new(fixed, BLUE.stroke_width(2)))
            .map_err(|e| e.to_string())?
            .label("fixed Mocap")
            .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BLUE));
        chart
            .draw_series(LineSeries::new(unc, RED))
            .map_err(|e| e.to_string())?
            .label("RobCap, uncalibrated")
            .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], RED));
        if cal.iter().any(|p| p.1.is_finite()) {
            let green = RGBColor(0, 150, 0);
            chart
                .draw_series(LineSeries::new(cal, green))
                .map_err(|e| e.to_string())?
                .label("RobCap, calibrated")
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], green));
        }
        legend(&mut chart)?;
    }
    root.present().map_err(|e| e.to_string())
}

/// Fig. 4: 3D error (mean ± std, and max) against NC.
pub fn nc_sweep(path: &Path, sweep: &[SweepPoint]) -> Result<(), crate::io::OutputError> {
    crate::io::draw_atomically(path, |tmp| nc_sweep_inner(tmp, sweep))
}

fn nc_sweep_inner(path: &Path, sweep: &[SweepPoint]) -> Result<(), String> {
    register_font();
    let pts: Vec<(f64, f64, f64, f64)> = sweep
        .iter()
        .filter_map(|p| Some((p.nc as f64, p.mean?, p.std?, p.max?)))
        .collect();
    let root = SVGBackend::new(path, (800, 500)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let x_max = sweep.iter().map(|p| p.nc).max().unwrap_or(1) as f64 + 25.0;
    let y_max = pts.iter().map(|p| p.3.max(p.1 + p.2)).fold(1.0, f64::max) * 1.1;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "Fig. 4 — influence of the calibration length NC",
            ("sans-serif", 22),
        )
        .margin(15)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(axis_range(-25.0, x_max), axis_range(0.0, y_max))
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc("NC (calibration frames)")
        .y_desc("3D error (mm)")
        .draw()
        .map_err(|e| e.to_string())?;
    chart
        .draw_series(pts.iter().map(|&(x, m, s, _)| {
            ErrorBar::new_vertical(x, (m - s).max(0.0), m, m + s, BLUE.filled(), 12)
        }))
        .map_err(|e| e.to_string())?
        .label("mean ± std")
        .legend(|(x, y)| Circle::new((x + 10, y), 4, BLUE.filled()));
    chart
        .draw_series(pts.iter().map(|&(x, _, _, mx)| Cross::new((x, mx), 5, RED)))
        .map_err(|e| e.to_string())?
        .label("max")
        .legend(|(x, y)| Cross::new((x + 10, y), 5, RED));
    legend(&mut chart)?;
    root.present().map_err(|e| e.to_string())
}

#[cfg(test)]
mod tests {
    use super::axis_range;
    use plotters::prelude::*;
    use proptest::prelude::*;

    /// Draws a chart with its mesh (where plotters computes the ticks) on the range.
    fn draw(x: std::ops::Range<f64>, y: std::ops::Range<f64>) {
        super::register_font();
        let mut buf = vec![0u8; 200 * 100 * 3];
        let root = BitMapBackend::with_buffer(&mut buf, (200, 100)).into_drawing_area();
        let mut ch = ChartBuilder::on(&root)
            .x_label_area_size(20)
            .y_label_area_size(30)
            .build_cartesian_2d(x, y)
            .unwrap();
        ch.configure_mesh().draw().unwrap();
        root.present().unwrap();
    }

    fn special() -> impl Strategy<Value = f64> {
        prop_oneof![
            Just(f64::NAN),
            Just(f64::INFINITY),
            Just(f64::NEG_INFINITY),
            Just(f64::MAX),
            Just(-1e300),
            Just(0.0),
            Just(1e-300),
            Just(1e12),
            -1e15..1e15f64,
            -10.0..10.0f64,
        ]
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 200, rng_seed: proptest::test_runner::RngSeed::Fixed(7), ..ProptestConfig::default() })]
        /// Whatever the data gave, the range is finite, ordered, not empty, within the
        /// limit, holds the bounds it was given where they were drawable, and plotters
        /// draws it (it hung on an infinite one).
        #[test]
        fn any_bounds_give_a_range_plotters_draws(lo in special(), hi in special()) {
            let r = axis_range(lo, hi);
            prop_assert!(r.start.is_finite() && r.end.is_finite());
            prop_assert!(r.start < r.end, "{r:?}");
            prop_assert!(r.start >= -1e12 && r.end <= 1e12 * (1.0 + 1e-8), "{r:?}");
            if lo.is_finite() && hi.is_finite() && lo.abs() <= 1e12 && hi.abs() <= 1e12 && hi - lo > 1e-3 {
                prop_assert_eq!(r.clone(), lo..hi);
            }
            draw(r.clone(), r);
        }
    }
}
