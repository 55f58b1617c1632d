//! `report.html`: one self-contained page (plots inline as SVG, strips as
//! base64 PNG) — the headline table, the failures with their errors, the
//! means per kind, then each sequence's tables, plots and strip.

use super::plots;
use super::report::*;
use base64::Engine as _;
use std::fmt::Write as _;
use std::path::Path;

fn esc(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;")
}

fn num(v: Option<f64>, digits: usize) -> String {
    v.filter(|x| x.is_finite()).map_or("–".into(), |x| format!("{x:.digits$}"))
}

fn f32n(v: Option<f32>, digits: usize) -> String {
    num(v.map(f64::from), digits)
}

/// The ratio cell: "≤" / "≥" mark bounds (see [`H264Match::bound`]).
pub fn ratio_cell(m: Option<&H264Match>) -> String {
    m.map_or("–".into(), |m| {
        let mark = match m.bound.as_str() {
            "at_most" => "≤ ",
            "above_range" => "> ",
            _ => "",
        };
        let digits = if m.ratio < 10.0 { 1 } else { 0 };
        format!("{mark}{:.digits$}×", m.ratio)
    })
}

/// The headline row cells of one sequence (shared by the HTML and the terminal table).
pub fn headline(r: &SequenceResult) -> Vec<String> {
    let t = &r.tracking;
    let h = r.h264.as_ref();
    vec![
        r.frames.to_string(),
        f32n(t.default.as_ref().map(|a| a.nme), 2),
        f32n(t.paper.as_ref().map(|a| a.nme), 2),
        f32n(t.default.as_ref().map(|a| a.failure_pct), 1),
        f32n(t.paper.as_ref().map(|a| a.failure_pct), 1),
        num(Some(r.coding.file.payload_kbps), 3),
        num(Some(r.coding.live.payload_kbps), 3),
        num(Some(r.coding.live.wire_kbps), 2),
        num(Some(r.coding.live.error_mean_pct_iod), 2),
        num(Some(r.rendering.ssim), 3),
        ratio_cell(h.and_then(|h| h.vs_payload.as_ref())),
        ratio_cell(h.and_then(|h| h.vs_stream.as_ref())),
    ]
}

/// Column titles of [`headline`].
pub const HEADLINE: [&str; 12] = [
    "frames",
    "NME default %",
    "NME paper %",
    "fail default %",
    "fail paper %",
    "file kbit/s",
    "live kbit/s",
    "live wire kbit/s",
    "coding err % IOD",
    "SSIM",
    "H.264 ÷ payload",
    "H.264 ÷ stream",
];

fn table(head: &[&str], rows: &[Vec<String>]) -> String {
    let mut s = String::from("<table><tr>");
    for h in head {
        let _ = write!(s, "<th>{}</th>", esc(h));
    }
    s.push_str("</tr>");
    for r in rows {
        s.push_str("<tr>");
        for c in r {
            let _ = write!(s, "<td>{}</td>", esc(c));
        }
        s.push_str("</tr>");
    }
    s.push_str("</table>\n");
    s
}

fn plot(svg: Result<String, String>) -> String {
    match svg {
        Ok(s) => format!("<div class=\"plot\">{s}</div>"),
        Err(e) => format!("<p class=\"err\">plot failed: {}</p>", esc(&e)),
    }
}

fn accuracy_rows(t: &Tracking) -> Vec<Vec<String>> {
    [("default (file)", &t.default), ("live", &t.live), ("paper", &t.paper)]
        .into_iter()
        .filter_map(|(l, a)| {
            a.as_ref().map(|a| {
                vec![
                    l.to_string(),
                    f32n(Some(a.nme), 2),
                    f32n(a.regions.mouth, 2),
                    f32n(a.regions.eyes, 2),
                    f32n(a.regions.brows, 2),
                    f32n(a.regions.nose, 2),
                    f32n(Some(a.final_nme), 2),
                    format!("{} ({:.1} %)", a.failure_frames, a.failure_pct),
                ]
            })
        })
        .collect()
}

fn rates_row(label: &str, r: &Rates) -> Vec<String> {
    vec![
        label.into(),
        num(Some(r.payload_kbps), 3),
        num(Some(r.envelope_kbps), 3),
        num(Some(r.file_kbps), 3),
        num(Some(r.wire_kbps), 2),
        num(Some(r.error_mean_pct_iod), 2),
        num(Some(r.error_max_pct_iod), 2),
        r.messages.to_string(),
    ]
}

fn summary_row(label: &str, s: &Summary) -> Vec<String> {
    vec![
        label.into(),
        s.sequences.to_string(),
        num(s.nme_default, 2),
        num(s.nme_paper, 2),
        num(s.failure_pct_default, 1),
        num(s.failure_pct_paper, 1),
        num(s.file_payload_kbps, 3),
        num(s.live_payload_kbps, 3),
        num(s.live_wire_kbps, 2),
        num(s.live_error_mean_pct_iod, 2),
        num(s.ssim, 3),
        num(s.h264_ratio_vs_payload_median, 0),
        num(s.h264_ratio_vs_stream_median, 1),
    ]
}

