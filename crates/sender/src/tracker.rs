//! The FCP tracker, frame by frame, in two modes.
//!
//! * [`Method::Paper`]: the seed paper exactly — each tracked point's 11×11
//!   window in the previous frame is correlated (normalised, no mean removal)
//!   over the 21×21 window around the same integer position in the new frame;
//!   the best match is the new position. Kept as the baseline we report against.
//! * [`Method::Default`]: a head transform (by default the rigid 3-D pose
//!   of [`crate::pose`] on a generic face depth, robust IRLS fit, with the
//!   mouth and jaw carried by the planar similarity of the same anchors;
//!   `depth` 0 gives the similarity alone) from
//!   textured rigid anchors matched against their frame-1 templates; every
//!   tracked point then matched against its own frame-1 template in the frame
//!   sampled back to frame-1 coordinates (no drift, rotation/scale handled),
//!   with zero-mean NCC, sub-pixel peaks, a displacement prior toward the
//!   point's neutral position, fallback to the head-predicted position when the
//!   match is poor, and re-acquisition around the neutral position.
//!
//! Shape rules on top of the per-point matches (each a [`Params`] field,
//! chosen on the ten clips shared first, real ones scored per region; the
//! three real clips that came later, lp_d3, lp_d9 and lp_d14, had no say, and
//! `bench/tuning_split.py` is how any constant is chosen from now on):
//! * the lips are matched first; the mouth corners' search centre and prior
//!   follow a share of the lips' vertical motion (`corner_couple`: a wide
//!   opening drags the corners down faster than their own search reaches),
//!   and a corner moving inward has a tighter prior than one moving out
//!   (`corner_spread_in`: smiles widen a lot, openings narrow a little);
//! * the lower lip stays below the upper lip by part of the lips' thickness,
//!   the mouth closes by at most `close_step` per frame, and of the near-best
//!   local peaks the lowest wins (`lower_tol`: teeth, tongue and the upper
//!   lip's inner edge inside an open mouth look like the lower lip) unless
//!   a wide look at frame 1's lip finds it among them (`lower_wide`: the
//!   mentolabial fold and the chin's shading below look like it too); a
//!   lower lip at or above neutral also searches up to the upper lip
//!   (`close_reach`: clips that start with the mouth open); the chin's step
//!   (`jaw_floor`, `jaw_ratio`) widens the lip's search after a fast jaw
//!   drop, and the lip stays above the chin (`chin_gap`);
//! * lower lids drop at most `lid_down` below and rise at most `lid_up`
//!   above neutral (a closed lid's lash line, a gazing eye's iris rim), an
//!   upper lid stays above its lower lid (`lid_order`), and the outer brows search
//!   further sideways (`brow_reach_x`: head turns foreshorten them) but are
//!   held tightly to their pose-predicted column (`brow_spread_x`: a brow
//!   moves up and down, and a thin brow's tail lets a match slide along it);
//! * an outer brow, a lid or the nose tip sitting on an edge has a prior
//!   on its motion *along* that edge (`edge_prior`, weighted by the
//!   frame-1 patch's edge coherence): there the match slides freely (the
//!   aperture problem). Not the lips or inner brows.

use crate::input::Frame;
use crate::jaw::{JAW_LOOK, JAW_REACH, Jaw};
use crate::learned::TrackModel;
use crate::ncc::{MAX_RADIUS, Scratch, TSIDE, Template, best, peak_offset, refine, search, search_rect};
use crate::pose::{Pose, depth_at, fcp_depths};
use crate::scale::{Octaves, halvings};
use crate::warp::Affine;
use crate::wide::WideTemplate;
use fap::schema::{FcpSet, NUM_FCP, fcp, iod};

/// One template's best match: canonical place, ZNCC score, cost (score less
/// the priors' penalties), and the lower lip's wide-look score (NaN when not taken).
type Match = ([f32; 2], f32, f32, f32);

/// Tracker mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Method {
    /// The seed paper's integer cross-correlation against the previous frame.
    Paper,
    /// Frame-1 templates, head transform, priors, sub-pixel ZNCC.
    #[default]
    Default,
}

/// Per-point confidence, 0 (lost) ..= 1.
pub type Confidence = [f32; NUM_FCP];

/// 1-based ids the tracker follows frame to frame (the schema's `tracked`).
pub const TRACKED: [usize; 13] = [1, 2, 3, 6, 7, 10, 11, 22, 23, 24, 25, 28, 29];

