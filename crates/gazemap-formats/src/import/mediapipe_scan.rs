//! A hand-written scanner of the common MediaPipe JSON Lines record,
//! `{"frame": N, "timestamp_ms": T, "matrix": [[a, b, c, d], [..], [..], [..]]}` (keys in any
//! order, `timestamp_ms` optional or `null`), that reads the 18 numbers straight from the text
//! with no intermediate structure: the importer's hot path ([`super::mediapipe`]).
//!
//! It accepts only what JSON (RFC 8259) accepts for that record and gives exactly the numbers
//! serde_json gives (both parse correctly rounded: the workspace enables serde_json's
//! `float_roundtrip`; the scanner reads the digits in one pass and takes Clinger's exact fast
//! path where it applies, `str::parse::<f64>` elsewhere), about twice as fast. Anything
//! else — another key, an escape in a key, a duplicate key, a flat matrix, a non-finite or
//! out-of-range number, a syntax error, trailing text — returns `None`, and the caller parses
//! the line by the typed and then the general serde path, which words every message. A test
//! checks the scanner against serde_json on every record it takes and on near misses.

/// The common record: frame index, time (ms) if given, the matrix row by row.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct CommonRecord {
    pub frame: u64,
    pub timestamp_ms: Option<f64>,
    pub matrix: [[f64; 4]; 4],
}

/// The record of `text` if it is a common record with finite numbers, else `None`.
pub(crate) fn scan_common(text: &str) -> Option<CommonRecord> {
    let mut s = Scanner {
        text,
        bytes: text.as_bytes(),
        at: 0,
    };
    s.record()
}

struct Scanner<'a> {
    text: &'a str,
    bytes: &'a [u8],
    at: usize,
}

