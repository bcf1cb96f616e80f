//! The capture-volume analysis: the region of the room that the nominal (and operational)
//! volume covers as the robot moves the bar over its reachable, in-limit configurations.
//!
//! Monte Carlo over joint space, counted on a voxel grid. A1…A5 are drawn uniformly within
//! their limits; A6 is then set to the roll that brings the bar's up axis nearest the
//! vertical (the tilt is a sinusoid in A6, solved exactly from three evaluations), and the
//! sample is kept when that tilt is within `level_deg`, the camera and flange are above the
//! floor, and A6 is within its limits. Every voxel whose centre lies inside the volume of a
//! kept pose, above the floor, counts. Samples come in batches until one more batch adds less
//! than `tolerance` of the volume (the stated convergence check) or `max_samples` is reached.

use nalgebra::{Isometry3, Vector3};
use serde::Serialize;

use crate::config::rig::Rig;
use crate::core::kinematics::{Joints, N_JOINTS};
use crate::core::mocap::Volume;
use crate::core::rng::Rng;

#[derive(Debug, Clone, PartialEq)]
pub struct VolumeOptions {
    /// The bar's up axis stays within this angle of the vertical (degrees).
    pub level_deg: f64,
    pub voxel_m: f64,
    pub batch: usize,
    pub max_samples: usize,
    /// Stop when a batch grows both volumes by less than this fraction.
    pub tolerance: f64,
    /// The camera must stay this far above the floor (m).
    pub floor_clearance_m: f64,
    /// If set, the bar's viewing direction (depth axis, projected on the floor) stays within
    /// this many degrees of the base's +x axis: the bar keeps facing one motion area.
    pub heading_deg: Option<f64>,
    pub seed: u64,
}

impl Default for VolumeOptions {
    fn default() -> Self {
        Self {
            level_deg: 10.0,
            voxel_m: 0.25,
            batch: 4000,
            max_samples: 64000,
            tolerance: 0.005,
            floor_clearance_m: 0.3,
            heading_deg: None,
            seed: 1,
        }
    }
}

/// A boolean voxel grid over an axis-aligned region of F.
#[derive(Debug, Clone)]
pub struct Grid {
    pub origin: Vector3<f64>,
    pub voxel_m: f64,
    pub dims: [usize; 3],
    cells: Vec<u64>,
}

impl Grid {
    fn new(origin: Vector3<f64>, extent: Vector3<f64>, voxel_m: f64) -> Self {
        let dims = [0, 1, 2].map(|k| (extent[k] / voxel_m).ceil().max(1.0) as usize);
        let n = dims[0] * dims[1] * dims[2];
        Self {
            origin,
            voxel_m,
            dims,
            cells: vec![0; n.div_ceil(64)],
        }
    }
    fn index(&self, i: usize, j: usize, k: usize) -> usize {
        (k * self.dims[1] + j) * self.dims[0] + i
    }
    pub fn get(&self, i: usize, j: usize, k: usize) -> bool {
        let n = self.index(i, j, k);
        self.cells[n / 64] >> (n % 64) & 1 == 1
    }
    fn set(&mut self, i: usize, j: usize, k: usize) {
        let n = self.index(i, j, k);
        self.cells[n / 64] |= 1 << (n % 64);
    }
    pub fn count(&self) -> usize {
        self.cells.iter().map(|c| c.count_ones() as usize).sum()
    }
    pub fn volume_m3(&self) -> f64 {
        self.count() as f64 * self.voxel_m.powi(3)
    }
    fn merge(&mut self, other: &Grid) {
        for (a, b) in self.cells.iter_mut().zip(&other.cells) {
            *a |= b;
        }
    }
    pub fn centre(&self, i: usize, j: usize, k: usize) -> Vector3<f64> {
        self.origin + Vector3::new(i as f64 + 0.5, j as f64 + 0.5, k as f64 + 0.5) * self.voxel_m
    }

