//! `robcap replay`: the closed loop on a recording, its summary, per-tick CSV and plots.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::config::rig::Rig;
use crate::control::{FollowConfig, SolverReport, State};
use crate::core::kinematics::N_JOINTS;
use crate::pipeline::oracle::Prediction;
use crate::sim::closed_loop::{run, LoopOptions, LoopResult};
use crate::sim::subject::Trajectory;

#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ErrorSummary {
    pub mean: f64,
    pub p95: f64,
    pub max: f64,
}

/// The figures of one run (ratios are of the robot's configured limits).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Metrics {
    pub frames: usize,
    pub ticks: usize,
    pub duration_s: f64,
    pub in_nominal_fraction: f64,
    pub in_operational_fraction: f64,
    pub visible_fraction: f64,
    pub centring_error_mm: ErrorSummary,
    pub limit_violations: usize,
    pub max_joint_speed_ratio: f64,
    pub max_joint_accel_ratio: f64,
    pub max_joint_jerk_ratio: f64,
    pub min_joint_limit_margin_deg: f64,
    pub min_separation_m: f64,
    pub states: BTreeMap<String, f64>,
    /// Ticks whose QP was skipped exactly, solved, or fell back.
    pub qp_unconstrained: usize,
    pub qp_solved: usize,
    pub qp_fallback: usize,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    #[serde(flatten)]
    pub follow: Metrics,
    pub standing_still: Metrics,
    /// The best the arm could do knowing the whole recording (`--oracle`), the same keys.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub oracle: Option<Metrics>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub oracle_report: Option<crate::pipeline::oracle::OracleReport>,
    /// The controller's in-nominal fraction as a fraction of the oracle's.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub follow_of_oracle: Option<f64>,
}

/// The oracle on a subject, sampled at the robot cycle — the one yardstick `replay` and
/// `tune` both measure against: planned from standing still and from the controller's own
/// set-points (`follow`), or with `opts.receding_horizon_s` re-planned from the past alone.
pub fn oracle_run(
    rig: &Rig,
    cfg: &FollowConfig,
    traj: &Trajectory,
    follow: &LoopResult,
    opts: &crate::pipeline::oracle::OracleOptions,
) -> (LoopResult, Metrics, crate::pipeline::oracle::OracleReport) {
    let (spline, report) = match opts.receding_horizon_s {
        Some(h) => crate::pipeline::oracle::plan_receding(rig, cfg, traj, opts, h),
        None => {
            let controller: Vec<[f64; N_JOINTS]> =
                follow.records.iter().map(|r| r.setpoint.q).collect();
            crate::pipeline::oracle::plan(rig, cfg, traj, Some(&controller), opts)
        }
    };
    let r = crate::pipeline::oracle::sample(rig, traj, &spline, opts.mocap_seed);
    let m = metrics(rig, traj, &r);
    (r, m, report)
}

/// Adds the oracle ([`oracle_run`]) to a replay's summary; `None` if its plan was
/// interrupted (`opts.stop`): then only its report, marked `interrupted`, is added.
pub fn add_oracle(
    summary: &mut Summary,
    rig: &Rig,
    cfg: &FollowConfig,
    traj: &Trajectory,
    follow: &LoopResult,
    opts: &crate::pipeline::oracle::OracleOptions,
) -> Option<LoopResult> {
    let (r, m, report) = oracle_run(rig, cfg, traj, follow, opts);
    let interrupted = report.interrupted;
    summary.oracle_report = Some(report);
    if interrupted {
        return None;
    }
    summary.follow_of_oracle = (m.in_nominal_fraction > 0.0)
        .then(|| summary.follow.in_nominal_fraction / m.in_nominal_fraction);
    summary.oracle = Some(m);
    Some(r)
}

