//! The KUKA RSI wire format (Robot Sensor Interface, KR C4): the controller's `<Rob>` packet
//! and the sensor's `<Sen>` reply, XML over UDP, one each robot cycle (docs/rsi.md).
//!
//! Robot → PC: `<Rob TYPE="KUKA"><RIst …/><RSol …/><AIPos A1=… A6=…/><ASPos …/><Delay D="n"/>
//! <IPOC>n</IPOC></Rob>` (axes in degrees). PC → robot: `<Sen Type="…"><AK A1=… A6=…/>
//! <IPOC>n</IPOC></Sen>`. Parsed with quick-xml: attribute order, whitespace, an XML
//! declaration, extra elements (EIPos, digital I/O …) and the case of `TYPE`/`Type` are all
//! tolerated. A parser is built once and reused: a well-formed packet costs no allocation.

use std::io::{Cursor, Write};

use quick_xml::events::{BytesStart, Event};
use quick_xml::Reader;

/// Axes of the arm.
pub const AXES: usize = 6;
/// The largest datagram taken; a real `<Rob>` is well under 2 KiB.
pub const MAX_DATAGRAM: usize = 8192;

/// Why a packet was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum PacketError {
    #[error("datagram of {0} bytes, over the {MAX_DATAGRAM}-byte limit")]
    Oversized(usize),
    #[error("not XML a parser can read to its end (truncated?)")]
    Truncated,
    #[error("not well-formed XML: {0}")]
    Xml(String),
    #[error("the root element is <{0}>, not <{1}>")]
    WrongRoot(String, &'static str),
    #[error("no {0}")]
    Missing(&'static str),
    #[error("{element} {attribute}: not a finite number")]
    BadNumber {
        element: &'static str,
        attribute: &'static str,
    },
    #[error("IPOC: not a whole number")]
    BadIpoc,
}

/// What a `<Rob>` packet says (what robcap uses of it).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rob {
    /// The controller's interpolation clock, echoed in the reply.
    pub ipoc: u64,
    /// Actual axis angles A1…A6 (deg).
    pub aipos_deg: [f64; AXES],
    /// Set-point axis angles, if sent (deg).
    pub aspos_deg: Option<[f64; AXES]>,
    /// The controller's count of late packets, if sent.
    pub delay: Option<u64>,
}

/// What a `<Sen>` reply says.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sen {
    pub ipoc: u64,
    /// The axis correction A1…A6 (deg).
    pub ak_deg: [f64; AXES],
}

fn number(v: &[u8]) -> Option<f64> {
    std::str::from_utf8(v)
        .ok()?
        .trim()
        .parse::<f64>()
        .ok()
        .filter(|x| x.is_finite())
}

/// Reads A1…A6 from an element's attributes (any order; others ignored).
fn axes(e: &BytesStart, element: &'static str) -> Result<[f64; AXES], PacketError> {
    const NAMES: [&str; AXES] = ["A1", "A2", "A3", "A4", "A5", "A6"];
    let mut out = [f64::NAN; AXES];
    for a in e.attributes().with_checks(false) {
        let a = a.map_err(|e| PacketError::Xml(e.to_string()))?;
        let key = a.key.local_name();
        if let Some(i) = NAMES
            .iter()
            .position(|n| key.as_ref().eq_ignore_ascii_case(n.as_bytes()))
        {
            out[i] = number(&a.value).ok_or(PacketError::BadNumber {
                element,
                attribute: NAMES[i],
            })?;
        }
    }
    for (i, v) in out.iter().enumerate() {
        if v.is_nan() {
            return Err(PacketError::BadNumber {
                element,
                attribute: NAMES[i],
            });
        }
    }
    Ok(out)
}

fn is(name: &[u8], want: &str) -> bool {
    name.eq_ignore_ascii_case(want.as_bytes())
}

/// The element being read inside the root, for its text.
#[derive(Clone, Copy, PartialEq)]
enum Inside {
    Other,
    Ipoc,
}

/// A reusable parser of one kind of packet: its reader, buffers and name stack persist
/// between packets, so that parsing a well-formed one allocates nothing.
pub struct Parser {
    reader: Reader<Cursor<Vec<u8>>>,
    buf: Vec<u8>,
    root: &'static str,
}

