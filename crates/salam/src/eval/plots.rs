//! The report's plots as SVG text (plotters): rate–distortion with the
//! H.264 encodes on the same axes, coding error against rate, NME and bits
//! per frame over time. One small line-chart builder draws them all.

use super::report::SequenceResult;
use plotters::prelude::*;

/// One line of a chart.
pub struct Series {
    /// Legend text.
    pub label: String,
    /// Colour.
    pub colour: RGBColor,
    /// Points, in data units (x > 0 on a log axis).
    pub points: Vec<(f64, f64)>,
    /// Draw a marker at each point (sparse curves: RD).
    pub markers: bool,
    /// Dashed (the baselines).
    pub dashed: bool,
}

/// A chart's frame.
pub struct Chart<'a> {
    /// Title.
    pub title: &'a str,
    /// X axis label.
    pub x: &'a str,
    /// Y axis label.
    pub y: &'a str,
    /// Logarithmic x axis.
    pub log_x: bool,
    /// Size, px.
    pub size: (u32, u32),
}

const PALETTE: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
];

/// The i-th colour of the report's palette.
pub fn colour(i: usize) -> RGBColor {
    PALETTE[i % PALETTE.len()]
}

fn span(vals: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    let (lo, hi) =
        vals.filter(|v| v.is_finite()).fold((f64::MAX, f64::MIN), |(a, b), v| (a.min(v), b.max(v)));
    if lo > hi {
        return None;
    }
    let pad = ((hi - lo) * 0.05).max(1e-6);
    Some((lo - pad, hi + pad))
}

/// Draws `series` into an SVG document.
pub fn line_chart(c: &Chart, series: &[Series]) -> Result<String, String> {
    let tx = |x: f64| if c.log_x { x.max(1e-9).log10() } else { x };
    let pts: Vec<Vec<(f64, f64)>> = series
        .iter()
        .map(|s| {
            s.points.iter().filter(|p| p.0.is_finite() && p.1.is_finite()).map(|&(x, y)| (tx(x), y)).collect()
        })
        .collect();
    let (x0, x1) = span(pts.iter().flatten().map(|p| p.0)).unwrap_or((0.0, 1.0));
    let (y0, y1) = span(pts.iter().flatten().map(|p| p.1)).unwrap_or((0.0, 1.0));
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, c.size).into_drawing_area();
        let err = |e: &dyn std::fmt::Display| e.to_string();
        root.fill(&WHITE).map_err(|e| err(&e))?;
        let mut chart = ChartBuilder::on(&root)
            .caption(c.title, ("sans-serif", 16))
            .margin(10)
            .x_label_area_size(36)
            .y_label_area_size(56)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(|e| err(&e))?;
        let fmt_x = |v: &f64| {
            let x = if c.log_x { 10f64.powf(*v) } else { *v };
            if x.abs() >= 100.0 {
                format!("{x:.0}")
            } else if x.abs() >= 1.0 {
                format!("{x:.1}")
            } else {
                format!("{x:.2}")
            }
        };
        chart
            .configure_mesh()
            .x_desc(c.x)
            .y_desc(c.y)
            .x_label_formatter(&fmt_x)
            .draw()
            .map_err(|e| err(&e))?;
        for (s, p) in series.iter().zip(&pts) {
            let style = s.colour.stroke_width(2);
            let anno = if s.dashed {
                chart.draw_series(DashedLineSeries::new(p.clone(), 6, 4, style)).map_err(|e| err(&e))?
            } else {
                chart.draw_series(LineSeries::new(p.clone(), style)).map_err(|e| err(&e))?
            };
            let col = s.colour;
            anno.label(s.label.clone())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], col.stroke_width(2)));
            if s.markers {
                chart
                    .draw_series(p.iter().map(|&q| Circle::new(q, 3, s.colour.filled())))
                    .map_err(|e| err(&e))?;
            }
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::LowerRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 12))
            .draw()
            .map_err(|e| err(&e))?;
        root.present().map_err(|e| err(&e))?;
    }
    Ok(svg)
}

const SIZE: (u32, u32) = (560, 340);

/// Face-region SSIM against rate: our live stream over qscale (payload
/// and every byte) and each H.264 frame size over CRF (without and with
/// its IDR frame), on one log-rate axis.
pub fn rd_fidelity(r: &SequenceResult) -> Result<String, String> {
    let mut series = vec![
        Series {
            label: "salam payload (qscale)".into(),
            colour: colour(0),
            points: r.rd.qscale.iter().map(|q| (q.live_payload_kbps, q.ssim)).collect(),
            markers: true,
            dashed: false,
        },
        Series {
            label: "salam whole stream".into(),
            colour: colour(1),
            points: r.rd.qscale.iter().map(|q| (q.live_stream_kbps, q.ssim)).collect(),
            markers: true,
            dashed: false,
        },
    ];
    if let Some(h) = &r.h264 {
        let mut scales: Vec<f64> = h.runs.iter().map(|x| x.scale).collect();
        scales.sort_by(|a, b| b.total_cmp(a));
        scales.dedup();
        for (i, s) in scales.iter().enumerate() {
            let runs: Vec<_> = h.runs.iter().filter(|x| x.scale == *s).collect();
            let (w, ht) = runs.first().map_or((0, 0), |x| (x.width, x.height));
            series.push(Series {
                label: format!("H.264 {w}x{ht} (CRF)"),
                colour: colour(2 + i),
                points: runs.iter().map(|x| (x.kbps, x.ssim)).collect(),
                markers: true,
                dashed: true,
            });
        }
    }
    line_chart(
        &Chart { title: "Rate vs face-region SSIM", x: "kbit/s (log)", y: "SSIM", log_x: true, size: SIZE },
        &series,
    )
}

