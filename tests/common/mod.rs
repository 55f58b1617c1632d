//! Helpers shared by the `salam` binary's integration tests (tests/*.rs):
//! a child process that dies with the test, and waiting for one to succeed.
#![allow(dead_code)]

use std::io::Read;
use std::process::Child;
use std::time::{Duration, Instant};

/// Kills the process however the test ends (a failed assert half-way must
/// not leave a relay or a sender running).
pub struct Proc(pub Child);

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

impl Proc {
    /// Waits up to `limit` for the process to exit 0; fails with its stderr otherwise.
    pub fn wait_ok(&mut self, what: &str, limit: Duration) {
        let t0 = Instant::now();
        loop {
            if let Some(st) = self.0.try_wait().unwrap() {
                let mut err = String::new();
                if let Some(e) = self.0.stderr.as_mut() {
                    let _ = e.read_to_string(&mut err);
                }
                assert!(st.success(), "{what} failed: {st}\n{err}");
                return;
            }
            assert!(t0.elapsed() < limit, "{what} did not finish within {limit:?}");
            std::thread::sleep(Duration::from_millis(50));
        }
    }
}