fn sequence_section(out: &Path, e: &SequenceEntry, r: &SequenceResult) -> String {
    let mut s = String::new();
    let _ = write!(
        s,
        "<section id=\"{id}\"><h2>{name} <small>({kind}, {n} frames at {fps} fps, {w}×{h}, reference: {rf})</small></h2>",
        id = esc(&e.name),
        name = esc(&e.name),
        kind = esc(&e.kind),
        n = r.frames,
        fps = r.fps,
        w = r.width,
        h = r.height,
        rf = esc(r.reference.as_deref().unwrap_or("none")),
    );
    if !r.unscored_points.is_empty() {
        let _ =
            write!(s, "<p>Not scored (meta.json reference_unreliable): points {:?}.</p>", r.unscored_points);
    }
    let png =
        std::fs::read(out.join(&r.strip_png)).map(|b| base64::engine::general_purpose::STANDARD.encode(b));
    match png {
        Ok(b) => {
            let _ = write!(
                s,
                "<p class=\"strip\"><img alt=\"original, cartoon and texture frames of {}\" src=\"data:image/png;base64,{b}\"><br><small>rows: original, cartoon, texture mode (decoded live stream)</small></p>",
                esc(&e.name)
            );
        }
        Err(err) => {
            let _ = write!(s, "<p class=\"err\">strip missing: {}</p>", esc(&err.to_string()));
        }
    }
    let acc = accuracy_rows(&r.tracking);
    if !acc.is_empty() {
        s.push_str(&table(
            &["tracker", "NME %", "mouth", "eyes", "brows", "nose", "final", "frames > 10 %"],
            &acc,
        ));
    }
    let _ =
        write!(s, "<p>Live tracking: {:.0} frames/s incl. JPEG decoding.</p>", r.tracking.live_frames_per_s);
    s.push_str(&table(
        &[
            "encoder",
            "payload kbit/s",
            "envelope",
            "whole file",
            "wire",
            "error mean % IOD",
            "max",
            "messages",
        ],
        &[rates_row("file", &r.coding.file), rates_row("live", &r.coding.live)],
    ));
    let rd = r.rd.qscale.iter().map(|q| {
        vec![
            q.qscale.to_string(),
            num(Some(q.file_payload_kbps), 3),
            num(Some(q.file_error_mean_pct_iod), 2),
            num(Some(q.live_payload_kbps), 3),
            num(Some(q.live_error_mean_pct_iod), 2),
            num(Some(q.live_stream_kbps), 2),
            num(Some(q.ssim), 4),
            num(Some(q.psnr_db), 2),
        ]
    });
    s.push_str(&table(
        &[
            "qscale",
            "file kbit/s",
            "file err",
            "live kbit/s",
            "live err",
            "live stream kbit/s",
            "SSIM",
            "PSNR dB",
        ],
        &rd.collect::<Vec<_>>(),
    ));
    let delays = r.rd.max_delay.iter().map(|d| {
        vec![
            format!("{}", d.max_delay_ms),
            d.frames_per_packet.to_string(),
            num(Some(d.payload_kbps), 3),
            num(Some(d.envelope_kbps), 3),
            num(Some(d.wire_kbps), 2),
            d.messages.to_string(),
        ]
    });
    s.push_str(&table(
        &["--max-delay ms", "frames/packet", "payload kbit/s", "envelope", "wire", "messages"],
        &delays.collect::<Vec<_>>(),
    ));
    let _ = write!(
        s,
        "<p>Texture mode: face-region PSNR {:.2} dB, SSIM {:.4}; keyframe {} B, whole stream {} B, payload {} B.</p>",
        r.rendering.psnr_db,
        r.rendering.ssim,
        r.rendering.keyframe_bytes,
        r.rendering.stream_bytes,
        r.rendering.payload_bytes
    );
    if let Some(h) = &r.h264 {
        let m = |label: &str, m: Option<&H264Match>| {
            m.map_or(format!("{label}: no match"), |m| {
                format!(
                    "{label}: H.264 {:.2} kbit/s at scale {} vs ours {:.3} kbit/s = {} ({})",
                    m.h264_kbps,
                    m.scale,
                    m.ours_kbps,
                    ratio_cell(Some(m)),
                    m.bound
                )
            })
        };
        let _ = write!(
            s,
            "<p>{}<br>{}</p>",
            esc(&m("payload (no IDR)", h.vs_payload.as_ref())),
            esc(&m("whole stream (IDR; header, keyframe, envelopes)", h.vs_stream.as_ref()))
        );
        let runs = h.runs.iter().map(|x| {
            vec![
                format!("{}×{}", x.width, x.height),
                x.crf.to_string(),
                num(Some(x.kbps), 2),
                num(Some(x.steady_kbps), 2),
                num(Some(x.ssim), 4),
                num(Some(x.psnr_db), 2),
            ]
        });
        s.push_str("<details><summary>H.264 encodes</summary>");
        s.push_str(&table(
            &["size", "CRF", "kbit/s", "kbit/s without IDR", "SSIM", "PSNR dB"],
            &runs.collect::<Vec<_>>(),
        ));
        s.push_str("</details>");
    }
    s.push_str("<div class=\"plots\">");
    s.push_str(&plot(plots::rd_fidelity(r)));
    s.push_str(&plot(plots::rd_coding(r)));
    s.push_str(&plot(plots::rate_over_delay(r)));
    if let Some(p) = plots::nme_over_time(r) {
        s.push_str(&plot(p));
    }
    s.push_str(&plot(plots::bits_over_time(r)));
    s.push_str("</div></section>\n");
    s
}

