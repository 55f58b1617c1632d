//! `salam init-eval`: how good the automatic initialisation is, measured
//! honestly. The clips are split in two halves (`train::clips`, the
//! convention of `bench/tuning_split.py`); for each half in turn the face
//! model is trained and its constants chosen on that half, then reported on
//! the other half, which had no say. The template fit's constants (the
//! shape model's ridge `lambda`, intensity or gradient templates) are chosen
//! on the half's own probes (they are averages, hardly able to overfit); the
//! refinement cascade's (ridge, start, mirror augmentation, stage count,
//! run-time starts) by two-fold cross-validation between the half's clips,
//! since a regressor scored on its own training frames would always want
//! less regularisation.
//! Printed per held-out clip: the initialisation error on frame 1 and on 20
//! random frames (mean and max % IOD over the 29 points), and the tracking
//! NME of the whole pipeline started from the automatic points beside the
//! same started from `fcp_init.json`.

use anyhow::Context;
use fap::schema::{FcpSet, NUM_FCP, iod};
use sender::detect::{self, FaceBox};
use sender::fit::{FaceModel, Level, Pyramid};
use sender::sdm::StageCfg;
use std::path::PathBuf;
use train::clips::{self, Clip};
use train::face::{Sample, train_face_model};
use train::sdm::{self, Example, train_cascade};

/// Arguments of `salam init-eval`.
#[derive(clap::Args)]
pub struct Args {
    /// The shared data folder (synth/ and real/ clips).
    #[arg(long, default_value = "../shared/data")]
    data: PathBuf,
    /// Ridge constants tried for the shape model (IOD²).
    #[arg(long, value_delimiter = ',', default_value = "0,0.0003,0.001,0.003,0.01")]
    lambdas: Vec<f32>,
    /// Training frames taken per clip (evenly spread).
    #[arg(long, default_value_t = 16)]
    train_frames: usize,
    /// Also train on every clip (lambda chosen on all) and write the model
    /// here: how the shipped `crates/sender/face_model.json` is made.
    #[arg(long)]
    write_model: Option<PathBuf>,
    /// Search levels as JSON (for experiments; default: `sender::fit::LEVELS`).
    #[arg(long, hide = true)]
    levels: Option<String>,
    /// Also train on every training frame seen in a mirror (an experiment:
    /// it made both held-out halves worse, mean frame-1 error 3.81 → 4.21
    /// and 3.19 → 3.60 % IOD, so the shipped model is trained without).
    #[arg(long, hide = true)]
    mirror: bool,
    /// Skip the tracking comparison (it tracks every held-out clip twice).
    #[arg(long)]
    no_tracking: bool,
    /// Write each held-out clip's automatic frame-1 points to
    /// `DIR/<clip>.json` (fcp29): the start a user's call gets, so tracker
    /// constants can be checked from it too (`salam track SEQ --init
    /// DIR/<clip>.json`), not only from the reference's `fcp_init.json`.
    #[arg(long, value_name = "DIR")]
    save_inits: Option<PathBuf>,
    /// Write each half's model to `DIR/half_<H>.json` (trained and tuned on
    /// half H only), so a tracker experiment can use a model that has
    /// never seen the clips it is scored on.
    #[arg(long, value_name = "DIR")]
    save_models: Option<PathBuf>,
    /// Report the template fit alone (no refinement cascade).
    #[arg(long)]
    no_refine: bool,
    /// Ridge constants tried for the refinement stages (0.003 and 0.1 lost
    /// to these in the cross-validation of both halves).
    #[arg(long, value_delimiter = ',', default_value = "0.01,0.03")]
    refine_lambdas: Vec<f32>,
    /// Frames per clip the refinement trains on (evenly spread). 20 and 80
    /// both did worse on the held-out real clips (frame-1 mean 2.52 and
    /// 2.52 against 2.38 % IOD over both halves).
    #[arg(long, default_value_t = 40)]
    refine_frames: usize,
    /// Perturbed starts per training frame (20 against 10: cross-validation
    /// 3.02 vs 3.09 and 2.56 vs 2.55 % IOD).
    #[arg(long, default_value_t = 20)]
    starts: usize,
    /// Refinement stages as JSON `[{"step":…,"cell":…},…]` (default: `refine_stages()`).
    #[arg(long, hide = true)]
    stages: Option<String>,
    /// Refinement start modes tried: `box` (mean in the detector box), `fit`
    /// (the template fit's result; `box` lost in every cross-validation,
    /// e.g. 3.93 vs 3.64 and 3.91 vs 3.17 % IOD with 4 stages).
    #[arg(long, value_delimiter = ',', default_value = "fit")]
    refine_starts: Vec<String>,
    /// Mirror augmentation choices tried for the refinement (`no`, `yes`:
    /// also train on every frame seen in a mirror; `yes` won the
    /// cross-validation of both halves with 10 stages, 3.16 vs 3.38 and
    /// 2.67 vs 2.81 % IOD).
    #[arg(long, value_delimiter = ',', default_value = "yes")]
    refine_mirrors: Vec<String>,
    /// Leave the synthetic clips' base photos out of the refinement's
    /// training (every synthetic clip is drawn from one of them, so with
    /// them in, a held-out synthetic clip shows a face the model has seen).
    #[arg(long)]
    no_bases: bool,
    /// Leave the London Set photos (`DATA/faces/london`: 99 people,
    /// neutral and smiling, dlib's 68 points through the schema) out of the
    /// refinement's training. They are people no clip shows (the five that
    /// are synthetic bases are left out with `--no-bases` too), so the
    /// held-out tables stay by identity.
    #[arg(long)]
    no_london: bool,
    /// Project the shape onto the shape model after every refinement stage
    /// (with the template fit's ridge constant).
    #[arg(long)]
    refine_project: bool,
    /// Cross-validate by identity instead of by half: split the London
    /// people and the clips (a synthetic clip goes with its base person)
    /// into K folds, train on K-1 and predict the held-out fold's frames
    /// and photos, every identity held out once (`folds`). Needs `--fold-out`.
    #[arg(long, value_name = "K")]
    folds: Option<usize>,
    /// Where `--folds` writes its held-out predictions (`predictions.jsonl`,
    /// scored by `bench/start_cv.py`) and each clip's automatic frame-1
    /// points (`init_<clip>.json`, for `salam track --init`).
    #[arg(long, value_name = "DIR")]
    fold_out: Option<PathBuf>,
}

