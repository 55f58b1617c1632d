//! Tracker behaviour on real pixels: known shifts of a frame of the bundled
//! sample are recovered, brightness changes do not move points, and the
//! paper mode gives the hand-checked integer answer.

use fap::schema::{FcpSet, fcp};
use sender::input::{Frame, FrameSource};
use sender::tracker::TRACKED;
use sender::{Method, Tracker, init::load_init};
use std::path::Path;

fn sample() -> (Frame, FcpSet) {
    let seq = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/sample/speech_salam"));
    let f = FrameSource::open(seq).unwrap().next().unwrap().unwrap();
    let init = load_init(&seq.join("fcp_init.json"), f.width, f.height).unwrap();
    (f, init)
}

/// Lanczos-8 fractional-delay taps for a shift by `s` px.
fn taps(s: f32) -> Vec<(isize, f32)> {
    let a = 8.0f64;
    let (i0, frac) = (s.floor() as isize, f64::from(s - s.floor()));
    let sinc = |x: f64| {
        if x.abs() < 1e-9 { 1.0 } else { (std::f64::consts::PI * x).sin() / (std::f64::consts::PI * x) }
    };
    let mut t: Vec<(isize, f64)> = (-7..=8)
        .map(|k| {
            let x = k as f64 - frac;
            (i0 + k as isize, if x.abs() < a { sinc(x) * sinc(x / a) } else { 0.0 })
        })
        .collect();
    let sum: f64 = t.iter().map(|p| p.1).sum();
    t.iter_mut().for_each(|p| p.1 /= sum);
    t.into_iter().map(|(k, w)| (k, w as f32)).collect()
}

/// The frame moved by (dx, dy) — content at p appears at p + d — with a
/// near-ideal (Lanczos-8, separable) interpolator, so the shift is exact up
/// to the image's own band limit; integer shifts are exact copies.
fn shifted(f: &Frame, dx: f32, dy: f32) -> Frame {
    let (w, h) = (f.width as isize, f.height as isize);
    let at = |x: isize, y: isize| f.data[(y.clamp(0, h - 1) * w + x.clamp(0, w - 1)) as usize];
    let (tx, ty) = (taps(-dx), taps(-dy));
    let mut tmp = vec![0f32; f.data.len()];
    for y in 0..h {
        for x in 0..w {
            tmp[(y * w + x) as usize] = tx.iter().map(|&(k, c)| c * at(x + k, y)).sum();
        }
    }
    let at2 = |x: isize, y: isize| tmp[(y.clamp(0, h - 1) * w + x) as usize];
    let data = (0..h)
        .flat_map(|y| (0..w).map(move |x| (x, y)))
        .map(|(x, y)| ty.iter().map(|&(k, c)| c * at2(x, y + k)).sum())
        .collect();
    Frame::new(f.width, f.height, data).unwrap()
}

fn max_error(got: &FcpSet, init: &FcpSet, d: [f32; 2]) -> f32 {
    TRACKED
        .iter()
        .map(|&id| {
            let (g, i) = (got[fcp(id)], init[fcp(id)]);
            (g[0] - i[0] - d[0]).abs().max((g[1] - i[1] - d[1]).abs())
        })
        .fold(0.0, f32::max)
}

#[test]
fn integer_shift_is_recovered_exactly() {
    let (f, init) = sample();
    for method in [Method::Default, Method::Paper] {
        let mut t = Tracker::new(method, &f, &init);
        let (p, conf) = t.track(&shifted(&f, 3.0, -2.0));
        // The paper's points live on whole pixels from the start.
        let start = if method == Method::Paper { init.map(|q| q.map(f32::round)) } else { init };
        let e = max_error(&p, &start, [3.0, -2.0]);
        assert!(e < 0.02, "{method:?}: max error {e} px");
        assert!(TRACKED.iter().all(|&id| conf[fcp(id)] > 0.95), "{method:?}: {conf:?}");
    }
}

