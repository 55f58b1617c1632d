//! The shape of `report.json`: every key `salam eval` writes, as types, so
//! the file is stable and each key is documented once — here and in
//! `proto/REPORT.md` (a test checks every key written is listed there).
//! Rates are kbit/s (1000 bit/s), errors % of the inter-ocular distance.

use serde::Serialize;

/// Bumped when a key changes meaning or goes away (new keys do not bump it).
pub const REPORT_FORMAT: u32 = 1;

/// The whole report.
#[derive(Debug, Serialize)]
pub struct Report {
    /// [`REPORT_FORMAT`].
    pub format: u32,
    /// `salam` version that wrote it.
    pub salam_version: String,
    /// The DATA_DIR argument.
    pub data_dir: String,
    /// Wall-clock seconds the whole evaluation took.
    pub elapsed_s: f64,
    /// Worker threads the sequences ran on.
    pub threads: usize,
    /// What was measured and how.
    pub settings: Settings,
    /// One entry per sequence found, sorted by path.
    pub sequences: Vec<SequenceEntry>,
    /// Names of the sequences that failed (their errors are in `sequences`).
    pub failed: Vec<String>,
    /// Means over the sequences that were measured, per kind.
    pub overall: Overall,
}

/// The settings of a run.
#[derive(Debug, Clone, Serialize)]
pub struct Settings {
    /// `--frames`: at most this many frames per sequence (None: all).
    pub frames_limit: Option<usize>,
    /// The qscale values of the rate–distortion curve (the default is the codec's).
    pub qscales: Vec<u16>,
    /// The codec's default qscale (the point every other figure uses).
    pub default_qscale: u16,
    /// The `--max-delay` values (ms) of the live wire-rate curve.
    pub max_delays_ms: Vec<f64>,
    /// Face-region dilation for PSNR/SSIM, fraction of the IOD.
    pub face_dilate_iod: f32,
    /// The H.264 baseline's settings.
    pub h264: H264Settings,
}

/// How the H.264 baseline ran (or why it did not).
#[derive(Debug, Clone, Serialize)]
pub struct H264Settings {
    /// ffmpeg with libx264 was found and used.
    pub available: bool,
    /// Why not, when it was not (e.g. "ffmpeg not on PATH").
    pub note: Option<String>,
    /// x264 CRF values tried at each frame size.
    pub crfs: Vec<u32>,
    /// Frame-size factors tried (1 = full size; 0.5 = half width and height,
    /// scaled back up with bicubic before scoring).
    pub scales: Vec<f64>,
    /// x264 preset.
    pub preset: String,
}

/// One sequence: its result, or the error that stopped it.
#[derive(Debug, Serialize)]
pub struct SequenceEntry {
    /// Folder name.
    pub name: String,
    /// Folder path.
    pub path: String,
    /// The parent folder's name (`synth`, `real`, …).
    pub kind: String,
    /// Why the sequence could not be measured; None when it was.
    pub error: Option<String>,
    /// The measurements; None when `error` is set.
    pub result: Option<SequenceResult>,
}

/// Everything measured on one sequence.
#[derive(Debug, Serialize)]
pub struct SequenceResult {
    /// Frames measured.
    pub frames: usize,
    /// Frame rate.
    pub fps: f64,
    /// Frame width, px.
    pub width: u32,
    /// Frame height, px.
    pub height: u32,
    /// The reference file scored against (`fcp_gt.json`, `landmarks_ref.json`), or None.
    pub reference: Option<String>,
    /// FCP ids `meta.json` marks `reference_unreliable` (never scored).
    pub unscored_points: Vec<usize>,
    /// Tracking accuracy and speed.
    pub tracking: Tracking,
    /// Rates and coding error at the default settings.
    pub coding: Coding,
    /// The rate–distortion curves.
    pub rd: RateDistortion,
    /// Texture-mode fidelity of the default live stream.
    pub rendering: Rendering,
    /// The H.264 baseline (None when ffmpeg is unavailable).
    pub h264: Option<H264>,
    /// The original / cartoon / texture strip, relative to the report folder.
    pub strip_png: String,
}

/// Tracking accuracy of each method (None without a reference).
#[derive(Debug, Serialize)]
pub struct Tracking {
    /// The default tracker on a file (zero-phase smoothed), what `salam track` writes.
    pub default: Option<Accuracy>,
    /// The default tracker frame by frame, what `salam send` tracks.
    pub live: Option<Accuracy>,
    /// The seed paper's method (`--method paper`).
    pub paper: Option<Accuracy>,
    /// Live tracking speed, frames per second, including JPEG decoding.
    pub live_frames_per_s: f64,
}