    /// Marks every voxel (centre above `floor`) inside `volume` placed at `t_f_c`.
    pub fn paint(&mut self, volume: &Volume, t_f_c: &Isometry3<f64>, floor: f64) {
        let corners = volume.corners().map(|c| t_f_c * nalgebra::Point3::from(c));
        let lo = corners
            .iter()
            .fold(Vector3::repeat(f64::INFINITY), |m, c| m.inf(&c.coords));
        let hi = corners
            .iter()
            .fold(Vector3::repeat(f64::NEG_INFINITY), |m, c| m.sup(&c.coords));
        let (origin, voxel, dims) = (self.origin, self.voxel_m, self.dims);
        let range = |k: usize| {
            let a = ((lo[k] - origin[k]) / voxel).floor().max(0.0) as usize;
            let b = (((hi[k] - origin[k]) / voxel).ceil().max(0.0) as usize).min(dims[k]);
            a..b
        };
        let inv = t_f_c.inverse();
        for k in range(2) {
            let z = self.origin.z + (k as f64 + 0.5) * self.voxel_m;
            if z < floor {
                continue;
            }
            for j in range(1) {
                for i in range(0) {
                    let p = inv * nalgebra::Point3::from(self.centre(i, j, k));
                    if volume.contains(&p.coords) {
                        self.set(i, j, k);
                    }
                }
            }
        }
    }
}

#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Convergence {
    pub samples: usize,
    pub accepted: usize,
    pub nominal_m3: f64,
    pub operational_m3: f64,
}

/// `volume.json`, plus what the summary prints.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct VolumeReport {
    pub fixed_nominal_m3: f64,
    pub fixed_operational_m3: f64,
    pub swept_nominal_m3: f64,
    pub swept_operational_m3: f64,
    pub voxel_m: f64,
    pub samples: usize,
    pub accepted_samples: usize,
    pub level_deg: f64,
    pub heading_deg: Option<f64>,
    pub floor_z_m: f64,
    /// The fixed volumes counted on the same grid at the start pose: the voxel error.
    pub fixed_nominal_voxelised_m3: f64,
    pub fixed_operational_voxelised_m3: f64,
    pub converged: bool,
    pub convergence: Vec<Convergence>,
}

pub struct VolumeResult {
    pub report: VolumeReport,
    pub nominal: Grid,
    pub operational: Grid,
}

/// The tilt of the camera's up axis from the vertical (rad).
fn tilt(rig: &Rig, q: &Joints) -> f64 {
    let y = rig.camera_pose(q).rotation * Vector3::y();
    y.z.clamp(-1.0, 1.0).acos()
}

/// Sets A6 to the roll that makes the bar most level; `None` if no in-limit A6 does.
fn level_last_joint(rig: &Rig, q: &mut Joints) -> Option<f64> {
    let up = |q6: f64, q: &Joints| {
        let mut qq = *q;
        qq[N_JOINTS - 1] = q6;
        (rig.camera_pose(&qq).rotation * Vector3::y()).z
    };
    let (f0, f90, f180) = (
        up(0.0, q),
        up(std::f64::consts::FRAC_PI_2, q),
        up(std::f64::consts::PI, q),
    );
    let c = 0.5 * (f0 + f180);
    let a = 0.5 * (f0 - f180);
    let b = f90 - c;
    let best = b.atan2(a);
    let lim = &rig.chain.joints[N_JOINTS - 1].limits;
    let tau = std::f64::consts::TAU;
    let mut cand = best - tau * ((best - lim.min_rad) / tau).floor();
    if cand > lim.max_rad {
        return None;
    }
    // prefer the solution nearest zero among those in range
    while cand - tau >= lim.min_rad && (cand - tau).abs() < cand.abs() {
        cand -= tau;
    }
    q[N_JOINTS - 1] = cand;
    Some(tilt(rig, q))
}

fn sample_batch(
    rig: &Rig,
    opts: &VolumeOptions,
    seed: u64,
    n: usize,
    nominal: &mut Grid,
    operational: &mut Grid,
) -> usize {
    let mut rng = Rng::new(seed);
    let mut accepted = 0;
    let level = opts.level_deg.to_radians();
    for _ in 0..n {
        let mut q = [0.0; N_JOINTS];
        for (i, v) in q.iter_mut().enumerate().take(N_JOINTS - 1) {
            let l = &rig.chain.joints[i].limits;
            *v = rng.range(l.min_rad, l.max_rad);
        }
        let Some(t) = level_last_joint(rig, &mut q) else {
            continue;
        };
        if t > level {
            continue;
        }
        let cam = rig.camera_pose(&q);
        if let Some(h) = opts.heading_deg {
            let d = rig.t_f_b.rotation.inverse() * (cam.rotation * Vector3::z());
            if d.y.atan2(d.x).abs() > h.to_radians() {
                continue;
            }
        }
        let flange = rig.t_f_b * rig.chain.flange_pose(&q);
        if cam.translation.z < rig.floor_z_m + opts.floor_clearance_m
            || flange.translation.z < rig.floor_z_m
        {
            continue;
        }
        accepted += 1;
        nominal.paint(&rig.mocap.nominal, &cam, rig.floor_z_m);
        operational.paint(&rig.mocap.operational, &cam, rig.floor_z_m);
    }
    accepted
}