#[test]
fn subpixel_shifts_are_recovered_within_005_px() {
    let (f, init) = sample();
    for d in [[0.3f32, -0.45], [1.7, 0.6], [-2.25, 1.5]] {
        let mut t = Tracker::new(Method::Default, &f, &init);
        let (p, _) = t.track(&shifted(&f, d[0], d[1]));
        let e = max_error(&p, &init, d);
        assert!(e < 0.05, "shift {d:?}: max error {e} px");
        // The head transform carries the untracked points along too.
        let nb = p[fcp(21)];
        assert!((nb[0] - init[fcp(21)][0] - d[0]).abs() < 0.05, "nose bridge {nb:?}");
    }
}

#[test]
fn large_head_motion_is_followed() {
    // 14 px in one frame: beyond the paper's ±5 px reach, within the default's.
    let (f, init) = sample();
    let mut t = Tracker::new(Method::Default, &f, &init);
    let (p, _) = t.track(&shifted(&f, 14.0, -9.0));
    let e = max_error(&p, &init, [14.0, -9.0]);
    assert!(e < 0.05, "max error {e} px");
    let mut paper = Tracker::new(Method::Paper, &f, &init);
    let (p, _) = paper.track(&shifted(&f, 14.0, -9.0));
    assert!(max_error(&p, &init, [14.0, -9.0]) > 4.0, "the paper's window cannot reach 14 px");
}

#[test]
fn brightness_and_contrast_change_do_not_move_points() {
    let (f, init) = sample();
    let brighter = Frame::new(f.width, f.height, f.data.iter().map(|v| 1.3 * v + 25.0).collect()).unwrap();
    let mut t = Tracker::new(Method::Default, &f, &init);
    for _ in 0..3 {
        let (p, _) = t.track(&brighter);
        let e = max_error(&p, &init, [0.0, 0.0]);
        assert!(e < 0.02, "moved by {e} px");
    }
}

/// A 40×40 dark frame with one bright L-shaped mark whose corner is at `at`.
fn mark(at: (usize, usize)) -> Frame {
    let mut data = vec![10.0f32; 40 * 40];
    for k in 0..5 {
        data[at.1 * 40 + at.0 + k] = 200.0; // arm to the right
        data[(at.1 + k) * 40 + at.0] = 200.0; // arm downwards
    }
    data[(at.1 + 2) * 40 + at.0 + 2] = 120.0;
    Frame::new(40, 40, data).unwrap()
}

#[test]
fn paper_mode_matches_hand_checked_integer_result() {
    // Every point starts on the mark's corner at (17, 20); the mark moves to
    // (21, 17), i.e. by (+4, -3), inside the ±5 px window: the 11×11 window
    // correlates perfectly only there. Then it moves by (+1, +1) again from
    // the new template (the previous frame's window, as in the paper).
    let init: FcpSet = [[17.0, 20.0]; 29];
    let mut t = Tracker::new(Method::Paper, &mark((17, 20)), &init);
    let (p, conf) = t.track(&mark((21, 17)));
    for &id in &TRACKED {
        assert_eq!(p[fcp(id)], [21.0, 17.0], "point {id}");
        assert!((conf[fcp(id)] - 1.0).abs() < 1e-4);
    }
    // Jaw points follow the lower lip's vertical motion (−3), the rest stay.
    assert_eq!(p[fcp(16)], [17.0, 17.0]);
    assert_eq!(p[fcp(21)], [17.0, 20.0]);
    let (p, _) = t.track(&mark((22, 18)));
    assert_eq!(p[fcp(1)], [22.0, 18.0]);
}

#[test]
fn key_templates_change_nothing_while_frame_one_templates_match() {
    // The bank is a fallback: a face whose looks stay those of frame 1
    // (here the sample frame shifted about) is tracked bit for bit as
    // without it.
    let (f, init) = sample();
    let frames: Vec<Frame> =
        [(1.5, -0.5), (3.0, 1.0), (-2.0, 2.5), (0.0, 0.0)].iter().map(|&(x, y)| shifted(&f, x, y)).collect();
    let run = |bank: usize| {
        let p = sender::Params { bank, ..sender::Params::default() };
        let mut t = Tracker::with_params(Method::Default, &f, &init, p);
        frames.iter().map(|g| t.track(g).0).collect::<Vec<_>>()
    };
    assert_eq!(run(0), run(4));
}

