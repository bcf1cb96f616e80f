//! `robcap calibrate hand-eye`: from sample rows to the mount and base transforms.

use std::fmt::Write as _;

use nalgebra::{Isometry3, Rotation3, Translation3, UnitQuaternion};

use crate::config::rig::RawPose;
use crate::core::frames::{plate_pose, Basis, PlateGeometry};
use crate::core::handeye::{calibrate, HandEyeLimits, HandEyeResult, HandEyeSample};
use crate::core::kinematics::Chain;
use crate::io::handeye::RawSample;

/// The calibration and what it was made from.
#[derive(Debug, Clone)]
pub struct HandEyeRun {
    pub result: HandEyeResult,
    pub plate: PlateGeometry,
    pub used: usize,
    /// Rows whose O, A, B could not define a frame (index, reason).
    pub skipped: Vec<(usize, String)>,
}

/// The bar pose `T_F_M` fitted to one row's frame markers.
pub fn bar_pose(
    plate: &PlateGeometry,
    m: &[nalgebra::Vector3<f64>; 3],
) -> Result<Isometry3<f64>, String> {
    let pose = plate_pose(Basis::Rigid, plate, &m[0], &m[1], &m[2]).map_err(|e| e.to_string())?;
    let r = Rotation3::from_matrix_unchecked(pose.t_f_m.linear);
    Ok(Isometry3::from_parts(
        Translation3::from(pose.t_f_m.translation),
        UnitQuaternion::from_rotation_matrix(&r),
    ))
}

pub fn run(
    chain: &Chain,
    rows: &[RawSample],
    limits: &HandEyeLimits,
) -> Result<HandEyeRun, String> {
    let plate = PlateGeometry::estimate(rows.iter().map(|(_, m)| [&m[0], &m[1], &m[2]]))
        .ok_or("no row has usable frame markers O, A, B")?;
    let mut samples = Vec::with_capacity(rows.len());
    let mut skipped = Vec::new();
    for (i, (q, m)) in rows.iter().enumerate() {
        match bar_pose(&plate, m) {
            Ok(t_f_m) => samples.push(HandEyeSample {
                t_b_e: chain.flange_pose(q),
                observed: *m,
                t_f_m,
            }),
            Err(e) => skipped.push((i, e)),
        }
    }
    let result =
        calibrate(&samples, &[plate.o, plate.a, plate.b], limits).map_err(|e| e.to_string())?;
    Ok(HandEyeRun {
        result,
        plate,
        used: samples.len(),
        skipped,
    })
}

/// The output file: `[mount]` and `[base]` in the rig's pose format, with the fit's figures.
pub fn render(run: &HandEyeRun, samples_file: &str) -> String {
    let r = &run.result;
    let pose = |p: &Isometry3<f64>| {
        let raw = RawPose::from_isometry(p);
        format!(
            "translation_mm = [{:.4}, {:.4}, {:.4}]\nrpy_deg = [{:.6}, {:.6}, {:.6}]\n",
            raw.translation_mm[0],
            raw.translation_mm[1],
            raw.translation_mm[2],
            raw.rpy_deg[0],
            raw.rpy_deg[1],
            raw.rpy_deg[2]
        )
    };
    let mut s = String::new();
    let _ = writeln!(s, "# Written by `robcap calibrate hand-eye` from {samples_file}: {} samples used, {} skipped.", run.used, run.skipped.len());
    let _ = writeln!(s, "# Frame-marker residual RMS {:.3} mm (max {:.3} mm; closed form alone {:.3} mm); flange rotations span {:.1}°.", r.rms_marker_m * 1e3, r.max_marker_m * 1e3, r.closed_form_rms_m * 1e3, r.rotation_spread_deg);
    let _ = writeln!(
        s,
        "# Plate measured: |OA| {:.2} mm, |OB| {:.2} mm, angle AOB {:.3}°.",
        (run.plate.a - run.plate.o).norm() * 1e3,
        (run.plate.b - run.plate.o).norm() * 1e3,
        run.plate.angle_aob_rad().to_degrees()
    );
    let _ = writeln!(s, "# [mount] is T_E_M, flange → the Mocap's local frame M (the frame of O, A, B); it is the rig's");
    let _ = writeln!(s, "# T_E_C when the mobile Mocap reports in its camera frame. Paste both tables into rig.toml.\n");
    let _ = writeln!(s, "[mount]\n{}", pose(&r.t_e_m));
    let _ = writeln!(s, "[base]\n{}", pose(&r.t_f_b));
    s
}