/// Runs the analysis; `progress` is called after each batch.
pub fn analyse(
    rig: &Rig,
    opts: &VolumeOptions,
    mut progress: impl FnMut(&Convergence),
) -> VolumeResult {
    // A grid that holds every reachable placement: the chain's total length plus the
    // farthest corner of the operational volume, around the base.
    let chain_len: f64 = rig
        .chain
        .joints
        .iter()
        .map(|j| j.fixed.translation.vector.norm())
        .sum::<f64>()
        + rig.chain.flange.translation.vector.norm()
        + rig.t_e_c.translation.vector.norm();
    let far = rig
        .mocap
        .operational
        .corners()
        .iter()
        .map(|c| c.norm())
        .fold(0.0, f64::max);
    let r = chain_len + far + opts.voxel_m;
    let base = rig.t_f_b.translation.vector;
    let origin = Vector3::new(
        base.x - r,
        base.y - r,
        rig.floor_z_m
            .min(base.z - r)
            .max(rig.floor_z_m - opts.voxel_m),
    );
    let extent = Vector3::new(2.0 * r, 2.0 * r, base.z + r - origin.z);
    let mut nominal = Grid::new(origin, extent, opts.voxel_m);
    let mut operational = nominal.clone();

    let mut history: Vec<Convergence> = Vec::new();
    let (mut samples, mut accepted) = (0, 0);
    let mut batch_index = 0u64;
    let converged = loop {
        // Two workers, each with its own grids, merged after the batch.
        let half = opts.batch / 2;
        let results: Vec<(usize, Grid, Grid)> = std::thread::scope(|s| {
            let handles: Vec<_> = (0..2)
                .map(|w| {
                    let (mut gn, mut go) = (
                        Grid::new(origin, extent, opts.voxel_m),
                        Grid::new(origin, extent, opts.voxel_m),
                    );
                    let seed = opts
                        .seed
                        .wrapping_mul(1_000_003)
                        .wrapping_add(batch_index * 2 + w);
                    let n = if w == 0 { half } else { opts.batch - half };
                    s.spawn(move || {
                        let a = sample_batch(rig, opts, seed, n, &mut gn, &mut go);
                        (a, gn, go)
                    })
                })
                .collect();
            handles
                .into_iter()
                .map(|h| h.join().expect("volume worker panicked"))
                .collect()
        });
        for (a, gn, go) in &results {
            accepted += a;
            nominal.merge(gn);
            operational.merge(go);
        }
        samples += opts.batch;
        batch_index += 1;
        let c = Convergence {
            samples,
            accepted,
            nominal_m3: nominal.volume_m3(),
            operational_m3: operational.volume_m3(),
        };
        progress(&c);
        let grew = history.last().map(|p| {
            ((c.nominal_m3 - p.nominal_m3) / c.nominal_m3.max(1e-9))
                .max((c.operational_m3 - p.operational_m3) / c.operational_m3.max(1e-9))
        });
        history.push(c);
        if accepted > 0 && grew.is_some_and(|g| g < opts.tolerance) {
            break true;
        }
        if samples >= opts.max_samples {
            break false;
        }
    };

    let start = rig.camera_pose(&rig.start_q);
    let mut fixed_n = Grid::new(origin, extent, opts.voxel_m);
    let mut fixed_o = fixed_n.clone();
    fixed_n.paint(&rig.mocap.nominal, &start, f64::NEG_INFINITY);
    fixed_o.paint(&rig.mocap.operational, &start, f64::NEG_INFINITY);
    let report = VolumeReport {
        fixed_nominal_m3: rig.mocap.nominal.volume_m3(),
        fixed_operational_m3: rig.mocap.operational.volume_m3(),
        swept_nominal_m3: nominal.volume_m3(),
        swept_operational_m3: operational.volume_m3(),
        voxel_m: opts.voxel_m,
        samples,
        accepted_samples: accepted,
        level_deg: opts.level_deg,
        heading_deg: opts.heading_deg,
        floor_z_m: rig.floor_z_m,
        fixed_nominal_voxelised_m3: fixed_n.volume_m3(),
        fixed_operational_voxelised_m3: fixed_o.volume_m3(),
        converged,
        convergence: history,
    };
    VolumeResult {
        report,
        nominal,
        operational,
    }
}