/// Tunable constants of the default tracker; the defaults are what the
/// evaluation chose. Public so experiments need no rebuild of callers.
#[derive(Debug, Clone, Copy, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Params {
    /// Run the learned correction ([`crate::learned`]) on every frame, after
    /// the templates: it moves the points a frame-1 template cannot follow
    /// (a broad smile's corners and lips).
    pub learned: bool,
    /// Search radius for expression points (canonical px).
    pub radius: usize,
    /// Search radius for head anchors at ¼ resolution (canonical px there).
    pub head_radius: usize,
    /// Search radius for head anchors at full resolution, after the coarse pass.
    pub fine_radius: usize,
    /// Number of head anchors picked from frame 1 (textured points plus
    /// the six rigid FCPs). 40: both halves of the tuning split chose it
    /// over 24/32/48/64 once the pose was 3-D (A 2.868 → 2.847, B 2.566 →
    /// 2.508); the pose's pitch is better held with more of them.
    pub anchors: usize,
    /// Weight of the displacement prior (score units per σ²).
    pub prior: f32,
    /// Below this ZNCC the match is discarded for the head-predicted
    /// position (and the key templates are tried). 0.6, was 0.5.
    ///
    /// One of five constants chosen together by the split with the changed
    /// copies (`bench/tuning_split.py --inits --copies`, 2026-12-21; with
    /// `drop` 0.25, `corner_couple` 0.4, `head_cut` 5.5, `lip_gap` 0.7):
    /// half A chose them (6.688 → 6.387), and held-out B improved (6.328 →
    /// 5.984); B's own choice did less on held-out A (6.683 → 6.561).
    pub fallback: f32,
    /// Re-search around the neutral position beyond this many σ from it.
    pub reacquire: f32,
    /// Scales every point's anatomical spread.
    pub spread: f32,
    /// Tukey cutoff of the head fit, in px: 5.5, chosen in
    /// [`Params::fallback`]'s run. It was 4.5, chosen with
    /// [`Params::flat_mouth`] (together on half A of the split, 2.847 →
    /// 2.798, and better on held-out B, 2.508 → 2.447): the 3-D pose
    /// keeps more anchors.
    pub head_cut: f32,
    /// Spread of the nose tip around its head-predicted position (fraction
    /// of IOD). The tip is rigid, and its patch — smooth skin under soft
    /// light — has little texture: its own match slides sideways while the
    /// 3-D pose, fitted to 40 anchors, knows where it is (lp_d9 frames
    /// 85–123: 8 % IOD off at 0.1). Split from both starts
    /// (`bench/tuning_split.py --inits`, grids 0.03–0.14 then 0.01–0.03):
    /// both halves chose the tightest, 0.01 (A 7.028 → 7.002, B 6.413 →
    /// 6.355); held out, B 6.417 → 6.357 and A 7.032 → 7.010. It was 0.1.
    pub nose_spread: f32,
    /// Lower lip kept this share of the two lips' thickness below the upper
    /// lip. 0.7 since [`Params::fallback`]'s run (was 0.6).
    pub lip_gap: f32,
    /// A match this far below the point's running mean score is held back.
    /// 0.25 since [`Params::fallback`]'s run (was 0.2).
    pub drop: f32,
    /// Prior weight of the mouth corners, × `prior`.
    pub corner_prior: f32,
    /// Prior weight of the upper lip, × `prior`.
    pub upper_prior: f32,
    /// Run the coarse head search when fewer anchors than this share agree
    /// with the fine-only fit.
    pub coarse_below: f32,
    /// Gauss–Newton steps refining each head anchor.
    pub anchor_steps: usize,
    /// Refine anchors with the Lanczos kernel (else bilinear).
    pub anchor_fine: bool,
    /// Gauss–Newton steps refining each tracked point.
    pub point_steps: usize,
    /// Horizontal spread of the mouth corners moving outward (fraction of
    /// IOD): smiles pull them far out, and a stretched lip line's end is a
    /// poorly conditioned match, so a tight prior holds a smiling corner
    /// inside it (degraded_noise_drift_occluder frames 16–52: ~7 px in).
    /// Split (`bench/tuning_split.py --grid '{"corner_spread_x": [0.15, 0.2,
    /// 0.25, 0.35]}'`): A chose 0.25 (2.745 → 2.728, 0.2 a tie at 2.729;
    /// held-out B 2.366 → 2.365), B was flat and chose 0.35 (2.366 → 2.365;
    /// held-out A 2.745 → 2.752). 0.2, up from 0.15: tracked from the
    /// held-out automatic init (`salam init-eval`'s points) rather than
    /// `fcp_init.json`, st_aoc's misplaced corners run out further the looser
    /// the prior (4.14 % at 0.15, 4.33 at 0.2, 4.52 at 0.25).
    pub corner_spread_x: f32,
    /// Vertical search reach of the lower lip, × `radius`.
    pub lower_reach: f32,
    /// Vertical search reach of the upper lip, × `radius`.
    pub upper_reach: f32,
    /// Horizontal search reach of the mouth corners, × `radius`.
    pub corner_reach: f32,
    /// On fallback, go to the neutral position (true) or keep the previous
    /// head-relative position (false).
    pub fallback_neutral: bool,
    /// Mouth corners follow this share of the two lips' summed vertical
    /// displacement (a wide opening drags them down faster than their search
    /// reaches). 0.4 since [`Params::fallback`]'s run (was 0.3).
    pub corner_couple: f32,
    /// Horizontal search reach of the outer brows, × `radius`: a head turn
    /// foreshortens the far brow beyond what the similarity head carries.
    pub brow_reach_x: f32,
    /// Horizontal spread of the outer brows (fraction of IOD). Brows move
    /// up and down on the face; sideways, an outer brow goes where the 3-D
    /// pose carries it, while its match slides along the thin tail (st_aoc's
    /// right outer brow from `fcp_init.json`: 3–6 % IOD sideways at 0.12 in
    /// frames 20–79). Where the pose itself is off, the tight spread holds
    /// the brow off with it (st_aoc frames 40–59: 7–8 % IOD at 0.03, five
    /// more failed frames). Split from both starts (`bench/tuning_split.py --inits`,
    /// grids 0.04–0.12 then 0.01–0.04): A chose 0.03 (7.002 → 6.829), B
    /// 0.01 (6.355 → 6.317); held out, B 6.357 → 6.337 with A's 0.03 and A
    /// 7.010 → 6.885 with B's 0.01. 0.03 has the lower sum over both halves
    /// (13.165 against 13.200). It was 0.12.
    pub brow_spread_x: f32,
    /// Lower lids drop at most this far below neutral (fraction of IOD): a
    /// closed lid's lash line looks like the lower lid's edge a little lower.
    pub lid_down: f32,
    /// The mouth closes by at most this much per frame (fraction of IOD):
    /// a wide-open mouth's upper teeth look like a closed lower lip, and a
    /// one-frame jump there is a capture, not a closing.
    pub close_step: f32,
    /// Horizontal spread of a mouth corner moving inward (fraction of IOD):
    /// an opening narrows the mouth a little, and the corner's template
    /// slides along the dark lip line further than the corner moves
    /// (lp_d18 frames 201–210: 29 px inward at a match of 0.8). Chosen by
    /// the split from both starts (`bench/tuning_split.py --inits`, grid
    /// 0.04–0.085): A chose 0.06, B 0.05 (6.411 against 6.413 at 0.06, a
    /// tie); held out, B 6.510 → 6.417 and A 7.135 → 7.032. 0.06 has the
    /// lower sum over both halves (13.441 against 13.443). It was 0.1.
    pub corner_spread_in: f32,
    /// The lower lip takes the lowest local peak whose cost is within this
    /// of the best (0 = plain best).
    pub lower_tol: f32,
    /// When the mouth is open, the lower lip's search also reaches this
    /// share of its radius further up, toward the upper lip.
    pub close_reach: f32,
    /// Smoothing factor (1 = off) of the reported horizontal position of
    /// the points that sit on a horizontal edge ([`EDGE_POINTS`]: lip
    /// middles, lids, brows). Along an edge a template match is poorly
    /// conditioned (the aperture problem), so their x jitters frame to
    /// frame far more than the reference's (measured: lids 1.5–1.8 % IOD
    /// per frame vs 0.9 on lp_d10), while their real sideways motion
    /// relative to the head is slow. The search itself still starts from
    /// the raw match.
    pub edge_x_smooth: f32,
    /// Share of the way the reported lower lip's x is pulled to the upper
    /// lip's x plus their frame-1 offset (the search still starts from the
    /// lower lip's own match). The lower lip's lowest point lies on a
    /// horizontal edge whose x its own match barely fixes — on st_aoc it
    /// slid 2–4 % IOD sideways for the whole clip — while the upper lip's
    /// cupid's bow fixes its x, and the jaw rarely moves sideways. Split
    /// from both starts (`bench/tuning_split.py --inits`, grid 0–1 by
    /// 0.25): A chose 0.75 (6.829 → 6.718), B 0.5 (6.336 → 6.297); held
    /// out, B 6.337 → 6.303 and A 6.835 → 6.720. 0.5, the smaller choice.
    /// Applied to the state instead, the shift fed back into the next
    /// search and lp_d10's lower lip jumped onto the teeth (mouth 2.22 →
    /// 2.37 at 0.5, 2.66 at 0.75).
    pub lower_x_follow: f32,
    /// Scale of the generic face depth the head pose uses
    /// ([`crate::pose::fcp_depth`]): 1 = anthropometric means, 0 = a flat
    /// face (the planar similarity). 1.5 chosen
    /// by both halves of the tuning split together with [`Params::lid_up`]
    /// (`bench/tuning_split.py --joint`; alone, half B preferred the flat
    /// face because its lower lids then jumped onto the iris under sideways
    /// gaze): turning heads gain most (lp_d3 3.75 → 3.25 % NME, its nose
    /// 4.19 → 2.45; st_aoc 3.45 → 2.71). More than the anthropometric 1 —
    /// perspective at phone distance exaggerates the depth effect.
    pub depth: f32,
    /// Faces larger than this inter-ocular distance (px) are tracked in
    /// frames halved (2×2 box) until they are not ([`crate::scale`]); 0 =
    /// never. 200: on the tuning split with every clip's re-encoded,
    /// mirrored, 0.7× and 1.4× copies and automatic starts
    /// (`bench/tuning_split.py --inits /tmp/inits --copies /tmp/pertall
    /// --grid '{"face_iod": [0, 170, 200, 240]}'`, 2026-12-21 session 7)
    /// half A chose 200 (6.413 → 6.243) and half B 170 (5.916 → 5.761);
    /// held out, A's 200 gives B 5.790 and B's 170 gives A 6.286, both
    /// better than off; 200 has the lower sum over both halves (12.033 vs
    /// 12.047) and leaves lp_d3 (185 px) at full size. An exact scale to
    /// one face size (an area resampler, 140 px, session 6) also won on
    /// both halves but shrank faces that track well (lp_d3's failed frames
    /// 6.7 → 19.4 %) and cost more than the tracker itself.
    pub face_iod: f32,
    /// Up to this many key templates per point learned while tracking
    /// (0 = frame 1's only). A shut eye, a pressed or rounded mouth changes
    /// a point's look within a few frames until the frame-1 template no
    /// longer matches (lp_d18's mouth corner: ZNCC 0.93 → 0.42 over three
    /// frames, then 0.2–0.4 for a second while the tracker holds it at
    /// neutral). The looks in between, which frame 1's template still
    /// finds, are kept; when it finds nothing (below [`Params::fallback`])
    /// the kept looks are searched instead of giving up. Drift-corrected as
    /// in Matthews, Ishikawa & Baker (PAMI 2004): a key template is only
    /// taken where frame 1's template put the point, never where another
    /// key template did, so no chain of updates can walk off the feature,
    /// and frame 1's template is used whenever it matches.
    pub bank: usize,
    /// A point whose frame-1 template match scores below this (but above
    /// [`Params::fallback`]) has its look kept as a key template.
    pub bank_capture: f32,
    /// A look is kept as a key template only where frame 1's template
    /// found the point with at least this score (and below
    /// [`Params::bank_capture`]). A weak match is often a wrong one, and a
    /// look kept there is the wrong place's look: later, when frame 1's
    /// template fails, it finds that place again with a high score and
    /// holds the point on it (lp_d18 frames 195–200: the pressed mouth's
    /// corner accepted at ZNCC 0.53–0.56 on the cheek's crease 14 px above
    /// the lip line and kept there; from frame 201 that key template won at
    /// 0.96 on the crease). Split (`bench/tuning_split.py --grid
    /// '{"bank_floor": [0, 0.7, 0.75, 0.8, 0.85]}'`): both halves chose
    /// 0.8 (A 2.713 → 2.693, B 2.365 → 2.353); 0.7 and 0.75 gain little
    /// (A 2.707 / 2.709) or lose (B 2.377 / 2.372), 0.85 keeps too few
    /// looks (lp_d14's eyes 2.28 → 2.42 %, failed frames 2.3 → 6.7 %).
    pub bank_floor: f32,
    /// With [`Params::depth`], carry the mouth (and the jaw that follows
    /// it) by the planar similarity of the same anchors, blended with the
    /// 3-D pose ([`Params::flat_share`]), instead of the pose alone: the
    /// anchors all sit between the brows and the nose, and the pose's
    /// small pitch errors grow with depth and distance below them. On
    /// with `head_cut` 4.5 (5.5 now): without it the looser pose fit's pitch
    /// takes st_aoc's lower lip 11.7 % IOD off (half B alone chose 4.5
    /// without it, 2.426, which fails on held-out A: 3.057).
    pub flat_mouth: bool,
    /// The planar head's share in the mouth's map ([`Params::flat_mouth`]):
    /// the lower points go where this blend of the planar map and the 3-D
    /// pose's puts them (1 = planar only). Neither model is right below
    /// the anchors — the pose's pitch errs, the plane ignores the mouth's
    /// depth — and their errors differ, so a blend of the two is steadier
    /// than either. Split from both starts (`bench/tuning_split.py --inits`,
    /// grid 0.5, 0.75, 1): A chose 0.75 (6.724 → 6.678), B 0.5 (6.297 →
    /// 6.030, 0.75: 6.282); held out, A's 0.75 on B 6.297 → 6.282, B's 0.5
    /// on A 6.724 → 6.761. 0.75 is better than 1 on both halves, 0.5 is
    /// not; on the re-encoded and mirrored copies (`bench/perturb.py`) real
    /// mean 2.165 → 2.124 and 2.268 → 2.145. It was 1.
    pub flat_share: f32,
    /// Spread (fraction of IOD; 0 = off) of the lower lip above where it
    /// sits when the mouth is closed — the upper lip's place now plus both
    /// lips' frame-1 thickness — penalised like the displacement prior. A
    /// lower lip above that is the lower teeth's edge or the lip's inner
    /// edge (lp_d10 frames 144–201: 16 px above, locked there for 50
    /// frames); frame 1's place is not the closed place when the clip
    /// starts with the mouth open (st_aoc).
    pub lower_up: f32,
    /// Most a lower lid rises above its neutral place (fraction of IOD;
    /// 0 = unbounded). Lower lids rise only a little (a squint, a smile's
    /// cheeks); a lower lid found higher is on the iris's or the upper
    /// lid's edge — its frame-1 look holds the iris's lower rim, which a
    /// sideways gaze moves away (lp_d10 frames 229–235, 283–295).
    pub lid_up: f32,
    /// An upper lid is searched only above where its lower lid was last
    /// frame: a wide-open or turned eye's upper lid, whose frame-1 look is
    /// gone, otherwise matches the lower lid's edge (lp_d3 frames 229–247:
    /// 18 % IOD low). Split: A chose it (2.882 → 2.868), B a tie (2.566).
    pub lid_order: bool,
    /// Extra prior weight, × the frame-1 patch's edge coherence, on a
    /// point's displacement *along* the edge it sits on (0 = off). Along an
    /// edge the match is poorly conditioned (the aperture problem): a thin
    /// brow's tail or a lip line lets the template slide along it with a
    /// high score, while the image says little about that component (lp_d3's
    /// far outer brow slid 13 px down its tail in ten frames). Not on the
    /// lips or inner brows, whose along-edge motion is the expression (a
    /// smile, a frown); the outer brows, lids and nose tip have it. Split (`bench/tuning_split.py --grid '{"edge_prior":
    /// [3, 6]}'`): A chose 3 (2.798 → 2.746; held-out B 2.447 → 2.42), B
    /// chose 6 (2.447 → 2.394; held-out A 2.798 → 2.754); 6 is the better
    /// of the two over all clips.
    pub edge_prior: f32,
    /// A lower lip whose match is doubtful (below [`Params::fallback`], or
    /// [`Params::drop`] below how well it usually matches) is also searched
    /// where it sits with the mouth shut: under the upper lip now, one
    /// frame-1 lip thickness down. A mouth that snaps shut moves the lip
    /// further in one frame than its search reaches (lp_d9 frames 12→13:
    /// 27 px), and below the open place lie only look-alikes — the
    /// mentolabial fold took lp_d9's lip and held it for six frames. Shut is
    /// where a lost lower lip most often is. No new constant; both halves of
    /// the tuning split chose it (`bench/tuning_split.py --grid
    /// '{"lower_recover": [false, true]}'`: A 2.752 → 2.745, B 2.394 →
    /// 2.366). Searched every frame instead of only when doubtful, the shut
    /// place's look-alikes (the teeth's edge) take open lips: lp_d13 failed
    /// frames 7.4 → 24.4 % (won on cost), lp_d10 2.18 → 2.30 % (won on score).
    pub lower_recover: bool,
    /// A mouth corner that no template finds while the mouth is open (the
    /// lips apart by more than their own thickness) goes to the end of the
    /// open mouth's dark interior on its side, at the row where that
    /// interior is widest — where the lips meet — instead of back to
    /// neutral. A rounded or wide-open mouth's corner looks like nothing
    /// frame 1 or the kept looks know (lp_d18 frames 67–92: ZNCC 0.2–0.5),
    /// and it is neither at neutral nor beside it: it is on the cavity's
    /// side (prototyped on those frames: 3–5 % IOD against neutral's
    /// 10–13). Teeth between the lips (no dark centre) leave the corner at
    /// neutral as before. Only the upper half of the opening is searched:
    /// over all of it, a wide-open mouth's dark crescent above the lower
    /// lip (frames 121–153, teeth and tongue above it) took the corners
    /// down to it (lp_d18 mouth 4.21 → 5.38 %). Split (`--grid
    /// '{"cavity_corners": [false, true]}'`): A 2.729 → 2.713, B unchanged
    /// (no corner is lost in an open mouth there).
    pub cavity_corners: bool,
    /// A lip middle (1, 2) that no template finds holds its last place
    /// instead of going to neutral like the other points: the lower lip's
    /// neutral is frame 1's mouth, usually shut, and a wide-open lower lip
    /// sent there is out of its search's reach for as long as the mouth
    /// stays open (lp_d18 at 0.7× size, `bench/perturb.py --scale 0.7`:
    /// frame 68's stretched lip matched at 0.57, the lip went 47 → 8 % IOD
    /// from neutral and stayed shut to frame ~95; that copy 2.43 → 1.88 %).
    /// At full size no clip's score moves in the second decimal (two
    /// clips' tracks move, by ≤ 1.4 px). Both halves of the split
    /// chose it with the re-encoded, mirrored and 0.7× copies in their
    /// objectives (`bench/tuning_split.py --inits /tmp/inits --copies
    /// /tmp/pert70 --grid '{"lip_hold": [false, true]}'`, run under the
    /// name `lower_hold`: A 6.418 → 6.386, B 5.998 → 5.990).
    pub lip_hold: bool,
    /// Width (fraction of IOD; height 0.4 of it; 0 = off) of the lower
    /// lip's wide look ([`crate::wide`]): frame 1's lip, its arc and the
    /// skin under it, which decides between the 11×11 template's near-best
    /// peaks when it matches one of them at [`Params::fallback`] or more
    /// (else the lowest peak is taken, as before), and between the lip's
    /// searches (around its last place, the jaw's, the shut and the
    /// neutral one) whose costs are within [`Params::lower_tol`]. Below a
    /// pressed lower lip the mentolabial fold matches the small template
    /// within 0.04 of the lip (lp_d18 frames 38–40, 183–200) and the lowest
    /// peak took it. Not cut when frame 1's mouth is open (inner lips apart
    /// by more than half both lips' thickness): the look is a shut lip's,
    /// and a start inside an open mouth (st_aoc's automatic one, lower lip
    /// 11 % IOD up on the inner edge) would be held there. Offline
    /// (`bench/wide_lip.py`) 0.3 × 0.12 found the lip best on half A; the
    /// split (`bench/tuning_split.py --inits /tmp/inits --copies
    /// /tmp/pertall --grid '{"lower_wide": [0, 0.22, 0.3], "jaw_floor":
    /// [0, 0.7, 0.8], "jaw_ratio": [2, 3, 4]}'`): A chose 0.22 (6.443 →
    /// 6.407; off 6.452), B 0.3 (0.22: 5.956, 0.3: 5.949, off 6.030);
    /// 0.22 has the lower sum. With [`Params::chin_gap`] in the grid
    /// (see there) both halves chose 0.22 over off (A 6.452 → 6.429, B
    /// 5.937 → 5.858).
    pub lower_wide: f32,
    /// The chin's look ([`crate::jaw`]) must match at least this for its
    /// step to move the lower lip's search (0 = no chin): a jaw that
    /// drops further in one frame than the lip's search reaches left the
    /// lip on the tongue for 24 frames (lp_d10 frames 95–118 with
    /// [`Params::lower_wide`] on). Same split: B chose 0.7 (off 6.156 →
    /// 5.949; 0.8: 5.957), A ties 0 and 0.7 (6.407 both; 0.8 6.497). In
    /// the final split (see [`Params::chin_gap`]) the halves disagree: B
    /// chose 0.7 (off 6.184 → 5.858), A off (0.7 6.429 → 6.407); with the
    /// final code (the chin's quarter-grid first pass, the second search
    /// only where the span leaves the usual window) A 6.413, B 5.916: on
    /// has the lower sum over both (12.329 against 12.591), so it is on. Under
    /// 0.7 the chin of a turned head (lp_d3) or a wide-open mouth
    /// (lp_d18) is followed onto the neck: 0.6 put lp_d18's mouth at 3.82 %.
    pub jaw_floor: f32,
    /// The lower lip is searched from once to this many times the chin's
    /// step further: the lip moves more than the chin (dlib's references:
    /// the chin's step is 0.27–0.67 of the lip's where the lip moves by
    /// more than 0.05 IOD, `bench/wide_lip.py`). Same split: B chose 4
    /// (3: 5.949 → 5.835; 2: 5.972), A flat (6.407 at 2, 3 and 4); in the
    /// final one B again (3: 5.961 → 5.858).
    pub jaw_ratio: f32,
    /// The lower lip stays above the chin found this frame by this share of
    /// frame 1's lip-to-chin distance (0 = no bound; frames where the chin
    /// is not found are not bounded). With the jaw's far window the wide
    /// look took a pouting lip onto the chin's bottom edge, whose arc it
    /// resembles (lp_d9 from its automatic start, frames 218–299: 3.06 →
    /// 4.00 %). Split (`--grid '{"chin_gap": [0, 0.5], "lower_wide": [0,
    /// 0.22], "jaw_floor": [0, 0.7], "jaw_ratio": [3, 4]}'`, with
    /// `--inits` and `--copies`): both halves chose 0.5 (A 6.430 → 6.429,
    /// B 6.174 → 5.858).
    pub chin_gap: f32,
}

