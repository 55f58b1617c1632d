//! `salam lips`: mouth width and opening over time (the seed paper's Fig. 8,
//! lip tracking of the Persian word "salam"), as an SVG plot.

use anyhow::{Context, Result, bail};
use fap::schema::fcp;
use fap::{FcpSet, Tracks};
use plotters::prelude::*;
use std::path::{Path, PathBuf};

/// Plot mouth width (corners 3-23) and opening (outer lips 1-2) per frame.
///
/// INPUT is a tracks file (tracks.json, decoded.json, fcp_gt.json) or a
/// sequence folder, which is tracked first; when the folder has
/// fcp_gt.json, the ground truth is drawn dashed beside the tracked curves.
#[derive(clap::Args)]
#[command(verbatim_doc_comment)]
pub struct Args {
    /// A tracks file or a sequence folder (SEQ/frames/, SEQ/fcp_init.json).
    pub input: PathBuf,
    /// Output SVG.
    #[arg(long)]
    pub out: PathBuf,
    /// Plot size in pixels, WxH.
    #[arg(long, default_value = "900x420")]
    pub size: String,
}

/// Mouth width and opening in pixels, per frame.
pub fn lip_curves(t: &Tracks) -> (Vec<f32>, Vec<f32>) {
    let d =
        |f: &FcpSet, a: usize, b: usize| ((f[a][0] - f[b][0]).powi(2) + (f[a][1] - f[b][1]).powi(2)).sqrt();
    let w = t.frames.iter().map(|f| d(f, fcp(3), fcp(23))).collect();
    let h = t.frames.iter().map(|f| d(f, fcp(1), fcp(2))).collect();
    (w, h)
}

fn load(input: &Path) -> Result<(Tracks, Option<Tracks>, String)> {
    if input.is_dir() {
        let bar = indicatif::ProgressBar::new(0);
        let tracks = sender::track_sequence(input, &sender::TrackOptions::default(), &mut |done, total| {
            if total > 0 && bar.length() != Some(total as u64) {
                bar.set_length(total as u64);
            }
            bar.set_position(done as u64);
        })
        .with_context(|| format!("tracking {}", input.display()))?;
        bar.finish_and_clear();
        let gt_path = input.join("fcp_gt.json");
        let gt = if gt_path.is_file() {
            let text = std::fs::read_to_string(&gt_path)
                .with_context(|| format!("cannot read {}", gt_path.display()))?;
            Some(Tracks::from_json(&text).with_context(|| format!("{}", gt_path.display()))?)
        } else {
            None
        };
        Ok((tracks, gt, input.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default()))
    } else {
        let text =
            std::fs::read_to_string(input).with_context(|| format!("cannot read {}", input.display()))?;
        let t = Tracks::from_json(&text).with_context(|| format!("{}", input.display()))?;
        Ok((t, None, input.display().to_string()))
    }
}

/// Runs `salam lips`.
pub fn run(a: Args) -> Result<()> {
    let (w, h) = super::render::parse_size(&a.size)?;
    let (tracks, gt, name) = load(&a.input)?;
    if tracks.frames.len() < 2 {
        bail!("{}: need at least two frames to plot", a.input.display());
    }
    let (mw, mo) = lip_curves(&tracks);
    let ref_curves = gt.as_ref().map(lip_curves);
    let fps = tracks.fps.max(1e-3);
    let t_end = (tracks.frames.len() - 1) as f64 / fps;
    let all = mw.iter().chain(&mo).chain(ref_curves.iter().flat_map(|(a, b)| a.iter().chain(b)));
    let ymax = all.fold(1.0f32, |m, v| m.max(*v)) as f64 * 1.45;

    let root = SVGBackend::new(&a.out, (w, h)).into_drawing_area();
    let draw = || -> Result<(), Box<dyn std::error::Error + '_>> {
        root.fill(&WHITE)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(format!("Lip tracking: {name}"), ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(48)
            .build_cartesian_2d(0.0..t_end, 0.0..ymax)?;
        chart.configure_mesh().x_desc("time (s)").y_desc("pixels").draw()?;
        let series = |v: &[f32]| {
            v.iter().enumerate().map(|(k, &y)| (k as f64 / fps, f64::from(y))).collect::<Vec<_>>()
        };
        chart
            .draw_series(LineSeries::new(series(&mw), BLUE.stroke_width(2)))?
            .label("mouth width |3-23|")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLUE.stroke_width(2)));
        chart
            .draw_series(LineSeries::new(series(&mo), RED.stroke_width(2)))?
            .label("mouth opening |1-2|")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RED.stroke_width(2)));
        if let Some((gw, go)) = &ref_curves {
            for (v, c, l) in
                [(gw, BLUE.mix(0.5), "width, ground truth"), (go, RED.mix(0.5), "opening, ground truth")]
            {
                chart
                    .draw_series(DashedLineSeries::new(series(v), 6, 4, c.stroke_width(1)))?
                    .label(l)
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(1)));
            }
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()?;
        root.present()?;
        Ok(())
    };
    draw().map_err(|e| anyhow::anyhow!("cannot write {}: {e}", a.out.display()))?;
    eprintln!("wrote {} ({} frames)", a.out.display(), tracks.frames.len());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plots_the_sample_to_svg() {
        let out = std::env::temp_dir().join(format!("salam-lips-{}.svg", std::process::id()));
        let input =
            PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/sample/speech_salam/fcp_gt.json"));
        run(Args { input, out: out.clone(), size: "600x300".into() }).unwrap();
        let svg = std::fs::read_to_string(&out).unwrap();
        assert!(svg.starts_with("<svg") && svg.contains("mouth width") && svg.contains("<polyline"));
        std::fs::remove_file(&out).unwrap();
    }

    #[test]
    fn curves_measure_the_right_points() {
        let mut f = [[0.0f32; 2]; fap::NUM_FCP];
        f[fcp(3)] = [0.0, 0.0];
        f[fcp(23)] = [30.0, 40.0];
        f[fcp(1)] = [10.0, 0.0];
        f[fcp(2)] = [10.0, 12.0];
        let (w, h) = lip_curves(&Tracks { fps: 25.0, frames: vec![f], confidence: None, size: None });
        assert_eq!((w[0], h[0]), (50.0, 12.0));
    }
}