/// One track scored against the reference.
#[derive(Debug, Serialize)]
pub struct Accuracy {
    /// Mean NME over the tracked points and frames 2..N.
    pub nme: f32,
    /// NME of the last scored frame.
    pub final_nme: f32,
    /// Frames scored.
    pub scored_frames: usize,
    /// Frames with any scored point over 10 % IOD.
    pub failure_frames: usize,
    /// `failure_frames` as % of `scored_frames`.
    pub failure_pct: f32,
    /// Mean NME per region (None when the region's points are all unscored).
    pub regions: Regions,
    /// NME of each frame (index k = frame k+1; None = not scored).
    pub per_frame: Vec<Option<f32>>,
}

/// NME per face region.
#[derive(Debug, Serialize)]
pub struct Regions {
    /// Points 1, 2, 3, 23.
    pub mouth: Option<f32>,
    /// Points 6, 7, 24, 25.
    pub eyes: Option<f32>,
    /// Points 10, 11, 28, 29.
    pub brows: Option<f32>,
    /// Point 22.
    pub nose: Option<f32>,
}

/// The file encoder on the file track and the live encoder on the live track.
#[derive(Debug, Serialize)]
pub struct Coding {
    /// `salam encode` (whole-clip look-ahead, 16 frames per packet).
    pub file: Rates,
    /// `salam send` (default look-ahead, one frame per message).
    pub live: Rates,
}

/// What one encoder run costs and how far its decode is from its input.
#[derive(Debug, Clone, Serialize)]
pub struct Rates {
    /// Entropy-coded FAP payload.
    pub payload_kbps: f64,
    /// Packet envelopes around the payload (envelope bytes only).
    pub envelope_kbps: f64,
    /// The whole `.salam` file (header, packets, container framing).
    pub file_kbps: f64,
    /// On the link: packets + websocket/TCP/IPv4/Ethernet headers per message.
    pub wire_kbps: f64,
    /// Mean decoded-vs-input distance of the tracked points, % IOD.
    pub error_mean_pct_iod: f64,
    /// Largest such distance.
    pub error_max_pct_iod: f64,
    /// Messages sent (frame packets and keep-alives).
    pub messages: u64,
    /// Payload bits of each frame (index k = frame k+1; 0 = not sent).
    pub bits_per_frame: Vec<u32>,
}

/// Rate–distortion curves.
#[derive(Debug, Serialize)]
pub struct RateDistortion {
    /// Over qscale: both encoders' rates and coding error, and the live
    /// stream's texture-mode fidelity.
    pub qscale: Vec<QscalePoint>,
    /// The live encoder at each `--max-delay` (frames per packet).
    pub max_delay: Vec<DelayPoint>,
}

/// One qscale.
#[derive(Debug, Serialize)]
pub struct QscalePoint {
    /// The quantiser scale.
    pub qscale: u16,
    /// File encoder payload.
    pub file_payload_kbps: f64,
    /// File encoder coding error (mean).
    pub file_error_mean_pct_iod: f64,
    /// Live encoder payload.
    pub live_payload_kbps: f64,
    /// Live encoder coding error (mean).
    pub live_error_mean_pct_iod: f64,
    /// The live stream's every byte (header, keyframe, envelopes, payload).
    pub live_stream_kbps: f64,
    /// Texture-mode face-region SSIM of the live stream.
    pub ssim: f64,
    /// Texture-mode face-region PSNR, dB.
    pub psnr_db: f64,
}

/// One batching delay.
#[derive(Debug, Serialize)]
pub struct DelayPoint {
    /// `--max-delay`, ms.
    pub max_delay_ms: f64,
    /// Frames per packet it gives.
    pub frames_per_packet: u8,
    /// Payload.
    pub payload_kbps: f64,
    /// Envelopes.
    pub envelope_kbps: f64,
    /// On the link.
    pub wire_kbps: f64,
    /// Messages sent.
    pub messages: u64,
}