/// The map `(1 − w)·a + w·b`: each point goes to that blend of where the
/// two maps put it ([`Params::flat_share`]).
fn mix(a: &Affine, b: &Affine, w: f32) -> Affine {
    // Exactly `b` at 1: the planar map alone, bit for bit as before the blend.
    if w >= 1.0 {
        return *b;
    }
    let l = |x: f32, y: f32| x + w * (y - x);
    Affine {
        a: l(a.a, b.a),
        b: l(a.b, b.b),
        c: l(a.c, b.c),
        d: l(a.d, b.d),
        tx: l(a.tx, b.tx),
        ty: l(a.ty, b.ty),
    }
}

/// The mouth and the jaw that follows it ([`Params::flat_mouth`]).
fn is_lower(id: usize) -> bool {
    matches!(id, 1..=5 | 12..=20 | 23)
}

/// Tracked points on a horizontal edge, whose x [`Params::edge_x_smooth`] steadies.
pub const EDGE_POINTS: [usize; 10] = [1, 2, 6, 7, 10, 11, 24, 25, 28, 29];

impl Default for Params {
    fn default() -> Self {
        Params {
            learned: true,
            radius: 6,
            head_radius: 6,
            fine_radius: 3,
            anchors: 40,
            prior: 0.03,
            fallback: 0.6,
            reacquire: 1.0,
            spread: 1.0,
            head_cut: 5.5,
            fallback_neutral: true,
            lower_reach: 2.5,
            corner_spread_x: 0.2,
            anchor_steps: 1,
            anchor_fine: true,
            point_steps: 2,
            coarse_below: 0.6,
            corner_prior: 3.0,
            upper_prior: 3.0,
            drop: 0.25,
            lip_gap: 0.7,
            nose_spread: 0.01,
            upper_reach: 1.5,
            corner_reach: 1.0,
            corner_couple: 0.4,
            brow_reach_x: 2.0,
            brow_spread_x: 0.03,
            lid_down: 0.04,
            close_step: 0.35,
            corner_spread_in: 0.06,
            lower_tol: 0.08,
            close_reach: 1.0,
            edge_x_smooth: 0.3,
            lower_x_follow: 0.5,
            depth: 1.5,
            face_iod: 200.0,
            bank: 4,
            bank_capture: 0.9,
            bank_floor: 0.8,
            flat_mouth: true,
            flat_share: 0.75,
            lower_up: 0.08,
            lid_up: 0.04,
            lid_order: true,
            edge_prior: 6.0,
            lower_recover: true,
            cavity_corners: true,
            lip_hold: true,
            lower_wide: 0.22,
            jaw_floor: 0.7,
            jaw_ratio: 4.0,
            chin_gap: 0.5,
        }
    }
}

