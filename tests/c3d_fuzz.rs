//! Mutation fuzzing of the C3D reader over real files: truncations, byte flips, lying
//! header and parameter fields. The reader must return a value (a recording or an error
//! that names the problem) and never panic. `ROBCAP_FUZZ_CASES` raises the case count.

use std::path::PathBuf;

use proptest::prelude::*;
use proptest::test_runner::{Config, TestRunner};
use robcap::io::c3d::parse_c3d;

mod common;
use common::crafted::{file, V};

fn bundled_seed() -> Vec<Vec<u8>> {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    vec![std::fs::read(root.join("data/Vicon.c3d")).unwrap()]
}

/// The shared recordings cover the DEC, MIPS and int16 decoders.
fn shared_seeds() -> Vec<Vec<u8>> {
    let shared = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data/c3d");
    [
        "Gait.c3d",
        "Eb015si.c3d",
        "format_variants/dec_int.c3d",
        "format_variants/sgi_real.c3d",
        "shd01.c3d",
    ]
    .iter()
    .map(|name| {
        let p = shared.join(name);
        std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e} (needs ../shared)", p.display()))
    })
    .collect()
}

#[derive(Debug, Clone)]
enum Mutation {
    Truncate(usize),
    Flip(usize, u8),
    /// Overwrite a 16-bit word of the header (counts, frames, data start, …).
    HeaderWord(usize, u16),
    /// Overwrite bytes of the parameter section, where names, offsets and dims live.
    Param(usize, u8),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        any::<usize>().prop_map(Mutation::Truncate),
        (any::<usize>(), any::<u8>()).prop_map(|(i, b)| Mutation::Flip(i, b)),
        (0usize..12, any::<u16>()).prop_map(|(i, w)| Mutation::HeaderWord(i, w)),
        (0usize..4096, any::<u8>()).prop_map(|(i, b)| Mutation::Param(i, b)),
    ]
}

fn apply(bytes: &[u8], muts: &[Mutation]) -> Vec<u8> {
    let mut b = bytes.to_vec();
    for m in muts {
        match *m {
            Mutation::Truncate(n) => b.truncate(n % (b.len() + 1)),
            Mutation::Flip(i, v) if !b.is_empty() => {
                let i = i % b.len();
                b[i] ^= v;
            }
            Mutation::HeaderWord(i, w) if b.len() >= 24 => {
                b[2 * i..2 * i + 2].copy_from_slice(&w.to_le_bytes())
            }
            Mutation::Param(i, v) if b.len() > 512 + i => b[512 + i] = v,
            _ => {}
        }
    }
    b
}

#[test]
fn mutated_bundled_file_never_panics() {
    fuzz(&bundled_seed(), 1000);
}

/// The audit's crafted cases as seeds: lying counts, offsets and types, then mutated.
#[test]
fn mutated_crafted_files_never_panic() {
    let seeds = vec![
        file(&[], 3),
        file(&[("USED", V::F32(1e30))], 3),
        file(&[("USED", V::I16(0)), ("DATA_START", V::I16(299))], 299),
        file(&[("USED", V::I16(0)), ("FRAMES", V::F32(3e38))], 3),
        file(&[("DATA_START", V::I16(0))], 3),
        file(&[("FRAMES", V::F32(1e12))], 3),
        file(&[("SCALE", V::F32(0.1))], 3),
    ];
    fuzz(&seeds, 2000);
}

#[test]
#[ignore = "needs ../shared/data/c3d"]
fn mutated_shared_files_never_panic() {
    fuzz(&shared_seeds(), 2000);
}

fn fuzz(seeds: &[Vec<u8>], default_cases: u32) {
    let cases: u32 = std::env::var("ROBCAP_FUZZ_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default_cases);
    let mut runner = TestRunner::new(Config {
        cases,
        failure_persistence: None,
        rng_seed: proptest::test_runner::RngSeed::Fixed(1),
        ..Config::default()
    });
    let (ok, err) = (std::cell::Cell::new(0u64), std::cell::Cell::new(0u64));
    let strategy = (0..seeds.len(), proptest::collection::vec(mutation(), 1..5));
    runner
        .run(&strategy, |(k, muts)| {
            let bytes = apply(&seeds[k], &muts);
            match std::panic::catch_unwind(|| parse_c3d(&bytes)) {
                Ok(Ok(_)) => ok.set(ok.get() + 1),
                Ok(Err(e)) => {
                    prop_assert!(!e.to_string().is_empty());
                    err.set(err.get() + 1);
                }
                Err(_) => prop_assert!(false, "reader panicked on {muts:?} of seed {k}"),
            }
            Ok(())
        })
        .unwrap();
    eprintln!(
        "{} cases: {} decoded, {} refused with an error",
        ok.get() + err.get(),
        ok.get(),
        err.get()
    );
}

#[test]
fn truncation_at_every_block_is_an_error_naming_the_data() {
    let bytes =
        std::fs::read(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("data/Vicon.c3d")).unwrap();
    for cut in (0..bytes.len() - 1).step_by(512) {
        let e = parse_c3d(&bytes[..cut]).expect_err("a truncated file must not decode");
        let msg = e.to_string();
        assert!(
            msg.contains("bytes") || msg.contains("parameter") || msg.contains("block"),
            "cut {cut}: {msg}"
        );
    }
}
