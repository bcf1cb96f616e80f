//! `robcap tune`: search the follow controller's tunables on recorded movements.

use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};

use super::{CliError, CliResult, UpArg};
use crate::config::rig::Rig;
use crate::control::FollowSettings;
use crate::pipeline::tune::{params, score, search, Case, Scored, Weights};

#[derive(clap::Args, Debug)]
// recordings or synthetic subjects (or both), named as such when neither is given
#[command(group(clap::ArgGroup::new("training").required(true).multiple(true).args(["trajectories", "synthetic"])))]
pub struct Args {
    /// Recordings to tune on (C3D or CSV files, or folders of them: every .c3d and .csv
    /// entry, not descending into sub-folders; one that cannot be read is an error).
    #[arg(
        long,
        num_args = 1..,
        requires = "marker",
        value_name = "FILE_OR_DIR"
    )]
    pub trajectories: Vec<PathBuf>,
    /// Synthetic subjects to tune on as well (as `replay --synthetic`), each `--duration`
    /// long, seeded by --seed.
    #[arg(long, value_enum, value_delimiter = ',')]
    pub synthetic: Vec<super::replay::SyntheticArg>,
    /// Duration of each synthetic subject (s).
    #[arg(long, default_value_t = 20.0, allow_negative_numbers = true)]
    pub duration: f64,
    /// Speeds of the synthetic sprints (m/s): each sprint kind at each of them [default:
    /// 2.5]. Only the sprints have one.
    #[arg(long, value_delimiter = ',', num_args = 1.., allow_negative_numbers = true)]
    pub speed: Vec<f64>,
    /// Recordings kept apart for validation (scored, never tuned on).
    #[arg(long, num_args = 1.., requires = "marker", value_name = "FILE_OR_DIR")]
    pub validate: Vec<PathBuf>,
    /// Synthetic subjects kept apart for validation, each `--duration` long, at
    /// `--validate-speed`, seeded by --seed + 1: other subjects of the same kinds than
    /// the training ones (a validation subject identical to a training one is refused —
    /// `jump` has no randomness, so it cannot be in both lists).
    #[arg(long, value_enum, value_delimiter = ',')]
    pub validate_synthetic: Vec<super::replay::SyntheticArg>,
    /// Speeds of the validation sprints (m/s; default: --speed).
    #[arg(long, value_delimiter = ',', num_args = 1.., allow_negative_numbers = true)]
    pub validate_speed: Vec<f64>,
    /// The marker to follow in each recording: the first of these labels it has (a label
    /// matches with or without a subject prefix). Needed with --trajectories or --validate.
    #[arg(long, value_delimiter = ',', num_args = 1.., value_name = "LABEL")]
    pub marker: Vec<String>,
    /// How many candidate configurations to evaluate (each a replay of every training
    /// recording).
    #[arg(long, default_value_t = 200, allow_negative_numbers = true)]
    pub budget: usize,
    /// Seed of the search (the same seed, recordings and settings give the same result).
    #[arg(long, default_value_t = 1, allow_negative_numbers = true)]
    pub seed: u64,
    /// Also plan the oracle on each recording and score time inside the nominal volume as a
    /// fraction of the oracle's (slower: seconds per recording).
    #[arg(long)]
    pub oracle: bool,
    /// The score's weights (`[score]` table; default: config/tune.toml's values).
    #[arg(long, value_name = "FILE")]
    pub weights: Option<PathBuf>,
    /// The configuration the search starts from (default: the built-in follow.toml).
    #[arg(long, value_name = "FILE")]
    pub follow: Option<PathBuf>,
    /// Rig file.
    #[arg(long, default_value_os_t = crate::config::default_file("rig.toml"))]
    pub config: PathBuf,
    /// The recordings' up axis.
    #[arg(long, value_enum, default_value = "z")]
    pub up: UpArg,
    /// The simulated robot's servo lag (ms).
    #[arg(long, default_value_t = 30.0, allow_negative_numbers = true)]
    pub servo_lag_ms: f64,
    /// Output folder: best.toml, report.json, evaluations.csv, objective.png, cases.png.
    #[arg(long)]
    pub out: PathBuf,
}