/// Reduces a run to its figures.
pub fn metrics(rig: &Rig, traj: &Trajectory, r: &LoopResult) -> Metrics {
    let with_truth: Vec<_> = r.records.iter().filter(|x| x.marker_c.is_some()).collect();
    let n = with_truth.len().max(1) as f64;
    let mut errs: Vec<f64> = with_truth
        .iter()
        .filter_map(|x| x.centring_error_m)
        .map(|e| e * 1e3)
        .collect();
    errs.sort_by(f64::total_cmp);
    let (mut vmax, mut amax, mut jmax, mut margin, mut violations) =
        (0.0f64, 0.0f64, 0.0f64, f64::INFINITY, 0usize);
    for rec in &r.records {
        let mut bad = !rig.chain.within_limits(&rec.setpoint.q);
        for i in 0..N_JOINTS {
            let l = &rig.chain.joints[i].limits;
            let (sv, sa, sj) = (
                rec.setpoint.qd[i].abs() / l.vel_rad_s,
                rec.setpoint.qdd[i].abs() / l.acc_rad_s2,
                rec.jerk[i].abs() / l.jerk_rad_s3,
            );
            vmax = vmax.max(sv);
            amax = amax.max(sa);
            jmax = jmax.max(sj);
            bad |= sv > 1.0 + 1e-9 || sa > 1.0 + 1e-9 || sj > 1.0 + 1e-6;
        }
        margin = margin.min(rig.chain.limit_margin(&rec.setpoint.q).1);
        violations += bad as usize;
    }
    let mut states: BTreeMap<String, f64> = State::ALL
        .iter()
        .map(|s| (s.name().to_string(), 0.0))
        .collect();
    for rec in &r.records {
        *states.entry(rec.state.name().to_string()).or_insert(0.0) += r.cycle_s;
    }
    let count = |f: fn(&SolverReport) -> bool| r.records.iter().filter(|x| f(&x.solver)).count();
    Metrics {
        frames: traj.positions.len(),
        ticks: r.records.len(),
        duration_s: r.records.len() as f64 * r.cycle_s,
        in_nominal_fraction: with_truth.iter().filter(|x| x.in_nominal).count() as f64 / n,
        in_operational_fraction: with_truth.iter().filter(|x| x.in_operational).count() as f64 / n,
        visible_fraction: if r.exposures > 0 {
            r.seen as f64 / r.exposures as f64
        } else {
            0.0
        },
        centring_error_mm: ErrorSummary {
            mean: errs.iter().sum::<f64>() / errs.len().max(1) as f64,
            p95: crate::core::stats::quantile(&errs, 0.95),
            max: errs.last().copied().unwrap_or(0.0),
        },
        limit_violations: violations,
        max_joint_speed_ratio: vmax,
        max_joint_accel_ratio: amax,
        max_joint_jerk_ratio: jmax,
        min_joint_limit_margin_deg: margin.to_degrees(),
        min_separation_m: with_truth
            .iter()
            .filter_map(|x| x.separation_m)
            .fold(f64::INFINITY, f64::min),
        states,
        qp_unconstrained: count(|s| matches!(s, SolverReport::Unconstrained)),
        qp_solved: count(|s| matches!(s, SolverReport::Solved { .. })),
        qp_fallback: count(|s| matches!(s, SolverReport::Fallback)),
    }
}

/// Runs the follow loop and the standing-still comparison.
pub fn replay(
    rig: &Rig,
    cfg: &FollowConfig,
    traj: &Trajectory,
    opts: &LoopOptions,
) -> (Summary, LoopResult, LoopResult) {
    let follow = run(rig, cfg, traj, opts);
    let still = run(
        rig,
        cfg,
        traj,
        &LoopOptions {
            follow: false,
            ..opts.clone()
        },
    );
    let summary = Summary {
        follow: metrics(rig, traj, &follow),
        standing_still: metrics(rig, traj, &still),
        oracle: None,
        oracle_report: None,
        follow_of_oracle: None,
    };
    (summary, follow, still)
}

