//! `salam track-train`: trains the tracker's learned correction
//! ([`sender::learned`]) and reports it honestly: trained on one half of the
//! clips (`train::clips`, the tuning split) and the London Set, scored on
//! the other half, both halves in turn, against the templates alone. With
//! `--write-model` it then trains on every clip and writes the model
//! `crates/sender/track_model.json` ships.

use anyhow::Context;
use fap::schema::{FcpSet, Region};
use sender::input::FrameSource;
use sender::learned::TrackModel;
use sender::sdm::StageCfg;
use sender::tracker::{Method, Params, Tracker};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use train::clips::{self, Clip};
use train::face::Sample;
use train::sdm::Rng;
use train::track::TrackSet;

/// Arguments of `salam track-train`.
#[derive(clap::Args)]
pub struct Args {
    /// The shared data folder (synth/, real/ and faces/london).
    #[arg(long, default_value = "../shared/data")]
    data: PathBuf,
    /// FCP ids the correction moves.
    #[arg(long, value_delimiter = ',', default_value = "1,2,3,23")]
    points: Vec<usize>,
    /// Stages of the cascade (6 from step 1/24 lost to 8 from 1/16 on
    /// both halves' held-out real clips, 2026-12-25).
    #[arg(long, default_value_t = 8)]
    stages: usize,
    /// Ridge constant of every stage.
    #[arg(long, default_value_t = 0.03)]
    lambda: f32,
    /// Every how many frames a training clip gives an example.
    #[arg(long, default_value_t = 5)]
    every: usize,
    /// Spread (IOD) of the single-point moves of `--points` on the London
    /// photos ([`TrackSet::add_moved`]; 0: none; 0.05 beat 0 and 0.1 on the
    /// held-out real clips, 2026-12-25).
    #[arg(long, default_value_t = 0.05)]
    moved: f32,
    /// Leave the London Set out of the training.
    #[arg(long)]
    no_london: bool,
    /// Train on every clip and write the model here (after the halves' report).
    #[arg(long)]
    write_model: Option<PathBuf>,
    /// Gates tried (IOD; [`TrackModel::gate`]): each is reported on the
    /// held-out half; the one written is the first of the list.
    #[arg(long, value_delimiter = ',', default_value = "0.04,0,0.02,0.06")]
    gates: Vec<f32>,
    /// Sampling step of the first stage is 1 / this (face-frame units, IOD 1).
    #[arg(long, default_value_t = 16.0)]
    first_step: f32,
    /// Write each held-out clip's corrected track (the first gate) to
    /// `DIR/<clip>.json`, to look at with `../shared/tools/overlay.py`.
    #[arg(long, value_name = "DIR")]
    save_tracks: Option<PathBuf>,
    /// Only report the half trained on this one (`A` or `B`): half the time.
    #[arg(long)]
    half: Option<char>,
}

/// The stages' sampling steps (face-frame units, IOD 1): the fine end of
/// the start's cascade (`salam init-eval`'s `1 / (12 + 4k)`), since the
/// tracked shape is already close.
fn stage_cfgs(n: usize, first: f32) -> Vec<StageCfg> {
    (0..n).map(|k| StageCfg { step: 1.0 / (first + 4.0 * k as f32), cell: 4 }).collect()
}

/// The London Set's pairs (neutral, smiling) with dlib's points mapped to
/// FCPs, leaving out the synthetic clips' base identities (a held-out
/// synthetic clip must not show a face the model trained on).
fn london_pairs(data: &Path) -> anyhow::Result<Vec<(Sample, Sample)>> {
    let dir = data.join("faces/london");
    let bases: Vec<String> = std::fs::read_dir(data.join("synth/bases"))
        .map(|rd| {
            rd.filter_map(|e| {
                e.ok()?.file_name().to_str()?.strip_prefix("london_")?.get(..3).map(str::to_string)
            })
            .collect()
        })
        .unwrap_or_default();
    let Ok(rd) = std::fs::read_dir(&dir) else { return Ok(Vec::new()) };
    let mut ids: Vec<String> = rd
        .filter_map(|e| e.ok()?.file_name().to_str()?.strip_suffix("_neutral.json").map(str::to_string))
        .filter(|id| !bases.contains(id))
        .collect();
    ids.sort();
    let load = |id: &str, kind: &str| -> anyhow::Result<Option<Sample>> {
        let json = dir.join(format!("{id}_{kind}.json"));
        let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json)?)
            .with_context(|| format!("{}: not JSON", json.display()))?;
        let Some(pts) = v.get("dlib68") else { return Ok(None) };
        let pts: Vec<[f32; 2]> =
            serde_json::from_value(pts.clone()).with_context(|| format!("{}: dlib68", json.display()))?;
        let Ok(pts) = <[[f32; 2]; 68]>::try_from(pts) else { return Ok(None) };
        let frame = sender::input::decode_image(&json.with_extension("jpg"))?;
        Ok(Some(Sample { frame, points: fap::schema::Schema::get().from_ibug68(&pts), face: None }))
    };
    let mut out = Vec::new();
    for id in ids {
        if let (Some(n), Some(s)) = (load(&id, "neutral")?, load(&id, "smiling")?) {
            out.push((n, s));
        }
    }
    Ok(out)
}