#[derive(Debug, Default, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct WeightsFile {
    #[serde(default)]
    score: Weights,
}

/// The recordings a list of files and folders names (folders: their C3D and CSV files,
/// sorted by name). Nothing in a folder is passed over silently: an entry that cannot be
/// listed, or one named as a recording that is not a readable file (a dangling link, a
/// folder), is an error naming it rather than a recording the score never sees.
fn recordings(list: &[PathBuf], flag: &'static str) -> Result<Vec<PathBuf>, CliError> {
    let mut out = Vec::new();
    for p in list {
        if p.is_dir() {
            let unlisted = |e: std::io::Error| {
                CliError::flag(flag, p.display(), format!("cannot list the folder: {e}"))
            };
            let mut v = Vec::new();
            for entry in std::fs::read_dir(p).map_err(unlisted)? {
                let f = entry.map_err(unlisted)?.path();
                let named = f.extension().is_some_and(|x| {
                    x.eq_ignore_ascii_case("c3d") || x.eq_ignore_ascii_case("csv")
                });
                if !named {
                    continue;
                }
                if !f.is_file() {
                    return Err(CliError::flag(
                        flag,
                        f.display(),
                        "named as a recording in the folder, but not a file that can be read \
                         (a dangling link, or a folder)",
                    ));
                }
                v.push(f);
            }
            v.sort();
            if v.is_empty() {
                return Err(CliError::flag(
                    flag,
                    p.display(),
                    "the folder holds no .c3d or .csv recording",
                ));
            }
            out.extend(v);
        } else if p.is_file() {
            out.push(p.clone());
        } else {
            return Err(CliError::flag(flag, p.display(), "no such file or folder"));
        }
    }
    Ok(out)
}

/// Loads each recording with the first of `labels` it has, placed at the start centre.
fn cases(
    rig: &Rig,
    files: &[PathBuf],
    labels: &[String],
    up: UpArg,
) -> Result<Vec<Case>, CliError> {
    files
        .iter()
        .map(|f| {
            let rec = crate::io::read_recording(f)?;
            let label = labels
                .iter()
                .find(|l| rec.point_index(l).is_ok())
                .ok_or_else(|| {
                    CliError::flag(
                        "--marker",
                        labels.join(","),
                        format!("{} has none of these labels", f.display()),
                    )
                })?;
            let traj = crate::sim::subject::load_placed(
                rig,
                f,
                std::slice::from_ref(label),
                up.into(),
                None,
                0.0,
            )?;
            let name = format!(
                "{} {}",
                f.file_name()
                    .map_or(String::new(), |n| n.to_string_lossy().into_owned()),
                label
            );
            Ok(Case::new(rig, name, traj))
        })
        .collect()
}

/// The seed of the synthetic validation subjects: never the training subjects' own.
fn validation_seed(seed: u64) -> u64 {
    seed.wrapping_add(1)
}

