//! `salam init`: find the face in a frame and write its 29 FCPs as
//! `face.json`, so a user with a camera and no points file can start; with
//! `--edit`, a local page to check the points and drag any that are off.

use anyhow::{Context, bail};
use fap::schema::FcpSet;
use sender::input::{Frame, FrameSource};
use std::io::Write;
use std::path::{Path, PathBuf};

/// Shown under `salam init --help`.
const AFTER_HELP: &str = "\
The face is found by SeetaFace's frontal detector (built in), the 29 points
are placed by the built-in shape model and refined on the image. A frame with
no face, or several and no --face N, is an error. With --edit the frame and the
points open in a page at http://127.0.0.1:PORT/ ; drag a point, press Save, and
face.json is written (the page's Save can be pressed any number of times;
Ctrl-C ends it).";

/// Arguments of `salam init`.
#[derive(clap::Args)]
#[command(after_help = AFTER_HELP)]
pub struct Args {
    /// A sequence folder, frame folder or .y4m file, or one PNG/JPEG image.
    input: PathBuf,
    /// Where the points go (fcp29 JSON, the fcp_init.json layout).
    #[arg(long)]
    out: PathBuf,
    /// Which face when the frame has several (1 = leftmost).
    #[arg(long)]
    face: Option<usize>,
    /// Which frame of a sequence (1-based).
    #[arg(long, default_value_t = 1)]
    frame: usize,
    /// Serve a page to check and drag the points; Save writes --out.
    #[arg(long)]
    edit: bool,
    /// Start the page from these points instead of finding the face
    /// (e.g. to correct an existing face.json).
    #[arg(long, requires = "edit")]
    points: Option<PathBuf>,
    /// The page's address (port 0 = any free port; the URL is printed).
    #[arg(long, default_value = "127.0.0.1:0")]
    addr: String,
}

fn is_image(p: &Path) -> bool {
    matches!(
        p.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase).as_deref(),
        Some("png" | "jpg" | "jpeg")
    )
}

/// Frame `k` (1-based) of a sequence, or the image itself.
pub fn read_frame(input: &Path, k: usize) -> anyhow::Result<Frame> {
    if input.is_file() && is_image(input) {
        return Ok(sender::input::decode_image(input)?);
    }
    let mut src = FrameSource::open(input)?;
    let k = k.max(1);
    match src.nth(k - 1) {
        Some(f) => Ok(f?),
        None => bail!("{}: has no frame {k}", input.display()),
    }
}

/// Runs `salam init`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let frame = read_frame(&args.input, args.frame)?;
    let points = match &args.points {
        Some(p) => sender::init::load_init(p, frame.width, frame.height)?,
        None => {
            let start = std::time::Instant::now();
            let p = sender::auto_init(&frame, args.face)
                .with_context(|| format!("{} frame {}", args.input.display(), args.frame))?;
            eprintln!("face found and fitted in {:.0} ms", start.elapsed().as_secs_f64() * 1e3);
            p
        }
    };
    write_points(&args.out, &points)?;
    eprintln!("29 points -> {}", args.out.display());
    if args.edit {
        edit(&args.addr, &frame, points, &args.out)?;
    }
    Ok(())
}

fn write_points(out: &Path, p: &FcpSet) -> anyhow::Result<()> {
    std::fs::write(out, sender::init::to_fcp29_json(p))
        .with_context(|| format!("{}: cannot write", out.display()))
}

/// The editing page (plain HTML + JS, no build step).
const PAGE: &str = include_str!("../../../../web/edit.html");

/// What the edit page's routes share.
struct EditState {
    png: Vec<u8>,
    names: Vec<String>,
    points: std::sync::Mutex<FcpSet>,
    size: (usize, usize),
    out: PathBuf,
}

