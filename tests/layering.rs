//! The layering, enforced by reading the source (a tidy test, as rust-analyzer has one):
//! `core` uses nothing of the crate outside `core` and no clock, file, network or log;
//! `control` uses only `core` (and itself) and no clock, file, network or log; the daemon's
//! sans-IO core neither (nor iceoryx2, nor a panic); nothing in the library uses `cli`.

use std::path::{Path, PathBuf};

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// The code lines of a file (comments dropped), numbered from 1, up to its unit tests.
fn code_lines(path: &Path) -> Vec<(usize, String)> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .take_while(|l| !l.contains("#[cfg(test)]"))
        .enumerate()
        .filter_map(|(i, l)| {
            let code = match l.find("//") {
                Some(k) => &l[..k],
                None => l,
            };
            (!code.trim().is_empty()).then(|| (i + 1, code.to_string()))
        })
        .collect()
}

/// Every `crate::<module>` a line names.
fn crate_modules(line: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut rest = line;
    while let Some(i) = rest.find("crate::") {
        let after = &rest[i + "crate::".len()..];
        let name: String = after
            .chars()
            .take_while(|c| c.is_alphanumeric() || *c == '_')
            .collect();
        // `crate::{a, b}` lists several
        if after.starts_with('{') {
            let end = after.find('}').unwrap_or(after.len());
            for part in after[1..end].split(',') {
                let m: String = part
                    .trim()
                    .chars()
                    .take_while(|c| c.is_alphanumeric() || *c == '_')
                    .collect();
                if !m.is_empty() {
                    out.push(m);
                }
            }
        } else if !name.is_empty() {
            out.push(name);
        }
        rest = after;
    }
    out
}

fn src() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("src")
}

fn violations(layer: &str, allowed: &[&str], banned: &[&str]) -> Vec<String> {
    let mut files = Vec::new();
    let path = src().join(layer);
    if path.is_file() {
        files.push(path);
    } else {
        rust_files(&path, &mut files);
    }
    assert!(!files.is_empty(), "no files under src/{layer}");
    let mut bad = Vec::new();
    for f in files {
        for (n, line) in code_lines(&f) {
            for m in crate_modules(&line) {
                if !allowed.contains(&m.as_str()) {
                    bad.push(format!("{}:{n}: uses crate::{m}", f.display()));
                }
            }
            for b in banned {
                if line.contains(b) {
                    bad.push(format!("{}:{n}: uses {b}", f.display()));
                }
            }
        }
    }
    bad
}

/// What a pure layer may not touch: clocks, files, the network, processes, logs.
const IMPURE: &[&str] = &[
    "std::fs",
    "std::time",
    "Instant",
    "SystemTime",
    "std::net",
    "std::process",
    "std::thread",
    "println!",
    "eprintln!",
    "tracing::",
    "libc::",
];

#[test]
fn core_uses_only_core_and_nothing_impure() {
    let bad = violations("core", &["core"], IMPURE);
    assert!(bad.is_empty(), "{}", bad.join("\n"));
}

#[test]
fn control_uses_only_core_and_nothing_impure() {
    let bad = violations("control", &["core", "control"], IMPURE);
    assert!(bad.is_empty(), "{}", bad.join("\n"));
}

/// The daemon's sans-IO core decides; only its shell talks to iceoryx2, reads the clock,
/// writes the log. It may not panic either: no unwrap, expect or panic outside its tests.
#[test]
fn the_daemon_core_is_sans_io_and_does_not_panic() {
    let mut banned = IMPURE.to_vec();
    banned.extend([
        "monotonic_ns",
        "iceoryx2",
        "SessionLog",
        ".unwrap()",
        ".expect(",
        "panic!",
        "unreachable!",
    ]);
    let bad = violations(
        "ipc/daemon/sans_io.rs",
        &["config", "control", "core", "ipc"],
        &banned,
    );
    assert!(bad.is_empty(), "{}", bad.join("\n"));
}

/// What a sans-IO edge core may not touch besides the impure: the clock the shell reads,
/// iceoryx2, sockets, and a panic.
fn sans_io_edge(layer: &str, allowed: &[&str]) {
    let mut banned = IMPURE.to_vec();
    banned.extend([
        "monotonic_ns",
        "iceoryx2",
        "UdpSocket",
        ".unwrap()",
        "panic!",
    ]);
    let bad = violations(layer, allowed, &banned);
    assert!(bad.is_empty(), "{}", bad.join("\n"));
}

/// The RSI driver's and the simulated controller's decisions (their shells: `ipc::rsi`).
#[test]
fn the_rsi_cores_are_sans_io() {
    sans_io_edge("rsi", &["config", "core", "io", "ipc", "rsi"]);
}

/// The CODA bridge's decisions (its shell: `ipc::coda`).
#[test]
fn the_coda_core_is_sans_io() {
    sans_io_edge("coda", &["config", "core", "io", "ipc"]);
}

#[test]
fn nothing_in_the_library_uses_the_cli() {
    let mut files = Vec::new();
    rust_files(&src(), &mut files);
    let cli = src().join("cli");
    let mut bad = Vec::new();
    for f in files
        .iter()
        .filter(|f| !f.starts_with(&cli) && !f.ends_with("main.rs"))
    {
        for (n, line) in code_lines(f) {
            if crate_modules(&line).iter().any(|m| m == "cli") || line.contains("robcap::cli") {
                bad.push(format!("{}:{n}", f.display()));
            }
        }
    }
    assert!(
        bad.is_empty(),
        "the library uses the CLI:\n{}",
        bad.join("\n")
    );
}

/// The checker itself: it must see what it is meant to refuse.
#[test]
fn the_checker_sees_paths_and_lists() {
    assert_eq!(crate_modules("use crate::io::c3d;"), ["io"]);
    assert_eq!(crate_modules("use crate::{core, sim::x};"), ["core", "sim"]);
    assert_eq!(
        crate_modules("let r = crate::sim::dataset::Rng::new(crate::core::x);"),
        ["sim", "core"]
    );
    assert!(crate_modules("use super::x;").is_empty());
}

/// Text for the terminal goes through `console`'s `outln!`/`out!`/`errln!`/`err!`, which drop
/// a line a closed pipe will not take; `println!` and its kin panic there, and a command read
/// through `| head` lost its work (tune wrote nothing, replay exited 101).
#[test]
fn nothing_prints_with_a_macro_that_panics_on_a_closed_pipe() {
    let mut files = Vec::new();
    rust_files(&src(), &mut files);
    let mut bad = Vec::new();
    for f in &files {
        for (n, line) in code_lines(f) {
            let panicking = ["println!", "print!", "eprintln!", "eprint!", "dbg!"]
                .iter()
                .any(|m| {
                    line.match_indices(m).any(|(i, _)| {
                        // the whole macro name, not the end of `outln!` or `errln!`
                        line[..i]
                            .chars()
                            .last()
                            .is_none_or(|c| !(c.is_alphanumeric() || c == '_'))
                    })
                });
            if panicking {
                bad.push(format!("{}:{n}: {}", f.display(), line.trim()));
            }
        }
    }
    assert!(bad.is_empty(), "{}", bad.join("\n"));
}