mod folds;

/// The refinement's stages, coarse to fine: a patch `2·cell` samples
/// across, `step` IOD apart (0.67 IOD wide at first, 0.14 at the end).
/// Measured by the cross-validation on both tuning halves: every added stage
/// still helped up to 16 (4 stages 3.68/3.24 % IOD, 6: 3.40/2.87, 10 with
/// mirroring: 3.16/2.67, 12: 3.06/2.56, 16: 2.98/2.43 with ridge 0.03), at
/// ~145 kB of shipped model a stage.
fn refine_stages() -> Vec<StageCfg> {
    (0..16).map(|k| StageCfg { step: 1.0 / (12.0 + 4.0 * k as f32), cell: 4 }).collect()
}

/// Spread of the training starts around the start they perturb: log-scale,
/// rotation (rad), shift (IOD) standard deviations.
const JITTER: [f32; 3] = [0.05, 0.07, 0.05];

/// One evaluated frame: the detector's boxes, frame and reference.
struct Probe {
    faces: Vec<FaceBox>,
    frame: sender::input::Frame,
    reference: Option<FcpSet>,
}

/// Error of `p` against `r` over the scored points: (mean, max) in % IOD.
fn error(p: &FcpSet, r: &FcpSet, unscored: &[usize]) -> (f32, f32) {
    let d = iod(r).max(1e-6);
    let errs: Vec<f32> = (0..NUM_FCP)
        .filter(|i| !unscored.contains(&(i + 1)))
        .map(|i| 100.0 * (p[i][0] - r[i][0]).hypot(p[i][1] - r[i][1]) / d)
        .collect();
    (errs.iter().sum::<f32>() / errs.len().max(1) as f32, errs.iter().copied().fold(0.0, f32::max))
}

/// The box holding the reference's centre (training only: which face is the annotated one).
fn box_of(faces: &[FaceBox], r: &FcpSet) -> Option<FaceBox> {
    let c = r.iter().fold([0.0, 0.0], |c, q| [c[0] + q[0] / NUM_FCP as f32, c[1] + q[1] / NUM_FCP as f32]);
    faces.iter().copied().find(|b| c[0] > b.x && c[0] < b.x + b.size && c[1] > b.y && c[1] < b.y + b.size)
}

