//! Helpers shared by test binaries.

/// Crafted C3D files like the hostile-input audit's: Intel, float storage, a POINT group, 10
/// frames × 1 point at (1, 2, 3) mm, 1536 bytes; each case changes one parameter.
#[allow(dead_code)]
pub mod crafted {
    #[derive(Clone, Copy)]
    pub enum V {
        I16(i16),
        F32(f32),
    }

    /// `params` override or add POINT parameters; `header_start` is the header's data-start
    /// block.
    pub fn file(params: &[(&str, V)], header_start: u16) -> Vec<u8> {
        let (frames, points) = (10u16, 1u16);
        let mut b = vec![0u8; 512 * 3];
        b[0] = 2;
        b[1] = 0x50;
        b[2..4].copy_from_slice(&points.to_le_bytes());
        b[6..8].copy_from_slice(&1u16.to_le_bytes());
        b[8..10].copy_from_slice(&frames.to_le_bytes());
        b[12..16].copy_from_slice(&(-1.0f32).to_le_bytes());
        b[16..18].copy_from_slice(&header_start.to_le_bytes());
        b[20..24].copy_from_slice(&100.0f32.to_le_bytes());
        // parameter section at block 2: one block, Intel
        let mut p = vec![0x01, 0x50, 1, 84];
        let item = |p: &mut Vec<u8>, name: &str, id: i8, body: &[u8], last: bool| {
            p.push(name.len() as u8);
            p.push(id as u8);
            p.extend_from_slice(name.as_bytes());
            let off: i16 = if last { 0 } else { (2 + body.len()) as i16 };
            p.extend_from_slice(&off.to_le_bytes());
            p.extend_from_slice(body);
        };
        item(&mut p, "POINT", -1, &[0], false);
        let mut all: Vec<(String, V)> = vec![
            ("USED".into(), V::I16(points as i16)),
            ("SCALE".into(), V::F32(-1.0)),
            ("RATE".into(), V::F32(100.0)),
            ("DATA_START".into(), V::I16(3)),
            ("FRAMES".into(), V::I16(frames as i16)),
        ];
        for (k, v) in params {
            match all.iter_mut().find(|(n, _)| n == k) {
                Some(slot) => slot.1 = *v,
                None => all.push((k.to_string(), *v)),
            }
        }
        let n = all.len();
        for (i, (name, v)) in all.iter().enumerate() {
            let mut body = Vec::new();
            match v {
                V::I16(x) => {
                    body.extend_from_slice(&[2, 0]);
                    body.extend_from_slice(&x.to_le_bytes());
                }
                V::F32(x) => {
                    body.extend_from_slice(&[4, 0]);
                    body.extend_from_slice(&x.to_le_bytes());
                }
            }
            body.push(0); // no description
            item(&mut p, name, 1, &body, i + 1 == n);
        }
        b[512..512 + p.len()].copy_from_slice(&p);
        // data: block 3, one point per frame at (1, 2, 3) mm, residual 0
        for f in 0..frames as usize {
            let at = 1024 + f * 16;
            for (k, v) in [1.0f32, 2.0, 3.0, 0.0].iter().enumerate() {
                b[at + 4 * k..at + 4 * k + 4].copy_from_slice(&v.to_le_bytes());
            }
        }
        b
    }
}