impl Scanner<'_> {
    fn skip_ws(&mut self) {
        while let Some(b' ' | b'\t' | b'\n' | b'\r') = self.bytes.get(self.at) {
            self.at += 1;
        }
    }

    /// Skips whitespace, then consumes `byte` (or fails).
    fn expect(&mut self, byte: u8) -> Option<()> {
        self.skip_ws();
        (self.bytes.get(self.at) == Some(&byte)).then(|| self.at += 1)
    }

    /// A key without escapes.
    fn key(&mut self) -> Option<&str> {
        self.expect(b'"')?;
        let start = self.at;
        let len = self.bytes[start..]
            .iter()
            .position(|&b| b == b'"' || b == b'\\' || b < 0x20)?;
        if self.bytes[start + len] != b'"' {
            return None;
        }
        self.at = start + len + 1;
        Some(&self.text[start..start + len])
    }

    fn record(&mut self) -> Option<CommonRecord> {
        self.expect(b'{')?;
        let (mut frame, mut time, mut matrix) = (None, None::<Option<f64>>, None);
        loop {
            match self.key()? {
                "frame" if frame.is_none() => {
                    self.expect(b':')?;
                    frame = Some(self.unsigned()?);
                }
                "timestamp_ms" if time.is_none() => {
                    self.expect(b':')?;
                    self.skip_ws();
                    time = Some(if self.bytes[self.at..].starts_with(b"null") {
                        self.at += 4;
                        None
                    } else {
                        Some(self.number()?)
                    });
                }
                "matrix" if matrix.is_none() => {
                    self.expect(b':')?;
                    matrix = Some(self.matrix()?);
                }
                _ => return None,
            }
            self.skip_ws();
            match self.bytes.get(self.at)? {
                b',' => self.at += 1,
                b'}' => {
                    self.at += 1;
                    break;
                }
                _ => return None,
            }
        }
        self.skip_ws();
        if self.at != self.bytes.len() {
            return None;
        }
        Some(CommonRecord {
            frame: frame?,
            timestamp_ms: time.flatten(),
            matrix: matrix?,
        })
    }

    fn matrix(&mut self) -> Option<[[f64; 4]; 4]> {
        let mut m = [[0.0; 4]; 4];
        self.expect(b'[')?;
        for (i, row) in m.iter_mut().enumerate() {
            if i > 0 {
                self.expect(b',')?;
            }
            self.expect(b'[')?;
            for (j, x) in row.iter_mut().enumerate() {
                if j > 0 {
                    self.expect(b',')?;
                }
                *x = self.number()?;
            }
            self.expect(b']')?;
        }
        self.expect(b']')?;
        Some(m)
    }

    /// A JSON integer ≥ 0 that fits in u64 (no sign, fraction or exponent, no leading zero).
    fn unsigned(&mut self) -> Option<u64> {
        self.skip_ws();
        let start = self.at;
        let digits = self.digits();
        if digits == 0 || (digits > 1 && self.bytes[start] == b'0') {
            return None;
        }
        if let Some(b'.' | b'e' | b'E') = self.bytes.get(self.at) {
            return None;
        }
        self.text[start..self.at].parse().ok()
    }

    /// A finite JSON number: `-?(0|[1-9][0-9]*)(\.[0-9]+)?([eE][+-]?[0-9]+)?`, in one pass.
    /// Its value is the decimal w·10^e with the digits w accumulated on the way; where w < 2⁵³
    /// and |e| ≤ 22 both are exact doubles and one multiplication or division rounds correctly
    /// (Clinger's fast path, as serde_json and the standard library take it); any other
    /// number goes to `str::parse`, correctly rounded too.
    fn number(&mut self) -> Option<f64> {
        const POW10: [f64; 23] = [
            1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10, 1e11, 1e12, 1e13, 1e14, 1e15,
            1e16, 1e17, 1e18, 1e19, 1e20, 1e21, 1e22,
        ];
        self.skip_ws();
        let start = self.at;
        let negative = self.bytes.get(self.at) == Some(&b'-');
        if negative {
            self.at += 1;
        }
        // w, its digit count (leading zeros of the fraction included: harmless, w stays small).
        let (mut w, mut digits, mut frac) = (0u64, 0usize, 0i32);
        let int_start = self.at;
        let int_digits = self.accumulate(&mut w);
        if int_digits == 0 || (int_digits > 1 && self.bytes[int_start] == b'0') {
            return None;
        }
        digits += int_digits;
        if self.bytes.get(self.at) == Some(&b'.') {
            self.at += 1;
            let frac_digits = self.accumulate(&mut w);
            if frac_digits == 0 {
                return None;
            }
            digits += frac_digits;
            frac = frac_digits as i32;
        }
        let mut exp = 0i32;
        if let Some(b'e' | b'E') = self.bytes.get(self.at) {
            self.at += 1;
            let minus = match self.bytes.get(self.at) {
                Some(b'-') => {
                    self.at += 1;
                    true
                }
                Some(b'+') => {
                    self.at += 1;
                    false
                }
                _ => false,
            };
            let exp_start = self.at;
            while let Some(&b) = self.bytes.get(self.at)
                && b.is_ascii_digit()
            {
                exp = exp.saturating_mul(10).saturating_add(i32::from(b - b'0'));
                self.at += 1;
            }
            if self.at == exp_start {
                return None;
            }
            if minus {
                exp = -exp;
            }
        }
        let e = exp.saturating_sub(frac);
        let x = if digits <= 19 && w < (1 << 53) && (-22..=22).contains(&e) {
            let m = w as f64;
            let v = if e >= 0 {
                m * POW10[e as usize]
            } else {
                m / POW10[(-e) as usize]
            };
            if negative { -v } else { v }
        } else {
            self.text[start..self.at].parse().ok()?
        };
        x.is_finite().then_some(x)
    }

    /// Consumes ASCII digits, appending them to `w` (wrapping: only meaningful for ≤ 19
    /// digits in all); their count.
    fn accumulate(&mut self, w: &mut u64) -> usize {
        let start = self.at;
        while let Some(&b) = self.bytes.get(self.at)
            && b.is_ascii_digit()
        {
            *w = w.wrapping_mul(10).wrapping_add(u64::from(b - b'0'));
            self.at += 1;
        }
        self.at - start
    }

    /// Consumes ASCII digits; their count.
    fn digits(&mut self) -> usize {
        let n = self.bytes[self.at..]
            .iter()
            .take_while(|b| b.is_ascii_digit())
            .count();
        self.at += n;
        n
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// What serde_json (the reference: typed, `float_roundtrip`) makes of a line, in the
    /// scanner's terms; `None` where it fails or where the record is not the common one.
    fn by_serde(text: &str) -> Option<CommonRecord> {
        #[derive(serde::Deserialize)]
        #[serde(deny_unknown_fields)]
        struct Line {
            frame: u64,
            #[serde(default)]
            timestamp_ms: Option<f64>,
            matrix: [[f64; 4]; 4],
        }
        let line: Line = serde_json::from_str(text).ok()?;
        let finite = line.timestamp_ms.is_none_or(f64::is_finite)
            && line.matrix.iter().flatten().all(|x| x.is_finite());
        finite.then_some(CommonRecord {
            frame: line.frame,
            timestamp_ms: line.timestamp_ms,
            matrix: line.matrix,
        })
    }

    fn line(frame: &str, time: &str, numbers: [&str; 16]) -> String {
        let row = |i: usize| numbers[4 * i..4 * i + 4].join(", ");
        format!(
            r#"{{"frame": {frame}{time}, "matrix": [[{}], [{}], [{}], [{}]]}}"#,
            row(0),
            row(1),
            row(2),
            row(3)
        )
    }

    #[test]
    fn the_scanner_reads_what_serde_json_reads() {
        let taken = [
            r#"{"frame": 7, "timestamp_ms": 233.3, "matrix": [[0.98, 0.0, 0.2, 1.5], [0, 1, 0, -2.0], [-0.2, 0.0, 0.98, -6e1], [0, 0, 0, 1]]}"#,
            r#"{"matrix":[[1,0,0,0],[0,1,0,0],[0,0,1,-50.5],[0,0,0,1.0]],"timestamp_ms":null,"frame":0}"#,
            "{ \"frame\" :12 ,\t\"matrix\" : [ [ 0.0 , -1.0,0.0,3.25E0],[1.0,0.0,0.0,0],[0,0,1,-40],[0,0,0,1] ] }  ",
            r#"{"frame": 18446744073709551615, "matrix": [[1e-320, -0.0, 2.2250738585072014e-308, 1.7976931348623157e308], [0.1, 0.2, 0.3, 123456789012345678901234567890], [0.30000000000000004, 9007199254740993, 1E+2, 1e-2], [0, 0, 0, 1]]}"#,
        ];
        for text in taken {
            let scanned = scan_common(text);
            assert!(scanned.is_some(), "{text}");
            let reference = by_serde(text).expect("serde_json reads it");
            // Bit for bit (−0.0 included).
            let bits = |r: &CommonRecord| {
                (
                    r.frame,
                    r.timestamp_ms.map(f64::to_bits),
                    r.matrix.map(|row| row.map(f64::to_bits)),
                )
            };
            assert_eq!(bits(&scanned.unwrap()), bits(&reference), "{text}");
        }
    }

    #[test]
    fn near_misses_go_to_the_serde_paths() {
        let ok = [
            "1", "0", "0", "0", "0", "1", "0", "0", "0", "0", "1", "0", "0", "0", "0", "1",
        ];
        let with = |k: usize, v: &'static str| {
            let mut n = ok;
            n[k] = v;
            line("3", "", n)
        };
        let refused = [
            with(0, "01"),
            with(1, "1."),
            with(2, ".5"),
            with(3, "+1"),
            with(4, "1e"),
            with(5, "1e+"),
            with(6, "1e400"),
            with(7, "NaN"),
            with(8, "\"1\""),
            with(9, "- 1"),
            with(10, "null"),
            line("-1", "", ok),
            line("1.0", "", ok),
            line("1e2", "", ok),
            line("01", "", ok),
            line("18446744073709551616", "", ok),
            line("3", r#", "timestamp_ms": Infinity"#, ok),
            line("3", r#", "timestamp_ms": nul"#, ok),
            line("3", r#", "timestamp_ms": 1, "timestamp_ms": 2"#, ok),
            line("3", r#", "frame": 4"#, ok),
            line("3", r#", "extra": 1"#, ok),
            line("3", r#", "fr\u0061me": 4"#, ok),
            r#"{"frame": 1, "matrix": [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]}"#.into(),
            r#"{"frame": 1, "matrix": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0]]}"#.into(),
            r#"{"frame": 1, "matrix": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1, 5]]}"#.into(),
            r#"{"frame": 1, "matrix": null}"#.into(),
            r#"{"frame": 1}"#.into(),
            r#"{"matrix": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}"#.into(),
            format!("{} x", line("3", "", ok)),
            format!("{},", line("3", "", ok)),
            line("3", "", ok).replacen('{', "{,", 1),
            line("3", "", ok).replace(", \"matrix\"", " \"matrix\""),
            line("3", "", ok).replacen("]]", "],]", 1),
            String::new(),
            "{".into(),
            "[1, 2]".into(),
        ];
        for text in &refused {
            assert_eq!(scan_common(text), None, "{text}");
        }
        // The scanner refuses only where the serde paths are needed: each refused line that
        // serde_json reads as a common record with finite numbers would be a scanner bug.
        for text in &refused {
            assert_eq!(by_serde(text), None, "serde_json reads {text}");
        }
    }

    proptest::proptest! {
        /// Random records in the forms a writer produces (shortest, exponent, fixed, integer;
        /// with or without spaces) read the same as by serde_json.
        #[test]
        fn random_records_read_as_by_serde_json(
            values in proptest::collection::vec((-1e3f64..1e3, -8i32..8, 0u8..4), 17),
            frame in proptest::num::u64::ANY,
            compact in proptest::bool::ANY,
        ) {
            let numbers: Vec<String> = values
                .iter()
                .map(|&(m, e, form)| {
                    let x = m * 10f64.powi(e);
                    match form {
                        0 => format!("{x}"),
                        1 => format!("{x:e}"),
                        2 => format!("{x:.6}"),
                        _ => format!("{}", x.round() as i64),
                    }
                })
                .collect();
            let n: [&str; 16] = std::array::from_fn(|k| numbers[k].as_str());
            let time = format!(r#", "timestamp_ms": {}"#, numbers[16]);
            let text = line(&frame.to_string(), &time, n);
            let text = if compact { text.replace(", ", ",") } else { text };
            proptest::prop_assert!(scan_common(&text).is_some(), "{}", text);
            proptest::prop_assert_eq!(scan_common(&text), by_serde(&text), "{}", text);
        }
    }
}