fn training_set(
    clips: &[&Clip],
    per_clip: usize,
    mirror: bool,
) -> anyhow::Result<(Vec<Sample>, Vec<FcpSet>)> {
    let mut samples = Vec::new();
    let mut shapes = Vec::new();
    for c in clips {
        shapes.extend(c.reference.frames.iter().flatten().copied());
        let n = c.frames.len().min(c.reference.frames.len());
        for j in 0..per_clip.min(n) {
            let k = j * n / per_clip.min(n);
            let Some(points) = c.reference.frames[k] else { continue };
            let frame = c.frame(k)?;
            let face = box_of(&detect::detect(&frame), &points);
            let s = Sample { frame, points, face };
            if mirror {
                samples.push(s.mirrored());
            }
            samples.push(s);
        }
    }
    Ok((samples, shapes))
}

/// Frame 1 then 20 random frames of a clip, detected once (the detector
/// does not depend on the constant being chosen).
fn probes(c: &Clip) -> anyhow::Result<Vec<Probe>> {
    let n = c.frames.len().min(c.reference.frames.len());
    let mut ks = vec![0];
    ks.extend(clips::random_frames(&c.name, n, 20));
    ks.into_iter()
        .map(|k| {
            let frame = c.frame(k)?;
            Ok(Probe { faces: detect::detect(&frame), frame, reference: c.reference.frames[k] })
        })
        .collect()
}

/// Per probe: the (mean, max) error, or `None` when no single face was found.
fn run_probes(model: &FaceModel, c: &Clip, ps: &[Probe]) -> Vec<Option<(f32, f32)>> {
    ps.iter()
        .map(|p| {
            let r = p.reference?;
            let b = detect::choose(&p.faces, None).ok()?;
            Some(error(&model.fit(&p.frame, &b), &r, &c.reference.unscored))
        })
        .collect()
}

/// [`run_probes`] after every number of refinement stages `0..=n`, in one pass:
/// element `k` holds every probe's error after `k` stages.
fn run_probes_trace(model: &FaceModel, c: &Clip, ps: &[Probe], n: usize) -> Vec<Errors> {
    let mut out = vec![Vec::with_capacity(ps.len()); n + 1];
    for p in ps {
        let fits = p.reference.and_then(|r| {
            let b = detect::choose(&p.faces, None).ok()?;
            Some((model.fit_trace(&p.frame, &b), r))
        });
        for (k, e) in out.iter_mut().enumerate() {
            e.push(fits.as_ref().map(|(f, r)| error(&f[k.min(f.len() - 1)], r, &c.reference.unscored)));
        }
    }
    out
}

/// The synthetic clips' five base photos with their 68 landmarks (mapped
/// to fcp29 by the schema): more faces for the refinement to learn from.
fn bases(data: &std::path::Path) -> anyhow::Result<Vec<Sample>> {
    Ok(bases_named(data)?.into_iter().map(|(_, s)| s).collect())
}

/// [`bases`] with each photo's London id (`"011"`), so a fold can leave
/// out the person it holds out.
fn bases_named(data: &std::path::Path) -> anyhow::Result<Vec<(String, Sample)>> {
    let dir = data.join("synth/bases");
    let Ok(rd) = std::fs::read_dir(&dir) else { return Ok(Vec::new()) };
    let mut pngs: Vec<PathBuf> = rd
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "png"))
        .collect();
    pngs.sort();
    let mut out = Vec::new();
    for png in pngs {
        let Some(stem) = png.file_stem().and_then(|s| s.to_str()) else { continue };
        let json = png.with_file_name(format!("{stem}_68.json"));
        if !json.exists() {
            continue;
        }
        let frame = sender::input::decode_image(&png)?;
        let points = sender::init::load_init(&json, frame.width, frame.height)?;
        let face = box_of(&detect::detect(&frame), &points);
        let id = stem.strip_prefix("london_").unwrap_or(stem).to_string();
        out.push((id, Sample { frame, points, face }));
    }
    Ok(out)
}

/// London Set ids the synthetic clips are drawn from (`synth/bases`).
fn base_ids(data: &std::path::Path) -> Vec<String> {
    let Ok(rd) = std::fs::read_dir(data.join("synth/bases")) else { return Vec::new() };
    rd.filter_map(|e| e.ok()?.file_name().to_str()?.strip_prefix("london_")?.get(..3).map(str::to_string))
        .collect()
}

