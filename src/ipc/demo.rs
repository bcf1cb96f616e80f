//! `robcap demo`: the simulated rig as three processes over shared memory (`launch/sim.toml`:
//! driver, daemon, Mocap) following the bundled real recording's wrist; then the figures a
//! person wants first (frames followed, time inside the nominal volume, centring error,
//! latency) and a plot of the marker's path against the volume.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Duration;

use serde_json::Value;

use super::launch::LaunchOutcome;
use super::{write_output, IpcError, IpcResult};
use crate::config::rig::Rig;

/// What one demo run measured, read from the processes' summaries.
#[derive(Debug, Clone)]
pub struct DemoReport {
    pub launch: LaunchOutcome,
    pub daemon: Value,
    pub mocap: Value,
    /// How the driver saw its cycles answered: `sim-driver`'s summary, or the RSI driver's
    /// and the simulated KR C4's.
    pub driver: Vec<Value>,
    pub files: Vec<PathBuf>,
}

/// The folder of `rig.toml` and `follow.toml`: `config/` here, else the crate's own.
pub fn config_dir() -> PathBuf {
    crate::config::default_file("rig.toml")
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_default()
}

/// Runs the closed loop over shared memory on the bundled recording, writing into `out`.
/// Which robot the demo drives.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Robot {
    /// `sim-driver` over shared memory (`launch/sim.toml`).
    SimDriver,
    /// A simulated KR C4 over RSI through `rsi-driver` (`launch/rsi.toml`).
    Rsi,
    /// Both real protocols: a simulated CX1 over CODA RTnet through `coda-bridge`, and the
    /// KR C4 over RSI (`launch/wire.toml`).
    Wire,
}

/// The summaries each launch leaves, besides the daemon's and the Mocap's.
fn driver_files(robot: Robot) -> &'static [&'static str] {
    match robot {
        Robot::SimDriver => &["driver_summary.json"],
        Robot::Rsi => &["rsi_driver_summary.json", "sim_rsi_summary.json"],
        Robot::Wire => &[
            "rsi_driver_summary.json",
            "sim_rsi_summary.json",
            "coda_bridge_summary.json",
        ],
    }
}