/// Texture-mode renders of the decoded live stream (warping its JPEG
/// keyframe) against the real frames 2..N, over the face region (convex
/// hull of the reference FCPs — the tracked ones where there is none —
/// dilated by `settings.face_dilate_iod`).
#[derive(Debug, Clone, Serialize)]
pub struct Rendering {
    /// Mean face-region PSNR, dB.
    pub psnr_db: f64,
    /// Mean face-region SSIM.
    pub ssim: f64,
    /// The keyframe image's bytes (sent once).
    pub keyframe_bytes: u64,
    /// The stream's every byte: header, keyframe, frame packets, keep-alives, end.
    pub stream_bytes: u64,
    /// Frame payload bytes.
    pub payload_bytes: u64,
}

/// The H.264 baseline.
#[derive(Debug, Serialize)]
pub struct H264 {
    /// Every encode tried.
    pub runs: Vec<H264Run>,
    /// The cheapest H.264 at our SSIM, against our frame payload (H.264
    /// without its first IDR access unit).
    pub vs_payload: Option<H264Match>,
    /// The same, whole streams: H.264 with its IDR against our stream with
    /// header, keyframe and envelopes.
    pub vs_stream: Option<H264Match>,
}

/// One ffmpeg/libx264 encode, scored like our renders.
#[derive(Debug, Clone, Serialize)]
pub struct H264Run {
    /// Frame-size factor.
    pub scale: f64,
    /// Encoded width, px.
    pub width: u32,
    /// Encoded height, px.
    pub height: u32,
    /// x264 CRF.
    pub crf: u32,
    /// Whole elementary stream (x264's SEI banner removed).
    pub total_bytes: u64,
    /// Without the first (IDR) access unit.
    pub steady_bytes: u64,
    /// `total_bytes` as a rate.
    pub kbps: f64,
    /// `steady_bytes` as a rate.
    pub steady_kbps: f64,
    /// Face-region SSIM after scaling back to full size.
    pub ssim: f64,
    /// Face-region PSNR, dB.
    pub psnr_db: f64,
}

/// The H.264 rate that matches our SSIM, and how many times ours it is.
#[derive(Debug, Clone, Serialize)]
pub struct H264Match {
    /// The frame-size factor of the cheapest match.
    pub scale: f64,
    /// H.264 kbit/s at our SSIM (log-linear between the bracketing CRFs).
    pub h264_kbps: f64,
    /// Our kbit/s it is compared with.
    pub ours_kbps: f64,
    /// `h264_kbps / ours_kbps`.
    pub ratio: f64,
    /// `interpolated`; `at_most` (even the cheapest encode at that size was
    /// better: the ratio is an upper bound); `above_range` (no encode
    /// reached our SSIM: the best one's rate, a lower bound).
    pub bound: String,
}

/// Means over the measured sequences.
#[derive(Debug, Serialize)]
pub struct Overall {
    /// Sequences measured.
    pub measured: usize,
    /// Sequences that failed.
    pub failed: usize,
    /// Every measured sequence.
    pub all: Summary,
    /// Per kind (`synth`, `real`, …), sorted by kind.
    pub by_kind: Vec<KindSummary>,
}

/// A [`Summary`] of one kind of sequence.
#[derive(Debug, Serialize)]
pub struct KindSummary {
    /// The kind (parent folder name).
    pub kind: String,
    /// Its means.
    pub summary: Summary,
}

/// Means (ratios: medians) of the headline figures; None when no sequence had one.
#[derive(Debug, Default, Serialize)]
pub struct Summary {
    /// Sequences in it.
    pub sequences: usize,
    /// Default tracker NME.
    pub nme_default: Option<f64>,
    /// Paper method NME.
    pub nme_paper: Option<f64>,
    /// Default tracker failed frames, %.
    pub failure_pct_default: Option<f64>,
    /// Paper method failed frames, %.
    pub failure_pct_paper: Option<f64>,
    /// File encoder payload.
    pub file_payload_kbps: Option<f64>,
    /// Live encoder payload.
    pub live_payload_kbps: Option<f64>,
    /// Live encoder on the link.
    pub live_wire_kbps: Option<f64>,
    /// File encoder coding error (mean).
    pub file_error_mean_pct_iod: Option<f64>,
    /// Live encoder coding error (mean).
    pub live_error_mean_pct_iod: Option<f64>,
    /// Texture-mode SSIM.
    pub ssim: Option<f64>,
    /// Texture-mode PSNR, dB.
    pub psnr_db: Option<f64>,
    /// Median H.264 ÷ our payload at equal SSIM.
    pub h264_ratio_vs_payload_median: Option<f64>,
    /// Median H.264 ÷ our whole stream at equal SSIM.
    pub h264_ratio_vs_stream_median: Option<f64>,
}