/// The London Set photos, neutral and smiling, with dlib's 68 points
/// mapped to fcp29 by the schema (the references' own convention; the
/// hand-placed template is not in the FCP layout): 99 faces and 99 broad
/// smiles no clip shows. `skip` lists ids left out.
fn london(data: &std::path::Path, skip: &[String]) -> anyhow::Result<Vec<Sample>> {
    Ok(london_named(data, skip)?.into_iter().map(|(_, s)| s).collect())
}

/// [`london`] with each photo's file stem (`"001_neutral"`): the first
/// three characters are the person.
fn london_named(data: &std::path::Path, skip: &[String]) -> anyhow::Result<Vec<(String, Sample)>> {
    let dir = data.join("faces/london");
    let Ok(rd) = std::fs::read_dir(&dir) else { return Ok(Vec::new()) };
    let mut jsons: Vec<PathBuf> = rd
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "json"))
        .filter(|p| {
            !p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| skip.iter().any(|id| n.starts_with(id.as_str())))
        })
        .collect();
    jsons.sort();
    let mut out = Vec::new();
    for json in jsons {
        let jpg = json.with_extension("jpg");
        let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json)?)
            .with_context(|| format!("{}: not JSON", json.display()))?;
        let Some(pts) = v.get("dlib68") else { continue };
        let pts: Vec<[f32; 2]> =
            serde_json::from_value(pts.clone()).with_context(|| format!("{}: dlib68", json.display()))?;
        let Ok(pts) = <[[f32; 2]; 68]>::try_from(pts) else { continue };
        let frame = sender::input::decode_image(&jpg)?;
        let points = fap::schema::Schema::get().from_ibug68(&pts);
        let face = box_of(&detect::detect(&frame), &points);
        let stem = json.file_stem().and_then(|s| s.to_str()).unwrap_or_default().to_string();
        out.push((stem, Sample { frame, points, face }));
    }
    Ok(out)
}

/// `per_clip` evenly spread reference frames of one clip.
fn clip_samples(c: &Clip, per_clip: usize) -> anyhow::Result<Vec<Sample>> {
    Ok(training_set(&[c], per_clip, false)?.0)
}

/// `train` and, when `mirror`, `mirrored` (its mirror images) together.
fn with_mirror<'a>(train: &[&'a Sample], mirrored: &'a [Sample], mirror: bool) -> Vec<&'a Sample> {
    let mut v = train.to_vec();
    if mirror {
        v.extend(mirrored.iter());
    }
    v
}

/// The box a detector would most likely give around `points` (for a
/// training frame where it found none): the box-to-shape mean fitted to them.
fn box_from(model: &FaceModel, points: &FcpSet) -> FaceBox {
    let t = sender::pdm::Similarity::fit(&model.in_box, points, &[1.0; NUM_FCP]);
    FaceBox { x: t.target[0], y: t.target[1], size: t.scale(), score: 0.0 }
}

/// How the refinement is trained: its ridge constant and where it starts.
#[derive(Clone, Copy, Debug)]
struct RefineCfg {
    lambda: f32,
    from_box: bool,
    project: bool,
    mirror: bool,
}

/// Training starts: per frame `k` starts, the first exact, the rest jittered
/// by [`JITTER`]; from the mean in the box, or (fit mode) alternately from
/// the template fit's result and the box (its failures start near the box).
fn examples(
    model: &FaceModel,
    samples: &[&Sample],
    k: usize,
    from_box: bool,
) -> (Vec<Pyramid>, Vec<Example>) {
    let mut rng = sdm::Rng::new(0x5EED);
    let (mut pyrs, mut ex) = (Vec::new(), Vec::new());
    for (i, s) in samples.iter().enumerate() {
        let pyr = Pyramid::new(&s.frame);
        let b = s.face.unwrap_or_else(|| box_from(model, &s.points));
        let placed = model.place(&b);
        let fitted = if from_box { placed } else { model.fit_templates(&pyr, &b) };
        let d = iod(&s.points);
        for j in 0..k.max(1) {
            let base = if j % 2 == 0 { fitted } else { placed };
            let start = if j == 0 { base } else { sdm::jitter(&base, &mut rng, d, JITTER) };
            ex.push(Example { frame: i, truth: s.points, start });
        }
        pyrs.push(pyr);
    }
    (pyrs, ex)
}

/// Per probe: the (mean, max) error, `None` when no single face was found.
type Errors = Vec<Option<(f32, f32)>>;