/// Top (x–y) and side (x–z) views as PNG: voxels covered by the nominal volume dark, by the
/// operational only light, the robot base a red cross.
pub fn write_views(
    res: &VolumeResult,
    rig: &Rig,
    dir: &std::path::Path,
) -> Result<Vec<std::path::PathBuf>, crate::io::OutputError> {
    views_inner(res, rig, dir).map_err(|e| crate::io::OutputError::new(dir, e))
}

/// The report as `robcap volume` prints it.
pub fn render(r: &VolumeReport) -> String {
    let mut o = if r.converged {
        format!(
            "converged after {} samples ({} kept)\n",
            r.samples, r.accepted_samples
        )
    } else {
        format!(
            "NOT converged after {} samples ({} kept): raise --max-samples\n",
            r.samples, r.accepted_samples
        )
    };
    o += "                     fixed bar    swept     paper (fixed → swept)\n";
    o += &format!(
        "nominal volume     {:>8.1} m³ {:>7.1} m³   75 → 523 m³\n",
        r.fixed_nominal_m3, r.swept_nominal_m3
    );
    o += &format!(
        "operational volume {:>8.1} m³ {:>7.1} m³  105 → 1436 m³\n",
        r.fixed_operational_m3, r.swept_operational_m3
    );
    o += &format!(
        "(voxel error: the fixed volumes count {:.1} and {:.1} m³ on this grid)\n",
        r.fixed_nominal_voxelised_m3, r.fixed_operational_voxelised_m3
    );
    o += "The paper does not say how its swept volumes were computed. Sweeping every reachable, level bar pose in every direction gives far more; 523 / 1436 m³ fit a bar that keeps facing one motion area (try --heading-deg) over the part of the reach the lab used.";
    o
}

fn views_inner(
    res: &VolumeResult,
    rig: &Rig,
    dir: &std::path::Path,
) -> Result<Vec<std::path::PathBuf>, String> {
    use plotters::prelude::*;
    super::plots::register_font();
    let g = &res.nominal;
    let mut out = Vec::new();
    for (name, a, b, label_b) in [("top", 0usize, 1usize, "y (m)"), ("side", 0, 2, "z (m)")] {
        let path = dir.join(format!("volume_{name}.png"));
        let lo = |k: usize| g.origin[k];
        let hi = |k: usize| g.origin[k] + g.dims[k] as f64 * g.voxel_m;
        let tmp = crate::io::TempFile::new(&path).map_err(|e| e.to_string())?;
        let root = BitMapBackend::new(&tmp.path, (1000, 900)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        let title = format!(
            "{} view — swept nominal {:.0} m³ (dark), operational {:.0} m³ (light); level ±{}°",
            name,
            res.report.swept_nominal_m3,
            res.report.swept_operational_m3,
            res.report.level_deg
        );
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 20))
            .margin(15)
            .x_label_area_size(40)
            .y_label_area_size(50)
            .build_cartesian_2d(
                super::plots::axis_range(lo(a), hi(a)),
                super::plots::axis_range(lo(b), hi(b)),
            )
            .map_err(|e| e.to_string())?;
        chart
            .configure_mesh()
            .x_desc("x (m)")
            .y_desc(label_b)
            .draw()
            .map_err(|e| e.to_string())?;
        let projected = |grid: &Grid, i: usize, j: usize| -> bool {
            let other = 3 - a - b;
            (0..grid.dims[other]).any(|k| {
                let mut idx = [0usize; 3];
                idx[a] = i;
                idx[b] = j;
                idx[other] = k;
                grid.get(idx[0], idx[1], idx[2])
            })
        };
        let v = g.voxel_m;
        let mut cells = Vec::new();
        for i in 0..g.dims[a] {
            for j in 0..g.dims[b] {
                let colour = if projected(&res.nominal, i, j) {
                    Some(RGBColor(40, 70, 160))
                } else if projected(&res.operational, i, j) {
                    Some(RGBColor(170, 195, 240))
                } else {
                    None
                };
                if let Some(col) = colour {
                    let x0 = lo(a) + i as f64 * v;
                    let y0 = lo(b) + j as f64 * v;
                    cells.push(Rectangle::new([(x0, y0), (x0 + v, y0 + v)], col.filled()));
                }
            }
        }
        chart.draw_series(cells).map_err(|e| e.to_string())?;
        let base = rig.t_f_b.translation.vector;
        chart
            .draw_series(std::iter::once(Cross::new(
                (base[a], base[b]),
                8,
                RED.stroke_width(3),
            )))
            .map_err(|e| e.to_string())?;
        root.present().map_err(|e| e.to_string())?;
        drop(chart);
        drop(root);
        out.push(path);
    }
    Ok(out)
}