/// Anatomical spread (σx, σy) of each tracked point around its neutral
/// position, as a fraction of the inter-ocular distance: lips open far down,
/// lids little sideways, the nose tip is rigid.
fn spread(p: &Params, id: usize) -> [f32; 2] {
    match id {
        22 => [p.nose_spread, p.nose_spread],
        1 => [0.08, 0.12],
        2 => [0.10, 0.35],
        3 | 23 => [p.corner_spread_x, 0.10],
        6 | 24 => [0.03, 0.08],
        7 | 25 => [0.03, 0.05],
        10 | 28 => [0.06, 0.10],
        11 | 29 => [p.brow_spread_x, 0.10],
        _ => [0.1, 0.1],
    }
}

/// Search reach per axis relative to the base radius: the lower lip drops
/// fast with the jaw, mouth corners spread sideways.
fn reach(p: &Params, id: usize) -> [f32; 2] {
    match id {
        2 => [1.0, p.lower_reach],
        1 => [1.0, p.upper_reach],
        3 | 23 => [p.corner_reach, 1.0],
        11 | 29 => [p.brow_reach_x, 1.0],
        _ => [1.0, 1.0],
    }
}

/// The shipped learned correction when `p` asks for it.
fn learned(p: &Params) -> Option<std::sync::Arc<TrackModel>> {
    p.learned.then(TrackModel::builtin)
}

/// A frame-by-frame FCP tracker (for live sending, or via [`crate::track_sequence`]).
pub struct Tracker {
    inner: Inner,
    scratch: Scratch,
    /// The learned correction run after the templates (none: templates alone).
    learned: Option<std::sync::Arc<TrackModel>>,
    /// Set when the face is tracked in halved frames ([`Params::face_iod`]).
    scaled: Option<Octaves>,
}

/// Where the tracker will read in the next frame: the points' box with a
/// margin of one inter-ocular distance (the coarse head search reaches
/// ±24 px plus a 44 px template at ¼ resolution: 0.5 IOD at 130 px; the
/// rest is head motion), clamped to the frame.
fn face_roi(p: &FcpSet, f: &Frame) -> [usize; 4] {
    let m = iod(p).max(10.0);
    let (mut lo, mut hi) = ([f32::MAX; 2], [f32::MIN; 2]);
    for q in p {
        for i in 0..2 {
            lo[i] = lo[i].min(q[i]);
            hi[i] = hi[i].max(q[i]);
        }
    }
    let c = |v: f32, n: usize| (v.max(0.0) as usize).min(n);
    [c(lo[0] - m, f.width), c(hi[0] + m + 1.0, f.width), c(lo[1] - m, f.height), c(hi[1] + m + 1.0, f.height)]
}

enum Inner {
    Paper(Box<PaperState>),
    Default(Box<DefaultState>),
}

struct PaperState {
    init: FcpSet,
    pos: [[f32; 2]; NUM_FCP],
    templates: Vec<Template>,
}

struct Anchor {
    at: [f32; 2],
    /// Depth of the generic face here (px), for the head pose.
    z: f32,
    t: Template,
    /// Template at the coarse pyramid level (4× wider context) and its position there.
    coarse: Template,
    at_coarse: [f32; 2],
}

/// How many windows are named to the CPU before the first search
/// ([`DefaultState::ahead`]); then one more per anchor, one for the chin,
/// two per point. A speed knob only (the tracks do not depend on it),
/// timed on lp_d13 alone: 2, 4 and 8 alike (`speed` example, interleaved
/// runs, medians 554–560 µs); no hints and no warm-up pass ~18 % slower.
const AHEAD: usize = 4;

/// Pyramid level of the coarse head search: ¼ resolution, so a ±6 px search
/// there reaches ±24 px of head motion per frame.
const COARSE: u32 = 2;

struct DefaultState {
    p: Params,
    init: FcpSet,
    head: Pose,
    /// Depth (px) of each FCP of the generic face scaled to this one.
    depth: [f32; NUM_FCP],
    /// The head pose near each tracked point (its depth applied), this frame.
    local: Vec<Affine>,
    anchors: Vec<Anchor>,
    templates: Vec<Template>,
    /// The lower lip's wide look ([`Params::lower_wide`]).
    wide: Option<WideTemplate>,
    /// This frame's windows in the order they are read ([`DefaultState::plan_reads`]).
    reads: Vec<([f32; 2], [f32; 2])>,
    /// The first of `reads` not yet named to the CPU.
    read_at: usize,
    /// The chin's outline ([`Params::jaw_floor`]).
    jaw: Option<Jaw>,
    /// Key templates learned per tracked point ([`Params::bank`]), with the
    /// frame each last won, for least-recently-used replacement.
    bank: Vec<Vec<(Template, u64)>>,
    /// Frames tracked so far.
    frame_no: u64,
    /// Canonical (frame-1) positions of the tracked points, in TRACKED order.
    u: Vec<[f32; 2]>,
    /// The reported canonical x of each tracked point ([`Params::edge_x_smooth`]).
    out_x: Vec<f32>,
    sigma: Vec<[f32; 2]>,
    /// Per tracked point: the frame-1 edge tangent (unit) and the weight of
    /// the along-edge prior per canonical px² ([`Params::edge_prior`]).
    edge: Vec<([f32; 2], f32)>,
    /// Running mean of each point's accepted match score.
    score_avg: Vec<f32>,
    /// Both lips' frame-1 thickness (canonical px): the closed mouth's
    /// distance from the upper lip's top to the lower lip's bottom.
    lips: f32,
    /// Least canonical distance of the lower lip below the upper lip.
    lip_gap: f32,
    /// Most canonical distance of a lower lid below its neutral position.
    lid_down: f32,
    /// Most canonical distance of a lower lid above its neutral position ([`Params::lid_up`]).
    lid_up: f32,
    /// Canonical horizontal spread of a mouth corner moving inward.
    corner_in: f32,
    /// Canonical px per frame the mouth may close.
    close_step: f32,
    src: Vec<[f32; 2]>,
    src_z: Vec<f32>,
    dst: Vec<[f32; 2]>,
    w0: Vec<f32>,
    w: Vec<f32>,
    /// The planar head of this frame's fine fit ([`Params::flat_mouth`]).
    flat: Option<Affine>,
    quarter: Frame,
}

impl Tracker {
    /// Starts a tracker on `first` with the initial points `init` (validated
    /// by the caller, e.g. [`crate::init::load_init`]).
    pub fn new(method: Method, first: &Frame, init: &FcpSet) -> Tracker {
        Tracker::with_params(method, first, init, Params::default())
    }

    /// As [`Tracker::new`] with explicit tuning.
    pub fn with_params(method: Method, first: &Frame, init: &FcpSet, p: Params) -> Tracker {
        let d = iod(init);
        let k = halvings(d, p.face_iod);
        if method == Method::Default && k > 0 {
            let mut o = Octaves::new(first, k);
            let init = init.map(|q| o.to_small(q));
            let inner = Inner::Default(Box::new(DefaultState::new(o.small(), &init, p)));
            o.set_roi(face_roi(&init, o.small()));
            return Tracker { inner, scratch: Scratch::default(), learned: learned(&p), scaled: Some(o) };
        }
        let inner = match method {
            Method::Paper => {
                let pos = init.map(|q| [q[0].round(), q[1].round()]);
                let templates = TRACKED
                    .iter()
                    .map(|&id| Template::cut(first, &Affine::IDENTITY, pos[fcp(id)], false))
                    .collect();
                Inner::Paper(Box::new(PaperState { init: *init, pos, templates }))
            }
            Method::Default => Inner::Default(Box::new(DefaultState::new(first, init, p))),
        };
        let learned = if method == Method::Default { learned(&p) } else { None };
        Tracker { inner, scratch: Scratch::default(), learned, scaled: None }
    }

    /// Replaces the learned correction (training evaluates a model that is
    /// not the shipped one; `None` runs the templates alone).
    pub fn set_learned(&mut self, m: Option<std::sync::Arc<TrackModel>>) {
        self.learned = m;
    }

    /// Tracks one new frame; returns all 29 points and their confidence.
    pub fn track(&mut self, frame: &Frame) -> (FcpSet, Confidence) {
        let (p, c) = match &mut self.scaled {
            None => self.inner.track(frame, &mut self.scratch),
            Some(o) => {
                let (p, c) = self.inner.track(o.shrink(frame), &mut self.scratch);
                let roi = face_roi(&p, o.small());
                o.set_roi(roi);
                (p.map(|q| o.to_full(q)), c)
            }
        };
        let Some(m) = &self.learned else { return (p, c) };
        (m.correct(frame, &p), c)
    }
}

