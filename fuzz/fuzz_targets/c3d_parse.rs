//! The C3D reader on arbitrary bytes: it must return (a recording or an error), never panic,
//! hang or allocate more than the input justifies. Seed the corpus with data/Vicon.c3d and
//! ../shared/data/c3d/*.c3d.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = robcap::io::c3d::parse_c3d(data);
});
