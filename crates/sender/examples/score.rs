//! Tracks and scores sequences without the `salam` binary (quick accuracy
//! iterations on the tracker alone):
//! `cargo run --release -p sender --example score -- [--paper] [--params JSON] [--out DIR] SEQ...`

use sender::{Method, TrackOptions};
use std::path::PathBuf;
use train::eval;

fn main() {
    let mut opts = TrackOptions::default();
    let mut seqs = Vec::new();
    let mut out: Option<PathBuf> = None;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--paper" => opts.method = Method::Paper,
            "--params" => {
                opts.params =
                    args.next().map(|s| serde_json::from_str(&s).unwrap_or_else(|e| panic!("--params: {e}")))
            }
            "--out" => out = args.next().map(PathBuf::from),
            _ => seqs.push(PathBuf::from(a)),
        }
    }
    let (mut sum, mut n) = (0.0f64, 0);
    for seq in seqs {
        let name = seq.file_name().map(|s| s.to_string_lossy().to_string()).unwrap_or_default();
        let t0 = std::time::Instant::now();
        let tracks = match sender::track_sequence(&seq, &opts, &mut |_, _| {}) {
            Ok(t) => t,
            Err(e) => {
                eprintln!("{name}: {e}");
                continue;
            }
        };
        let fps = tracks.frames.len() as f64 / t0.elapsed().as_secs_f64();
        if let Some(dir) = &out {
            let _ = std::fs::write(dir.join(format!("tr_{name}.json")), tracks.to_json());
        }
        if let Ok(Some(r)) = eval::load_reference(&seq) {
            let s = eval::score(&tracks.frames, &r);
            let reg: Vec<String> = s.regions.iter().map(|(g, v)| format!("{g:?}={v:.2}")).collect();
            println!(
                "{name:32} mean {:5.2} final {:5.2} fail {:5.1}% {:4.0}fps {}",
                s.mean_nme,
                s.final_nme,
                100.0 * s.failure_frac,
                fps,
                reg.join(" ")
            );
            sum += f64::from(s.mean_nme);
            n += 1;
        }
    }
    if n > 0 {
        println!("average {:.3}", sum / n as f64);
    }
}