impl Inner {
    fn track(&mut self, frame: &Frame, sc: &mut Scratch) -> (FcpSet, Confidence) {
        match self {
            Inner::Paper(s) => s.track(frame, sc),
            Inner::Default(s) => s.track(frame, sc),
        }
    }
}

impl PaperState {
    fn track(&mut self, frame: &Frame, sc: &mut Scratch) -> (FcpSet, Confidence) {
        let mut conf = [1.0f32; NUM_FCP];
        for (k, &id) in TRACKED.iter().enumerate() {
            let i = fcp(id);
            let n = search(frame, &Affine::IDENTITY, self.pos[i], 5, &self.templates[k], sc);
            let (dx, dy, s) = best(&sc.scores, n);
            self.pos[i] = [self.pos[i][0] + dx as f32, self.pos[i][1] + dy as f32];
            conf[i] = s.clamp(0.0, 1.0);
            // The paper's template is always the previous frame's window.
            self.templates[k] = Template::cut(frame, &Affine::IDENTITY, self.pos[i], false);
        }
        let mut out = self.init;
        let dy2 = self.pos[fcp(2)][1] - self.init[fcp(2)][1];
        for (i, o) in out.iter_mut().enumerate() {
            let id = i + 1;
            if TRACKED.contains(&id) {
                *o = self.pos[i];
            } else if (12..=20).contains(&id) {
                o[1] += dy2;
            }
        }
        (out, conf)
    }
}

/// The edge a point sits on in `f`: the unit tangent (the structure
/// tensor's weak direction over the template window) and the coherence
/// `((λ1 − λ2) / (λ1 + λ2))²`, 0 for a blob or flat skin, 1 for a straight edge.
fn edge_tangent(f: &Frame, at: [f32; 2]) -> ([f32; 2], f32) {
    let [a, b, c] = structure_tensor(f, at[0].round() as isize, at[1].round() as isize);
    let tr = a + c;
    if tr <= 1e-6 {
        return ([1.0, 0.0], 0.0);
    }
    let d = ((a - c) * (a - c) + 4.0 * b * b).sqrt();
    // Dominant gradient at angle θ; the tangent is perpendicular to it.
    let theta = 0.5 * (2.0 * b).atan2(a - c);
    ([-theta.sin(), theta.cos()], (d / tr).powi(2))
}

/// Sums of gx², gx·gy, gy² (central differences) over the template window
/// around `(x, y)`: how strongly and in which directions the patch varies.
fn structure_tensor(f: &Frame, x: isize, y: isize) -> [f32; 3] {
    let (mut gxx, mut gxy, mut gyy) = (0f32, 0f32, 0f32);
    let h = (TSIDE / 2) as isize;
    for j in -h..=h {
        for i in -h..=h {
            let gx = f.at_clamped(x + i + 1, y + j) - f.at_clamped(x + i - 1, y + j);
            let gy = f.at_clamped(x + i, y + j + 1) - f.at_clamped(x + i, y + j - 1);
            gxx += gx * gx;
            gxy += gx * gy;
            gyy += gy * gy;
        }
    }
    [gxx, gxy, gyy]
}

/// Shi–Tomasi corner strength (smaller structure-tensor eigenvalue) over an
/// 11×11 window: anchors need texture in both directions.
fn corner_strength(f: &Frame, x: isize, y: isize) -> f32 {
    let [gxx, gxy, gyy] = structure_tensor(f, x, y);
    let tr = gxx + gyy;
    let det = gxx * gyy - gxy * gxy;
    0.5 * (tr - (tr * tr - 4.0 * det).max(0.0).sqrt())
}

/// Picks textured points on the rigid part of the face (nose, eye corners,
/// upper cheeks, glasses), away from lids, brows and mouth.
fn pick_anchors(f: &Frame, init: &FcpSet, n: usize) -> Vec<[f32; 2]> {
    let d = iod(init).max(10.0);
    let (l, r) = (init[fcp(9)], init[fcp(27)]);
    let c = [(l[0] + r[0]) / 2.0, (l[1] + r[1]) / 2.0];
    let ex = [(r[0] - l[0]) / d, (r[1] - l[1]) / d];
    let ey = [-ex[1], ex[0]];
    let local = |p: [f32; 2]| {
        let v = [p[0] - c[0], p[1] - c[1]];
        [(v[0] * ex[0] + v[1] * ex[1]) / d, (v[0] * ey[0] + v[1] * ey[1]) / d]
    };
    let nose = local(init[fcp(22)]);
    let avoid: Vec<[f32; 2]> =
        [6, 7, 24, 25, 10, 11, 28, 29].iter().map(|&id| local(init[fcp(id)])).collect();
    let step = ((d / 40.0).round() as usize).max(2);
    let margin = TSIDE as f32;
    let mut cands: Vec<(f32, [f32; 2])> = Vec::new();
    let (w, h) = (f.width as f32, f.height as f32);
    for y in (0..f.height).step_by(step) {
        for x in (0..f.width).step_by(step) {
            let p = [x as f32, y as f32];
            if p[0] < margin || p[1] < margin || p[0] > w - margin || p[1] > h - margin {
                continue;
            }
            let q = local(p);
            if q[0].abs() > 0.55 || q[1] < -0.12 || q[1] > nose[1] + 0.12 {
                continue;
            }
            if avoid.iter().any(|a| (a[0] - q[0]).abs() < 0.12 && (a[1] - q[1]).abs() < 0.1) {
                continue;
            }
            cands.push((corner_strength(f, x as isize, y as isize), p));
        }
    }
    cands.sort_by(|a, b| b.0.total_cmp(&a.0));
    let min_d = 0.1 * d;
    let mut out: Vec<[f32; 2]> = Vec::new();
    for (s, p) in cands {
        if out.len() >= n || s <= 1.0 {
            break;
        }
        if out.iter().all(|o| (o[0] - p[0]).powi(2) + (o[1] - p[1]).powi(2) > min_d * min_d) {
            out.push(p);
        }
    }
    // The rigid FCPs themselves vote too.
    for id in [8, 9, 21, 22, 26, 27] {
        out.push(init[fcp(id)]);
    }
    out
}

/// Both lips' frame-1 thickness (px): upper lip top to its inner edge plus
/// lower lip inner edge to its bottom.
fn both_lips(init: &FcpSet) -> f32 {
    (init[fcp(4)][1] - init[fcp(1)][1]).max(0.0) + (init[fcp(2)][1] - init[fcp(5)][1]).max(0.0)
}

impl DefaultState {
    fn new(first: &Frame, init: &FcpSet, p: Params) -> DefaultState {
        let d = iod(init).max(10.0);
        let mut half = Frame { width: 0, height: 0, data: Vec::new() };
        let mut quarter = half.clone();
        first.half_into(&mut half);
        half.half_into(&mut quarter);
        let to_coarse = Affine::to_level(COARSE);
        let depth = fcp_depths(init, p.depth);
        let anchors = pick_anchors(first, init, p.anchors)
            .into_iter()
            .map(|at| {
                let at_coarse = to_coarse.apply(at);
                Anchor {
                    at,
                    z: depth_at(init, &depth, at),
                    t: Template::cut_with(first, &Affine::IDENTITY, at, true, p.anchor_fine),
                    coarse: Template::cut(&quarter, &Affine::IDENTITY, at_coarse, true),
                    at_coarse,
                }
            })
            .filter(|a| a.t.textured)
            .collect::<Vec<_>>();
        let lips = both_lips(init);
        let templates =
            TRACKED.iter().map(|&id| Template::cut(first, &Affine::IDENTITY, init[fcp(id)], true)).collect();
        let sigma = TRACKED
            .iter()
            .map(|&id| {
                let s = spread(&p, id);
                [s[0] * d * p.spread, s[1] * d * p.spread]
            })
            .collect();
        let edge = TRACKED
            .iter()
            .zip(&sigma)
            .map(|(&id, sg): (&usize, &[f32; 2])| {
                // Not where the motion along the edge is the expression
                // itself: the lips (a smile widens the lip line) and the
                // inner brows (a frown draws them together along the brow).
                // Outer brows and lids move across their edges; the nose
                // tip, rigid, gets the prior too, scaled by its coherence.
                let (t, coh) = if matches!(id, 1 | 2 | 3 | 23 | 10 | 28) {
                    ([1.0, 0.0], 0.0)
                } else {
                    edge_tangent(first, init[fcp(id)])
                };
                let st2 = (t[0] * sg[0]).powi(2) + (t[1] * sg[1]).powi(2);
                (t, p.edge_prior * coh / st2.max(1e-6))
            })
            .collect();
        let k = anchors.len();
        DefaultState {
            p,
            init: *init,
            head: Pose::IDENTITY,
            depth,
            local: vec![Affine::IDENTITY; TRACKED.len()],
            anchors,
            templates,
            wide: (p.lower_wide > 0.0 && init[fcp(5)][1] - init[fcp(4)][1] <= 0.5 * lips)
                .then(|| {
                    let w = p.lower_wide * d;
                    WideTemplate::cut(first, &Affine::IDENTITY, init[fcp(2)], [w, 0.4 * w])
                })
                .filter(|t| t.textured),
            reads: Vec::new(),
            read_at: 0,
            jaw: (p.jaw_floor > 0.0)
                .then(|| {
                    let opening = init[fcp(5)][1] - init[fcp(4)][1];
                    Jaw::new(
                        first,
                        init[fcp(16)],
                        opening,
                        JAW_LOOK.map(|f| f * d),
                        JAW_REACH * d,
                        p.jaw_floor,
                    )
                })
                .flatten(),
            bank: vec![Vec::new(); TRACKED.len()],
            frame_no: 0,
            u: TRACKED.iter().map(|&id| init[fcp(id)]).collect(),
            out_x: TRACKED.iter().map(|&id| init[fcp(id)][0]).collect(),
            sigma,
            edge,
            score_avg: vec![0.9; TRACKED.len()],
            lips,
            lip_gap: p.lip_gap * lips,
            lid_down: p.lid_down * d,
            lid_up: if p.lid_up > 0.0 { p.lid_up * d } else { f32::INFINITY },
            corner_in: p.corner_spread_in * d * p.spread,
            close_step: p.close_step * d,
            src: Vec::with_capacity(k),
            src_z: Vec::with_capacity(k),
            dst: Vec::with_capacity(k),
            w0: Vec::with_capacity(k),
            w: Vec::with_capacity(k),
            flat: None,
            quarter,
        }
    }