/// Run-time start counts tried beside 1 (with every stage; 9 was no
/// better than 5 in either half's cross-validation and costs 0.1 ms a
/// stage per start).
const MULTI_CHOICES: [usize; 1] = [5];

/// `model` refining from `starts` starts.
fn with_starts(model: &FaceModel, starts: usize) -> FaceModel {
    let mut m = model.clone();
    if let Some(c) = &mut m.refine {
        c.starts = starts;
    }
    m
}

/// `model` with a refinement cascade trained on `samples`.
fn with_refine(
    model: &FaceModel,
    samples: &[&Sample],
    stages: &[StageCfg],
    cfg: RefineCfg,
    k: usize,
) -> FaceModel {
    let (pyrs, ex) = examples(model, samples, k, cfg.from_box);
    let project = cfg.project.then_some(model.lambda);
    let c = train_cascade(&pyrs, &model.pdm, &ex, stages, cfg.lambda, project);
    FaceModel { refine: Some(c), refine_from_box: cfg.from_box, ..model.clone() }
}

/// Chooses the refinement's constants (ridge, start, number of stages) by
/// two-fold cross-validation over `clips` (alternate clips; the template
/// model retrained on each training fold with `asm`'s constants), so the
/// choice never sees its own training frames. `extra` (the base photos)
/// is in every training fold.
#[allow(clippy::too_many_arguments)]
fn choose_refine(
    asm: &FaceModel,
    clips: &[&Clip],
    per_clip: &[Vec<Sample>],
    extra: &[Sample],
    probes: &[&[Probe]],
    stages: &[StageCfg],
    cfgs: &[RefineCfg],
    k: usize,
) -> ((RefineCfg, usize, usize), Vec<String>) {
    // (cfg, stages) → every probe's error over both folds.
    let mut errs: Vec<Vec<Errors>> = vec![vec![Vec::new(); stages.len() + 1]; cfgs.len()];
    // (cfg, run-time starts) → the same, all stages.
    let mut multi: Vec<Vec<Errors>> = vec![vec![Vec::new(); MULTI_CHOICES.len()]; cfgs.len()];
    for fold in 0..2 {
        let train: Vec<&Sample> = per_clip
            .iter()
            .enumerate()
            .filter(|(i, _)| i % 2 != fold)
            .flat_map(|(_, v)| v.iter())
            .chain(extra.iter())
            .collect();
        let owned: Vec<Sample> = train.iter().map(|s| (*s).clone()).collect();
        let shapes: Vec<FcpSet> = clips
            .iter()
            .enumerate()
            .filter(|(i, _)| i % 2 != fold)
            .flat_map(|(_, c)| c.reference.frames.iter().flatten().copied())
            .collect();
        let fold_asm = train_face_model(&owned, &shapes, &asm.levels, asm.lambda);
        drop(owned);
        let mirrored: Vec<Sample> = if cfgs.iter().any(|c| c.mirror) {
            train.iter().map(|s| s.mirrored()).collect()
        } else {
            Vec::new()
        };
        for (ci, cfg) in cfgs.iter().enumerate() {
            let m = with_refine(&fold_asm, &with_mirror(&train, &mirrored, cfg.mirror), stages, *cfg, k);
            for (i, (c, p)) in clips.iter().zip(probes).enumerate() {
                if i % 2 == fold {
                    for (e, t) in errs[ci].iter_mut().zip(run_probes_trace(&m, c, p, stages.len())) {
                        e.extend(t);
                    }
                }
            }
            for (j, &st) in MULTI_CHOICES.iter().enumerate() {
                let mm = with_starts(&m, st);
                for (i, (c, p)) in clips.iter().zip(probes).enumerate() {
                    if i % 2 == fold {
                        multi[ci][j].extend(run_probes(&mm, c, p));
                    }
                }
            }
        }
    }
    let mut log = Vec::new();
    let mut best = ((cfgs[0], stages.len(), 1), f32::INFINITY);
    for (ci, cfg) in cfgs.iter().enumerate() {
        let per: Vec<String> = (0..=stages.len())
            .map(|n| format!("{:.2}", objective(std::slice::from_ref(&errs[ci][n]))))
            .collect();
        let per_multi: Vec<String> = MULTI_CHOICES
            .iter()
            .zip(&multi[ci])
            .map(|(st, e)| format!("{st} starts {:.2}", objective(std::slice::from_ref(e))))
            .collect();
        log.push(format!(
            "{}{} lambda={}: {} ({})",
            if cfg.from_box { "box" } else { "fit" },
            if cfg.mirror { "+mirror" } else { "" },
            cfg.lambda,
            per.join("/"),
            per_multi.join(", ")
        ));
        for (n, e) in errs[ci].iter().enumerate().skip(1) {
            let o = objective(std::slice::from_ref(e));
            if o < best.1 {
                best = ((*cfg, n, 1), o);
            }
        }
        for (st, e) in MULTI_CHOICES.iter().zip(&multi[ci]) {
            let o = objective(std::slice::from_ref(e));
            if o < best.1 {
                best = ((*cfg, stages.len(), *st), o);
            }
        }
    }
    (best.0, log)
}

