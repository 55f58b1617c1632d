//! Fuzzes the y4m reader (`sender::input::FrameSource::from_y4m`): any bytes
//! must give frames or an error, never a panic or an unbounded allocation.
#![no_main]

use libfuzzer_sys::fuzz_target;
use sender::input::FrameSource;

fuzz_target!(|data: &[u8]| {
    let reader = Box::new(std::io::Cursor::new(data.to_vec()));
    if let Ok(src) = FrameSource::from_y4m(reader, "fuzz.y4m".into()) {
        for f in src.take(8) {
            if f.is_err() {
                break;
            }
        }
    }
});