pub fn run(out: &Path, robot: Robot) -> IpcResult<DemoReport> {
    let recording = out.join("Vicon.c3d");
    write_output(&recording, crate::io::BUNDLED_RECORDING)?;
    let config = config_dir();
    let rig = crate::config::rig::load_rig(&config.join("rig.toml"))?;
    for f in [
        "driver_summary.json",
        "rsi_driver_summary.json",
        "sim_rsi_summary.json",
        "coda_bridge_summary.json",
        "daemon_summary.json",
        "mocap_summary.json",
        "mocap_truth.csv",
    ] {
        let _ = std::fs::remove_file(out.join(f));
    }
    let launch = match robot {
        Robot::SimDriver => crate::config::launch::parse_launch(
            include_str!("../../launch/sim.toml"),
            Path::new("launch/sim.toml (embedded)"),
        )?,
        Robot::Rsi => crate::config::launch::parse_launch(
            include_str!("../../launch/rsi.toml"),
            Path::new("launch/rsi.toml (embedded)"),
        )?,
        Robot::Wire => crate::config::launch::parse_launch(
            include_str!("../../launch/wire.toml"),
            Path::new("launch/wire.toml (embedded)"),
        )?,
    };
    let vars: BTreeMap<String, String> = [
        ("CONFIG", config.display().to_string()),
        ("PREFIX", format!("robcap-demo-{}", std::process::id())),
        ("RECORDING", recording.display().to_string()),
        ("MARKER", "Daphnee:WRIST".to_string()),
        ("OUT", out.display().to_string()),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect();
    let outcome = super::launch::run(&launch, &vars, Duration::from_secs(30))?;
    let read = |name: &str| -> IpcResult<Value> {
        let p = out.join(name);
        let missing = |what: String| IpcError::Input {
            path: p.clone(),
            what: format!("{what} (did a process fail? see its log above)"),
        };
        let t = std::fs::read_to_string(&p).map_err(|e| missing(e.to_string()))?;
        serde_json::from_str(&t).map_err(|e| missing(e.to_string()))
    };
    let (daemon, mocap) = (read("daemon_summary.json")?, read("mocap_summary.json")?);
    let driver: Vec<Value> = driver_files(robot)
        .iter()
        .map(|f| read(f))
        .collect::<IpcResult<_>>()?;
    let plot = plot(out, &rig)?;
    Ok(DemoReport {
        launch: outcome,
        daemon,
        mocap,
        driver,
        files: driver_files(robot)
            .iter()
            .map(|f| out.join(f))
            .chain([
                out.join("daemon_summary.json"),
                out.join("mocap_summary.json"),
                out.join("mocap_truth.csv"),
                plot,
            ])
            .collect(),
    })
}

impl DemoReport {
    /// The report as the demo prints it.
    pub fn render(&self) -> String {
        let (d, m) = (&self.daemon, &self.mocap);
        let f = |v: &Value| v.as_f64().unwrap_or(f64::NAN);
        let mut s = String::from(match self.driver.len() {
            3 => "\n== robcap demo: the whole chain over CODA RTnet and KUKA RSI (a simulated CX1 and KR C4) ==\n",
            2 => "\n== robcap demo: the closed loop over KUKA RSI (a simulated KR C4) ==\n",
            _ => "\n== robcap demo: the closed loop over shared memory ==\n",
        });
        s += &format!("frames played by the Mocap        {}\n", m["frames"]);
        s += &format!(
            "frames received by the daemon     {}\n",
            d["markers_received"]
        );
        s += &format!(
            "following                         {:.2} s of {:.2} s\n",
            f(&d["states_s"]["following"]),
            f(&d["duration_s"])
        );
        s += &format!(
            "marker inside the nominal volume  {:.1} % of frames (true position)\n",
            100.0 * f(&m["in_nominal_fraction"])
        );
        s += &format!(
            "marker visible to the bar         {:.1} %\n",
            100.0 * f(&m["visible_fraction"])
        );
        s += &format!(
            "centring error (true)             p50 {:.0} mm, p99 {:.0} mm, max {:.0} mm\n",
            f(&m["centring_error_mm"]["p50"]),
            f(&m["centring_error_mm"]["p99"]),
            f(&m["centring_error_mm"]["max"])
        );
        s += &format!("end-to-end latency                p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms (exposure → set-point published; 10 ms of it is the simulated Mocap's)\n", f(&d["end_to_end_latency_ms"]["p50"]), f(&d["end_to_end_latency_ms"]["p99"]), f(&d["end_to_end_latency_ms"]["max"]));
        s += &format!(
            "tick computation                  p50 {:.1} µs, p99 {:.1} µs, max {:.1} µs; {} cycles missed; {} after a hold by the driver\n",
            f(&d["tick_compute_us"]["p50"]),
            f(&d["tick_compute_us"]["p99"]),
            f(&d["tick_compute_us"]["max"]),
            d["missed_cycles"],
            d["driver_held_ticks"]
        );
        let pct = |v: &Value| {
            format!(
                "p50 {:.0} µs, p99 {:.0} µs, p99.9 {:.0} µs, max {:.0} µs",
                f(&v["p50"]),
                f(&v["p99"]),
                f(&v["p999"]),
                f(&v["max"])
            )
        };
        match self.driver.as_slice() {
            [r] => {
                s += &format!(
                    "robot cycles (seen by the driver) {} answered once, {} with none, {} with more than one\n",
                    r["answered_once"], r["unanswered"], r["answered_more_than_once"]
                );
                s += &format!(
                    "joint state → set-point           {}\n",
                    pct(&r["answer_latency_us"])
                );
            }
            [d, c, ..] => {
                s += &format!(
                    "RSI packets answered              {} ({} held: {} without a set-point in time, {} after a late reply, {} jumps, {} outside the window)\n",
                    d["replies"], d["holds"], d["holds_no_setpoint"], d["holds_doubt"], d["holds_jump"], d["holds_window"]
                );
                s += &format!(
                    "RSI reply time (with set-point)   {}\n",
                    pct(&d["answered_reply_time_us"])
                );
                s += &format!(
                    "RSI reply time (every reply)      {}\n",
                    pct(&d["reply_time_us"])
                );
                s += &format!(
                    "late replies (controller, driver) {}, {}; refused datagrams {}\n",
                    c["late_replies"],
                    d["late_replies"],
                    f(&d["malformed"]) + f(&d["foreign"]) + f(&d["ipoc_backwards"])
                );
                s += &format!(
                    "largest AK step                   {:.3}° = {:.2} of one cycle at the speed limit ({:.2} across late replies); {} cycles at a joint limit\n",
                    f(&c["largest_ak_step_deg"]),
                    f(&c["largest_ak_step_of_limit"]),
                    f(&c["largest_ak_step_after_late_of_limit"]),
                    c["position_limit_cycles"]
                );
            }
            _ => {}
        }
        if let [_, _, b] = self.driver.as_slice() {
            s += &format!(
                "CODA datagrams → frames           {} → {} at {:.1} Hz ({} dropped: {} repeated ticks, {} malformed, {} foreign)\n",
                b["datagrams"],
                b["frames"],
                f(&b["decoded_rate_hz"]),
                f(&b["repeated_ticks"]) + f(&b["malformed"]) + f(&b["foreign"]) + f(&b["unknown_packets"]) + f(&b["other_unit"]),
                b["repeated_ticks"],
                f(&b["malformed"]) + f(&b["unknown_packets"]),
                b["foreign"]
            );
            s += &format!(
                "bridge: datagram → frame out      {}; inter-arrival p50 {:.1} ms, p99 {:.1} ms\n",
                pct(&b["receipt_to_publish_us"]),
                f(&b["inter_arrival_us"]["p50"]) * 1e-3,
                f(&b["inter_arrival_us"]["p99"]) * 1e-3
            );
            s += &format!(
                "exposure → RSI reply              ≈ p50 {:.2} ms (exposure → set-point p50 {:.2} ms + the RSI round trip p50 {:.2} ms)\n",
                f(&d["end_to_end_latency_ms"]["p50"]) + f(&self.driver[0]["answered_reply_time_us"]["p50"]) * 1e-3,
                f(&d["end_to_end_latency_ms"]["p50"]),
                f(&self.driver[0]["answered_reply_time_us"]["p50"]) * 1e-3
            );
        }
        s += &format!(
            "wrote {}",
            self.files
                .iter()
                .map(|p| p.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        );
        s
    }
}

/// One row of `mocap_truth.csv` (written by `sim-mocap --truth-csv`).
#[derive(Debug, serde::Deserialize)]
struct TruthRow {
    t_s: f64,
    marker_x_m: f64,
    marker_y_m: f64,
    marker_z_m: f64,
}

fn read_truth(path: &Path) -> IpcResult<Vec<TruthRow>> {
    let bad = |e: csv::Error| IpcError::Input {
        path: path.to_path_buf(),
        what: e.to_string(),
    };
    let mut r = csv::Reader::from_path(path).map_err(bad)?;
    r.deserialize()
        .collect::<Result<Vec<TruthRow>, _>>()
        .map_err(bad)
}

/// The marker's true path in the camera frame against the nominal volume (top view), and its
/// distance from the volume's centre over time.
fn plot(out: &Path, rig: &Rig) -> IpcResult<PathBuf> {
    use plotters::prelude::*;
    crate::pipeline::plots::register_font();
    let rows = read_truth(&out.join("mocap_truth.csv"))?;
    let path = out.join("demo_marker_path.png");
    let centre = rig.mocap.nominal.centre();
    let draw = |tmp: &Path| -> Result<(), Box<dyn std::error::Error>> {
        let root = BitMapBackend::new(tmp, (1200, 600)).into_drawing_area();
        root.fill(&WHITE)?;
        let (left, right) = root.split_horizontally(600);
        let mut top = ChartBuilder::on(&left)
            .caption(
                "Marker in the moving camera frame (top view)",
                ("sans-serif", 18),
            )
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(45)
            .build_cartesian_2d(-4.0f64..4.0, 0.0f64..9.0)?;
        top.configure_mesh()
            .x_desc("x along the bar (m)")
            .y_desc("depth (m)")
            .draw()?;
        let c = rig.mocap.nominal.corners();
        let lo = c.iter().fold((f64::INFINITY, f64::INFINITY), |a, p| {
            (a.0.min(p.x), a.1.min(p.z))
        });
        let hi = c
            .iter()
            .fold((f64::NEG_INFINITY, f64::NEG_INFINITY), |a, p| {
                (a.0.max(p.x), a.1.max(p.z))
            });
        top.draw_series(std::iter::once(Rectangle::new(
            [lo, hi],
            RGBColor(40, 70, 160).stroke_width(2),
        )))?;
        top.draw_series(LineSeries::new(
            rows.iter().map(|r| (r.marker_x_m, r.marker_z_m)),
            RGBColor(0, 140, 0),
        ))?;
        let dist: Vec<(f64, f64)> = rows
            .iter()
            .map(|r| {
                let d = nalgebra::Vector3::new(r.marker_x_m, r.marker_y_m, r.marker_z_m) - centre;
                (r.t_s, d.norm() * 1e3)
            })
            .collect();
        let t_max = rows.last().map_or(1.0, |r| r.t_s).max(0.1);
        let y_max = dist.iter().map(|p| p.1).fold(100.0, f64::max) * 1.1;
        let mut err = ChartBuilder::on(&right)
            .caption(
                "Distance from the nominal volume's centre",
                ("sans-serif", 18),
            )
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(55)
            .build_cartesian_2d(
                crate::pipeline::plots::axis_range(0.0, t_max),
                crate::pipeline::plots::axis_range(0.0, y_max),
            )?;
        err.configure_mesh()
            .x_desc("time (s)")
            .y_desc("mm")
            .draw()?;
        err.draw_series(LineSeries::new(dist, RGBColor(0, 140, 0)))?;
        root.present()?;
        Ok(())
    };
    crate::io::draw_atomically(&path, |tmp| draw(tmp).map_err(|e| e.to_string()))?;
    Ok(path)
}
