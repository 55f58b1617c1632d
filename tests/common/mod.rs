//! Helpers shared by the `salam` binary's integration tests (tests/*.rs):
//! a child process that dies with the test, and waiting for one to succeed.
#![allow(dead_code)]

use std::io::{BufRead, BufReader, Read, Write};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// `salam serve --addr ADDR` (with SALAM_SECRET set or removed), once it
/// listens; its `HOST:PORT`. `stderr` is where its logs go (a pipe only when
/// the test reads it: an unread pipe fills and stalls the relay).
pub fn serve_with(addr: &str, secret: Option<&str>, stderr: Stdio) -> (Proc, String) {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_salam"));
    cmd.args(["serve", "--addr", addr]).stdout(Stdio::piped()).stderr(stderr);
    match secret {
        Some(s) => cmd.env("SALAM_SECRET", s),
        None => cmd.env_remove("SALAM_SECRET"),
    };
    let mut child = cmd.spawn().unwrap();
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap()).read_line(&mut line).unwrap();
    let addr =
        line.trim().strip_prefix("listening on http://").unwrap_or_else(|| panic!("{line:?}")).to_string();
    (Proc(child), addr)
}

/// One HTTP/1.1 request over a fresh connection; the whole response (status
/// line, headers, body; binary bodies lossily as text).
pub fn http(addr: &str, method: &str, path: &str, body: &[u8]) -> String {
    let mut s = std::net::TcpStream::connect(addr).unwrap();
    write!(
        s,
        "{method} {path} HTTP/1.1\r\nHost: {addr}\r\nContent-Length: {}\r\nConnection: close\r\n\r\n",
        body.len()
    )
    .unwrap();
    s.write_all(body).unwrap();
    let mut buf = Vec::new();
    s.read_to_end(&mut buf).unwrap();
    String::from_utf8_lossy(&buf).into_owned()
}

/// The body of `GET path`.
pub fn http_get(addr: &str, path: &str) -> String {
    http(addr, "GET", path, b"").split_once("\r\n\r\n").map(|(_, b)| b.to_string()).unwrap_or_default()
}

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
    /// Waits up to `limit` for the process to exit 0; fails with its stderr
    /// otherwise, and returns it (what a piped stderr said) on success.
    pub fn wait_ok(&mut self, what: &str, limit: Duration) -> String {
        let t0 = Instant::now();
        loop {
            if let Some(st) = self.0.try_wait().unwrap() {
                let mut err = String::new();
                if let Some(e) = self.0.stderr.as_mut() {
                    let _ = e.read_to_string(&mut err);
                }
                assert!(st.success(), "{what} failed: {st}\n{err}");
                return err;
            }
            assert!(t0.elapsed() < limit, "{what} did not finish within {limit:?}");
            std::thread::sleep(Duration::from_millis(50));
        }
    }
}