/// What the constant is chosen by: mean error over every probe, a missed
/// detection counted as 100 % IOD.
fn objective(errs: &[Vec<Option<(f32, f32)>>]) -> f32 {
    let all: Vec<f32> = errs.iter().flatten().map(|e| e.map_or(100.0, |e| e.0)).collect();
    all.iter().sum::<f32>() / all.len().max(1) as f32
}

/// Which levels match gradient magnitude instead of intensity: none, the
/// coarse one, the fine ones, all. Chosen with lambda on the tuning half.
const GRAD_CHOICES: [[bool; 3]; 4] =
    [[false, false, false], [true, false, false], [false, true, true], [true, true, true]];

/// Trains one model per feature choice and picks it and lambda together,
/// by [`objective`] on `clips`.
fn choose(
    levels: &[Level],
    lambdas: &[f32],
    train: &(Vec<Sample>, Vec<FcpSet>),
    clips: &[&Clip],
    probes: &[&[Probe]],
) -> (FaceModel, Vec<String>) {
    let mut best: Option<(f32, FaceModel)> = None;
    let mut log = Vec::new();
    for g in GRAD_CHOICES {
        let lv: Vec<Level> =
            levels.iter().enumerate().map(|(i, l)| Level { grad: g[i.min(2)], ..*l }).collect();
        let base = train_face_model(&train.0, &train.1, &lv, 0.0);
        for &l in lambdas {
            let m = FaceModel { lambda: l, ..base.clone() };
            let errs: Vec<_> = clips.iter().zip(probes).map(|(c, p)| run_probes(&m, c, p)).collect();
            let o = objective(&errs);
            log.push(format!("grad={g:?} lambda={l}: {o:.2}"));
            if best.as_ref().is_none_or(|b| o < b.0) {
                best = Some((o, m));
            }
        }
    }
    // `GRAD_CHOICES` and `lambdas` are non-empty (clap gives a default list).
    let model = best.map(|b| b.1).unwrap_or_else(|| train_face_model(&train.0, &train.1, levels, 0.0));
    (model, log)
}

fn fmt_stats(e: &[Option<(f32, f32)>]) -> String {
    let ok: Vec<(f32, f32)> = e.iter().flatten().copied().collect();
    if ok.is_empty() {
        return "– | –".into();
    }
    let mean = ok.iter().map(|e| e.0).sum::<f32>() / ok.len() as f32;
    let max = ok.iter().map(|e| e.1).fold(0.0, f32::max);
    let miss = e.len() - ok.len();
    let miss = if miss > 0 { format!(" ({miss} missed)") } else { String::new() };
    format!("{mean:.2}{miss} | {max:.1}")
}

fn tracking_nme(c: &Clip, init: Option<&FcpSet>) -> anyhow::Result<f32> {
    let path = match init {
        Some(p) => {
            let path =
                std::env::temp_dir().join(format!("salam-init-eval-{}-{}.json", std::process::id(), c.name));
            std::fs::write(&path, sender::init::to_fcp29_json(p))?;
            path
        }
        None => c.dir.join("fcp_init.json"),
    };
    let opts = sender::TrackOptions { init: Some(path.clone()), ..Default::default() };
    let t = sender::track_sequence(&c.dir, &opts, &mut |_, _| {})?;
    if init.is_some() {
        let _ = std::fs::remove_file(&path);
    }
    Ok(train::eval::score(&t.frames, &c.reference).mean_nme)
}

/// The refinement's settings from the arguments.
struct RefineArgs {
    stages: Vec<StageCfg>,
    cfgs: Vec<RefineCfg>,
    extra: Vec<Sample>,
}

