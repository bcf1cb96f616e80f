//! The CODA RTnet data stream of a Codamotion CX1 (facts and their sources:
//! `shared/protocols/coda-rtnet.md`; what robcap assumes: docs/coda.md): one UDP datagram per
//! frame and unit, `u16 device, u16 packet, u32 tick, u32 page`, the payload, a 4-byte
//! checksum trailer [assumed]. Decoding borrows the datagram (no allocation), never reads
//! past it, and refuses what the safe-parsing rules refuse; encoding is for the simulated CX1.

/// Header and checksum trailer (bytes).
pub const HEADER: usize = 12;
pub const TRAILER: usize = 4;
/// The largest datagram the SDK sends.
pub const MAX_DATAGRAM: usize = 4096;
/// The CX1's most markers (at 100 Hz).
pub const MAX_MARKERS: usize = 56;

pub const PACKET_3DRESULT: u16 = 1;
pub const PACKET_3DRESULT_EXT: u16 = 2;
pub const PACKET_ADC16: u16 = 10;
pub const PACKET_CALCFLOAT32: u16 = 21;

/// The byte order of the stream: big-endian per the SDK's decoders; the header's is an
/// assumption (docs/coda.md).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum ByteOrder {
    Big,
    Little,
}

/// Why a datagram was not decoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum CodaError {
    #[error("{0} bytes: under the 16 of a header and checksum")]
    TooShort(usize),
    #[error("{0} bytes: over the {MAX_DATAGRAM}-byte maximum")]
    TooLong(usize),
    #[error("unknown packet ID {0} (skipped)")]
    UnknownPacket(u16),
    #[error("{0} markers: over the CX1's {MAX_MARKERS}")]
    TooManyMarkers(usize),
    #[error("{0} cameras per marker: not a multiple of 3 up to 24")]
    BadCameras(u8),
    #[error("{0} residuals per marker: over 8 units")]
    BadResiduals(u8),
    #[error(
        "{markers} markers of {stride} bytes need {need} payload bytes, the datagram has {have}"
    )]
    SizeMismatch {
        markers: usize,
        stride: usize,
        need: usize,
        have: usize,
    },
    #[error("neither byte order gives a consistent header and size")]
    NoByteOrder,
}

/// A datagram's header.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Header {
    pub device: u16,
    pub packet: u16,
    pub tick: u32,
    pub page: u32,
}

/// One marker of a 3D packet.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Marker<'a> {
    /// Position in the CX1's frame (mm) if in view and finite — out-of-view coordinates are
    /// never used.
    pub position_mm: Option<[f32; 3]>,
    /// Intensity per camera (values below 10 are error codes); empty for 3DRESULT.
    pub intensities: &'a [u8],
    residuals: &'a [u8],
    order: ByteOrder,
}

impl Marker<'_> {
    /// Residual of unit `k` against the combined position (µm).
    pub fn residual_um(&self, k: usize) -> Option<u16> {
        let b = self.residuals.get(2 * k..2 * k + 2)?;
        Some(u16_at(b, 0, self.order))
    }
}

/// The markers of a 3D packet, decoded on access.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Markers<'a> {
    records: &'a [u8],
    count: usize,
    stride: usize,
    cameras: usize,
    order: ByteOrder,
}

impl<'a> Markers<'a> {
    pub fn len(&self) -> usize {
        self.count
    }
    pub fn is_empty(&self) -> bool {
        self.count == 0
    }
    pub fn get(&self, i: usize) -> Option<Marker<'a>> {
        if i >= self.count {
            return None;
        }
        let r = &self.records[i * self.stride..(i + 1) * self.stride];
        let xyz = [
            f32_at(r, 0, self.order),
            f32_at(r, 4, self.order),
            f32_at(r, 8, self.order),
        ];
        let in_view = r[12] != 0 && xyz.iter().all(|v| v.is_finite());
        Some(Marker {
            position_mm: in_view.then_some(xyz),
            intensities: &r[13..13 + self.cameras],
            residuals: &r[13 + self.cameras..],
            order: self.order,
        })
    }
    pub fn iter(&self) -> impl Iterator<Item = Marker<'a>> + '_ {
        (0..self.count).filter_map(|i| self.get(i))
    }
}