/// The summary as `robcap replay` prints it (`cpu_s`: the wall time the two runs took).
pub fn render(summary: &Summary, cpu_s: f64) -> String {
    let f = &summary.follow;
    let s = &summary.standing_still;
    let or = summary.oracle.as_ref();
    let mut o = String::from("                         following   standing still");
    if or.is_some() {
        o += "   oracle";
    }
    o += "\n";
    for (name, get) in [
        (
            "inside nominal volume",
            (|m| m.in_nominal_fraction) as fn(&Metrics) -> f64,
        ),
        ("inside operational", |m| m.in_operational_fraction),
        ("marker visible", |m| m.visible_fraction),
    ] {
        let _ = write!(
            o,
            "{name:<24} {:>8.1} %   {:>8.1} %",
            100.0 * get(f),
            100.0 * get(s)
        );
        if let Some(m) = or {
            let _ = write!(o, "   {:>6.1} %", 100.0 * get(m));
        }
        o += "\n";
    }
    let _ = write!(
        o,
        "centring error mean      {:>8.0} mm  {:>8.0} mm",
        f.centring_error_mm.mean, s.centring_error_mm.mean
    );
    if let Some(m) = or {
        let _ = write!(o, "   {:>6.0} mm", m.centring_error_mm.mean);
    }
    o += "\n";
    if let (Some(m), Some(r)) = (or, summary.follow_of_oracle) {
        let which = match &summary.oracle_report {
            Some(rep) if rep.held_until_s > 0.0 => {
                // to the millisecond, without trailing zeros: knots may be finer than 0.1 s
                format!(
                    "the causal oracle (held until {} s)",
                    (rep.held_until_s * 1e3).round() / 1e3
                )
            }
            Some(crate::pipeline::oracle::OracleReport {
                receding_horizon_s: Some(h),
                prediction,
                ..
            }) => match prediction {
                Some(Prediction::Acceleration) => {
                    format!("the receding-horizon planner ({h} s, predicting the acceleration)")
                }
                Some(Prediction::Truth) => {
                    format!("the receding-horizon planner ({h} s, told the future)")
                }
                _ => format!("the receding-horizon planner ({h} s)"),
            },
            _ => "the oracle".to_string(),
        };
        let _ = writeln!(
            o,
            "following keeps the marker inside the nominal volume {:.0} % as often as {which} ({:.3} of {:.3}); the oracle: {} limit violations, peak speed {:.2}, acceleration {:.2}, jerk {:.2} of the limits",
            100.0 * r,
            f.in_nominal_fraction,
            m.in_nominal_fraction,
            m.limit_violations,
            m.max_joint_speed_ratio,
            m.max_joint_accel_ratio,
            m.max_joint_jerk_ratio
        );
    }
    let _ = writeln!(
        o,
        "centring error p95 / max {:>5.0} / {:<5.0} mm {:>5.0} / {:<5.0} mm",
        f.centring_error_mm.p95,
        f.centring_error_mm.max,
        s.centring_error_mm.p95,
        s.centring_error_mm.max
    );
    let _ = writeln!(o, "limits: {} violations; peak speed {:.2}, acceleration {:.2}, jerk {:.2} of the limits; closest joint {:.1}° from a limit; closest approach {:.2} m", f.limit_violations, f.max_joint_speed_ratio, f.max_joint_accel_ratio, f.max_joint_jerk_ratio, f.min_joint_limit_margin_deg, f.min_separation_m);
    let _ = writeln!(
        o,
        "states: {}",
        f.states
            .iter()
            .filter(|(_, v)| **v > 0.0)
            .map(|(k, v)| format!("{k} {v:.2} s"))
            .collect::<Vec<_>>()
            .join(", ")
    );
    let _ = writeln!(
        o,
        "QP: {} ticks unconstrained (solver skipped), {} solved, {} fell back",
        f.qp_unconstrained, f.qp_solved, f.qp_fallback
    );
    let _ = write!(
        o,
        "simulated {:.1} s in {:.2} s of CPU ({:.0}× real time)",
        f.duration_s,
        cpu_s,
        f.duration_s / cpu_s.max(1e-9)
    );
    o
}

/// The per-tick CSV: time, state, true marker in C (mm), centring error (mm), set-point (deg).
pub fn ticks_csv(r: &LoopResult) -> Result<String, csv::Error> {
    let mut header: Vec<String> = [
        "t_s",
        "state",
        "solver",
        "marker_x_mm",
        "marker_y_mm",
        "marker_z_mm",
        "in_nominal",
        "centring_error_mm",
    ]
    .map(String::from)
    .to_vec();
    header.extend((1..=N_JOINTS).map(|i| format!("a{i}_deg")));
    header.extend((1..=N_JOINTS).map(|i| format!("a{i}_deg_s")));
    let mut t = crate::io::csv::Table::new(&header)?;
    let mut row: Vec<String> = Vec::with_capacity(header.len());
    for rec in &r.records {
        let solver = match rec.solver {
            SolverReport::None => "none",
            SolverReport::Unconstrained => "unconstrained",
            SolverReport::Solved { .. } => "solved",
            SolverReport::Fallback => "fallback",
        };
        row.clear();
        row.extend([
            format!("{:.4}", rec.t),
            rec.state.name().to_string(),
            solver.to_string(),
        ]);
        match rec.marker_c {
            Some(p) => row.extend([
                format!("{:.2}", p.x * 1e3),
                format!("{:.2}", p.y * 1e3),
                format!("{:.2}", p.z * 1e3),
                (rec.in_nominal as u8).to_string(),
                format!("{:.2}", rec.centring_error_m.unwrap_or(0.0) * 1e3),
            ]),
            None => row.extend(std::iter::repeat_n(String::new(), 5)),
        }
        row.extend(
            rec.setpoint
                .q
                .iter()
                .map(|v| format!("{:.5}", v.to_degrees())),
        );
        row.extend(
            rec.setpoint
                .qd
                .iter()
                .map(|v| format!("{:.5}", v.to_degrees())),
        );
        t.row(&row)?;
    }
    t.finish()
}

