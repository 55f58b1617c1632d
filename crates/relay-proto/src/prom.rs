//! Reading the relay's `/metrics` (Prometheus text exposition): the relay
//! writes it, and its tests, the load generator and tools read numbers back
//! out of it. One reader here, so both sides agree on the format.

/// The value of the sample `name` (with its labels, if any, spelled as in
/// the text: `salam_limit_hits_total{limit="text_rate"}`), if present.
pub fn sample(text: &str, name: &str) -> Option<f64> {
    text.lines().find_map(|l| l.strip_prefix(name)?.strip_prefix(' ')?.trim().parse().ok())
}

/// The cumulative buckets `(le, count)` of histogram `name` (`name_bucket{le="…"}`),
/// in the order written; `+Inf` is infinity.
pub fn buckets(text: &str, name: &str) -> Vec<(f64, f64)> {
    let prefix = format!("{name}_bucket{{le=\"");
    text.lines()
        .filter_map(|l| {
            let rest = l.strip_prefix(prefix.as_str())?;
            let (le, n) = rest.split_once("\"} ")?;
            let le = if le == "+Inf" { f64::INFINITY } else { le.parse().ok()? };
            Some((le, n.trim().parse().ok()?))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_samples_and_buckets() {
        let t = "# HELP x\nsalam_rooms 3\nsalam_hits{limit=\"a\"} 2\nh_bucket{le=\"0.5\"} 1\nh_bucket{le=\"+Inf\"} 4\n";
        assert_eq!(sample(t, "salam_rooms"), Some(3.0));
        assert_eq!(sample(t, "salam_hits{limit=\"a\"}"), Some(2.0));
        assert_eq!(sample(t, "salam_room"), None, "a prefix of another name is not it");
        assert_eq!(buckets(t, "h"), vec![(0.5, 1.0), (f64::INFINITY, 4.0)]);
    }
}