/// A decoded datagram.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Payload<'a> {
    /// 3DRESULT_EXT (what the CX1 sends) or the legacy 3DRESULT.
    Markers(Markers<'a>),
    /// ADC16 samples (raw big-endian i16 pairs).
    Adc16(&'a [u8]),
    /// CALCFLOAT32 values (raw f32).
    CalcFloat32(&'a [u8]),
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Packet<'a> {
    pub header: Header,
    pub payload: Payload<'a>,
    /// The 4 trailer bytes (the checksum, algorithm unknown: kept, not verified).
    pub checksum: [u8; 4],
}

fn u16_at(b: &[u8], at: usize, o: ByteOrder) -> u16 {
    let v = [b[at], b[at + 1]];
    match o {
        ByteOrder::Big => u16::from_be_bytes(v),
        ByteOrder::Little => u16::from_le_bytes(v),
    }
}

fn u32_at(b: &[u8], at: usize, o: ByteOrder) -> u32 {
    let v = [b[at], b[at + 1], b[at + 2], b[at + 3]];
    match o {
        ByteOrder::Big => u32::from_be_bytes(v),
        ByteOrder::Little => u32::from_le_bytes(v),
    }
}

fn f32_at(b: &[u8], at: usize, o: ByteOrder) -> f32 {
    f32::from_bits(u32_at(b, at, o))
}

/// Decodes a datagram in byte order `o`.
pub fn decode(d: &[u8], o: ByteOrder) -> Result<Packet<'_>, CodaError> {
    if d.len() < HEADER + TRAILER {
        return Err(CodaError::TooShort(d.len()));
    }
    if d.len() > MAX_DATAGRAM {
        return Err(CodaError::TooLong(d.len()));
    }
    let header = Header {
        device: u16_at(d, 0, o),
        packet: u16_at(d, 2, o),
        tick: u32_at(d, 4, o),
        page: u32_at(d, 8, o),
    };
    let payload = &d[HEADER..d.len() - TRAILER];
    let mut checksum = [0u8; 4];
    checksum.copy_from_slice(&d[d.len() - TRAILER..]);
    let payload = match header.packet {
        PACKET_3DRESULT_EXT => {
            if payload.len() < 4 {
                return Err(CodaError::SizeMismatch {
                    markers: 0,
                    stride: 0,
                    need: 4,
                    have: payload.len(),
                });
            }
            let m = u16_at(payload, 0, o) as usize;
            let (c, r) = (payload[2], payload[3]);
            if m > MAX_MARKERS {
                return Err(CodaError::TooManyMarkers(m));
            }
            if c > 24 || c % 3 != 0 {
                return Err(CodaError::BadCameras(c));
            }
            if r > 8 {
                return Err(CodaError::BadResiduals(r));
            }
            let stride = 13 + c as usize + 2 * r as usize;
            let need = 4 + m * stride;
            // exactly: a datagram longer than its markers is as suspect as a short one
            if need != payload.len() {
                return Err(CodaError::SizeMismatch {
                    markers: m,
                    stride,
                    need,
                    have: payload.len(),
                });
            }
            Payload::Markers(Markers {
                records: &payload[4..],
                count: m,
                stride,
                cameras: c as usize,
                order: o,
            })
        }
        PACKET_3DRESULT => {
            if payload.len() % 13 != 0 || payload.len() / 13 > MAX_MARKERS {
                return Err(CodaError::SizeMismatch {
                    markers: payload.len() / 13,
                    stride: 13,
                    need: payload.len() / 13 * 13,
                    have: payload.len(),
                });
            }
            Payload::Markers(Markers {
                records: payload,
                count: payload.len() / 13,
                stride: 13,
                cameras: 0,
                order: o,
            })
        }
        PACKET_ADC16 => Payload::Adc16(payload),
        PACKET_CALCFLOAT32 => Payload::CalcFloat32(payload),
        other => return Err(CodaError::UnknownPacket(other)),
    };
    Ok(Packet {
        header,
        payload,
        checksum,
    })
}

/// The byte order whose header names a known packet and whose sizes are consistent, big
/// first (the SDK's); `None` if neither.
pub fn detect(d: &[u8]) -> Option<ByteOrder> {
    [ByteOrder::Big, ByteOrder::Little]
        .into_iter()
        .find(|o| decode(d, *o).is_ok())
}

/// One marker to encode: its position (mm) if seen, intensities per camera, residuals per
/// unit (µm).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MarkerOut<'a> {
    pub position_mm: Option<[f32; 3]>,
    pub intensities: &'a [u8],
    pub residuals_um: &'a [u16],
}