/// A clip tracked frame by frame as the live sender does (no smoothing),
/// with `learned` as the correction (none: the templates alone).
fn track(c: &Clip, learned: Option<Arc<TrackModel>>) -> anyhow::Result<Vec<FcpSet>> {
    let mut src = FrameSource::open(&c.dir)?;
    let first = src.next().context("no frames")??;
    let init = sender::init::load_init(&c.dir.join("fcp_init.json"), first.width, first.height)?;
    let mut t =
        Tracker::with_params(Method::Default, &first, &init, Params { learned: false, ..Params::default() });
    t.set_learned(learned);
    let mut out = vec![init];
    for f in src {
        out.push(t.track(&f?).0);
    }
    Ok(out)
}

/// Mean, mouth and failed-frame figures of a track, as printed.
fn figures(tracks: &[FcpSet], c: &Clip) -> (f32, f32, f32) {
    let s = train::eval::score(tracks, &c.reference);
    let mouth = s.regions.iter().find(|(r, _)| *r == Region::Mouth).map_or(f32::NAN, |r| r.1);
    (s.mean_nme, mouth, 100.0 * s.failure_frac)
}

/// Trains on `clips` (plus the London pairs).
fn train_on(args: &Args, clips: &[&Clip], london: &[(Sample, Sample)]) -> anyhow::Result<TrackModel> {
    let mut set = TrackSet::default();
    let mut rng = Rng::new(0x5EED);
    for (n, s) in london {
        let (nm, sm) = (n.mirrored(), s.mirrored());
        set.add_pair(n, s, &mut rng);
        set.add_pair(&nm, &sm, &mut rng);
        if args.moved > 0.0 {
            for p in [n, s, &nm, &sm] {
                set.add_moved(p, &args.points, args.moved, &mut rng);
            }
        }
    }
    for c in clips {
        let tracked = track(c, None)?;
        for k in (1..tracked.len()).step_by(args.every.max(1)) {
            let Some(points) = c.reference.frames.get(k).copied().flatten() else { continue };
            let s = Sample { frame: c.frame(k)?, points, face: None };
            set.add_tracked(&s, &tracked[k], &mut rng);
        }
    }
    tracing::info!(examples = set.examples.len(), frames = set.pyrs.len(), "training the correction");
    let mean = sender::fit::FaceModel::builtin().pdm.mean;
    Ok(set.train(&mean, &stage_cfgs(args.stages, args.first_step), args.lambda, &args.points))
}

/// Runs `salam track-train`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let all = clips::list(&args.data).map_err(anyhow::Error::msg)?;
    anyhow::ensure!(!all.is_empty(), "{}: no clips with references", args.data.display());
    let london = if args.no_london { Vec::new() } else { london_pairs(&args.data)? };
    println!("{} London pairs, {} clips", london.len(), all.len());
    let gates = args.gates.clone();
    let heads: Vec<String> = gates.iter().map(|g| format!("gate {g}")).collect();
    println!("| held-out clip | half | templates: all / mouth / failed % | {} |", heads.join(" | "));
    println!("|---|---|---|{}", "---|".repeat(gates.len()));
    let mut sums = vec![[0.0f32; 3]; gates.len() + 1];
    for h in ['A', 'B'] {
        if args.half.is_some_and(|x| x != h) {
            continue;
        }
        let train: Vec<&Clip> = all.iter().filter(|(_, x)| *x == h).map(|(c, _)| c).collect();
        let model = train_on(&args, &train, &london)?;
        for (c, _) in all.iter().filter(|(_, x)| *x != h) {
            let mut figs = vec![figures(&track(c, None)?, c)];
            for (i, &gate) in gates.iter().enumerate() {
                let m = Arc::new(TrackModel { gate, ..model.clone() });
                let t = track(c, Some(m))?;
                if let (0, Some(dir)) = (i, &args.save_tracks) {
                    let tracks = fap::Tracks { fps: 25.0, frames: t.clone(), confidence: None, size: None };
                    std::fs::create_dir_all(dir)?;
                    std::fs::write(dir.join(format!("{}.json", c.name)), tracks.to_json())?;
                }
                figs.push(figures(&t, c));
            }
            let cells: Vec<String> =
                figs.iter().map(|v| format!("{:.2} / {:.2} / {:.1}", v.0, v.1, v.2)).collect();
            println!("| {} | {} | {} |", c.name, if h == 'A' { 'B' } else { 'A' }, cells.join(" | "));
            if c.kind == "real" {
                for (s, v) in sums.iter_mut().zip(&figs) {
                    s[0] += v.0;
                    s[1] += v.1;
                    s[2] += v.2;
                }
            }
        }
    }
    let cells: Vec<String> =
        sums.iter().map(|v| format!("{:.2} / {:.2} / {:.1}", v[0], v[1], v[2])).collect();
    println!("| sum, held-out real clips | | {} |", cells.join(" | "));
    if let Some(path) = &args.write_model {
        let every: Vec<&Clip> = all.iter().map(|(c, _)| c).collect();
        let model =
            TrackModel { gate: gates.first().copied().unwrap_or(0.0), ..train_on(&args, &every, &london)? };
        std::fs::write(path, model.to_json()).with_context(|| format!("{}: cannot write", path.display()))?;
        println!("wrote {}", path.display());
    }
    Ok(())
}