/// The three plots a person looks at: the marker's path in C against the nominal box, the
/// centring error over time (following vs standing still, and the oracle's when it was
/// planned), the joints against their limits.
pub fn plots(
    dir: &Path,
    rig: &Rig,
    follow: &LoopResult,
    still: &LoopResult,
    oracle: Option<&LoopResult>,
) -> Result<Vec<PathBuf>, crate::io::OutputError> {
    plots_inner(dir, rig, follow, still, oracle).map_err(|e| crate::io::OutputError::new(dir, e))
}

/// The oracle's colour in every plot.
const ORACLE: plotters::style::RGBColor = plotters::style::RGBColor(150, 80, 200);

/// The runs drawn, each in its colour: the oracle under the others (it is the reference).
fn runs<'a>(
    still: &'a LoopResult,
    follow: &'a LoopResult,
    oracle: Option<&'a LoopResult>,
) -> Vec<(&'a LoopResult, plotters::style::RGBColor, &'static str)> {
    use plotters::style::RGBColor;
    let mut v = Vec::with_capacity(3);
    if let Some(o) = oracle {
        v.push((o, ORACLE, "oracle (knows the whole recording)"));
    }
    v.push((still, RGBColor(200, 60, 60), "bar standing still"));
    v.push((follow, RGBColor(0, 140, 0), "bar following"));
    v
}

/// One line per run (oracle, standing still, following), of the points `point` gives for
/// its ticks, with its legend entry.
fn draw_runs<DB: plotters::prelude::DrawingBackend>(
    chart: &mut plotters::prelude::ChartContext<
        '_,
        DB,
        plotters::prelude::Cartesian2d<
            plotters::coord::types::RangedCoordf64,
            plotters::coord::types::RangedCoordf64,
        >,
    >,
    still: &LoopResult,
    follow: &LoopResult,
    oracle: Option<&LoopResult>,
    point: impl Fn(&crate::sim::closed_loop::TickRecord) -> Option<(f64, f64)>,
) -> Result<(), String> {
    use plotters::prelude::*;
    for (r, colour, label) in runs(still, follow, oracle) {
        let pts: Vec<(f64, f64)> = r.records.iter().filter_map(&point).collect();
        chart
            .draw_series(LineSeries::new(pts, colour))
            .map_err(|e| e.to_string())?
            .label(label)
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], colour));
    }
    Ok(())
}