/// The synthetic subjects `kinds` (each sprint kind at each of `speeds`, named by it),
/// seeded by `seed`, each placed at its start.
fn synthetic_cases(
    rig: &Rig,
    kinds: &[super::replay::SyntheticArg],
    duration: f64,
    (flag, speeds): (&'static str, &[f64]),
    seed: u64,
    suffix: &str,
) -> Result<Vec<Case>, CliError> {
    for &v in speeds {
        super::replay::SyntheticArg::check_speed(flag, v)?;
    }
    let mut out = Vec::new();
    for kind in kinds {
        // a subject that is not a sprint ignores the speed: one case of it
        let at = if kind.is_sprint() {
            speeds
        } else {
            &speeds[..speeds.len().min(1)]
        };
        for &v in at {
            let t = kind.trajectory(rig, duration, v, seed);
            let traj = crate::sim::subject::placed(rig, t, Some(kind.start(rig)))?;
            let name = if kind.is_sprint() {
                format!("synthetic {kind:?} {v} m/s{suffix}")
            } else {
                format!("synthetic {kind:?}{suffix}")
            };
            out.push(Case::new(rig, name, traj));
        }
    }
    Ok(out)
}

pub fn run(a: &Args) -> CliResult {
    super::check_out_dir("--out", &a.out)?;
    if a.budget == 0 || a.budget > 1_000_000 {
        return Err(CliError::flag(
            "--budget",
            a.budget,
            "1 to 1000000 evaluations",
        ));
    }
    if !(a.servo_lag_ms.is_finite() && (0.0..=10_000.0).contains(&a.servo_lag_ms)) {
        return Err(CliError::flag(
            "--servo-lag-ms",
            a.servo_lag_ms,
            "must be in [0, 10000] ms",
        ));
    }
    let rig = crate::config::rig::load_rig(&a.config)?;
    let base_cfg = crate::config::follow::load_follow_or_default(a.follow.as_deref())?;
    let base = base_cfg.settings();
    let weights = match &a.weights {
        Some(p) => {
            let w = crate::config::load_toml::<WeightsFile>(p)?.score;
            w.check(p)?;
            w
        }
        None => Weights::default(),
    };
    let train_files = recordings(&a.trajectories, "--trajectories")?;
    let val_files = recordings(&a.validate, "--validate")?;
    if let Some(f) = val_files.iter().find(|f| train_files.contains(f)) {
        return Err(CliError::flag(
            "--validate",
            f.display(),
            "is also a training recording: validation must be kept apart",
        ));
    }
    let mut train = cases(&rig, &train_files, &a.marker, a.up)?;
    let train_recordings = train.len();
    if !(a.duration.is_finite() && a.duration > 0.1 && a.duration <= 3600.0) {
        return Err(CliError::flag(
            "--duration",
            a.duration,
            "must be in (0.1, 3600] s",
        ));
    }
    let sprints = |kinds: &[super::replay::SyntheticArg]| kinds.iter().any(|k| k.is_sprint());
    // --speed is the validation sprints' too unless --validate-speed is given
    let speed_used =
        sprints(&a.synthetic) || (a.validate_speed.is_empty() && sprints(&a.validate_synthetic));
    if let Some(v) = a.speed.first().filter(|_| !speed_used) {
        return Err(CliError::flag(
            "--speed",
            v,
            "no synthetic subject is a sprint: only the sprints have a speed",
        ));
    }
    if let Some(v) = a
        .validate_speed
        .first()
        .filter(|_| !sprints(&a.validate_synthetic))
    {
        return Err(CliError::flag(
            "--validate-speed",
            v,
            "no subject of --validate-synthetic is a sprint: only the sprints have a speed",
        ));
    }
    let default_speed = [super::replay::DEFAULT_SPRINT_SPEED];
    let speed = if a.speed.is_empty() {
        &default_speed[..]
    } else {
        &a.speed[..]
    };
    train.extend(synthetic_cases(
        &rig,
        &a.synthetic,
        a.duration,
        ("--speed", speed),
        a.seed,
        "",
    )?);
    let mut val = cases(&rig, &val_files, &a.marker, a.up)?;
    let val_recordings = val.len();
    let val_seed = validation_seed(a.seed);
    let val_speeds = if a.validate_speed.is_empty() {
        ("--speed", speed)
    } else {
        ("--validate-speed", &a.validate_speed[..])
    };
    for c in synthetic_cases(
        &rig,
        &a.validate_synthetic,
        a.duration,
        val_speeds,
        val_seed,
        &format!(" (seed {val_seed})"),
    )? {
        val.push(c);
    }
    // The same subject twice (one file under two names, a speed listed twice) would count
    // twice in the score, and a validation subject that is a training one validates nothing.
    // Training comes first, so a validation subject's earlier twin is either.
    let flag = |i: usize, n: usize, files: &'static str, synthetic: &'static str| {
        if i < n {
            files
        } else {
            synthetic
        }
    };
    let labelled: Vec<(&str, bool, &Case)> = (train.iter().enumerate())
        .map(|(i, c)| {
            (
                flag(i, train_recordings, "--trajectories", "--synthetic"),
                false,
                c,
            )
        })
        .chain(val.iter().enumerate().map(|(i, c)| {
            (
                flag(i, val_recordings, "--validate", "--validate-synthetic"),
                true,
                c,
            )
        }))
        .collect();
    for (j, &(flag, validation, c)) in labelled.iter().enumerate() {
        let same = |e: &&(&str, bool, &Case)| {
            e.2.traj.rate_hz == c.traj.rate_hz && e.2.traj.positions == c.traj.positions
        };
        if let Some(&(_, earlier_validation, e)) = labelled[..j].iter().find(same) {
            let why = if validation && !earlier_validation {
                if flag == "--validate-synthetic" {
                    // seeded apart, yet the same: a kind with no randomness (the jump)
                    "validation must be kept apart (this kind has no randomness at this duration and speed)"
                } else {
                    "validation must be kept apart"
                }
            } else {
                "it would count twice"
            };
            return Err(CliError::flag(
                flag,
                &c.name,
                format!(
                    "is the same subject as {} (the same samples): {why}",
                    e.name
                ),
            ));
        }
    }
    outln!(
        "tuning on {} recordings, validating on {}",
        train.len(),
        val.len()
    );
    let lag = a.servo_lag_ms * 1e-3;
    let mut oracle = serde_json::Map::new();
    if a.oracle {
        // refused before any case is planned: a case too long for one plan
        let knot = crate::pipeline::oracle::OracleOptions::default().knot_s;
        for c in train.iter().chain(val.iter()) {
            if let Some(why) = crate::pipeline::oracle::too_many_spans(c.traj.duration_s(), knot) {
                return Err(CliError::flag(
                    "--oracle",
                    &c.name,
                    format!("cannot be planned: {why} (tune plans at 0.2 s; `replay --oracle --oracle-knot` plans one recording at another grain)"),
                ));
            }
        }
        // each oracle plans its two starts on two cores (`oracle::plan`)
        for c in train.iter_mut().chain(val.iter_mut()) {
            let t = std::time::Instant::now();
            // the same yardstick as `replay --oracle`: from standing still and from the
            // starting configuration's own trajectory
            let follow = crate::sim::closed_loop::run(
                &rig,
                &base_cfg,
                &c.traj,
                &crate::sim::closed_loop::LoopOptions {
                    servo_lag_s: lag,
                    ..Default::default()
                },
            );
            let (_, m, _) = crate::pipeline::replay::oracle_run(
                &rig,
                &base_cfg,
                &c.traj,
                &follow,
                &Default::default(),
            );
            let secs = t.elapsed().as_secs_f64();
            outln!(
                "oracle for {}: {:.3} inside the nominal volume ({secs:.1} s)",
                c.name,
                m.in_nominal_fraction
            );
            c.oracle_in_nominal = Some(m.in_nominal_fraction);
            oracle.insert(c.name.clone(), serde_json::json!({"in_nominal_fraction": m.in_nominal_fraction, "centring_error_mm": m.centring_error_mm}));
        }
    }
    let baseline_train = score(&rig, &base_cfg, &train, &weights, lag);
    let baseline_val = (!val.is_empty()).then(|| score(&rig, &base_cfg, &val, &weights, lag));
    outln!(
        "baseline score {:.4} (lower is better)",
        baseline_train.score
    );

    crate::ipc::handle_termination();
    let tty = std::io::stderr().is_terminal();
    let start = std::time::Instant::now();
    let mut last_line = std::time::Instant::now();
    let budget = a.budget;
    let found = search(
        &rig,
        &base,
        &train,
        &weights,
        lag,
        budget,
        a.seed,
        |n, best| {
            let el = start.elapsed().as_secs_f64();
            let left = el / n.max(1) as f64 * budget.saturating_sub(n) as f64;
            if tty {
                let done = n as f64 / budget as f64;
                let bar: String = (0..30)
                    .map(|i| if (i as f64) < done * 30.0 { '#' } else { '.' })
                    .collect();
                err!(
                    "\r[{bar}] {n}/{budget} evaluations, best {best:.4}, {:.0} s left   ",
                    left
                );
                let _ = std::io::stderr().flush();
            } else if last_line.elapsed().as_secs() >= 10 {
                tracing::info!(
                    evaluations = n,
                    of = budget,
                    best,
                    seconds_left = left.round(),
                    "tuning"
                );
                last_line = std::time::Instant::now();
            }
        },
        crate::ipc::termination_requested,
    );
    if tty {
        errln!();
    }
    if found.interrupted {
        outln!(
            "interrupted: writing the best of {} evaluations",
            found.evaluations.len()
        );
    }
    let best_cfg = found
        .best
        .clone()
        .validate()
        .map_err(|e| CliError::flag("--follow", e.key, e.what))?;
    let best_train = score(&rig, &best_cfg, &train, &weights, lag);
    let best_val = (!val.is_empty()).then(|| score(&rig, &best_cfg, &val, &weights, lag));
    // keep the baseline if the search found nothing better (a rejected or worse best)
    let (chosen, chosen_train, chosen_val) = if best_train.score < baseline_train.score {
        (found.best.clone(), best_train, best_val)
    } else {
        (base.clone(), baseline_train.clone(), baseline_val.clone())
    };
    write_outputs(
        &a.out,
        a,
        &chosen,
        &weights,
        &baseline_train,
        &baseline_val,
        &chosen_train,
        &chosen_val,
        &found,
        oracle,
    )?;
    outln!(
        "best score {:.4} on training (baseline {:.4}){}",
        chosen_train.score,
        baseline_train.score,
        match (&chosen_val, &baseline_val) {
            (Some(b), Some(v)) =>
                format!(", {:.4} on validation (baseline {:.4})", b.score, v.score),
            _ => String::new(),
        }
    );
    for (c, b) in chosen_train.cases.iter().zip(&baseline_train.cases) {
        outln!(
            "  {:<40} inside {:.3} (baseline {:.3}, standing still {:.3}{}), centring {:.0} mm (baseline {:.0})",
            c.name,
            c.in_nominal_fraction,
            b.in_nominal_fraction,
            c.standing_still_in_nominal,
            c.in_nominal_of_oracle.map_or(String::new(), |r| format!(", {:.0} % of the oracle", 100.0 * r)),
            c.centring_error_mean_mm,
            b.centring_error_mean_mm
        );
    }
    outln!("wrote {}/best.toml (use it with --follow), report.json, evaluations.csv, objective.png, cases.png", a.out.display());
    Ok(())
}

#[allow(clippy::too_many_arguments)]
fn write_outputs(
    out: &Path,
    a: &Args,
    best: &FollowSettings,
    weights: &Weights,
    baseline: &Scored,
    baseline_val: &Option<Scored>,
    chosen: &Scored,
    chosen_val: &Option<Scored>,
    found: &crate::pipeline::tune::Search,
    oracle: serde_json::Map<String, serde_json::Value>,
) -> CliResult {
    let toml_text = toml::to_string(best)
        .map_err(|e| crate::io::OutputError::new(&out.join("best.toml"), e))?;
    let header = format!(
        "# robcap tune --seed {} --budget {}: the best follow configuration found ({} evaluations).\n# Load it with --follow; every key as in config/follow.toml.\n\n",
        a.seed,
        a.budget,
        found.evaluations.len()
    );
    crate::io::write_output(&out.join("best.toml"), (header + &toml_text).as_bytes())?;
    let ps = params();
    let report = serde_json::json!({
        "seed": a.seed,
        "validation_seed": (!a.validate_synthetic.is_empty()).then(|| validation_seed(a.seed)),
        "budget": a.budget,
        "evaluations": found.evaluations.len(),
        "interrupted": found.interrupted,
        "weights": weights,
        "parameters": ps.iter().map(|p| serde_json::json!({"key": p.key, "lo": p.lo, "hi": p.hi, "log": p.log})).collect::<Vec<_>>(),
        "baseline": {"training": baseline, "validation": baseline_val},
        "best": {"training": chosen, "validation": chosen_val},
        "validation": chosen_val,
        "oracle": oracle,
    });
    let text = serde_json::to_string_pretty(&report)
        .map_err(|e| crate::io::OutputError::new(&out.join("report.json"), e))?;
    crate::io::write_output(&out.join("report.json"), text.as_bytes())?;
    let path = out.join("evaluations.csv");
    let table = |e: csv::Error| crate::io::OutputError::new(&path, e);
    let mut head = vec![
        "index".to_string(),
        "generation".into(),
        "score".into(),
        "rejected".into(),
    ];
    head.extend(ps.iter().map(|p| p.key.to_string()));
    let mut t = crate::io::csv::Table::new(head).map_err(table)?;
    let base = FollowSettings::default();
    for e in &found.evaluations {
        let s = crate::pipeline::tune::settings_at(&base, &ps, &e.x);
        let v = crate::pipeline::tune::point_of(&s, &ps);
        let mut row = vec![
            e.index.to_string(),
            e.generation.to_string(),
            format!("{:.6}", e.score),
            e.rejected.clone().unwrap_or_default(),
        ];
        // the values, not the unit-cube coordinates
        row.extend(ps.iter().zip(&v).map(|(p, u)| {
            let val = if p.log {
                (p.lo.ln() + u * (p.hi.ln() - p.lo.ln())).exp()
            } else {
                p.lo + u * (p.hi - p.lo)
            };
            format!("{val:.6}")
        }));
        t.row(row).map_err(table)?;
    }
    crate::io::write_output(&path, t.finish().map_err(table)?.as_bytes())?;
    plot(out, found, baseline, chosen)?;
    Ok(())
}

fn plot(
    out: &Path,
    found: &crate::pipeline::tune::Search,
    baseline: &Scored,
    best: &Scored,
) -> CliResult {
    use crate::pipeline::plots::axis_range;
    use plotters::prelude::*;
    crate::pipeline::plots::register_font();
    let pts: Vec<(f64, f64)> = found
        .evaluations
        .iter()
        .filter(|e| e.rejected.is_none())
        .map(|e| (e.index as f64, e.score))
        .collect();
    let mut run_best = f64::INFINITY;
    let best_line: Vec<(f64, f64)> = found
        .evaluations
        .iter()
        .filter(|e| e.rejected.is_none())
        .map(|e| {
            run_best = run_best.min(e.score);
            (e.index as f64, run_best)
        })
        .collect();
    let (lo, hi) = pts.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |a, p| {
        (a.0.min(p.1), a.1.max(p.1))
    });
    let (lo, hi) = if lo.is_finite() {
        (
            lo - 0.05 * (hi - lo).abs().max(1e-3),
            hi + 0.05 * (hi - lo).abs().max(1e-3),
        )
    } else {
        (-1.0, 1.0)
    };
    let n = found.evaluations.len().max(1) as f64;
    let path = out.join("objective.png");
    crate::io::draw_atomically(&path, |tmp| {
        let e = |x: &dyn std::fmt::Display| x.to_string();
        let root = BitMapBackend::new(tmp, (900, 500)).into_drawing_area();
        root.fill(&WHITE).map_err(|x| e(&x))?;
        let mut ch = ChartBuilder::on(&root)
            .caption(
                "robcap tune: score of every evaluation (lower is better)",
                ("sans-serif", 18),
            )
            .margin(12)
            .x_label_area_size(35)
            .y_label_area_size(60)
            .build_cartesian_2d(axis_range(0.0, n), axis_range(lo, hi))
            .map_err(|x| e(&x))?;
        ch.configure_mesh()
            .x_desc("evaluation")
            .y_desc("score")
            .draw()
            .map_err(|x| e(&x))?;
        ch.draw_series(
            pts.iter()
                .map(|p| Circle::new(*p, 2, RGBColor(120, 120, 200).filled())),
        )
        .map_err(|x| e(&x))?;
        ch.draw_series(LineSeries::new(
            best_line.iter().copied(),
            RGBColor(200, 40, 40).stroke_width(2),
        ))
        .map_err(|x| e(&x))?
        .label("best so far")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RGBColor(200, 40, 40)));
        crate::pipeline::plots::legend(&mut ch)?;
        root.present().map_err(|x| e(&x))
    })?;
    let path = out.join("cases.png");
    let k = best.cases.len().max(1);
    crate::io::draw_atomically(&path, |tmp| {
        let e = |x: &dyn std::fmt::Display| x.to_string();
        let root = BitMapBackend::new(tmp, (1100, 520)).into_drawing_area();
        root.fill(&WHITE).map_err(|x| e(&x))?;
        let (l, r) = root.split_horizontally(550);
        let err_max = baseline
            .cases
            .iter()
            .chain(&best.cases)
            .map(|c| c.centring_error_mean_mm)
            .fold(100.0, f64::max)
            * 1.1;
        for (area, title, ymax, get) in [
            (
                &l,
                "inside the nominal volume (fraction)",
                1.05,
                (|c: &crate::pipeline::tune::CaseScore| c.in_nominal_fraction)
                    as fn(&crate::pipeline::tune::CaseScore) -> f64,
            ),
            (&r, "mean centring error (mm)", err_max, |c| {
                c.centring_error_mean_mm
            }),
        ] {
            let mut ch = ChartBuilder::on(area)
                .caption(title, ("sans-serif", 16))
                .margin(12)
                .x_label_area_size(35)
                .y_label_area_size(55)
                .build_cartesian_2d(axis_range(0.0, k as f64), axis_range(0.0, ymax))
                .map_err(|x| e(&x))?;
            ch.configure_mesh()
                .x_desc("recording (report.json order)")
                .draw()
                .map_err(|x| e(&x))?;
            let bars = |cases: &[crate::pipeline::tune::CaseScore], off: f64, color: RGBColor| {
                cases
                    .iter()
                    .enumerate()
                    .map(move |(i, c)| {
                        Rectangle::new(
                            [(i as f64 + off, 0.0), (i as f64 + off + 0.25, get(c))],
                            color.filled(),
                        )
                    })
                    .collect::<Vec<_>>()
            };
            ch.draw_series(bars(&baseline.cases, 0.1, RGBColor(150, 150, 150)))
                .map_err(|x| e(&x))?
                .label("baseline")
                .legend(|(x, y)| {
                    Rectangle::new(
                        [(x, y - 5), (x + 15, y + 5)],
                        RGBColor(150, 150, 150).filled(),
                    )
                });
            ch.draw_series(bars(&best.cases, 0.4, RGBColor(40, 110, 200)))
                .map_err(|x| e(&x))?
                .label("best")
                .legend(|(x, y)| {
                    Rectangle::new(
                        [(x, y - 5), (x + 15, y + 5)],
                        RGBColor(40, 110, 200).filled(),
                    )
                });
            if title.starts_with("inside") {
                let still: Vec<_> = best
                    .cases
                    .iter()
                    .enumerate()
                    .map(|(i, c)| {
                        Rectangle::new(
                            [
                                (i as f64 + 0.7, 0.0),
                                (i as f64 + 0.95, c.standing_still_in_nominal),
                            ],
                            RGBColor(230, 160, 40).filled(),
                        )
                    })
                    .collect();
                ch.draw_series(still)
                    .map_err(|x| e(&x))?
                    .label("standing still")
                    .legend(|(x, y)| {
                        Rectangle::new(
                            [(x, y - 5), (x + 15, y + 5)],
                            RGBColor(230, 160, 40).filled(),
                        )
                    });
                let orc: Vec<_> = best
                    .cases
                    .iter()
                    .enumerate()
                    .filter_map(|(i, c)| {
                        c.in_nominal_of_oracle
                            .filter(|r| *r > 0.0)
                            .map(|r| (i, c.in_nominal_fraction / r))
                    })
                    .map(|(i, o)| Cross::new((i as f64 + 0.5, o), 6, BLACK.stroke_width(2)))
                    .collect();
                ch.draw_series(orc)
                    .map_err(|x| e(&x))?
                    .label("oracle")
                    .legend(|(x, y)| Cross::new((x + 7, y), 5, BLACK));
            }
            crate::pipeline::plots::legend(&mut ch)?;
        }
        root.present().map_err(|x| e(&x))
    })?;
    Ok(())
}