impl RefineArgs {
    fn new(args: &Args) -> anyhow::Result<RefineArgs> {
        let stages: Vec<StageCfg> = match &args.stages {
            Some(j) => serde_json::from_str(j).context("--stages")?,
            None => refine_stages(),
        };
        anyhow::ensure!(!stages.is_empty(), "--stages: give at least one stage");
        let mut cfgs = Vec::new();
        for st in &args.refine_starts {
            let from_box = match st.as_str() {
                "box" => true,
                "fit" => false,
                o => anyhow::bail!("--refine-starts: {o:?} is neither box nor fit"),
            };
            for m in &args.refine_mirrors {
                let mirror = match m.as_str() {
                    "no" => false,
                    "yes" => true,
                    o => anyhow::bail!("--refine-mirrors: {o:?} is neither no nor yes"),
                };
                let project = args.refine_project;
                cfgs.extend(args.refine_lambdas.iter().map(|&lambda| RefineCfg {
                    lambda,
                    from_box,
                    project,
                    mirror,
                }));
            }
        }
        anyhow::ensure!(!cfgs.is_empty(), "--refine-lambdas/--refine-starts: give at least one value");
        let mut extra = if args.no_bases { Vec::new() } else { bases(&args.data)? };
        if !args.no_london {
            let skip = if args.no_bases { base_ids(&args.data) } else { Vec::new() };
            let faces = london(&args.data, &skip)?;
            tracing::info!("init-eval: {} London Set photos in the refinement's training", faces.len());
            extra.extend(faces);
        }
        Ok(RefineArgs { stages, cfgs, extra })
    }

    /// `asm` with a cascade whose constants are chosen by cross-validation
    /// over `clips`, then trained on all of them; and a line saying what was chosen.
    fn apply(
        &self,
        args: &Args,
        asm: &FaceModel,
        clips: &[&Clip],
        probes: &[&[Probe]],
    ) -> anyhow::Result<(FaceModel, String)> {
        let per_clip: Vec<Vec<Sample>> =
            clips.iter().map(|c| clip_samples(c, args.refine_frames)).collect::<Result<_, _>>()?;
        let ((cfg, n, starts), log) =
            choose_refine(asm, clips, &per_clip, &self.extra, probes, &self.stages, &self.cfgs, args.starts);
        let train: Vec<&Sample> = per_clip.iter().flatten().chain(self.extra.iter()).collect();
        let mirrored: Vec<Sample> =
            if cfg.mirror { train.iter().map(|s| s.mirrored()).collect() } else { Vec::new() };
        let train = with_mirror(&train, &mirrored, cfg.mirror);
        let model = with_starts(&with_refine(asm, &train, &self.stages[..n], cfg, args.starts), starts);
        let line = format!(
            "refinement: {} training frames × {} starts; cross-validated (error after 0..{} stages): {}; chosen: start from {}, mirror {}, lambda = {}, {n} stages, {starts} run-time start(s)",
            train.len(),
            args.starts,
            self.stages.len(),
            log.join("; "),
            if cfg.from_box { "box" } else { "template fit" },
            if cfg.mirror { "yes" } else { "no" },
            cfg.lambda
        );
        Ok((model, line))
    }
}