impl Parser {
    fn new(root: &'static str) -> Self {
        let mut p = Self {
            reader: Reader::from_reader(Cursor::new(Vec::with_capacity(MAX_DATAGRAM))),
            buf: Vec::with_capacity(MAX_DATAGRAM),
            root,
        };
        p.reset();
        p
    }

    /// The controller's `<Rob>` packets.
    pub fn rob() -> Self {
        Self::new("Rob")
    }

    /// The sensor's `<Sen>` replies.
    pub fn sen() -> Self {
        Self::new("Sen")
    }

    /// A fresh reader, after a packet it could not read to its end.
    fn reset(&mut self) {
        let data = std::mem::take(self.reader.get_mut().get_mut());
        self.reader = Reader::from_reader(Cursor::new(data));
        self.reader.config_mut().trim_text(true);
    }

    /// Feeds one datagram; the root element's children go to `on` as (name, element) for
    /// empty elements, and the IPOC text is returned.
    fn read(
        &mut self,
        datagram: &[u8],
        mut on: impl FnMut(&[u8], &BytesStart) -> Result<(), PacketError>,
    ) -> Result<u64, PacketError> {
        if datagram.len() > MAX_DATAGRAM {
            return Err(PacketError::Oversized(datagram.len()));
        }
        {
            let cursor = self.reader.get_mut();
            cursor.get_mut().clear();
            cursor.get_mut().extend_from_slice(datagram);
            cursor.set_position(0);
        }
        let r = self.read_root(&mut on);
        if r.is_err() {
            // the reader's state is unknown after a bad packet: start afresh
            self.reset();
        }
        r
    }

    fn read_root(
        &mut self,
        on: &mut impl FnMut(&[u8], &BytesStart) -> Result<(), PacketError>,
    ) -> Result<u64, PacketError> {
        let mut depth = 0usize;
        let mut inside = Inside::Other;
        let mut ipoc = None;
        loop {
            self.buf.clear();
            let ev = self
                .reader
                .read_event_into(&mut self.buf)
                .map_err(|e| PacketError::Xml(e.to_string()))?;
            match ev {
                Event::Start(e) => {
                    if depth == 0 && !is(e.local_name().as_ref(), self.root) {
                        let name = String::from_utf8_lossy(e.local_name().as_ref()).into_owned();
                        return Err(PacketError::WrongRoot(name, self.root));
                    }
                    if depth == 1 {
                        inside = if is(e.local_name().as_ref(), "IPOC") {
                            Inside::Ipoc
                        } else {
                            on(e.local_name().as_ref(), &e)?;
                            Inside::Other
                        };
                    }
                    depth += 1;
                }
                Event::Empty(e) => {
                    if depth == 0 {
                        let name = String::from_utf8_lossy(e.local_name().as_ref()).into_owned();
                        return Err(PacketError::WrongRoot(name, self.root));
                    }
                    if depth == 1 {
                        on(e.local_name().as_ref(), &e)?;
                    }
                }
                Event::Text(t) if depth == 2 && inside == Inside::Ipoc => {
                    let v = std::str::from_utf8(t.as_ref())
                        .ok()
                        .and_then(|s| s.trim().parse::<u64>().ok())
                        .ok_or(PacketError::BadIpoc)?;
                    ipoc = Some(v);
                }
                Event::End(_) => {
                    depth = depth.saturating_sub(1);
                    inside = Inside::Other;
                    if depth == 0 {
                        // the whole root read: stop here, before the end of the data (the
                        // reader stays usable for the next packet)
                        return ipoc.ok_or(PacketError::Missing("IPOC"));
                    }
                }
                Event::Eof => return Err(PacketError::Truncated),
                _ => {}
            }
        }
    }