    /// Computes the ¼-resolution frame around the predicted anchors only.
    fn coarse_roi(&mut self, frame: &Frame) {
        let (mut lo, mut hi) = ([f32::MAX; 2], [f32::MIN; 2]);
        for a in &self.anchors {
            let p = self.head.local(a.z).at_level(COARSE).apply(a.at_coarse);
            for i in 0..2 {
                lo[i] = lo[i].min(p[i]);
                hi[i] = hi[i].max(p[i]);
            }
        }
        // Search reach plus template half side plus bilinear/rotation slack.
        let m = (self.p.head_radius + TSIDE / 2 + 4) as f32;
        let clamp = |v: f32| v.max(0.0) as usize;
        frame.quarter_roi_into(
            &mut self.quarter,
            clamp(lo[0] - m),
            clamp(hi[0] + m + 1.0),
            clamp(lo[1] - m),
            clamp(hi[1] + m + 1.0),
        );
    }

    /// Coarse-to-fine head estimate: all anchors at ¼ resolution (large
    /// motion), then at full resolution with sub-pixel peaks. Returns the
    /// share of anchors that agreed with the fit, as the head confidence.
    fn update_head(&mut self, frame: &Frame, sc: &mut Scratch) -> f32 {
        // Usually the head moved little: a fine search around the last pose
        // finds most anchors. Only when it does not, pay for the coarse pass.
        let prev = self.head;
        if let Some(share) = self.fine_fit(frame, self.p.fine_radius, sc)
            && share >= self.p.coarse_below
        {
            return share;
        }
        self.head = prev;
        self.coarse_fit(frame, sc);
        self.fine_fit(frame, self.p.fine_radius, sc).unwrap_or(0.0)
    }

    /// All anchors at ¼ resolution, reaching ±4·`head_radius` px; sets `head`.
    fn coarse_fit(&mut self, frame: &Frame, sc: &mut Scratch) {
        self.coarse_roi(frame);
        let from_coarse = Affine::to_level(COARSE).inverse().unwrap_or(Affine::IDENTITY);
        self.src.clear();
        self.src_z.clear();
        self.dst.clear();
        self.w0.clear();
        for a in &self.anchors {
            if !a.coarse.textured {
                continue;
            }
            let map = self.head.local(a.z).at_level(COARSE);
            let n = search(&self.quarter, &map, a.at_coarse, self.p.head_radius, &a.coarse, sc);
            let (dx, dy, s) = best(&sc.scores, n);
            if s < 0.5 {
                continue;
            }
            let c = [a.at_coarse[0] + dx as f32, a.at_coarse[1] + dy as f32];
            self.src.push(a.at);
            self.src_z.push(a.z);
            self.dst.push(from_coarse.apply(map.apply(c)));
            self.w0.push(s.max(0.0));
        }
        let cut = self.p.head_cut * (1 << COARSE) as f32;
        if self.src.len() >= 3
            && let (Some(m), _) = self.fit_head(cut)
        {
            self.head = m;
        }
    }

    /// The robust head fit of the anchor matches in `src`/`dst`: the rigid
    /// 3-D pose, or with `depth` 0 the planar similarity; with the
    /// pose, also the robust planar similarity it started from.
    fn fit_head(&mut self, cut: f32) -> (Option<Pose>, Option<Affine>) {
        if self.p.depth > 0.0 {
            Pose::fit_robust(&self.src, &self.src_z, &self.dst, &self.w0, cut, &mut self.w)
        } else {
            let m = Affine::fit_robust(&self.src, &self.dst, &self.w0, cut, &mut self.w);
            (m.map(|m| Pose::from_affine(&m)), None)
        }
    }

    /// Full-resolution sub-pixel pass around the current `head`; on success
    /// sets `head` and returns the share of anchors that agree with it.
    fn fine_fit(&mut self, frame: &Frame, radius: usize, sc: &mut Scratch) -> Option<f32> {
        self.src.clear();
        self.src_z.clear();
        self.dst.clear();
        self.w0.clear();
        for i in 0..self.anchors.len() {
            self.ahead(frame, 1);
            let a = &self.anchors[i];
            let prev = self.head.local(a.z);
            let n = search(frame, &prev, a.at, radius, &a.t, sc);
            let (dx, dy, s) = best(&sc.scores, n);
            if s < 0.6 {
                continue;
            }
            let o = peak_offset(&sc.scores, n, n, dx, dy);
            let start = [a.at[0] + dx as f32 + o[0], a.at[1] + dy as f32 + o[1]];
            let (q, s) = refine(frame, &prev, start, &a.t, self.p.anchor_steps, self.p.anchor_fine, sc);
            self.src.push(a.at);
            self.src_z.push(a.z);
            self.dst.push(prev.apply(q));
            self.w0.push(s.max(0.0));
        }
        if self.src.len() < 3 {
            return None;
        }
        let (head, sim) = self.fit_head(self.p.head_cut);
        self.head = head?;
        // The planar head is the similarity the pose fit started from (the
        // same points, weights and cutoff): not fitted twice.
        self.flat = if self.p.flat_mouth && self.p.depth > 0.0 { sim } else { None };
        let kept: f32 = self.w.iter().zip(&self.w0).map(|(w, w0)| if *w0 > 0.0 { w / w0 } else { 0.0 }).sum();
        Some((kept / self.anchors.len().max(1) as f32).clamp(0.0, 1.0))
    }

    /// Best prior-weighted match around canonical `c` with the prior centred
    /// on `neutral`, within canonical rows `min_y..=max_y`, of template `t`; returns
    /// (position, raw score, cost).
    fn match_point(
        &self,
        frame: &Frame,
        k: usize,
        (c, neutral): ([f32; 2], [f32; 2]),
        (min_y, max_y, grow): (f32, f32, f32),
        t: &Template,
        sc: &mut Scratch,
    ) -> Match {
        let ext = reach(&self.p, TRACKED[k]);
        let (rx, mut ry) =
            ((ext[0] * self.p.radius as f32) as usize, (ext[1] * self.p.radius as f32) as usize);
        // `grow`: rows more each way (the jaw's span, [`Params::jaw_ratio`]).
        ry = (ry + grow.max(0.0).round() as usize).min(MAX_RADIUS);
        let mut c = c;
        if TRACKED[k] == 2
            && self.p.close_reach > 0.0
            && min_y < c[1] - ry as f32
            && c[1] <= neutral[1] + ry as f32
        {
            // A mouth open at the start can shut faster than the search
            // reaches: look up toward the upper lip too (else the lost lower
            // lip falls back to the open neutral and the chin's edge
            // captures it). Not while the lip is far below neutral, where
            // the teeth would.
            let lo = min_y.max(c[1] - ry as f32 * (1.0 + self.p.close_reach));
            let hi = c[1] + ry as f32;
            let half = ((hi - lo) / 2.0).ceil().min(MAX_RADIUS as f32);
            c[1] = hi - half;
            ry = half as usize;
        }
        let (nx, ny) = search_rect(frame, &self.local[k], c, rx, ry, t, sc);
        let (rx, ry) = (rx as isize, ry as isize);
        let sg = self.sigma[k];
        let prior = match TRACKED[k] {
            3 | 23 => self.p.prior * self.p.corner_prior,
            1 => self.p.prior * self.p.upper_prior,
            _ => self.p.prior,
        };
        // Mouth corners: +1 when inward is +x (the subject's right corner), −1 for the left.
        let inward = match TRACKED[k] {
            3 => 1.0,
            23 => -1.0,
            _ => 0.0,
        };
        let sg_in = self.corner_in;
        let (tan, w_edge) = self.edge[k];
        // Where the lower lip sits with the mouth closed ([`Params::lower_up`]).
        let (closed, sg_up) = if TRACKED[k] == 2 && self.p.lower_up > 0.0 {
            (self.u[0][1] + self.lips, self.p.lower_up * iod(&self.init).max(10.0))
        } else {
            (f32::NEG_INFINITY, 1.0)
        };
        let pos =
            |idx: usize| [c[0] + ((idx % nx) as isize - rx) as f32, c[1] + ((idx / nx) as isize - ry) as f32];
        // Every offset's cost — its score less the prior's penalties; −∞ outside rows min_y..=max_y — row by row, the row's
        // terms computed once, in a loop the compiler vectorises.
        for (r, (row, costs)) in
            sc.scores[..nx * ny].chunks_exact(nx).zip(sc.costs.chunks_exact_mut(nx)).enumerate()
        {
            let y = c[1] + (r as isize - ry) as f32;
            if y < min_y || y > max_y {
                costs.fill(f32::NEG_INFINITY);
                continue;
            }
            let ey = (y - neutral[1]) / sg[1];
            let eu = ((closed - y) / sg_up).max(0.0);
            for (x, (cost, &s)) in costs.iter_mut().zip(row).enumerate() {
                let px = c[0] + (x as isize - rx) as f32;
                let ex = (px - neutral[0]) / if (px - neutral[0]) * inward > 0.0 { sg_in } else { sg[0] };
                let along = (px - neutral[0]) * tan[0] + (y - neutral[1]) * tan[1];
                *cost = s - prior * (ex * ex + ey * ey + eu * eu + w_edge * along * along);
            }
        }
        let mut best = ([0f32; 2], f32::NEG_INFINITY, f32::NEG_INFINITY);
        let mut at = 0;
        for (idx, (&s, &cost)) in sc.scores[..nx * ny].iter().zip(&sc.costs).enumerate() {
            if cost > best.2 {
                best = (pos(idx), s, cost);
                at = idx;
            }
        }
        let mut wide = f32::NAN;
        if TRACKED[k] == 2 && best.2.is_finite() && self.p.lower_tol > 0.0 {
            // Inside an open mouth (teeth, tongue, the upper lip's inner
            // edge) lie lower-lip look-alikes; below the real lower lip is
            // only the chin. Of the near-best local peaks, take the lowest —
            // unless the wide look finds the lip among them: then the one
            // it matches best (below the lip lie look-alikes too, the
            // mentolabial fold and the chin's shading, which only a look
            // wider than the lip's middle tells apart).
            let floor = best.2 - self.p.lower_tol;
            let look = self.wide.as_ref().map(|w| w.through(&self.local[k]));
            let score = |q: [f32; 2]| look.as_ref().map_or(f32::NAN, |w| w.score(frame, q));
            let first = (best, at, score(best.0));
            let (mut lowest, mut widest) = ((best, at), first);
            for idx in nx..nx * (ny - 1) {
                let (x, s) = (idx % nx, sc.scores[idx]);
                if x == 0 || x + 1 == nx || idx == at {
                    continue;
                }
                let peak = [
                    idx - nx - 1,
                    idx - nx,
                    idx - nx + 1,
                    idx - 1,
                    idx + 1,
                    idx + nx - 1,
                    idx + nx,
                    idx + nx + 1,
                ]
                .iter()
                .all(|&j| sc.scores[j] <= s);
                let cost = sc.costs[idx];
                if !peak || cost < floor {
                    continue;
                }
                let here = (pos(idx), s, cost);
                if here.0[1] > lowest.0.0[1] {
                    lowest = (here, idx);
                }
                let w = score(here.0);
                if w > widest.2 {
                    widest = (here, idx, w);
                }
            }
            if widest.2 >= self.p.fallback {
                (best, at, wide) = widest;
            } else {
                (best, at) = lowest;
                wide = if at == first.1 { first.2 } else { score(best.0) };
            }
        }
        if best.1.is_finite() {
            let o = peak_offset(&sc.scores, nx, ny, (at % nx) as isize - rx, (at / nx) as isize - ry);
            best.0 = [best.0[0] + o[0], best.0[1] + o[1]];
        }
        (best.0, best.1, best.2, wide)
    }

