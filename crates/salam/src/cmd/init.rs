//! `salam init`: find the face in a frame and write its 29 FCPs as
//! `face.json`, so a user with a camera and no points file can start; with
//! `--edit`, a local page to check the points and drag any that are off.

use anyhow::{Context, bail};
use fap::schema::FcpSet;
use sender::input::{Frame, FrameSource};
use std::io::{BufRead, BufReader, Read, Write};
use std::net::{TcpListener, TcpStream};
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

/// Serves the page, the frame as PNG, the points, and Save, one request at
/// a time (one user on their own machine), until the process is stopped.
fn edit(addr: &str, frame: &Frame, points: FcpSet, out: &Path) -> anyhow::Result<()> {
    let listener = TcpListener::bind(addr).with_context(|| format!("--addr {addr}: cannot listen"))?;
    let png = frame_png(frame)?;
    let names: Vec<&str> = fap::schema::Schema::get().points.iter().map(|p| p.name.as_str()).collect();
    let mut points = points;
    println!("edit the points at http://{}/ (Save writes {})", listener.local_addr()?, out.display());
    std::io::stdout().flush()?;
    for conn in listener.incoming() {
        let Ok(mut conn) = conn else { continue };
        // A broken request from the browser must not end the session.
        if let Err(e) = serve_one(&mut conn, &png, &names, &mut points, frame, out) {
            tracing::warn!("edit page request: {e:#}");
        }
    }
    Ok(())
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

fn serve_one(
    conn: &mut TcpStream,
    png: &[u8],
    names: &[&str],
    points: &mut FcpSet,
    frame: &Frame,
    out: &Path,
) -> anyhow::Result<()> {
    conn.set_read_timeout(Some(std::time::Duration::from_secs(5)))?;
    let mut r = BufReader::new(conn.try_clone()?);
    let mut line = String::new();
    r.read_line(&mut line)?;
    let mut parts = line.split_whitespace();
    let (method, path) = (parts.next().unwrap_or(""), parts.next().unwrap_or(""));
    let mut len = 0usize;
    loop {
        let mut h = String::new();
        if r.read_line(&mut h)? == 0 || h.trim().is_empty() {
            break;
        }
        if let Some((k, v)) = h.split_once(':')
            && k.eq_ignore_ascii_case("content-length")
        {
            len = v.trim().parse().unwrap_or(0);
        }
    }
    let reply = |conn: &mut TcpStream, status: &str, ctype: &str, body: &[u8]| -> std::io::Result<()> {
        write!(
            conn,
            "HTTP/1.1 {status}\r\nContent-Type: {ctype}\r\nContent-Length: {}\r\nCache-Control: no-store\r\nConnection: close\r\n\r\n",
            body.len()
        )?;
        conn.write_all(body)
    };
    match (method, path) {
        ("GET", "/") => reply(conn, "200 OK", "text/html; charset=utf-8", PAGE.as_bytes())?,
        ("GET", "/frame.png") => reply(conn, "200 OK", "image/png", png)?,
        ("GET", "/points.json") => {
            let body = serde_json::json!({"names": names, "points": points.to_vec(), "out": out.display().to_string()});
            reply(conn, "200 OK", "application/json", body.to_string().as_bytes())?
        }
        ("POST", "/save") => {
            if len > MAX_BODY {
                return Ok(reply(conn, "413 Payload Too Large", "text/plain", b"too large")?);
            }
            let mut body = vec![0u8; len];
            r.read_exact(&mut body)?;
            match parse_save(&body, frame) {
                Ok(p) => {
                    write_points(out, &p)?;
                    *points = p;
                    eprintln!("saved 29 points -> {}", out.display());
                    reply(conn, "200 OK", "text/plain", b"saved")?
                }
                Err(e) => reply(conn, "400 Bad Request", "text/plain", e.as_bytes())?,
            }
        }
        _ => reply(conn, "404 Not Found", "text/plain", b"not found")?,
    }
    Ok(())
}

/// The page's Save body: `{"points": 29 × [x, y]}`, checked like any init file.
fn parse_save(body: &[u8], frame: &Frame) -> Result<FcpSet, String> {
    #[derive(serde::Deserialize)]
    struct Save {
        points: Vec<[f32; 2]>,
    }
    let s: Save = serde_json::from_slice(body).map_err(|e| format!("not a points list: {e}"))?;
    let p: FcpSet = s.points.try_into().map_err(|v: Vec<_>| format!("{} points, expected 29", v.len()))?;
    sender::init::validate(&p, frame.width, frame.height)?;
    Ok(p)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn save_body_is_checked() {
        let f = Frame::new(100, 80, vec![0.0; 8000]).unwrap();
        let ok = serde_json::json!({"points": vec![[10.0, 20.0]; 29]}).to_string();
        assert_eq!(parse_save(ok.as_bytes(), &f).unwrap()[28], [10.0, 20.0]);
        let few = serde_json::json!({"points": vec![[10.0, 20.0]; 3]}).to_string();
        assert!(parse_save(few.as_bytes(), &f).unwrap_err().contains("3 points"));
        let out = serde_json::json!({"points": vec![[500.0, 20.0]; 29]}).to_string();
        assert!(parse_save(out.as_bytes(), &f).unwrap_err().contains("outside"));
        assert!(parse_save(b"nonsense", &f).is_err());
    }
}