    /// Parses a controller packet.
    pub fn parse_rob(&mut self, datagram: &[u8]) -> Result<Rob, PacketError> {
        let (mut aipos, mut aspos, mut delay) = (None, None, None);
        let ipoc = self.read(datagram, |name, e| {
            if is(name, "AIPos") {
                aipos = Some(axes(e, "AIPos")?);
            } else if is(name, "ASPos") {
                aspos = Some(axes(e, "ASPos")?);
            } else if is(name, "Delay") {
                for a in e.attributes().with_checks(false).flatten() {
                    if a.key.local_name().as_ref().eq_ignore_ascii_case(b"D") {
                        delay = number(&a.value).filter(|d| *d >= 0.0).map(|d| d as u64);
                    }
                }
            }
            Ok(())
        })?;
        Ok(Rob {
            ipoc,
            aipos_deg: aipos.ok_or(PacketError::Missing("AIPos"))?,
            aspos_deg: aspos,
            delay,
        })
    }

    /// Parses a sensor reply.
    pub fn parse_sen(&mut self, datagram: &[u8]) -> Result<Sen, PacketError> {
        let mut ak = None;
        let ipoc = self.read(datagram, |name, e| {
            if is(name, "AK") {
                ak = Some(axes(e, "AK")?);
            }
            Ok(())
        })?;
        Ok(Sen {
            ipoc,
            ak_deg: ak.ok_or(PacketError::Missing("AK"))?,
        })
    }
}

/// Writes the reply `<Sen Type="…"><AK A1=… …/><IPOC>n</IPOC></Sen>` into `out` (cleared
/// first; no allocation once `out` has room).
pub fn write_sen(out: &mut Vec<u8>, sen_type: &str, ak_deg: &[f64; AXES], ipoc: u64) {
    out.clear();
    let _ = write!(out, "<Sen Type=\"{sen_type}\"><AK");
    for (i, a) in ak_deg.iter().enumerate() {
        let _ = write!(out, " A{}=\"{:.6}\"", i + 1, a);
    }
    let _ = write!(out, " /><IPOC>{ipoc}</IPOC></Sen>");
}

