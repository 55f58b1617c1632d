//! `salam init-eval --folds K`: the automatic start cross-validated by
//! identity. The two-half split of the parent module holds out clips only
//! and always trains on every London photo; here the London people and the
//! clips are dealt into K folds together (a synthetic clip goes with the
//! London person it was drawn from, and so does that person's base photo),
//! so every identity is held out exactly once and its frames and photos are
//! predicted by a model that never saw that face. The model's constants are
//! the shipped model's (template levels and shape ridge from
//! [`FaceModel::builtin`], the first `--refine-lambdas` value, every stage,
//! five run-time starts): chosen before this split existed, not per fold.
//! Predictions are written raw (`predictions.jsonl`) and scored per region,
//! against dlib and against the hand-placed template, by `bench/start_cv.py`.

use super::{
    Args, Clip, FaceModel, FcpSet, RefineCfg, Sample, bases_named, clip_samples, clips, detect, error,
    london_named, refine_stages, train_face_model, training_set, with_mirror, with_refine, with_starts,
};
use anyhow::Context;
use std::collections::BTreeSet;
use std::io::Write;

/// Run-time starts of the cross-validated models (the shipped model's).
const RUN_STARTS: usize = 5;

/// One held-out prediction as a JSON line: which image, which fold, the
/// 29 points (or `null` with the number of faces found when not one).
fn line(id: &str, kind: &str, frame: usize, fold: usize, fit: Option<&FcpSet>, faces: usize) -> String {
    let points = fit.map(|p| p.iter().map(|q| [q[0], q[1]]).collect::<Vec<_>>());
    serde_json::json!({"id": id, "kind": kind, "frame": frame, "fold": fold, "faces": faces, "points": points})
        .to_string()
}

/// The London person a synthetic clip was drawn from (`meta.json`'s
/// `base_image`, `synth/bases/london_NNN.png`), if any.
fn base_person(c: &Clip) -> Option<String> {
    let text = std::fs::read_to_string(c.dir.join("meta.json")).ok()?;
    let v: serde_json::Value = serde_json::from_str(&text).ok()?;
    let b = v.get("base_image")?.as_str()?;
    let stem = std::path::Path::new(b).file_stem()?.to_str()?;
    Some(stem.strip_prefix("london_")?.to_string())
}

/// The London person of a photo stem (`"001_neutral"`) or base id (`"001"`).
fn person(id: &str) -> &str {
    id.get(..3).unwrap_or(id)
}

/// The fold of a London person: the people in id order take the folds in turn.
fn fold_of_person(people: &[String], p: &str, k: usize) -> Option<usize> {
    people.iter().position(|q| q == p).map(|i| i % k)
}

/// Each clip's fold: a synthetic clip drawn from a London person goes with
/// that person (so its face is never in its own training); the others —
/// the real clips, each a different person — take the folds in turn, so
/// each fold holds one or two real faces.
fn deal(clip_people: &[Option<String>], people: &[String], k: usize) -> Vec<usize> {
    let mut own = 0usize;
    clip_people
        .iter()
        .map(|p| {
            p.as_deref().and_then(|p| fold_of_person(people, p, k)).unwrap_or_else(|| {
                own += 1;
                (own - 1) % k
            })
        })
        .collect()
}