#[test]
fn rigid_pose_with_a_planar_mouth_recovers_a_shift() {
    // Params::flat_mouth carries the mouth by the similarity and the rest
    // by the 3-D pose: on a pure shift both must agree with it.
    let (f, init) = sample();
    let p = sender::Params { depth: 1.0, flat_mouth: true, ..sender::Params::default() };
    let mut t = Tracker::with_params(Method::Default, &f, &init, p);
    let (q, _) = t.track(&shifted(&f, 2.0, -1.0));
    let e = max_error(&q, &init, [2.0, -1.0]);
    assert!(e < 0.05, "max error {e} px");
    // Untracked mouth and jaw points follow the same map.
    for id in [4, 5, 16] {
        let (g, i) = (q[fcp(id)], init[fcp(id)]);
        assert!(
            (g[0] - i[0] - 2.0).abs() < 0.05 && (g[1] - i[1] + 1.0).abs() < 0.05,
            "FCP {id}: {g:?} from {i:?}"
        );
    }
}

/// The sample's frame with the jaw dropped by `d` px: every row below the
/// lips' meeting line taken from `d` rows higher, the gap between the lips
/// filled with a dark mouth interior.
fn jaw_dropped(f: &Frame, split: usize, d: usize) -> Frame {
    let mut data = f.data.clone();
    for y in split..f.height {
        for x in 0..f.width {
            data[y * f.width + x] = if y < split + d { 30.0 } else { f.data[(y - d) * f.width + x] };
        }
    }
    Frame::new(f.width, f.height, data).unwrap()
}

#[test]
fn a_mouth_that_snaps_shut_gets_its_lower_lip_back() {
    // The jaw drops 4 px a frame to 28 px, then the mouth shuts in one
    // frame: further than the lower lip's search reaches from the open
    // place. Params::lower_recover looks where a shut lower lip sits.
    let (f, init) = sample();
    let split = init[fcp(4)][1].round() as usize;
    let mut frames: Vec<Frame> = (1..=7).map(|i| jaw_dropped(&f, split, 4 * i)).collect();
    // The shut frame keeps a noisy ghost of the open lower lip below the
    // shut one: a doubtful match where the lip was, as a fold or a shadow
    // below a shut mouth gives.
    let below = (split + 20) * f.width;
    let ghost = (0..f.data.len())
        .map(|i| {
            let noise = ((i as u32).wrapping_mul(2_654_435_761) >> 24) as f32 / 255.0 - 0.5;
            if i < below { f.data[i] } else { 0.5 * (frames[6].data[i] + f.data[i]) + 150.0 * noise }
        })
        .collect();
    frames.push(Frame::new(f.width, f.height, ghost).unwrap());
    let run = |lower_recover: bool| {
        // The ghost's match must be doubtful, not lost: with a `fallback`
        // above its score the lip would go to neutral (here: shut) with or
        // without recovery. These two bars make it so on this ghost.
        let p = sender::Params { lower_recover, fallback: 0.5, drop: 0.2, ..sender::Params::default() };
        let mut t = Tracker::with_params(Method::Default, &f, &init, p);
        let tracks: Vec<FcpSet> = frames.iter().map(|g| t.track(g).0).collect();
        let open = tracks[6][fcp(2)][1] - init[fcp(2)][1];
        let shut = (tracks[7][fcp(2)][1] - init[fcp(2)][1]).abs();
        (open, shut)
    };
    let (open, shut) = run(true);
    assert!((open - 28.0).abs() < 2.0, "open lower lip {open} px below neutral");
    assert!(shut < 1.0, "shut lower lip {shut} px off");
    // Without it the lip is held at the open place: the test exercises it.
    let (_, stuck) = run(false);
    assert!(stuck > 20.0, "without recovery the lower lip is {stuck} px off");
}

