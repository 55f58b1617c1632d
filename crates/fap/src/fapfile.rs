//! The MPEG-4 ASCII `.fap` file (mpeg4-fap.md §5), in the portable profile:
//! header `2.1 <name> <int fps> <n>`, then per frame a 68-token mask line and
//! a value line `<frame_no> <values of masked FAPs in FAP order>`; no
//! comments, `mask[1] = mask[2] = 0` (no viseme/expression), integer values.
//! The parser is more lenient (skips `#` lines, reads tokens not lines,
//! accepts FAP 1/2 entries with their 4/6 fields) but never allocates from a
//! number it read.

use thiserror::Error;

/// Low-level FAP count in a mask line.
pub const NUM_FAPS: usize = 68;

/// One frame: which FAPs are present and their values (index = FAP − 1).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FapFileFrame {
    /// 0-based frame number as written.
    pub frame_no: u32,
    /// Present flags, FAP 1..=68.
    pub mask: [bool; NUM_FAPS],
    /// Values (0 where not present). FAP 1/2 keep only their first field.
    pub values: [i32; NUM_FAPS],
}

/// A whole `.fap` file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FapFile {
    /// Version token, `2.1` when we write.
    pub version: String,
    /// Name token (no whitespace).
    pub name: String,
    /// Integer frame rate.
    pub fps: u32,
    /// The frames.
    pub frames: Vec<FapFileFrame>,
}

/// Why a `.fap` text was rejected.
#[derive(Debug, Error, PartialEq, Eq)]
#[error("line {line}: {what}")]
pub struct FapFileError {
    /// 1-based line.
    pub line: usize,
    /// What was expected.
    pub what: String,
}

/// Writes a file. The name is made whitespace-free; values are written as given.
pub fn write(f: &FapFile) -> String {
    let name: String = f.name.chars().map(|c| if c.is_whitespace() { '_' } else { c }).collect();
    let name = if name.is_empty() { "salam".to_string() } else { name };
    let mut s = format!("{} {} {} {}\n", f.version, name, f.fps, f.frames.len());
    for fr in &f.frames {
        let mask: Vec<&str> = fr.mask.iter().map(|&m| if m { "1" } else { "0" }).collect();
        s.push_str(&mask.join(" "));
        s.push('\n');
        s.push_str(&fr.frame_no.to_string());
        for (m, v) in fr.mask.iter().zip(&fr.values) {
            if *m {
                s.push(' ');
                s.push_str(&v.to_string());
            }
        }
        s.push('\n');
    }
    s
}

struct Tokens<'a> {
    lines: std::iter::Enumerate<std::str::Lines<'a>>,
    cur: std::str::SplitWhitespace<'a>,
    line: usize,
}

impl<'a> Tokens<'a> {
    fn next(&mut self) -> Option<(&'a str, usize)> {
        loop {
            if let Some(t) = self.cur.next() {
                return Some((t, self.line));
            }
            let (i, l) = self.lines.next()?;
            self.line = i + 1;
            self.cur =
                if l.trim_start().starts_with('#') { "".split_whitespace() } else { l.split_whitespace() };
        }
    }

    fn need(&mut self, what: &str) -> Result<(&'a str, usize), FapFileError> {
        let line = self.line.max(1);
        self.next().ok_or_else(|| FapFileError { line, what: format!("file ends, expected {what}") })
    }

    fn int<T: std::str::FromStr>(&mut self, what: &str) -> Result<T, FapFileError> {
        let (t, line) = self.need(what)?;
        // Xface accepts floats for values; round them rather than reject.
        t.parse::<T>().or_else(|_| {
            t.parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .and_then(|v| v.round().to_string().parse::<T>().ok())
                .ok_or_else(|| FapFileError { line, what: format!("{what}: {t:?} is not an integer") })
        })
    }
}

/// Parses a file.
pub fn parse(text: &str) -> Result<FapFile, FapFileError> {
    let mut t = Tokens { lines: text.lines().enumerate(), cur: "".split_whitespace(), line: 0 };
    let (version, _) = t.need("version")?;
    let (name, _) = t.need("name")?;
    let fps: f64 = t.int("fps")?;
    let n: u64 = t.int("frame count")?;
    let mut frames = Vec::new();
    for _ in 0..n {
        let mut mask = [false; NUM_FAPS];
        for m in mask.iter_mut() {
            let (tok, line) = t.need("mask flag")?;
            *m = match tok {
                "0" => false,
                "1" => true,
                _ => return Err(FapFileError { line, what: format!("mask flag {tok:?}, expected 0 or 1") }),
            };
        }
        let frame_no: u32 = t.int("frame number")?;
        let mut values = [0i32; NUM_FAPS];
        for (k, (m, v)) in mask.iter().zip(values.iter_mut()).enumerate() {
            if !m {
                continue;
            }
            *v = t.int(&format!("value of FAP {}", k + 1))?;
            let extra = match k {
                0 => 3,
                1 => 5,
                _ => 0,
            };
            for _ in 0..extra {
                let _: i64 = t.int("viseme/expression field")?;
            }
        }
        frames.push(FapFileFrame { frame_no, mask, values });
    }
    if let Some((tok, line)) = t.next() {
        return Err(FapFileError { line, what: format!("unexpected {tok:?} after {n} frames") });
    }
    Ok(FapFile { version: version.to_string(), name: name.to_string(), fps: fps.max(0.0) as u32, frames })
}

