//! The y4m reader takes untrusted bytes (a file, or a pipe from a camera):
//! whatever they are, it returns frames or one error, never panics, and never
//! sizes a buffer from an absurd header.

use proptest::prelude::*;
use sender::input::{FrameSource, Y4M_MAX_PIXELS};
use std::path::PathBuf;

/// Opens `bytes` as y4m and reads up to 4 frames; the error text if any.
fn read(bytes: Vec<u8>) -> Result<usize, String> {
    let mut src = FrameSource::from_y4m(Box::new(std::io::Cursor::new(bytes)), PathBuf::from("t.y4m"))
        .map_err(|e| e.to_string())?;
    let mut n = 0;
    for f in src.by_ref().take(4) {
        f.map_err(|e| e.to_string())?;
        n += 1;
    }
    Ok(n)
}

#[test]
fn a_token_starting_with_a_non_ascii_char_is_no_panic() {
    let mut clip = "YUV4MPEG2 W2 H2 éx Cmono ñ\nFRAME\n".as_bytes().to_vec();
    clip.extend([1, 2, 3, 4]);
    assert_eq!(read(clip), Ok(1));
}

#[test]
fn absurd_sizes_are_one_line_errors() {
    for header in ["YUV4MPEG2 W100000 H100000 Cmono\n", "YUV4MPEG2 W18446744073709551615 H2 Cmono\n"] {
        let e = read(header.as_bytes().to_vec()).unwrap_err();
        assert!(e.contains("larger than") && !e.contains('\n'), "{header}: {e}");
    }
    let side = (Y4M_MAX_PIXELS as f64).sqrt() as usize;
    // At the bound the header is accepted (the missing frame data is the error).
    let e = read(format!("YUV4MPEG2 W{side} H{side} Cmono\nFRAME\n").into_bytes()).unwrap_err();
    assert!(e.contains("truncated"), "{e}");
}

#[test]
fn a_line_without_end_is_refused() {
    let e = read(vec![b'Y'; 1 << 20]).unwrap_err();
    assert!(e.contains("longer than"), "{e}");
}

fn token() -> impl Strategy<Value = String> {
    prop_oneof![
        (0u32..70_000).prop_map(|w| format!("W{w}")),
        (0u32..70_000).prop_map(|h| format!("H{h}")),
        "F[0-9:]{0,6}",
        prop_oneof![Just("Cmono"), Just("Cmono16"), Just("C420jpeg"), Just("C444alpha"), Just("Cxyz")]
            .prop_map(str::to_string),
        "\\PC{0,6}",
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(400))]

    #[test]
    fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..300)) {
        let _ = read(bytes);
    }

    #[test]
    fn arbitrary_headers_and_bodies_never_panic(
        tokens in proptest::collection::vec(token(), 0..8),
        marker in prop_oneof![Just("FRAME\n"), Just("FRAME x\n"), Just("FRAM\n"), Just("")],
        body in proptest::collection::vec(any::<u8>(), 0..200),
    ) {
        let mut clip = format!("YUV4MPEG2 {}\n{marker}", tokens.join(" ")).into_bytes();
        clip.extend(body);
        if let Err(e) = read(clip) {
            prop_assert!(!e.is_empty() && !e.contains('\n'), "{e:?}");
        }
    }
}