#[test]
fn a_wide_open_lower_lip_that_loses_its_look_stays_open() {
    // The jaw drops 4 px a frame to 28 px and stays there while the lower
    // lip and the chin under it turn to plain skin (a look no template
    // finds, the kept looks included): the lip is
    // held where it was (Params::lip_hold), not sent to its neutral place —
    // frame 1's shut mouth, out of its search's reach from there.
    let (f, init) = sample();
    let split = init[fcp(4)][1].round() as usize;
    let lip = (init[fcp(2)][1] + 28.0).round() as usize;
    let (x0, x1) = (init[fcp(3)][0] as usize, init[fcp(23)][0] as usize);
    let skin = f.data[(init[fcp(1)][1] as usize - 12) * f.width + init[fcp(1)][0] as usize];
    let mut plain = jaw_dropped(&f, split, 28);
    for y in lip - 6..=lip + 30 {
        for x in x0 - 10..=x1 + 10 {
            plain.data[y * f.width + x] = skin;
        }
    }
    let run = |lip_hold: bool| {
        // The templates' own rule, without the learned correction after them.
        let p = sender::Params { lip_hold, learned: false, ..sender::Params::default() };
        let mut t = Tracker::with_params(Method::Default, &f, &init, p);
        let mut last = init;
        for i in 1..=7 {
            last = t.track(&jaw_dropped(&f, split, 4 * i)).0;
        }
        let open = last[fcp(2)][1] - init[fcp(2)][1];
        for _ in 0..3 {
            last = t.track(&plain).0;
        }
        (open, last[fcp(2)][1] - init[fcp(2)][1])
    };
    let (open, held) = run(true);
    assert!((open - 28.0).abs() < 2.0, "open lower lip {open} px below neutral");
    assert!((held - open).abs() < 2.0, "lost lower lip {held} px below neutral, was {open}");
    // Going to neutral instead shuts it: the test exercises the hold.
    let (_, shut) = run(false);
    assert!(shut < 8.0, "without the hold the lost lower lip is {shut} px below neutral");
}

#[test]
fn a_lost_corner_of_an_open_mouth_goes_to_the_mouths_dark_end() {
    // The jaw drops as above, but the mouth also rounds: the dark gap
    // between the lips is only ±`w` px wide and the lips' old corners are
    // plain skin, so no template finds the corners. Params::cavity_corners
    // puts them at the dark interior's ends instead of at neutral.
    let (f, init) = sample();
    let split = init[fcp(4)][1].round() as usize;
    let xc = 0.5 * (init[fcp(1)][0] + init[fcp(2)][0]);
    let w = 20.0;
    let skin = {
        let y = (init[fcp(1)][1] - 12.0) as usize;
        (0..9).map(|i| f.data[y * f.width + xc as usize - 4 + i]).sum::<f32>() / 9.0
    };
    let rounded = |d: usize| {
        let mut g = jaw_dropped(&f, split, d);
        for y in split - 10..split + d + 10 {
            for x in 0..f.width {
                let off = (x as f32 - xc).abs();
                let gap = y >= split && y < split + d;
                if off >= w && (gap || off < w + 25.0) {
                    g.data[y * f.width + x] = skin;
                }
            }
        }
        g
    };
    let run = |cavity_corners: bool| {
        let p = sender::Params { cavity_corners, learned: false, ..sender::Params::default() };
        let mut t = Tracker::with_params(Method::Default, &f, &init, p);
        let tracks: Vec<FcpSet> = (1..=7).map(|i| t.track(&rounded(4 * i)).0).collect();
        tracks[6]
    };
    let q = run(true);
    for (id, side) in [(3, -1.0), (23, 1.0)] {
        let c = q[fcp(id)];
        assert!(
            (c[0] - (xc + side * w)).abs() < 2.0,
            "FCP {id} at {c:?}, the gap ends at x {}",
            xc + side * w
        );
        assert!(c[1] >= split as f32 - 1.0 && c[1] <= split as f32 + 15.0, "FCP {id} at {c:?}");
    }
    // Without it the corners stay at neutral, 10 px further out.
    let n = run(false);
    assert!((n[fcp(3)][0] - init[fcp(3)][0]).abs() < 2.0, "{:?}", n[fcp(3)]);
}