/// Serves the page, the frame as PNG, the points, and Save (axum, as the
/// relay is) until Ctrl-C.
fn edit(addr: &str, frame: &Frame, points: FcpSet, out: &Path) -> anyhow::Result<()> {
    use axum::routing::{get, post};
    let state = std::sync::Arc::new(EditState {
        png: frame_png(frame)?,
        names: fap::schema::Schema::get().points.iter().map(|p| p.name.clone()).collect(),
        points: std::sync::Mutex::new(points),
        size: (frame.width, frame.height),
        out: out.to_path_buf(),
    });
    let app = axum::Router::new()
        .route(
            "/",
            get(|| async { reply(StatusCode::OK, "text/html; charset=utf-8", PAGE.as_bytes().to_vec()) }),
        )
        .route(
            "/frame.png",
            get(|State(s): State<Arc<EditState>>| async move {
                reply(StatusCode::OK, "image/png", s.png.clone())
            }),
        )
        .route("/points.json", get(points_json))
        .route("/save", post(save))
        .layer(axum::extract::DefaultBodyLimit::max(MAX_BODY))
        .with_state(state);
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("starting the async runtime")?;
    rt.block_on(async move {
        let listener = tokio::net::TcpListener::bind(addr)
            .await
            .with_context(|| format!("--addr {addr}: cannot listen"))?;
        println!("edit the points at http://{}/ (Save writes {})", listener.local_addr()?, out.display());
        std::io::stdout().flush()?;
        axum::serve(listener, app).with_graceful_shutdown(super::serve::shutdown_signal()).await?;
        Ok(())
    })
}

use axum::extract::State;
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};
use std::sync::Arc;

/// A reply the page never caches (the points change under it).
fn reply(status: StatusCode, ctype: &'static str, body: Vec<u8>) -> Response {
    (status, [(header::CONTENT_TYPE, ctype), (header::CACHE_CONTROL, "no-store")], body).into_response()
}

async fn points_json(State(s): State<Arc<EditState>>) -> Response {
    let points = *s.points.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
    let body =
        serde_json::json!({"names": s.names, "points": points.to_vec(), "out": s.out.display().to_string()});
    reply(StatusCode::OK, "application/json", body.to_string().into_bytes())
}

async fn save(State(s): State<Arc<EditState>>, body: axum::body::Bytes) -> Response {
    match parse_save(&body, s.size) {
        Ok(p) => {
            if let Err(e) = write_points(&s.out, &p) {
                return reply(StatusCode::INTERNAL_SERVER_ERROR, "text/plain", format!("{e:#}").into_bytes());
            }
            *s.points.lock().unwrap_or_else(std::sync::PoisonError::into_inner) = p;
            eprintln!("saved 29 points -> {}", s.out.display());
            reply(StatusCode::OK, "text/plain", b"saved".to_vec())
        }
        Err(e) => reply(StatusCode::BAD_REQUEST, "text/plain", e.into_bytes()),
    }
}

fn frame_png(f: &Frame) -> anyhow::Result<Vec<u8>> {
    let px: Vec<u8> = f.data.iter().map(|v| v.clamp(0.0, 255.0) as u8).collect();
    let img = image::GrayImage::from_raw(f.width as u32, f.height as u32, px).context("frame size")?;
    let mut buf = std::io::Cursor::new(Vec::new());
    img.write_to(&mut buf, image::ImageFormat::Png)?;
    Ok(buf.into_inner())
}

/// Largest Save body accepted: 29 points are ~1 kB.
const MAX_BODY: usize = 64 * 1024;

/// The page's Save body: `{"points": 29 × [x, y]}`, checked like any init file.
fn parse_save(body: &[u8], (width, height): (usize, usize)) -> Result<FcpSet, String> {
    #[derive(serde::Deserialize)]
    struct Save {
        points: Vec<[f32; 2]>,
    }
    let s: Save = serde_json::from_slice(body).map_err(|e| format!("not a points list: {e}"))?;
    let p: FcpSet = s.points.try_into().map_err(|v: Vec<_>| format!("{} points, expected 29", v.len()))?;
    sender::init::validate(&p, width, height)?;
    Ok(p)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn save_body_is_checked() {
        let f = (100, 80);
        let ok = serde_json::json!({"points": vec![[10.0, 20.0]; 29]}).to_string();
        assert_eq!(parse_save(ok.as_bytes(), f).unwrap()[28], [10.0, 20.0]);
        let few = serde_json::json!({"points": vec![[10.0, 20.0]; 3]}).to_string();
        assert!(parse_save(few.as_bytes(), f).unwrap_err().contains("3 points"));
        let out = serde_json::json!({"points": vec![[500.0, 20.0]; 29]}).to_string();
        assert!(parse_save(out.as_bytes(), f).unwrap_err().contains("outside"));
        assert!(parse_save(b"nonsense", f).is_err());
    }
}