/// Encodes a 3DRESULT_EXT datagram into `out` (cleared; `checksum` as the trailer). All
/// markers must have the same numbers of cameras and residuals.
pub fn encode_ext(
    out: &mut Vec<u8>,
    o: ByteOrder,
    h: Header,
    markers: &[MarkerOut],
    checksum: [u8; 4],
) {
    let put16 = |out: &mut Vec<u8>, v: u16| match o {
        ByteOrder::Big => out.extend_from_slice(&v.to_be_bytes()),
        ByteOrder::Little => out.extend_from_slice(&v.to_le_bytes()),
    };
    let put32 = |out: &mut Vec<u8>, v: u32| match o {
        ByteOrder::Big => out.extend_from_slice(&v.to_be_bytes()),
        ByteOrder::Little => out.extend_from_slice(&v.to_le_bytes()),
    };
    out.clear();
    put16(out, h.device);
    put16(out, PACKET_3DRESULT_EXT);
    put32(out, h.tick);
    put32(out, h.page);
    let c = markers.first().map_or(0, |m| m.intensities.len());
    let r = markers.first().map_or(0, |m| m.residuals_um.len());
    put16(out, markers.len() as u16);
    out.push(c as u8);
    out.push(r as u8);
    for m in markers {
        let (p, seen) = match m.position_mm {
            Some(p) => (p, 1u8),
            None => ([0.0; 3], 0),
        };
        for v in p {
            put32(out, v.to_bits());
        }
        out.push(seen);
        out.extend_from_slice(m.intensities);
        for v in m.residuals_um {
            put16(out, *v);
        }
    }
    out.extend_from_slice(&checksum);
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// TV1 of the protocol facts, its checksum bytes left zero (algorithm unknown).
    const TV1: [u8; 56] = [
        0x00, 0x01, 0x00, 0x02, 0x00, 0x00, 0x03, 0xE8, 0x00, 0x00, 0x00, 0x00, 0x00, 0x02, 0x03,
        0x01, 0x42, 0xC9, 0x00, 0x00, 0xC1, 0xA2, 0x00, 0x00, 0x44, 0xBB, 0x80, 0x00, 0x01, 0xC8,
        0xB4, 0x96, 0x00, 0xFA, 0xBF, 0x00, 0x00, 0x00, 0x43, 0x7A, 0x00, 0x00, 0x41, 0x4C, 0x00,
        0x00, 0x00, 0x05, 0x00, 0x00, 0x00, 0x00, 0, 0, 0, 0,
    ];

    #[test]
    fn tv1_decodes_to_its_values() {
        let p = decode(&TV1, ByteOrder::Big).unwrap();
        assert_eq!(
            p.header,
            Header {
                device: 1,
                packet: 2,
                tick: 1000,
                page: 0
            }
        );
        let Payload::Markers(m) = p.payload else {
            panic!("{p:?}")
        };
        assert_eq!(m.len(), 2);
        let m0 = m.get(0).unwrap();
        assert_eq!(m0.position_mm, Some([100.5, -20.25, 1500.0]));
        assert_eq!(m0.intensities, &[200, 180, 150]);
        assert_eq!(m0.residual_um(0), Some(250));
        let m1 = m.get(1).unwrap();
        assert_eq!(m1.position_mm, None, "out of view: never used");
        assert_eq!(m1.intensities, &[5, 0, 0]);
        assert_eq!(m1.residual_um(0), Some(0));
        assert_eq!(detect(&TV1), Some(ByteOrder::Big));
    }

    #[test]
    fn tv1_is_reproduced_byte_for_byte() {
        let mut out = Vec::new();
        encode_ext(
            &mut out,
            ByteOrder::Big,
            Header {
                device: 1,
                packet: PACKET_3DRESULT_EXT,
                tick: 1000,
                page: 0,
            },
            &[
                MarkerOut {
                    position_mm: Some([100.5, -20.25, 1500.0]),
                    intensities: &[200, 180, 150],
                    residuals_um: &[250],
                },
                MarkerOut {
                    position_mm: None,
                    intensities: &[5, 0, 0],
                    residuals_um: &[0],
                },
            ],
            [0; 4],
        );
        // marker 1's coordinates in TV1 are (-0.5, 250, 12.75) though out of view: the
        // encoder writes zeros for an unseen marker, so compare all but those 12 bytes
        assert_eq!(out.len(), 56);
        assert_eq!(&out[..34], &TV1[..34]);
        assert_eq!(&out[46..], &TV1[46..]);
        let mut with_coords = out.clone();
        with_coords[34..46].copy_from_slice(&TV1[34..46]);
        assert_eq!(with_coords, TV1);
    }

    #[test]
    fn the_variants_are_refused_skipped_or_read() {
        let mut tv2 = TV1;
        tv2[13] = 3; // M = 3
        assert!(matches!(
            decode(&tv2, ByteOrder::Big),
            Err(CodaError::SizeMismatch { markers: 3, .. })
        ));
        assert_eq!(
            decode(&TV1[..15], ByteOrder::Big),
            Err(CodaError::TooShort(15))
        );
        let mut tv4 = TV1;
        tv4[..4].copy_from_slice(&[0x01, 0x00, 0x02, 0x00]);
        assert_eq!(
            decode(&tv4, ByteOrder::Big),
            Err(CodaError::UnknownPacket(512))
        );
        let tv5: [u8; 29] = [
            0x00, 0x01, 0x00, 0x01, 0x00, 0x00, 0x00, 0x07, 0x00, 0x00, 0x00, 0x00, 0x3F, 0x80,
            0x00, 0x00, 0x40, 0x00, 0x00, 0x00, 0xC0, 0x40, 0x00, 0x00, 0x01, 0, 0, 0, 0,
        ];
        let p = decode(&tv5, ByteOrder::Big).unwrap();
        assert_eq!(p.header.tick, 7);
        let Payload::Markers(m) = p.payload else {
            panic!()
        };
        assert_eq!(m.get(0).unwrap().position_mm, Some([1.0, 2.0, -3.0]));
        let mut tv6 = tv5[..12].to_vec();
        tv6[3] = PACKET_ADC16 as u8;
        tv6.extend_from_slice(&[0x7F, 0xFF, 0x80, 0x00, 0, 0, 0, 0]);
        let Payload::Adc16(raw) = decode(&tv6, ByteOrder::Big).unwrap().payload else {
            panic!()
        };
        let v: Vec<i16> = raw
            .chunks(2)
            .map(|c| i16::from_be_bytes([c[0], c[1]]))
            .collect();
        assert_eq!(v, [32767, -32768]);
    }

    #[test]
    fn limits_and_non_finite_coordinates() {
        let mut big = TV1.to_vec();
        big.resize(MAX_DATAGRAM + 1, 0);
        assert_eq!(decode(&big, ByteOrder::Big), Err(CodaError::TooLong(4097)));
        let mut c = TV1;
        c[14] = 4;
        assert_eq!(decode(&c, ByteOrder::Big), Err(CodaError::BadCameras(4)));
        let mut r = TV1;
        r[15] = 9;
        assert_eq!(decode(&r, ByteOrder::Big), Err(CodaError::BadResiduals(9)));
        let mut nan = TV1;
        nan[16..20].copy_from_slice(&f32::NAN.to_be_bytes());
        let Payload::Markers(m) = decode(&nan, ByteOrder::Big).unwrap().payload else {
            panic!()
        };
        assert_eq!(m.get(0).unwrap().position_mm, None, "non-finite = not seen");
    }

    #[test]
    fn little_endian_streams_are_detected() {
        let mut out = Vec::new();
        let h = Header {
            device: 1,
            packet: PACKET_3DRESULT_EXT,
            tick: 77,
            page: 1,
        };
        let m = [MarkerOut {
            position_mm: Some([1.0, 2.0, 3.0]),
            intensities: &[50, 60, 70],
            residuals_um: &[],
        }];
        encode_ext(&mut out, ByteOrder::Little, h, &m, [0; 4]);
        assert_eq!(detect(&out), Some(ByteOrder::Little));
        assert_eq!(decode(&out, ByteOrder::Little).unwrap().header, h);
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 100_000, rng_seed: proptest::test_runner::RngSeed::Fixed(1), ..ProptestConfig::default() })]
        /// Mutated datagrams (bytes flipped, cut, extended) never panic (a read past the
        /// datagram would), whatever the byte order.
        #[test]
        fn mutated_datagrams_never_panic(
            flips in proptest::collection::vec((0usize..64, any::<u8>()), 0..6),
            cut in 0usize..70,
            extra in proptest::collection::vec(any::<u8>(), 0..40),
        ) {
            let mut d = TV1.to_vec();
            for (at, v) in flips {
                if at < d.len() {
                    d[at] = v;
                }
            }
            d.truncate(cut.max(1));
            d.extend_from_slice(&extra);
            for o in [ByteOrder::Big, ByteOrder::Little] {
                if let Ok(Packet { payload: Payload::Markers(m), .. }) = decode(&d, o) {
                    prop_assert!(m.len() <= MAX_MARKERS);
                    for mk in m.iter() {
                        let _ = mk.residual_um(7);
                    }
                }
            }
            let _ = detect(&d);
            CASES.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        }
    }

    static CASES: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);

    #[test]
    fn the_mutation_run_has_its_hundred_thousand_cases() {
        mutated_datagrams_never_panic();
        assert!(CASES.load(std::sync::atomic::Ordering::Relaxed) >= 100_000);
    }
}