/// Runs the K-fold cross-validation by identity and writes its predictions.
pub(super) fn run(args: &Args, k: usize, all: Vec<Clip>) -> anyhow::Result<()> {
    anyhow::ensure!(k >= 2, "--folds {k}: need at least 2 folds");
    let out = args.fold_out.as_ref().context("--folds needs --fold-out DIR")?;
    std::fs::create_dir_all(out).with_context(|| format!("--fold-out {}", out.display()))?;
    let london = if args.no_london { Vec::new() } else { london_named(&args.data, &[])? };
    let bases = if args.no_bases { Vec::new() } else { bases_named(&args.data)? };
    let people: Vec<String> =
        london.iter().map(|(id, _)| person(id).to_string()).collect::<BTreeSet<_>>().into_iter().collect();
    let person_fold = |p: &str| fold_of_person(&people, p, k);
    let clip_people: Vec<Option<String>> = all.iter().map(base_person).collect();
    let clip_fold = deal(&clip_people, &people, k);
    let shipped = FaceModel::builtin();
    let stages = match &args.stages {
        Some(j) => serde_json::from_str(j).context("--stages")?,
        None => refine_stages(),
    };
    let lambda = *args.refine_lambdas.first().context("--refine-lambdas: give a value")?;
    let cfg = RefineCfg { lambda, from_box: false, project: args.refine_project, mirror: true };
    let file = out.join("predictions.jsonl");
    let mut w = std::io::BufWriter::new(
        std::fs::File::create(&file).with_context(|| format!("writing {}", file.display()))?,
    );
    for fold in 0..k {
        let train_clips: Vec<&Clip> =
            all.iter().zip(&clip_fold).filter(|(_, f)| **f != fold).map(|(c, _)| c).collect();
        let held: Vec<&Clip> =
            all.iter().zip(&clip_fold).filter(|(_, f)| **f == fold).map(|(c, _)| c).collect();
        let names: Vec<&str> = held.iter().map(|c| c.name.as_str()).collect();
        tracing::info!("fold {}/{k}: holding out {names:?}", fold + 1);
        let (samples, shapes) = training_set(&train_clips, args.train_frames, false)?;
        let asm = train_face_model(&samples, &shapes, &shipped.levels, shipped.lambda);
        drop(samples);
        let per_clip: Vec<Vec<Sample>> =
            train_clips.iter().map(|c| clip_samples(c, args.refine_frames)).collect::<Result<_, _>>()?;
        let keep = |id: &str| person_fold(person(id)) != Some(fold);
        let train: Vec<&Sample> = per_clip
            .iter()
            .flatten()
            .chain(bases.iter().filter(|(id, _)| keep(id)).map(|(_, s)| s))
            .chain(london.iter().filter(|(id, _)| keep(id)).map(|(_, s)| s))
            .collect();
        let mirrored: Vec<Sample> = train.iter().map(|s| s.mirrored()).collect();
        let model = with_starts(
            &with_refine(&asm, &with_mirror(&train, &mirrored, true), &stages, cfg, args.starts),
            RUN_STARTS,
        );
        drop(mirrored);
        drop(per_clip);
        let mut frame1 = Vec::new();
        for c in &held {
            let n = c.frames.len().min(c.reference.frames.len());
            let mut ks = vec![0];
            ks.extend(clips::random_frames(&c.name, n, 20));
            for (j, &f) in ks.iter().enumerate() {
                let frame = c.frame(f).with_context(|| c.name.clone())?;
                let faces = detect::detect(&frame);
                let fit = detect::choose(&faces, None).ok().map(|b| model.fit(&frame, &b));
                if j == 0
                    && let Some(p) = &fit
                {
                    let init = out.join(format!("init_{}.json", c.name));
                    std::fs::write(&init, sender::init::to_fcp29_json(p))
                        .with_context(|| format!("writing {}", init.display()))?;
                    if let Some(r) = &c.reference.frames[0] {
                        frame1.push((c.name.clone(), error(p, r, &c.reference.unscored)));
                    }
                }
                writeln!(w, "{}", line(&c.name, c.kind, f + 1, fold, fit.as_ref(), faces.len()))?;
            }
        }
        for (id, s) in london.iter().filter(|(id, _)| !keep(id)) {
            let faces = detect::detect(&s.frame);
            let fit = detect::choose(&faces, None).ok().map(|b| model.fit(&s.frame, &b));
            writeln!(w, "{}", line(id, "london", 1, fold, fit.as_ref(), faces.len()))?;
        }
        w.flush()?;
        for (name, (mean, max)) in &frame1 {
            println!("fold {}: {name} frame 1 {mean:.2} % IOD mean, {max:.1} max", fold + 1);
        }
    }
    println!("held-out predictions -> {}", file.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_synthetic_clip_goes_with_its_person_and_the_rest_take_turns() {
        let people: Vec<String> = ["001", "005", "011", "021"].iter().map(|s| s.to_string()).collect();
        let clips =
            [None, Some("011".to_string()), None, None, Some("999".to_string()), Some("005".to_string())];
        let f = deal(&clips, &people, 3);
        // 011 is the third person: fold 2; 005 the second: fold 1; the
        // others (and a person not in the set) deal 0, 1, 2, 0.
        assert_eq!(f, [0, 2, 1, 2, 0, 1]);
        assert_eq!(person("011_smiling"), "011");
        assert_eq!(person("é"), "é");
    }

    #[test]
    fn every_person_is_held_out_exactly_once() {
        let people: Vec<String> = (0..99).map(|i| format!("{i:03}")).collect();
        for k in [2, 5, 7] {
            let mut held = vec![0; people.len()];
            for fold in 0..k {
                for (i, p) in people.iter().enumerate() {
                    held[i] += usize::from(fold_of_person(&people, p, k) == Some(fold));
                }
            }
            assert!(held.iter().all(|&n| n == 1), "k = {k}");
        }
    }
}