/// The whole page; `out` is the report folder (the strips are read from it).
pub fn page(rep: &Report, out: &Path) -> String {
    let mut s = String::from(
        "<!doctype html><html lang=\"en\"><head><meta charset=\"utf-8\"><title>Salam evaluation</title><style>\
         body{font-family:sans-serif;margin:2em;max-width:1500px}table{border-collapse:collapse;margin:.5em 0}\
         td,th{border:1px solid #ccc;padding:2px 6px;text-align:right}th{background:#f3f3f3}td:first-child{text-align:left}\
         .err{color:#b00}.plots{display:flex;flex-wrap:wrap;gap:8px}.strip img{max-width:100%}section{border-top:2px solid #ddd;margin-top:1.5em}\
         </style></head><body><h1>Salam evaluation</h1>\n",
    );
    let st = &rep.settings;
    let _ = write!(
        s,
        "<p>Data: <code>{}</code>, {} sequences ({} failed), {:.1} s on {} threads, salam {}. \
         NME: distance to the reference ÷ the reference's inter-ocular distance (points 9–27), %, over the 13 tracked points \
         and frames 2..N; points a clip's meta.json marks <code>reference_unreliable</code> are not scored. \
         Rates in kbit/s. Texture-mode PSNR/SSIM over the face region (convex hull of the reference FCPs dilated by {} IOD) against the real frames 2..N. \
         Frames limit: {}. Keys of report.json: proto/REPORT.md.</p>",
        esc(&rep.data_dir),
        rep.sequences.len(),
        rep.failed.len(),
        rep.elapsed_s,
        rep.threads,
        esc(&rep.salam_version),
        st.face_dilate_iod,
        st.frames_limit.map_or("none".into(), |n| n.to_string()),
    );
    let h = &st.h264;
    if h.available {
        let _ = write!(
            s,
            "<p>H.264: ffmpeg/libx264 preset {}, CRF {:?} at frame-size factors {:?} (scaled down with bicubic, encoded, decoded, scaled back up); \
             the ratio is the cheapest size's interpolated rate at our SSIM ÷ ours (≤: an upper bound, >: a lower bound).</p>",
            esc(&h.preset),
            h.crfs,
            h.scales
        );
    } else {
        let _ = write!(
            s,
            "<p class=\"err\">H.264 baseline not run: {}</p>",
            esc(h.note.as_deref().unwrap_or(""))
        );
    }
    if !rep.failed.is_empty() {
        s.push_str("<h2 class=\"err\">Failed sequences</h2><ul>");
        for e in rep.sequences.iter().filter(|e| e.error.is_some()) {
            let _ = write!(
                s,
                "<li class=\"err\"><b>{}</b> ({}): {}</li>",
                esc(&e.name),
                esc(&e.path),
                esc(e.error.as_deref().unwrap_or(""))
            );
        }
        s.push_str("</ul>\n");
    }
    s.push_str("<h2>Headline</h2>");
    let mut head = vec!["sequence"];
    head.extend(HEADLINE);
    let rows: Vec<Vec<String>> = rep
        .sequences
        .iter()
        .map(|e| {
            let mut row = vec![e.name.clone()];
            match &e.result {
                Some(r) => row.extend(headline(r)),
                None => row.push(format!("FAILED: {}", e.error.as_deref().unwrap_or(""))),
            }
            row
        })
        .collect();
    s.push_str(&table(&head, &rows));
    s.push_str("<h2>Means per kind</h2>");
    let mut sums = vec![summary_row("all", &rep.overall.all)];
    sums.extend(rep.overall.by_kind.iter().map(|k| summary_row(&k.kind, &k.summary)));
    // The headline's columns, frames → sequences; ratios are medians.
    let mut head = vec!["kind", "sequences"];
    head.extend(&HEADLINE[1..]);
    s.push_str(&table(&head, &sums));
    s.push_str("<p>Means over the sequences of each kind; the H.264 ratios are medians.</p>");
    for e in &rep.sequences {
        if let Some(r) = &e.result {
            s.push_str(&sequence_section(out, e, r));
        }
    }
    s.push_str("</body></html>\n");
    s
}