#[test]
fn a_weak_match_leaves_no_key_template_behind() {
    // A noise pattern covers the left mouth corner: first blended 55 : 45
    // with the corner (frame 1's template still finds the corner, weakly,
    // at ZNCC ~0.76), then alone and 4 px outward (frame 1's template finds
    // nothing). A look kept from the weak frames is half the pattern: it
    // follows the pattern out. Params::bank_floor keeps no look from a weak match, so
    // the lost corner falls back to neutral.
    let (f, init) = sample();
    let c = init[fcp(23)];
    let (cx, cy) = (c[0].round() as isize, c[1].round() as isize);
    let r = 16isize;
    let at = |x: isize, y: isize| f.data[(y as usize) * f.width + x as usize];
    let (mut m, mut q, mut n) = (0.0, 0.0, 0.0);
    for y in cy - r..=cy + r {
        for x in cx - r..=cx + r {
            m += at(x, y);
            q += at(x, y) * at(x, y);
            n += 1.0;
        }
    }
    let (mean, sd) = (m / n, (q / n - (m / n) * (m / n)).max(1.0).sqrt());
    // Uniform noise of the patch's own spread (σ of U(−½, ½) is 1/√12).
    let noise = |x: isize, y: isize| {
        // A hash with a finaliser (murmur3's): no pattern along x or y.
        // In 2 × 2 blocks, so resampling does not blur it away.
        let (x, y) = (x.div_euclid(2), y.div_euclid(2));
        let mut h = (x as u32).wrapping_mul(0x9E37_79B9) ^ (y as u32).wrapping_mul(0x85EB_CA6B);
        h ^= h >> 16;
        h = h.wrapping_mul(0x85EB_CA6B);
        h ^= h >> 13;
        h = h.wrapping_mul(0xC2B2_AE35);
        h ^= h >> 16;
        ((h >> 8) as f32 / (1u32 << 24) as f32 - 0.5) * sd * 12f32.sqrt()
    };
    let blend = |a: f32, shift: isize| {
        let mut g = f.data.clone();
        for y in cy - r..=cy + r {
            for x in cx - r..=cx + r {
                let v = a * at(x, y) + (1.0 - a) * (mean + noise(x - shift, y));
                g[(y as usize) * f.width + x as usize] = v;
            }
        }
        Frame::new(f.width, f.height, g).unwrap()
    };
    let mut frames: Vec<Frame> = (0..4).map(|_| blend(0.45, 0)).collect();
    frames.extend((0..4).map(|_| blend(0.0, 4)));
    let run = |bank_floor: f32| {
        let p = sender::Params { bank_floor, ..sender::Params::default() };
        let mut t = Tracker::with_params(Method::Default, &f, &init, p);
        let tracks: Vec<FcpSet> = frames.iter().map(|g| t.track(g).0).collect();
        tracks[7][fcp(23)][0] - c[0]
    };
    let off = run(sender::Params::default().bank_floor);
    assert!(off.abs() < 0.5, "corner {off} px off neutral with the floor");
    // Without it the kept looks follow the pattern (measured: +2.1 px, the
    // weak frames having taken the corner 2 px in first).
    let followed = run(0.0);
    assert!(followed > 1.5, "without the floor the corner is {followed} px out");
}

#[test]
fn the_lower_lips_reported_x_goes_half_way_to_the_upper_lips() {
    // The lower lip (and the skin below it, to the chin) slides 3 px
    // sideways while the upper lip stays: the lower lip's own match
    // follows, and the reported x goes `lower_x_follow` of the way back
    // to the upper lip's x plus their frame-1 offset. `edge_x_smooth` 1
    // so the report is the frame's own position.
    let (f, init) = sample();
    let d = (init[fcp(27)][0] - init[fcp(9)][0]).abs();
    let top = ((init[fcp(5)][1] + init[fcp(2)][1]) / 2.0).round() as usize;
    let (x0, x1) = ((init[fcp(2)][0] - 0.2 * d) as usize, (init[fcp(2)][0] + 0.2 * d) as usize);
    let slid = shifted(&f, 3.0, 0.0);
    let mut data = f.data.clone();
    for y in top..(init[fcp(2)][1] + 0.25 * d) as usize {
        for x in x0..x1 {
            data[y * f.width + x] = slid.data[y * f.width + x];
        }
    }
    let g = Frame::new(f.width, f.height, data).unwrap();
    let run = |lower_x_follow: f32| {
        let p = sender::Params { lower_x_follow, edge_x_smooth: 1.0, ..sender::Params::default() };
        let mut t = Tracker::with_params(Method::Default, &f, &init, p);
        let out = t.track(&g).0;
        (out[fcp(2)][0] - init[fcp(2)][0], out[fcp(1)][0] - init[fcp(1)][0])
    };
    let (own, upper) = run(0.0);
    assert!((own - 3.0).abs() < 0.5, "the lower lip's own match moved {own} px");
    assert!(upper.abs() < 0.5, "the upper lip moved {upper} px");
    let (half, _) = run(0.5);
    assert!((half - 0.5 * (own + upper)).abs() < 0.05, "reported {half} px, own {own}, upper {upper}");
}