fn plots_inner(
    dir: &Path,
    rig: &Rig,
    follow: &LoopResult,
    still: &LoopResult,
    oracle: Option<&LoopResult>,
) -> Result<Vec<PathBuf>, String> {
    use plotters::prelude::*;
    super::plots::register_font();
    let e = |e: DrawingAreaErrorKind<_>| e.to_string();
    let mut out = Vec::new();

    let path = dir.join("marker_path.png");
    let tmp = crate::io::TempFile::new(&path).map_err(|e| e.to_string())?;
    {
        let root = BitMapBackend::new(&tmp.path, (900, 900)).into_drawing_area();
        root.fill(&WHITE).map_err(e)?;
        let mut chart = ChartBuilder::on(&root)
            .caption("Marker in the camera frame (top view)", ("sans-serif", 22))
            .margin(15)
            .x_label_area_size(40)
            .y_label_area_size(50)
            .build_cartesian_2d(-4.0f64..4.0, 0.0f64..10.0)
            .map_err(e)?;
        chart
            .configure_mesh()
            .x_desc("x along the bar (m)")
            .y_desc("depth z (m)")
            .draw()
            .map_err(e)?;
        for (vol, colour, label) in [
            (
                &rig.mocap.operational,
                RGBColor(170, 195, 240),
                "operational",
            ),
            (&rig.mocap.nominal, RGBColor(40, 70, 160), "nominal"),
        ] {
            let c = vol.corners();
            let (x0, x1) = (
                c.iter().map(|p| p.x).fold(f64::INFINITY, f64::min),
                c.iter().map(|p| p.x).fold(f64::NEG_INFINITY, f64::max),
            );
            let (z0, z1) = (
                c.iter().map(|p| p.z).fold(f64::INFINITY, f64::min),
                c.iter().map(|p| p.z).fold(f64::NEG_INFINITY, f64::max),
            );
            chart
                .draw_series(std::iter::once(Rectangle::new(
                    [(x0, z0), (x1, z1)],
                    colour.stroke_width(2),
                )))
                .map_err(e)?
                .label(label)
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], colour));
        }
        draw_runs(&mut chart, still, follow, oracle, |x| {
            x.marker_c.map(|p| (p.x, p.z))
        })?;
        super::plots::legend(&mut chart)?;
        root.present().map_err(e)?;
    }
    tmp.commit().map_err(|e| e.to_string())?;
    out.push(path);

    let path = dir.join("centring_error.png");
    let tmp = crate::io::TempFile::new(&path).map_err(|e| e.to_string())?;
    {
        let root = BitMapBackend::new(&tmp.path, (1100, 500)).into_drawing_area();
        root.fill(&WHITE).map_err(e)?;
        let t_max = follow.records.last().map_or(1.0, |r| r.t).max(0.01);
        let y_max = follow
            .records
            .iter()
            .chain(&still.records)
            .chain(oracle.iter().flat_map(|o| &o.records))
            .filter_map(|r| r.centring_error_m)
            .fold(0.1f64, f64::max)
            * 1e3
            * 1.05;
        let mut chart = ChartBuilder::on(&root)
            .caption(
                "Distance of the marker from the nominal volume's centre",
                ("sans-serif", 22),
            )
            .margin(15)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(
                super::plots::axis_range(0.0, t_max),
                super::plots::axis_range(0.0, y_max),
            )
            .map_err(e)?;
        chart
            .configure_mesh()
            .x_desc("time (s)")
            .y_desc("centring error (mm)")
            .draw()
            .map_err(e)?;
        draw_runs(&mut chart, still, follow, oracle, |x| {
            x.centring_error_m.map(|v| (x.t, v * 1e3))
        })?;
        super::plots::legend(&mut chart)?;
        root.present().map_err(e)?;
    }
    tmp.commit().map_err(|e| e.to_string())?;
    out.push(path);

    let path = dir.join("joints.png");
    let tmp = crate::io::TempFile::new(&path).map_err(|e| e.to_string())?;
    {
        let root = BitMapBackend::new(&tmp.path, (1200, 900)).into_drawing_area();
        root.fill(&WHITE).map_err(e)?;
        let t_max = follow.records.last().map_or(1.0, |r| r.t).max(0.01);
        for (i, panel) in root.split_evenly((3, 2)).iter().enumerate() {
            let l = &rig.chain.joints[i].limits;
            let (lo, hi) = (l.min_rad.to_degrees(), l.max_rad.to_degrees());
            let pad = (hi - lo) * 0.05;
            let mut chart = ChartBuilder::on(panel)
                .caption(
                    format!("{} set-point (deg) and limits", rig.chain.joints[i].name),
                    ("sans-serif", 16),
                )
                .margin(8)
                .x_label_area_size(30)
                .y_label_area_size(50)
                .build_cartesian_2d(
                    super::plots::axis_range(0.0, t_max),
                    super::plots::axis_range(lo - pad, hi + pad),
                )
                .map_err(e)?;
            chart
                .configure_mesh()
                .x_desc("time (s)")
                .draw()
                .map_err(e)?;
            for lim in [lo, hi] {
                chart
                    .draw_series(LineSeries::new(
                        [(0.0, lim), (t_max, lim)],
                        RED.stroke_width(2),
                    ))
                    .map_err(e)?;
            }
            if let Some(o) = oracle {
                chart
                    .draw_series(LineSeries::new(
                        o.records
                            .iter()
                            .map(|r| (r.t, r.setpoint.q[i].to_degrees())),
                        ORACLE,
                    ))
                    .map_err(e)?
                    .label("oracle")
                    .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], ORACLE));
            }
            chart
                .draw_series(LineSeries::new(
                    follow
                        .records
                        .iter()
                        .map(|r| (r.t, r.setpoint.q[i].to_degrees())),
                    BLUE,
                ))
                .map_err(e)?
                .label("following")
                .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BLUE));
            if oracle.is_some() {
                super::plots::legend(&mut chart)?;
            }
        }
        root.present().map_err(e)?;
    }
    tmp.commit().map_err(|e| e.to_string())?;
    out.push(path);
    Ok(out)
}