/// Coding error against payload rate over qscale, both encoders.
pub fn rd_coding(r: &SequenceResult) -> Result<String, String> {
    let q = &r.rd.qscale;
    line_chart(
        &Chart {
            title: "Rate vs coding error",
            x: "payload kbit/s (log)",
            y: "mean error, % IOD",
            log_x: true,
            size: SIZE,
        },
        &[
            Series {
                label: "file encoder".into(),
                colour: colour(0),
                points: q.iter().map(|p| (p.file_payload_kbps, p.file_error_mean_pct_iod)).collect(),
                markers: true,
                dashed: false,
            },
            Series {
                label: "live encoder".into(),
                colour: colour(1),
                points: q.iter().map(|p| (p.live_payload_kbps, p.live_error_mean_pct_iod)).collect(),
                markers: true,
                dashed: false,
            },
        ],
    )
}

/// The live encoder's rates against `--max-delay` (frames per packet).
pub fn rate_over_delay(r: &SequenceResult) -> Result<String, String> {
    let d = &r.rd.max_delay;
    let s = |l: &str, i: usize, f: fn(&super::report::DelayPoint) -> f64| Series {
        label: l.into(),
        colour: colour(i),
        points: d.iter().map(|p| (p.max_delay_ms, f(p))).collect(),
        markers: true,
        dashed: false,
    };
    line_chart(
        &Chart {
            title: "Live rate vs --max-delay",
            x: "max delay (ms)",
            y: "kbit/s",
            log_x: false,
            size: SIZE,
        },
        &[
            s("wire", 0, |p| p.wire_kbps),
            s("envelope", 1, |p| p.envelope_kbps),
            s("payload", 2, |p| p.payload_kbps),
        ],
    )
}

fn over_time(v: &[Option<f32>], fps: f64) -> Vec<(f64, f64)> {
    v.iter().enumerate().filter_map(|(k, x)| x.map(|x| (k as f64 / fps, f64::from(x)))).collect()
}

/// NME of each frame over time, per method (None without a reference).
pub fn nme_over_time(r: &SequenceResult) -> Option<Result<String, String>> {
    let t = &r.tracking;
    let series: Vec<Series> = [("default (file)", &t.default), ("live", &t.live), ("paper", &t.paper)]
        .into_iter()
        .enumerate()
        .filter_map(|(i, (l, a))| {
            a.as_ref().map(|a| Series {
                label: l.into(),
                colour: colour(i),
                points: over_time(&a.per_frame, r.fps),
                markers: false,
                dashed: i == 2,
            })
        })
        .collect();
    if series.is_empty() {
        return None;
    }
    Some(line_chart(
        &Chart { title: "Tracking NME per frame", x: "time (s)", y: "NME, % IOD", log_x: false, size: SIZE },
        &series,
    ))
}

/// Payload bits of each frame over time, both encoders.
pub fn bits_over_time(r: &SequenceResult) -> Result<String, String> {
    let s = |l: &str, i: usize, bits: &[u32]| Series {
        label: l.into(),
        colour: colour(i),
        points: bits.iter().enumerate().map(|(k, &b)| (k as f64 / r.fps, f64::from(b))).collect(),
        markers: false,
        dashed: false,
    };
    line_chart(
        &Chart { title: "Payload bits per frame", x: "time (s)", y: "bits", log_x: false, size: SIZE },
        &[
            s("live encoder", 1, &r.coding.live.bits_per_frame),
            s("file encoder", 0, &r.coding.file.bits_per_frame),
        ],
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn draws_an_svg_with_its_legend_and_log_ticks() {
        let svg = line_chart(
            &Chart { title: "t", x: "kbit/s", y: "SSIM", log_x: true, size: (300, 200) },
            &[Series {
                label: "ours".into(),
                colour: colour(0),
                points: vec![(0.1, 0.8), (10.0, 0.9)],
                markers: true,
                dashed: false,
            }],
        )
        .unwrap();
        assert!(
            svg.starts_with("<svg")
                && svg.contains("ours")
                && svg.contains("<polyline")
                && svg.contains("<circle")
        );
        // Ticks are in kbit/s (0.1 … 10), not log10 units (−1 … 1).
        assert!(svg.contains("\n1.00\n") && svg.contains("\n10.0\n") && !svg.contains("\n-1.0"), "{svg}");
    }
}