#[test]
fn a_jaw_that_drops_past_the_lips_reach_takes_the_lower_lip_with_it() {
    // The jaw drops 20 px in one frame: further than the lower lip's own
    // search reaches (2.5 × 6 px), within the chin's (0.15 IOD = 18 px here,
    // and the chin is found again from there on the next frame). Params::
    // jaw_floor follows the chin and searches the lip as far as the chin
    // moved and up to jaw_ratio times that.
    let (f, init) = sample();
    let split = init[fcp(4)][1].round() as usize;
    let run = |jaw_floor: f32| {
        let p = sender::Params { jaw_floor, ..sender::Params::default() };
        let mut t = Tracker::with_params(Method::Default, &f, &init, p);
        let mut last = init;
        for d in [0, 0, 20, 20, 20] {
            last = t.track(&jaw_dropped(&f, split, d)).0;
        }
        last[fcp(2)][1] - init[fcp(2)][1]
    };
    let open = run(sender::Params::default().jaw_floor);
    assert!((open - 20.0).abs() < 2.0, "lower lip {open} px below neutral, the jaw 20");
    // Without the chin the lip stays behind: the test exercises the jaw.
    let behind = run(0.0);
    assert!((behind - 20.0).abs() > 5.0, "without the jaw the lower lip is {behind} px below neutral");
}

/// `f` at twice the size, each pixel repeated 2×2: the 2×2 box of the
/// result is `f` again, bit for bit.
fn doubled(f: &Frame) -> Frame {
    let w = 2 * f.width;
    let data = (0..w * 2 * f.height).map(|i| f.data[(i / w / 2) * f.width + (i % w) / 2]).collect();
    Frame::new(w, 2 * f.height, data).unwrap()
}

#[test]
fn a_face_twice_the_size_is_tracked_one_octave_down() {
    // The sample's face (120 px between the eye corners) doubled is over
    // `face_iod`: it is tracked in frames halved back to the sample, so
    // every point is the sample's own track mapped up (pixel i's centre
    // 2i + 0.5), on every frame.
    let seq = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/sample/speech_salam"));
    let frames: Vec<Frame> = FrameSource::open(seq).unwrap().take(12).map(|f| f.unwrap()).collect();
    let init = load_init(&seq.join("fcp_init.json"), frames[0].width, frames[0].height).unwrap();
    let init2 = init.map(|q| [2.0 * q[0] + 0.5, 2.0 * q[1] + 0.5]);
    let worst = |face_iod: f32| {
        let p = sender::Params { face_iod, ..sender::Params::default() };
        let mut small = Tracker::with_params(Method::Default, &frames[0], &init, p);
        let mut big = Tracker::with_params(Method::Default, &doubled(&frames[0]), &init2, p);
        let mut e = 0f32;
        for f in &frames[1..] {
            let (a, _) = small.track(f);
            let (b, _) = big.track(&doubled(f));
            for (a, b) in a.iter().zip(&b) {
                e = e.max((2.0 * a[0] + 0.5 - b[0]).abs()).max((2.0 * a[1] + 0.5 - b[1]).abs());
            }
        }
        e
    };
    let e = worst(200.0);
    assert!(e < 1e-3, "the doubled face's points are {e} px off the sample's, doubled");
    // Tracked at full size instead, the doubled face gives other points:
    // the comparison above can fail.
    assert!(worst(0.0) > 0.01, "without halving the tracks would not differ");
}
