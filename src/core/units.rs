//! Unit conversions at the edges. Inside robcap everything is SI (metres, seconds, radians);
//! files speak millimetres and degrees. Every conversion goes through here.

/// Metres per millimetre.
pub const M_PER_MM: f64 = 1e-3;

/// Millimetres to metres.
pub fn mm_to_m(mm: f64) -> f64 {
    mm * M_PER_MM
}

/// Metres to millimetres.
pub fn m_to_mm(m: f64) -> f64 {
    m / M_PER_MM
}

/// The size in metres of a C3D POINT:UNITS string (already trimmed of padding), if known.
pub fn length_unit_to_m(unit: &str) -> Option<f64> {
    match unit.trim_matches(|c: char| c == '\0' || c.is_whitespace()) {
        "mm" | "MM" | "millimeters" | "millimetres" => Some(1e-3),
        "cm" | "CM" => Some(1e-2),
        "m" | "M" | "meters" | "metres" => Some(1.0),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn units_round_trip_and_padding() {
        assert_eq!(m_to_mm(mm_to_m(123.5)), 123.5);
        assert_eq!(length_unit_to_m("mm\0\0"), Some(1e-3));
        assert_eq!(length_unit_to_m(" m  "), Some(1.0));
        assert_eq!(length_unit_to_m("furlong"), None);
    }
}
