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
            .build_cartesian_2d(0.0..t_max, lo..hi)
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
        .build_cartesian_2d(-25.0..x_max, 0.0..y_max)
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
