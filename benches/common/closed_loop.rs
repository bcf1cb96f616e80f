//! The closed loop the tick benchmarks run (shared by `tick.rs` and `stages.rs`): the
//! controller with a perfect robot; `moving` circles the marker fast enough for the QP's
//! bounds to bite, otherwise it rests at the centre (the solver is skipped).

use nalgebra::{Point3, Vector3};
use robcap::config::rig::{load_rig, Rig};
use robcap::control::qp::QpBackend;
use robcap::control::{
    Controller, FollowSettings, MarkerSample, Probe, Report, RobotState, TickInputs,
};

pub fn rig() -> Rig {
    load_rig(&std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("config/rig.toml")).unwrap()
}

pub struct Loop {
    pub rig: Rig,
    pub ctl: Controller,
    centre: Vector3<f64>,
    q: [f64; 6],
    qd: [f64; 6],
    k: usize,
    moving: bool,
}

impl Loop {
    /// The loop after 500 ticks (the estimator settled, the bar following).
    pub fn new(moving: bool, backend: QpBackend) -> Self {
        let rig = rig();
        let cfg = FollowSettings {
            qp_backend: backend,
            ..FollowSettings::default()
        }
        .validate()
        .expect("valid settings");
        let ctl = rig.controller(cfg);
        let centre = rig.start_centre();
        let mut l = Self {
            q: rig.start_q,
            rig,
            ctl,
            centre,
            qd: [0.0; 6],
            k: 0,
            moving,
        };
        for _ in 0..500 {
            l.step_with(&mut ());
        }
        l
    }

    /// The next tick's time, marker and robot state.
    pub fn inputs(&self) -> (f64, [MarkerSample; 1], RobotState) {
        let t = self.k as f64 * 0.004;
        let p = if self.moving {
            self.centre + Vector3::new(0.0, 1.5 * (t * 2.0).sin(), 0.6 * (t * 3.0).cos())
        } else {
            self.centre
        };
        let cam = self.rig.camera_pose(&self.q);
        let m = [MarkerSample {
            exposure_s: t,
            position_c: (cam.inverse() * Point3::from(p)).coords,
            bar_pose: None,
        }];
        (
            t,
            m,
            RobotState {
                stamp_s: t,
                q: self.q,
                qd: self.qd,
            },
        )
    }

    /// The perfect robot takes the tick's set-point.
    pub fn advance(&mut self, r: &Report) {
        self.q = r.setpoint.q;
        self.qd = r.setpoint.qd;
        self.k += 1;
    }

    /// One tick, its stages told to `probe`.
    pub fn step_with<P: Probe>(&mut self, probe: &mut P) -> Report {
        let (t, m, robot) = self.inputs();
        let r = self.ctl.step_probed(
            &TickInputs {
                now: t,
                markers: &m,
                robot: Some(robot),
                enable: true,
                held: None,
            },
            probe,
        );
        self.advance(&r);
        r
    }
}