/// The `.fap` file of a decoded stream: every MPEG-4 FAP we code or derive
/// (the same mask on every frame), values clamped to the codable range at
/// fap_quant 1 (I range × QP of mpeg4-fap.md §3.2), frames numbered from 0.
pub fn from_decoded(frames: &[crate::codec::DecodedFrame], name: &str, fps: f32) -> FapFile {
    use crate::faps::{CHANNELS, DERIVED};
    let mut mask = [false; NUM_FAPS];
    for f in CHANNELS.iter().map(|c| c.fap).chain(DERIVED) {
        if (1..=NUM_FAPS as u8).contains(&f) {
            mask[usize::from(f) - 1] = true;
        }
    }
    let frames = frames
        .iter()
        .enumerate()
        .map(|(i, d)| {
            let mut values = [0i32; NUM_FAPS];
            for (k, v) in values.iter_mut().enumerate() {
                if mask[k] {
                    let fap = (k + 1) as u8;
                    *v = d.faps.get(fap).clamp(-codable(fap), codable(fap));
                }
            }
            FapFileFrame { frame_no: i as u32, mask, values }
        })
        .collect();
    let fps = if fps.is_finite() { fps.round().clamp(1.0, 1000.0) as u32 } else { 25 };
    FapFile { version: "2.1".into(), name: name.into(), fps, frames }
}

/// Largest |value| the MPEG-4 reference codec can code for a FAP at
/// fap_quant 1 (I range × QP); derived FAPs use their standard entries.
pub fn codable(fap: u8) -> i32 {
    let (range, qp) = match fap {
        3 => (1080, 4),
        4 | 6 | 7 | 12 | 13 => (600, 2),
        5 => (1860, 2),
        33 | 34 => (900, 2),
        _ => return crate::faps::channel(fap).map_or(0, |c| i32::from(c.irange) * i32::from(c.qp)),
    };
    range * qp
}

#[cfg(test)]
mod tests {
    use super::*;

    const EXAMPLE: &str = "2.1 tracked_demo 25 3
0 0 1 1 1 1 1 0 0 0 0 1 1 0 0 0 0 0 1 1 1 1 0 0 0 0 0 0 0 0 1 1 1 1 1 1 0 0 0 0 0 0 0 0 0 0 0 1 1 1 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0
0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0
0 0 1 1 1 1 1 0 0 0 0 1 1 0 0 0 0 0 1 1 1 1 0 0 0 0 0 0 0 0 1 1 1 1 1 1 0 0 0 0 0 0 0 0 0 0 0 1 1 1 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0
1 150 -30 -220 40 40 25 25 0 0 0 0 60 60 80 80 60 60 0 8727 -3491
0 0 1 1 1 1 1 0 0 0 0 1 1 0 0 0 0 0 1 1 1 1 0 0 0 0 0 0 0 0 1 1 1 1 1 1 0 0 0 0 0 0 0 0 0 0 0 1 1 1 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0
2 300 -50 -420 60 60 40 40 900 900 100 100 120 120 140 140 100 100 -1745 17453 0
";

    #[test]
    fn parses_the_reference_example_and_writes_it_back_byte_for_byte() {
        let f = parse(EXAMPLE).unwrap();
        assert_eq!((f.fps, f.frames.len()), (25, 3));
        assert_eq!(f.frames[1].values[2], 150);
        assert_eq!(f.frames[2].values[49], 0);
        assert_eq!(f.frames[2].values[48], 17453);
        assert_eq!(f.frames[1].mask.iter().filter(|&&m| m).count(), 20);
        assert_eq!(write(&f), EXAMPLE);
    }

    #[test]
    fn errors_name_the_line() {
        let e = parse("2.1 x 25 1\n0 0 2").unwrap_err();
        assert_eq!(e.line, 2);
        assert!(parse("2.1 x 25 5\n").unwrap_err().what.contains("file ends"));
        assert!(parse(&format!("{EXAMPLE}junk")).is_err());
        // A huge frame count must not allocate up front.
        assert!(parse("2.1 x 25 99999999999\n").is_err());
    }

    #[test]
    fn export_of_a_decoded_stream_parses_back_to_the_same_values() {
        let frames = crate::sample();
        let mut enc = crate::codec::Encoder::new(crate::codec::Params::default(), &frames[0], 25.0, 0, 0);
        let mut pk = vec![enc.header()];
        for (i, f) in frames.iter().enumerate() {
            pk.extend(enc.push(f, None, i as u64 * 40_000));
        }
        pk.extend(enc.finish());
        let (_, dec) = crate::codec::decode_packets(&pk).unwrap();
        let file = from_decoded(&dec, "speech salam", 25.0);
        let text = write(&file);
        let back = parse(&text).unwrap();
        assert_eq!(back, FapFile { name: "speech_salam".into(), ..file.clone() });
        assert_eq!(back.frames.len(), dec.len());
        let mut moved = 0;
        for (f, d) in back.frames.iter().zip(&dec) {
            assert_eq!(f.mask.iter().filter(|&&m| m).count(), 29);
            for k in 0..NUM_FAPS {
                if f.mask[k] {
                    assert_eq!(f.values[k], d.faps.get((k + 1) as u8));
                    moved += usize::from(f.values[k] != 0);
                }
            }
        }
        assert!(moved > 100);
        // Header and first mask line as players expect them.
        let mut lines = text.lines();
        assert_eq!(lines.next(), Some("2.1 speech_salam 25 90"));
        assert_eq!(lines.next().map(|l| l.split(' ').count()), Some(68));
    }

    #[test]
    fn lenient_reader() {
        let f = parse("# comment\n2.1 x 25.0 1\n1 0 1 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0\n0 3 4 0 1 12.6\n").unwrap();
        assert_eq!(f.frames[0].values[0], 3);
        assert_eq!(f.frames[0].values[2], 13);
    }
}
