//! CPU time of this process, so speed examples report what a busy shared
//! machine does not inflate (criterion measures wall time).

/// User + system CPU seconds of this process, from /proc (Linux).
pub fn cpu_seconds() -> f64 {
    let s = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let f: Vec<&str> = s.rsplit(')').next().unwrap_or("").split_whitespace().collect();
    let tick = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    // Fields 14 and 15 (utime, stime) are 12 and 13 after the ")".
    (tick(11) + tick(12)) / 100.0
}
