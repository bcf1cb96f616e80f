//! Table I as Markdown.

use std::fmt::Write as _;

use super::evaluate::Report;
use crate::core::stats::AxisErrors;

fn block(e: Option<&AxisErrors>) -> [[String; 4]; 3] {
    let f = |v: f64| format!("{v:.2}");
    match e {
        None => std::array::from_fn(|_| std::array::from_fn(|_| "–".to_string())),
        Some(e) => {
            let cols = [e.x, e.y, e.z, e.d3];
            [
                cols.map(|s| f(s.mean)),
                cols.map(|s| f(s.std)),
                cols.map(|s| f(s.max)),
            ]
        }
    }
}

/// The paper's Table I for this evaluation, plus the paper's own numbers for comparison.
pub fn table1(r: &Report) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# Table I — 3D reconstruction error (mm)\n");
    let _ = writeln!(s, "Pipeline: `{}`  ", r.pipeline);
    let _ = writeln!(
        s,
        "Acquisitions used: {}, rejected: {}\n",
        r.acquisitions.used,
        r.acquisitions.rejected.len()
    );
    let nc = r.calibration.as_ref().map_or("–".to_string(), |c| {
        format!("{} ({} points, {})", c.nc, c.points, c.model)
    });
    let _ = writeln!(s, "| error (mm) | x | y | z | 3D | x | y | z | 3D |");
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|");
    let _ = writeln!(
        s,
        "| | **without calibration** | | | | **with calibration, NC = {nc}** | | | |"
    );
    let u = block(r.uncalibrated.as_ref());
    let c = block(r.calibrated.as_ref());
    for (i, name) in ["mean", "std", "max"].iter().enumerate() {
        let _ = writeln!(
            s,
            "| {name} | {} | {} |",
            u[i].join(" | "),
            c[i].join(" | ")
        );
    }
    let _ = writeln!(
        s,
        "\nCalibrated errors above exclude the calibration acquisitions{}.",
        r.calibration.as_ref().map_or(String::new(), |c| format!(
            " ({})",
            c.acquisitions.join(", ")
        ))
    );
    if let Some(i) = r.uncertainty.as_ref().and_then(|u| u.calibrated) {
        let _ = writeln!(
            s,
            "- calibrated 3D error {:.2} mm, 95 % interval {:.2}–{:.2} mm (bootstrap over the held-out acquisitions)",
            i.mean_mm, i.ci95_mm[0], i.ci95_mm[1]
        );
    }
    if let Some(m) = &r.model_selection {
        let c = &m.chosen;
        let _ = writeln!(
            s,
            "- chosen by cross-validation: smoothing ±{} frames ({:.2} s), {} calibration, {} loss — {}",
            c.smooth_frames, c.smooth_s, c.model, c.robust, m.why
        );
    }
    if let Some(n) = &r.model_selection_note {
        let _ = writeln!(s, "- {n}");
    }
    if let Some(sm) = &r.smoothing {
        if sm.frames > 0 {
            let _ = writeln!(
                s,
                "- smoothing ±{} frames can bias a fast-accelerating bar by up to {:.3} mm (95th percentile {:.3} mm)",
                sm.frames, sm.bias_max_mm, sm.bias_p95_mm
            );
        }
    }
    for (title, e) in [
        (
            "calibrated, every acquisition including the calibration one (the paper's way)",
            &r.calibrated_all,
        ),
        (
            "calibrated, the calibration acquisition alone",
            &r.calibration_acquisition,
        ),
    ] {
        if let Some(e) = e {
            let _ = writeln!(
                s,
                "- {title}: 3D {:.2} ± {:.2} mm (max {:.2})",
                e.d3.mean, e.d3.std, e.d3.max
            );
        }
    }
    if let Some(t) = &r.against_truth {
        let _ = writeln!(
            s,
            "\nAgainst simulated ground truth (held-out acquisitions):"
        );
        for (title, e) in [
            ("fixed Mocap", &t.fixed_mocap),
            ("uncalibrated", &t.uncalibrated),
            ("calibrated", &t.calibrated),
        ] {
            if let Some(e) = e {
                let _ = writeln!(
                    s,
                    "- {title}: 3D {:.2} ± {:.2} mm (max {:.2})",
                    e.d3.mean, e.d3.std, e.d3.max
                );
            }
        }
    }
    if !r.nc_sweep.is_empty() {
        let _ = writeln!(
            s,
            "\n## Fig. 4 — NC sweep (3D error, mm)\n\n| NC | mean | std | max |\n|---|---|---|---|"
        );
        for p in &r.nc_sweep {
            match (p.mean, p.std, p.max) {
                (Some(m), Some(sd), Some(mx)) => {
                    let _ = writeln!(s, "| {} | {m:.2} | {sd:.2} | {mx:.2} |", p.nc);
                }
                _ => {
                    let _ = writeln!(
                        s,
                        "| {} | refused: {} | | |",
                        p.nc,
                        p.error.as_deref().unwrap_or("no data")
                    );
                }
            }
        }
    }
    if let Some(e) = &r.calibration_error {
        let _ = writeln!(s, "\nCalibration not applied: {e}");
    }
    for rej in &r.acquisitions.rejected {
        let _ = writeln!(s, "- rejected {}: {}", rej.name, rej.reason);
    }
    let _ = writeln!(s, "\nThe paper (Table I, 140 acquisitions × 4 markers): without calibration 3D 9.7 ± 4.1 mm (max 22.8); with calibration NC = 100: 3.9 ± 0.8 mm (max 7.2).");
    s
}