    /// Of two matches of one point, the better: the higher cost, or for the
    /// lower lip with its wide look ([`Params::lower_wide`]) the one that
    /// look prefers when their costs are within [`Params::lower_tol`].
    fn pick(&self, a: Match, b: Match) -> Match {
        let close = a.3.is_finite()
            && b.3.is_finite()
            && a.3.max(b.3) >= self.p.fallback
            && (a.2 - b.2).abs() <= self.p.lower_tol;
        if close {
            if b.3 > a.3 { b } else { a }
        } else if b.2 > a.2 {
            b
        } else {
            a
        }
    }

    /// Keeps point `k`'s look at its accepted position this frame as a key
    /// template ([`Params::bank`]), replacing the one unused longest when full.
    fn capture(&mut self, frame: &Frame, k: usize) {
        let t = Template::cut(frame, &self.local[k], self.u[k], true);
        if !t.textured {
            return;
        }
        let bank = &mut self.bank[k];
        if bank.len() < self.p.bank {
            bank.push((t, self.frame_no));
        } else if let Some(old) = bank.iter_mut().min_by_key(|e| e.1) {
            *old = (t, self.frame_no);
        }
    }

    /// Where the open mouth's dark interior ends on one side (`side` −1:
    /// toward −x, the subject's right corner; +1 the left), at the row
    /// where it reaches furthest ([`Params::cavity_corners`]); `None` when
    /// the lips are not apart by more than their thickness or the mouth's
    /// centre between them is not dark (teeth, a closed mouth). Dark is
    /// below halfway between the darkest centre pixel and the skin above
    /// the upper lip, so the threshold comes from the frame; the skin
    /// sample's box (0.08–0.15 IOD above the upper lip, ±0.07 across) and
    /// the walk's 0.6 IOD bound are geometric choices, not tuned.
    fn cavity_end(&self, frame: &Frame, k: usize, side: f32) -> Option<[f32; 2]> {
        let (up, lo) = (self.u[0], self.u[1]);
        if lo[1] - up[1] <= 2.0 * self.lips {
            return None;
        }
        let d = iod(&self.init).max(10.0);
        let map = &self.local[k];
        // A 3 × 3 mean: a single pixel's noise must not end the walk.
        let at = |x: f32, y: f32| {
            let mut v = 0.0;
            for dy in [-1.0, 0.0, 1.0] {
                for dx in [-1.0, 0.0, 1.0] {
                    let q = map.apply([x + dx, y + dy]);
                    v += frame.bilinear(q[0], q[1]);
                }
            }
            v / 9.0
        };
        let xc = 0.5 * (up[0] + lo[0]);
        // The corners are where the lips meet: not below halfway down the
        // opening, where the jaw has taken only the lower lip (a wide-open
        // mouth's dark crescent over the lower lip runs far out there).
        let mid = 0.5 * (up[1] + lo[1]);
        let centre: Vec<(f32, f32)> =
            (up[1].ceil() as i32..=mid.floor() as i32).map(|y| (y as f32, at(xc, y as f32))).collect();
        let dark = centre.iter().map(|c| c.1).fold(f32::INFINITY, f32::min);
        let (mut skin, mut n) = (0.0, 0.0);
        let mut y = up[1] - 0.15 * d;
        while y <= up[1] - 0.08 * d {
            let mut x = xc - 0.07 * d;
            while x <= xc + 0.07 * d {
                skin += at(x, y);
                n += 1.0;
                x += 1.0;
            }
            y += 1.0;
        }
        if n == 0.0 || !dark.is_finite() || skin / n <= dark {
            return None;
        }
        let thr = 0.5 * (dark + skin / n);
        let mut best: Option<[f32; 2]> = None;
        for &(y, v) in &centre {
            if v >= thr {
                continue;
            }
            let mut x = xc;
            while (x - xc).abs() < 0.6 * d && at(x + 0.5 * side, y) < thr {
                x += 0.5 * side;
            }
            if best.is_none_or(|b| (x - xc).abs() > (b[0] - xc).abs()) {
                best = Some([x, y]);
            }
        }
        best
    }

    /// Lists, in the order this frame's searches will read them, the
    /// windows they read (frame px, centre and half size, from last frame's
    /// head): the anchors', the chin's, then the points' (last place and
    /// neutral). A fresh frame is not in cache; [`DefaultState::ahead`]
    /// names the next few to the CPU while it works on the current one, so
    /// their misses overlap the arithmetic instead of stalling it.
    fn plan_reads(&mut self) {
        self.reads.clear();
        self.read_at = 0;
        let ma = (self.p.fine_radius + TSIDE / 2 + 3) as f32;
        for a in &self.anchors {
            self.reads.push((self.head.apply(a.at, a.z), [ma, ma]));
        }
        if let Some(j) = &self.jaw {
            let [lo, hi] = j.reads();
            let z = self.depth[fcp(16)];
            let (a, b) = (self.head.apply(lo, z), self.head.apply(hi, z));
            let half = [0.5 * (b[0] - a[0]).abs() + 3.0, 0.5 * (b[1] - a[1]).abs() + 3.0];
            self.reads.push(([0.5 * (a[0] + b[0]), 0.5 * (a[1] + b[1])], half));
        }
        for (k, &id) in TRACKED.iter().enumerate() {
            let ext = reach(&self.p, id);
            let mut half = [
                ext[0] * self.p.radius as f32 + (TSIDE / 2 + 3) as f32,
                ext[1] * self.p.radius as f32 + (TSIDE / 2 + 3) as f32,
            ];
            if id == 2 {
                // The lower lip's wide look and the jaw's second search.
                half = [
                    half[0].max(0.5 * self.p.lower_wide * iod(&self.init) + 3.0),
                    (MAX_RADIUS + TSIDE) as f32,
                ];
            }
            let z = self.depth[fcp(id)];
            let (last, neutral) = (self.head.apply(self.u[k], z), self.head.apply(self.init[fcp(id)], z));
            self.reads.push((last, half));
            // The neutral search's window, unless it is the same one.
            if (neutral[0] - last[0]).abs() > 2.0 || (neutral[1] - last[1]).abs() > 2.0 {
                self.reads.push((neutral, half));
            }
        }
    }

    /// Names the next `n` windows of [`DefaultState::plan_reads`] to the CPU.
    fn ahead(&mut self, frame: &Frame, n: usize) {
        let end = (self.read_at + n).min(self.reads.len());
        for &(c, half) in &self.reads[self.read_at..end] {
            frame.prefetch(c, half);
        }
        self.read_at = end;
    }