/// Runs `salam init-eval`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let all = clips::list(&args.data).map_err(anyhow::Error::msg)?;
    anyhow::ensure!(!all.is_empty(), "{}: no clips with frames and a reference", args.data.display());
    if let Some(k) = args.folds {
        return folds::run(&args, k, all.into_iter().map(|(c, _)| c).collect());
    }
    let half = |h: char| all.iter().filter(|(_, x)| *x == h).map(|(c, _)| c).collect::<Vec<_>>();
    // Steps: each clip's probes, then per half the shape model, the
    // refinement and the held-out table, then the shipped model if asked.
    let steps = all.len() + 6 + if args.write_model.is_some() { 2 } else { 0 };
    let bar = super::progress_bar(steps, "init-eval", "steps");
    let mut probes_of = std::collections::HashMap::new();
    for (c, _) in &all {
        bar.set_message(format!("loading {}", c.name));
        probes_of.insert(c.name.clone(), probes(c).with_context(|| c.name.clone())?);
        bar.inc(1);
    }
    anyhow::ensure!(!args.lambdas.is_empty(), "--lambdas: give at least one value");
    let levels: Vec<Level> = match &args.levels {
        Some(j) => serde_json::from_str(j).context("--levels")?,
        None => sender::fit::LEVELS.to_vec(),
    };
    let refine = if args.no_refine { None } else { Some(RefineArgs::new(&args)?) };
    for (tune, held) in [('A', 'B'), ('B', 'A')] {
        let (tc, hc) = (half(tune), half(held));
        bar.set_message(format!("half {tune}: shape model"));
        let train = training_set(&tc, args.train_frames, args.mirror)?;
        let tp: Vec<&[Probe]> = tc.iter().map(|c| probes_of[&c.name].as_slice()).collect();
        let (mut model, log) = choose(&levels, &args.lambdas, &train, &tc, &tp);
        bar.inc(1);
        bar.set_message(format!("half {tune}: refinement"));
        let names: Vec<&str> = tc.iter().map(|c| c.name.as_str()).collect();
        println!("## Trained and tuned on half {tune} ({}), reported on half {held}\n", names.join(", "));
        let grad: Vec<bool> = model.levels.iter().map(|l| l.grad).collect();
        println!(
            "{} training frames; search: {}; chosen: gradient levels {grad:?}, lambda = {}\n",
            train.0.len(),
            log.join("; "),
            model.lambda
        );
        if let Some(r) = &refine {
            let (m, line) = r.apply(&args, &model, &tc, &tp)?;
            model = m;
            println!("{line}\n");
        }
        bar.inc(1);
        bar.set_message(format!("half {held}: held-out clips"));
        if let Some(dir) = &args.save_models {
            std::fs::create_dir_all(dir).with_context(|| format!("--save-models {}", dir.display()))?;
            let file = dir.join(format!("half_{tune}.json"));
            std::fs::write(&file, model.to_json()).with_context(|| format!("writing {}", file.display()))?;
        }
        println!(
            "| clip | frame 1 mean % IOD | frame 1 max | 20 random: mean | max | track NME from auto init | from fcp_init.json |"
        );
        println!("|---|---|---|---|---|---|---|");
        for c in &hc {
            let ps = &probes_of[&c.name];
            let e = run_probes(&model, c, ps);
            // The automatic frame-1 points, when the tracking columns or --save-inits want them.
            let wanted = !args.no_tracking || args.save_inits.is_some();
            let auto_init = detect::choose(&ps[0].faces, None)
                .ok()
                .filter(|_| wanted)
                .map(|b| model.fit(&ps[0].frame, &b));
            if let (Some(dir), Some(p)) = (&args.save_inits, &auto_init) {
                std::fs::create_dir_all(dir).with_context(|| format!("--save-inits {}", dir.display()))?;
                let file = dir.join(format!("{}.json", c.name));
                std::fs::write(&file, sender::init::to_fcp29_json(p))
                    .with_context(|| format!("writing {}", file.display()))?;
            }
            let track = if args.no_tracking {
                "– | –".to_string()
            } else {
                match &auto_init {
                    Some(p) => format!("{:.2} | {:.2}", tracking_nme(c, Some(p))?, tracking_nme(c, None)?),
                    None => format!("({} faces) | {:.2}", ps[0].faces.len(), tracking_nme(c, None)?),
                }
            };
            let tag = if c.kind == "real" { " (real)" } else { "" };
            println!("| {}{tag} | {} | {} | {track} |", c.name, fmt_stats(&e[..1]), fmt_stats(&e[1..]));
        }
        println!();
        bar.inc(1);
    }
    if let Some(out) = &args.write_model {
        bar.set_message("the model on every clip");
        let every: Vec<&Clip> = all.iter().map(|(c, _)| c).collect();
        let train = training_set(&every, args.train_frames, args.mirror)?;
        let ap: Vec<&[Probe]> = every.iter().map(|c| probes_of[&c.name].as_slice()).collect();
        let (mut model, log) = choose(&levels, &args.lambdas, &train, &every, &ap);
        if let Some(r) = &refine {
            let (m, line) = r.apply(&args, &model, &every, &ap)?;
            model = m;
            println!("{line}");
        }
        bar.inc(2);
        std::fs::write(out, model.to_json()).with_context(|| format!("{}: cannot write", out.display()))?;
        let grad: Vec<bool> = model.levels.iter().map(|l| l.grad).collect();
        println!(
            "model trained and tuned on all {} clips ({}; gradient levels {grad:?}, lambda = {}) -> {}",
            every.len(),
            log.join("; "),
            model.lambda,
            out.display()
        );
    }
    bar.finish_and_clear();
    Ok(())
}
