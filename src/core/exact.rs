//! Fixed-length arrays read from a settings file at exactly their length. serde reads an
//! `[T; N]` by taking its first N elements, and the TOML reader does not object to more: a
//! `gain = [1.0, 1.0, 0.8, 9.0]` (a fourth value that means nothing) was accepted as the
//! first three. Every fixed array of a file a person writes goes through [`array`] (or
//! [`matrix`]), so a value too many is an error at its line, as one too few always was.

use serde::de::{Deserialize, Deserializer, Error};

/// `#[serde(deserialize_with = "crate::core::exact::array")]` on an `[T; N]` field.
pub fn array<'de, D, T, const N: usize>(d: D) -> Result<[T; N], D::Error>
where
    D: Deserializer<'de>,
    T: Deserialize<'de>,
{
    let v = Vec::<T>::deserialize(d)?;
    let n = v.len();
    v.try_into()
        .map_err(|_| D::Error::invalid_length(n, &format!("an array of {N} values").as_str()))
}

/// The same for an `[[T; C]; R]` field (R rows of C values).
pub fn matrix<'de, D, T, const R: usize, const C: usize>(d: D) -> Result<[[T; C]; R], D::Error>
where
    D: Deserializer<'de>,
    T: Deserialize<'de>,
{
    let rows = Vec::<Vec<T>>::deserialize(d)?;
    let n = rows.len();
    let mut out = Vec::with_capacity(R);
    for (i, row) in rows.into_iter().enumerate() {
        let c = row.len();
        let row: [T; C] = row.try_into().map_err(|_| {
            D::Error::invalid_length(
                c,
                &format!("row {} of {R} rows of {C} values", i + 1).as_str(),
            )
        })?;
        out.push(row);
    }
    out.try_into()
        .map_err(|_| D::Error::invalid_length(n, &format!("{R} rows of {C} values").as_str()))
}

#[cfg(test)]
mod tests {
    use serde::Deserialize;

    #[derive(Debug, Deserialize, PartialEq)]
    struct S {
        #[serde(deserialize_with = "super::array")]
        v: [f64; 3],
        #[serde(deserialize_with = "super::matrix")]
        m: [[f64; 2]; 2],
    }

    fn parse(text: &str) -> Result<S, String> {
        toml::from_str(text).map_err(|e| e.to_string())
    }

    #[test]
    fn exactly_n_values_are_read_and_any_other_count_is_refused_at_its_line() {
        let ok = parse("v = [1.0, 2.0, 3.0]\nm = [[1.0, 2.0], [3.0, 4.0]]\n").unwrap();
        assert_eq!(ok.v, [1.0, 2.0, 3.0]);
        assert_eq!(ok.m, [[1.0, 2.0], [3.0, 4.0]]);
        for (text, line, needle) in [
            (
                "m = [[1.0, 2.0], [3.0, 4.0]]\nv = [1.0, 2.0, 3.0, 9.0]\n",
                2,
                "invalid length 4, expected an array of 3 values",
            ),
            (
                "v = [1.0, 2.0]\nm = [[1.0, 2.0], [3.0, 4.0]]\n",
                1,
                "invalid length 2, expected an array of 3 values",
            ),
            (
                "v = [1.0, 2.0, 3.0]\nm = [[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]]\n",
                2,
                "invalid length 3, expected 2 rows of 2 values",
            ),
            (
                "v = [1.0, 2.0, 3.0]\nm = [[1.0, 2.0], [3.0, 4.0, 5.0]]\n",
                2,
                "invalid length 3, expected row 2 of 2 rows of 2 values",
            ),
        ] {
            let e = parse(text).unwrap_err();
            assert!(e.contains(needle), "{text}: {e}");
            assert!(e.contains(&format!("line {line}")), "{text}: {e}");
        }
    }
}