    fn track(&mut self, frame: &Frame, sc: &mut Scratch) -> (FcpSet, Confidence) {
        self.plan_reads();
        self.ahead(frame, AHEAD);
        self.frame_no += 1;
        let head_conf = self.update_head(frame, sc);
        for (l, id) in self.local.iter_mut().zip(TRACKED) {
            *l = match self.flat {
                Some(m) if is_lower(id) => mix(&self.head.local(self.depth[fcp(id)]), &m, self.p.flat_share),
                _ => self.head.local(self.depth[fcp(id)]),
            };
        }
        let mut conf = [head_conf; NUM_FCP];
        // TRACKED[1] is the lower lip: the chin is seen through its map.
        self.ahead(frame, 1);
        let jaw_step = match self.jaw.as_mut() {
            Some(j) => j.step(frame, &self.local[1]),
            None => 0.0,
        };
        // The lower lip stays above the chin found this frame by a share of
        // frame 1's lip-to-chin distance ([`Params::chin_gap`]).
        let chin_floor = match self.jaw.as_ref().and_then(Jaw::y) {
            Some(y) if self.p.chin_gap > 0.0 => {
                y - self.p.chin_gap * (self.init[fcp(16)][1] - self.init[fcp(2)][1])
            }
            _ => f32::INFINITY,
        };
        // The lower lip's usual search reach (rows each way).
        let lower_ry = reach(&self.p, 2)[1] * self.p.radius as f32;
        let lips0 = self.u[0][1] + self.u[1][1];
        let opening0 = self.u[1][1] - self.u[0][1];
        for (k, &id) in TRACKED.iter().enumerate() {
            // The point and the one after it (its neutral window, or the next point).
            self.ahead(frame, 2);
            let mut neutral = self.init[fcp(id)];
            let mut c = self.u[k];
            if matches!(id, 3 | 23) {
                // The lips are matched first: their motion this frame and
                // their opening so far move the corners' search and prior.
                let lips = self.u[0][1] + self.u[1][1];
                let lips_n = self.init[fcp(1)][1] + self.init[fcp(2)][1];
                c[1] += self.p.corner_couple * (lips - lips0);
                neutral[1] += self.p.corner_couple * (lips - lips_n);
            }
            // The lower lip stays below the upper lip by (most of) the two
            // lips' thickness: an open mouth's upper-lip/teeth edge looks
            // like the lower lip's edge and must not capture it.
            let (min_y, max_y) = match id {
                2 => (self.u[0][1] + self.lip_gap.max(opening0 - self.close_step), chin_floor),
                7 | 25 => (neutral[1] - self.lid_up, neutral[1] + self.lid_down),
                // An upper lid is never below its lower lid (TRACKED lists
                // each lower lid right after its upper lid).
                6 | 24 if self.p.lid_order => (f32::NEG_INFINITY, self.u[k + 1][1]),
                _ => (f32::NEG_INFINITY, f32::INFINITY),
            };
            let sg = self.sigma[k];
            let far = ((self.u[k][0] - neutral[0]) / sg[0]).hypot((self.u[k][1] - neutral[1]) / sg[1]);
            let rows = (min_y, max_y);
            // The best match of one template: around the last position, and
            // around neutral too when the point is far from it.
            let look = |t: &Template, sc: &mut Scratch| {
                let mut m = self.match_point(frame, k, (c, neutral), (rows.0, rows.1, 0.0), t, sc);
                let (r, ry0) = (self.p.jaw_ratio.max(1.0), lower_ry);
                if id == 2 && r * jaw_step.abs() > ry0 {
                    // The jaw moved: the lip moved with it, once to
                    // `jaw_ratio` times as far. Search that span too where
                    // it leaves the usual window (inside it, the window
                    // above has already looked): rows from one step on
                    // (less the usual reach) to r steps on (plus it), the
                    // far end cut first where the largest window ends.
                    let (near, far) = (c[1] + jaw_step, c[1] + r * jaw_step);
                    let half = (0.5 * (far - near).abs() + ry0).min(MAX_RADIUS as f32);
                    let centre = [c[0], near + jaw_step.signum() * (half - ry0)];
                    let mj =
                        self.match_point(frame, k, (centre, neutral), (rows.0, rows.1, half - ry0), t, sc);
                    m = self.pick(m, mj);
                }
                if id == 2
                    && self.p.lower_recover
                    && (m.1 < self.score_avg[k] - self.p.drop || m.1 < self.p.fallback || m.1.is_nan())
                {
                    // TRACKED[0], the upper lip, is matched first.
                    let shut = [c[0], self.u[0][1] + self.lips];
                    let m3 = self.match_point(frame, k, (shut, neutral), (rows.0, rows.1, 0.0), t, sc);
                    m = self.pick(m, m3);
                }
                if far > self.p.reacquire {
                    let m2 = self.match_point(frame, k, (neutral, neutral), (rows.0, rows.1, 0.0), t, sc);
                    m = self.pick(m, m2);
                }
                m
            };
            let mut m = look(&self.templates[k], sc);
            // Which key template won: None for frame 1's. The kept looks
            // are a fallback: searched only where frame 1's template fails.
            let mut won = None;
            if self.p.bank > 0 && (m.1 < self.p.fallback || m.1.is_nan()) {
                for (j, (t, _)) in self.bank[k].iter().enumerate() {
                    let mb = look(t, sc);
                    if mb.2 > m.2 {
                        (m, won) = (mb, Some(j));
                    }
                }
            }
            if m.1 < self.p.fallback || !m.1.is_finite() {
                if self.p.fallback_neutral && !(matches!(id, 1 | 2) && self.p.lip_hold) {
                    self.u[k] = neutral;
                }
                if self.p.cavity_corners
                    && matches!(id, 3 | 23)
                    && let Some(q) = self.cavity_end(frame, k, if id == 3 { -1.0 } else { 1.0 })
                {
                    self.u[k] = q;
                }
                conf[fcp(id)] = 0.25 * m.1.max(0.0);
                continue;
            }
            if m.1 < self.score_avg[k] - self.p.drop {
                // Much worse than this point usually matches (an occluder, a
                // deformation the template does not know): hold it where the
                // head carries it rather than follow a doubtful peak.
                conf[fcp(id)] = 0.5 * m.1.max(0.0);
                continue;
            }
            let t = won.map_or(&self.templates[k], |j| &self.bank[k][j].0);
            let (q, s) = refine(frame, &self.local[k], m.0, t, self.p.point_steps, true, sc);
            // A refinement that runs away from the integer peak is not trusted.
            self.u[k] = if (q[0] - m.0[0]).abs() <= 1.0 && (q[1] - m.0[1]).abs() <= 1.0 { q } else { m.0 };
            self.u[k][1] = self.u[k][1].clamp(min_y.min(max_y), max_y);
            conf[fcp(id)] = s.clamp(0.0, 1.0);
            self.score_avg[k] += 0.1 * (m.1 - self.score_avg[k]);
            if let Some(j) = won {
                self.bank[k][j].1 = self.frame_no;
            }
            if self.p.bank > 0 && won.is_none() && s < self.p.bank_capture && s >= self.p.bank_floor {
                self.capture(frame, k);
            }
        }
        let mut canon = self.init;
        let a = self.p.edge_x_smooth.clamp(0.0, 1.0);
        for (k, &id) in TRACKED.iter().enumerate() {
            let x = &mut self.out_x[k];
            *x = if EDGE_POINTS.contains(&id) { *x + a * (self.u[k][0] - *x) } else { self.u[k][0] };
            canon[fcp(id)] = [*x, self.u[k][1]];
        }
        let w = self.p.lower_x_follow.clamp(0.0, 1.0);
        if w > 0.0 {
            // Reported position only: the search still starts from the raw
            // match (TRACKED[0] is the upper lip, matched first).
            let off = self.init[fcp(2)][0] - self.init[fcp(1)][0];
            let x = canon[fcp(2)][0];
            canon[fcp(2)][0] = x + w * (canon[fcp(1)][0] + off - x);
        }
        // The one rule for untracked points, shared with the decoder's synthesis.
        fap::mapping::derive_untracked(&self.init, &mut canon);
        let image = std::array::from_fn(|i| match self.flat {
            Some(m) if is_lower(i + 1) => {
                mix(&self.head.local(self.depth[i]), &m, self.p.flat_share).apply(canon[i])
            }
            _ => self.head.apply(canon[i], self.depth[i]),
        });
        (image, conf)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(f: impl Fn(f32, f32) -> f32) -> Frame {
        let (w, h) = (48, 48);
        let data = (0..w * h).map(|i| f((i % w) as f32, (i / w) as f32)).collect();
        Frame { width: w, height: h, data }
    }

    #[test]
    fn the_blended_map_puts_every_point_at_the_blend_of_its_two_images() {
        let a = Affine { a: 1.02, b: -0.05, c: 0.04, d: 0.97, tx: 3.0, ty: -2.0 };
        let b = Affine { a: 0.99, b: 0.02, c: -0.01, d: 1.01, tx: -1.5, ty: 4.0 };
        for w in [0.0, 0.25, 0.75, 1.0] {
            let m = mix(&a, &b, w);
            for p in [[0.0, 0.0], [120.0, 340.0], [-50.0, 75.5]] {
                let (pa, pb, pm) = (a.apply(p), b.apply(p), m.apply(p));
                for i in 0..2 {
                    let want = pa[i] + w * (pb[i] - pa[i]);
                    assert!((pm[i] - want).abs() < 1e-3, "w {w} p {p:?}: {pm:?} vs {want}");
                }
            }
        }
    }

    #[test]
    fn edge_tangent_follows_the_edge_and_ignores_blobs() {
        // A straight edge at 30° through the centre: the tangent lies along
        // it (either sign) and the coherence is near 1.
        let (s, c) = (30f32.to_radians().sin(), 30f32.to_radians().cos());
        // (A soft edge, as a camera images one.)
        let edge = frame(|x, y| 40.0 + 160.0 / (1.0 + (-((y - 24.0) * c - (x - 24.0) * s)).exp()));
        let (t, coh) = edge_tangent(&edge, [24.0, 24.0]);
        assert!((t[0] * c + t[1] * s).abs() > 0.99, "tangent {t:?}");
        assert!(coh > 0.9, "coherence {coh}");
        // A round blob: no direction is special.
        let blob = frame(|x, y| if (x - 24.0).hypot(y - 24.0) < 3.5 { 200.0 } else { 40.0 });
        assert!(edge_tangent(&blob, [24.0, 24.0]).1 < 0.1);
        // Flat skin: no edge at all.
        assert_eq!(edge_tangent(&frame(|_, _| 90.0), [24.0, 24.0]).1, 0.0);
    }
}
