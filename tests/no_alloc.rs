//! The per-tick math allocates nothing: a counting global allocator, armed only on the
//! measuring thread, around forward kinematics, the Jacobian and the manipulability.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};

use nalgebra::Isometry3;
use robcap::core::kinematics::{manipulability, translational_manipulability};
use robcap::io::robot::load_robot;

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);
thread_local! {
    static ARMED: Cell<bool> = const { Cell::new(false) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if ARMED.with(|a| a.get()) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn counted<R>(f: impl FnOnce() -> R) -> (R, usize) {
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    ARMED.with(|a| a.set(true));
    let r = f();
    ARMED.with(|a| a.set(false));
    (r, ALLOCATIONS.load(Ordering::Relaxed) - before)
}

#[test]
fn kinematics_and_the_mocap_model_allocate_nothing() {
    let chain = load_robot(
        &PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("config/robots/kr500_r2830.toml"),
    )
    .unwrap();
    let mount = Isometry3::translation(0.0, 0.0, 0.15);
    let ((), n) = counted(|| {
        let mut acc = 0.0;
        for k in 0..1000 {
            let q = [0.001 * k as f64, -1.5, 1.5, 0.2, 0.4, -0.3];
            let frames = chain.link_frames(&q);
            let (x, j) = chain.jacobian(&q, &mount);
            acc += frames[6].translation.x
                + x.translation.y
                + manipulability(&j)
                + translational_manipulability(&j);
            acc += chain.normalised_limit_margin(&q) + chain.limit_margin(&q).1;
        }
        std::hint::black_box(acc);
    });
    assert_eq!(n, 0, "{n} allocations");
    let model = robcap::io::rig::load_mocap(
        &PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("config/mocap/cx1.toml"),
    )
    .unwrap();
    let mut sim = robcap::sim::mocap::MocapSim::new(model, 4, 1);
    let ((), n) = counted(|| {
        for k in 0..1000 {
            let p = nalgebra::Vector3::new(0.001 * k as f64, 0.2, 3.0);
            std::hint::black_box(sim.observe(k as f64 * 0.01, k % 4, &p));
        }
    });
    assert_eq!(n, 0, "the Mocap simulator allocated {n} times");
    // the counter works: a Vec allocates
    let (_, n) = counted(|| std::hint::black_box(vec![1u8; 16]));
    assert!(n >= 1);
}