/// Writes a controller packet (the simulated KR C4's), with the TCP pose elements the real
/// controller sends (`RIst`, `RSol`, here zero: robcap does not read them).
pub fn write_rob(
    out: &mut Vec<u8>,
    aipos_deg: &[f64; AXES],
    aspos_deg: &[f64; AXES],
    delay: u64,
    ipoc: u64,
) {
    out.clear();
    let _ = write!(
        out,
        "<Rob TYPE=\"KUKA\"><RIst X=\"0.0\" Y=\"0.0\" Z=\"0.0\" A=\"0.0\" B=\"0.0\" C=\"0.0\" />\
         <RSol X=\"0.0\" Y=\"0.0\" Z=\"0.0\" A=\"0.0\" B=\"0.0\" C=\"0.0\" /><AIPos"
    );
    for (i, a) in aipos_deg.iter().enumerate() {
        let _ = write!(out, " A{}=\"{:.6}\"", i + 1, a);
    }
    let _ = write!(out, " /><ASPos");
    for (i, a) in aspos_deg.iter().enumerate() {
        let _ = write!(out, " A{}=\"{:.6}\"", i + 1, a);
    }
    let _ = write!(out, " /><Delay D=\"{delay}\" /><IPOC>{ipoc}</IPOC></Rob>");
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const KUKA: &str = r#"<Rob TYPE="KUKA">
  <RIst X="1815.0" Y="0.0" Z="2290.0" A="0.0" B="90.0" C="0.0"/>
  <RSol X="1815.0" Y="0.0" Z="2290.0" A="0.0" B="90.0" C="0.0"/>
  <AIPos A1="0.0" A2="-90.0" A3="90.0" A4="0.0" A5="0.0" A6="0.0"/>
  <ASPos A1="0.0" A2="-90.0" A3="90.0" A4="0.0" A5="0.0" A6="0.0"/>
  <EIPos E1="0.0" E2="0.0" E3="0.0" E4="0.0" E5="0.0" E6="0.0"/>
  <Delay D="0"/>
  <Digin>0</Digin>
  <IPOC>4208163280</IPOC>
</Rob>"#;

    #[test]
    fn a_controller_packet_with_extra_elements_reads() {
        let r = Parser::rob().parse_rob(KUKA.as_bytes()).unwrap();
        assert_eq!(r.ipoc, 4208163280);
        assert_eq!(r.aipos_deg, [0.0, -90.0, 90.0, 0.0, 0.0, 0.0]);
        assert_eq!(r.delay, Some(0));
        assert!(r.aspos_deg.is_some());
    }

    #[test]
    fn order_case_whitespace_and_a_declaration_are_tolerated() {
        let p = "<?xml version=\"1.0\"?>\n<Rob Type='KUKA'><IPOC> 12 </IPOC>\
                 <AIPos A6='6' A5=\"5\"  A4='4'\tA3='3' A2='-2.5e1' A1='1'></AIPos></Rob>\n";
        let r = Parser::rob().parse_rob(p.as_bytes()).unwrap();
        assert_eq!(r.ipoc, 12);
        assert_eq!(r.aipos_deg, [1.0, -25.0, 3.0, 4.0, 5.0, 6.0]);
        assert_eq!(r.delay, None);
    }

    #[test]
    fn bad_packets_are_refused_and_the_parser_recovers() {
        let mut p = Parser::rob();
        let cut = &KUKA.as_bytes()[..KUKA.len() / 2];
        for (bad, want) in [
            (cut.to_vec(), ""),
            (KUKA.replace("</Rob>", "").into_bytes(), "truncated"),
            (
                KUKA.replace("A2=\"-90.0\"", "A2=\"abc\"").into_bytes(),
                "AIPos A2",
            ),
            (
                KUKA.replace("A2=\"-90.0\"", "A2=\"NaN\"").into_bytes(),
                "AIPos A2",
            ),
            (
                KUKA.replace(" A5=\"0.0\" A6", " A6").into_bytes(),
                "AIPos A5",
            ),
            (
                KUKA.replace("<IPOC>4208163280</IPOC>", "").into_bytes(),
                "no IPOC",
            ),
            (KUKA.replace("4208163280", "-4").into_bytes(), "IPOC"),
            (KUKA.replace("Rob", "Sen").into_bytes(), "not <Rob>"),
            (vec![b' '; MAX_DATAGRAM + 1], "over the"),
            (b"\xff\xfe<<<".to_vec(), ""),
            (Vec::new(), "truncated"),
        ] {
            let e = p.parse_rob(&bad).unwrap_err().to_string();
            assert!(e.contains(want), "{e:?} lacks {want:?}");
            // the next good packet still reads
            assert_eq!(p.parse_rob(KUKA.as_bytes()).unwrap().ipoc, 4208163280);
        }
    }

    #[test]
    fn replies_round_trip() {
        let mut out = Vec::new();
        let ak = [0.5, -1.25, 3.0, 0.0, -0.000001, 170.0];
        write_sen(&mut out, "ImFree", &ak, 99);
        let s = std::str::from_utf8(&out).unwrap();
        assert!(
            s.starts_with("<Sen Type=\"ImFree\"><AK A1=\"0.500000\""),
            "{s}"
        );
        assert!(s.ends_with("<IPOC>99</IPOC></Sen>"), "{s}");
        let back = Parser::sen().parse_sen(&out).unwrap();
        assert_eq!(back.ipoc, 99);
        for i in 0..AXES {
            assert!((back.ak_deg[i] - ak[i]).abs() <= 5e-7);
        }
    }

    proptest! {
        // seeded: the same cases on every run
        #![proptest_config(ProptestConfig { rng_seed: proptest::test_runner::RngSeed::Fixed(1), ..ProptestConfig::default() })]
        #[test]
        fn written_packets_read_back(
            q in proptest::array::uniform6(-350.0f64..350.0),
            delay in 0u64..1000,
            ipoc in 0u64..u64::MAX / 2,
        ) {
            let mut out = Vec::new();
            write_rob(&mut out, &q, &q, delay, ipoc);
            let r = Parser::rob().parse_rob(&out).unwrap();
            prop_assert_eq!(r.ipoc, ipoc);
            prop_assert_eq!(r.delay, Some(delay));
            for i in 0..AXES {
                prop_assert!((r.aipos_deg[i] - q[i]).abs() <= 5e-7);
            }
        }

        #[test]
        fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..600)) {
            let mut p = Parser::rob();
            let _ = p.parse_rob(&bytes);
            prop_assert!(p.parse_rob(KUKA.as_bytes()).is_ok());
        }
    }
}
