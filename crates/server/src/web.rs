//! The browser receiver's files (`web/` at the repository root), embedded in
//! the binary so `salam serve` alone serves a working viewer: `/` (join
//! form), `/room/{room}` (viewer) and `/web/{file}` (ES modules, styles).
//!
//! Every response carries a Content-Security-Policy that allows only this
//! origin's scripts and websocket (no inline script, no CDN), and an ETag
//! with `Cache-Control: no-cache`: browsers revalidate on every load (cheap,
//! a 304) so a new binary's files are never mixed with old cached ones.

use axum::Router;
use axum::extract::Path;
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::get;

/// The policy of every page and module: same-origin scripts, styles and
/// websocket; images from blobs (the keyframe); nothing may frame the page.
pub const CSP: &str = "default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self' blob:; \
connect-src 'self'; base-uri 'none'; form-action 'self'; frame-ancestors 'none'";

struct Asset {
    name: &'static str,
    body: &'static [u8],
}

macro_rules! assets {
    ($($name:literal),* $(,)?) => {
        &[$(Asset { name: $name, body: include_bytes!(concat!("../../../web/", $name)) }),*]
    };
}

/// Everything the page loads. `web/test/` and `package.json` are not served.
static ASSETS: &[Asset] = assets![
    "index.html",
    "room.html",
    "style.css",
    "join.js",
    "viewer.js",
    "postcard.js",
    "envelope.js",
    "bank.js",
    "range.js",
    "channels.js",
    "codec.js",
    "mapping.js",
    "geom.js",
    "triangulate.js",
    "model.js",
    "render.js",
    "palette.js",
    "tile.js",
    "voice.js",
    "playout.js",
];

fn content_type(name: &str) -> &'static str {
    match name.rsplit('.').next() {
        Some("html") => "text/html; charset=utf-8",
        Some("js") => "text/javascript; charset=utf-8",
        Some("css") => "text/css; charset=utf-8",
        _ => "application/octet-stream",
    }
}

/// FNV-1a of the body: a stable validator that changes with the file.
fn etag(body: &[u8]) -> String {
    let h =
        body.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| (h ^ u64::from(b)).wrapping_mul(0x100_0000_01b3));
    format!("\"{h:016x}\"")
}

/// Total bytes of the embedded files (the page weight before the keyframe).
pub fn page_bytes() -> usize {
    ASSETS.iter().map(|a| a.body.len()).sum()
}

/// Each asset gzipped once (same order as [`ASSETS`]): the page is a
/// quarter of its size on the wire, which on a thin link is most of the
/// time to the first picture.
fn gzipped(i: usize) -> &'static [u8] {
    static GZ: std::sync::OnceLock<Vec<Vec<u8>>> = std::sync::OnceLock::new();
    let all = GZ.get_or_init(|| {
        ASSETS
            .iter()
            .map(|a| {
                use std::io::Write;
                let mut e = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::best());
                // Writing to a Vec cannot fail; an empty body would only cost the plain copy.
                let _ = e.write_all(a.body);
                e.finish().unwrap_or_default()
            })
            .collect()
    });
    all.get(i).map_or(&[], Vec::as_slice)
}

/// Whether the request's `Accept-Encoding` takes gzip.
fn takes_gzip(req: &HeaderMap) -> bool {
    req.get_all(header::ACCEPT_ENCODING).iter().filter_map(|v| v.to_str().ok()).any(|v| {
        v.split(',').any(|e| {
            let mut parts = e.split(';');
            let name = parts.next().unwrap_or("").trim();
            let q0 = parts.any(|p| {
                p.trim().strip_prefix("q=").is_some_and(|q| q.trim().parse::<f32>().is_ok_and(|q| q == 0.0))
            });
            name.eq_ignore_ascii_case("gzip") && !q0
        })
    })
}

fn serve_asset(name: &str, req: &HeaderMap) -> Response {
    let Some(i) = ASSETS.iter().position(|a| a.name == name) else {
        return (StatusCode::NOT_FOUND, "not found\n").into_response();
    };
    let a = &ASSETS[i];
    let gz = takes_gzip(req).then(|| gzipped(i)).filter(|b| !b.is_empty());
    // The two encodings are two representations: each its own validator.
    let tag = if gz.is_some() { etag(a.body).replace('"', "") } else { etag(a.body) };
    let tag = if gz.is_some() { format!("\"{tag}-gz\"") } else { tag };
    let mut h = HeaderMap::new();
    h.insert(header::CONTENT_TYPE, HeaderValue::from_static(content_type(a.name)));
    h.insert(header::CONTENT_SECURITY_POLICY, HeaderValue::from_static(CSP));
    h.insert(header::CACHE_CONTROL, HeaderValue::from_static("no-cache"));
    h.insert(header::X_CONTENT_TYPE_OPTIONS, HeaderValue::from_static("nosniff"));
    h.insert(header::REFERRER_POLICY, HeaderValue::from_static("no-referrer"));
    h.insert(header::VARY, HeaderValue::from_static("accept-encoding"));
    if let Ok(v) = HeaderValue::from_str(&tag) {
        h.insert(header::ETAG, v);
    }
    let fresh = req.get(header::IF_NONE_MATCH).and_then(|v| v.to_str().ok()).is_some_and(|v| v == tag);
    if fresh {
        return (StatusCode::NOT_MODIFIED, h).into_response();
    }
    match gz {
        Some(body) => {
            h.insert(header::CONTENT_ENCODING, HeaderValue::from_static("gzip"));
            (h, body).into_response()
        }
        None => (h, a.body).into_response(),
    }
}

/// The page routes (merged into the relay's router).
pub fn routes<S: Clone + Send + Sync + 'static>() -> Router<S> {
    Router::new()
        .route("/", get(|h: HeaderMap| async move { serve_asset("index.html", &h) }))
        .route(
            "/room/{room}",
            get(|Path(room): Path<String>, h: HeaderMap| async move {
                if crate::app::valid_room(&room) {
                    serve_asset("room.html", &h)
                } else {
                    (StatusCode::BAD_REQUEST, format!("{}\n", crate::app::ROOM_RULE)).into_response()
                }
            }),
        )
        // Browsers ask for it on every page; there is none, and a 404 would only fill logs.
        .route("/favicon.ico", get(|| async { StatusCode::NO_CONTENT }))
        .route("/web/{file}", get(|Path(f): Path<String>, h: HeaderMap| async move { serve_asset(&f, &h) }))
}

/// Whether a websocket upgrade's `Origin` may connect: absent (native
/// clients send none; every browser does), the relay's own origin
/// (`http(s)://` + the request's `Host`), or one of `allowed`.
pub fn origin_allowed(origin: Option<&str>, host: Option<&str>, allowed: &[String]) -> bool {
    let Some(o) = origin else { return true };
    let o = o.trim_end_matches('/');
    if let Some(h) = host
        && (o.strip_prefix("http://") == Some(h) || o.strip_prefix("https://") == Some(h))
    {
        return true;
    }
    allowed.iter().any(|a| a.trim_end_matches('/').eq_ignore_ascii_case(o))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn origins() {
        let allow = vec!["https://app.example".to_string()];
        assert!(origin_allowed(None, Some("127.0.0.1:8080"), &[]));
        assert!(origin_allowed(Some("http://127.0.0.1:8080"), Some("127.0.0.1:8080"), &[]));
        assert!(!origin_allowed(Some("http://127.0.0.1:9999"), Some("127.0.0.1:8080"), &[]));
        assert!(!origin_allowed(Some("null"), Some("127.0.0.1:8080"), &[]));
        assert!(!origin_allowed(Some("http://evil.example"), None, &[]));
        assert!(origin_allowed(Some("https://app.example"), Some("127.0.0.1:8080"), &allow));
        assert!(!origin_allowed(Some("https://app.example.evil"), Some("127.0.0.1:8080"), &allow));
    }

    #[test]
    fn every_asset_has_a_type_and_the_pages_exist() {
        for a in ASSETS {
            assert_ne!(content_type(a.name), "application/octet-stream", "{}", a.name);
        }
        assert!(
            ASSETS.iter().any(|a| a.name == "room.html") && ASSETS.iter().any(|a| a.name == "index.html")
        );
        assert_ne!(etag(b"a"), etag(b"b"));
    }

    #[test]
    fn every_module_a_page_imports_is_served() {
        // A module left out of ASSETS is a 404 only the browser sees (voice.js once was).
        for a in ASSETS.iter().filter(|a| a.name.ends_with(".js")) {
            let text = std::str::from_utf8(a.body).unwrap();
            for part in text.split("from './").skip(1) {
                let name = part.split('\'').next().unwrap();
                assert!(
                    ASSETS.iter().any(|b| b.name == name),
                    "{} imports {name}, which is not served",
                    a.name
                );
            }
        }
    }

    #[test]
    fn gzip_is_served_when_asked_and_decodes_to_the_file() {
        use std::io::Read;
        let mut req = HeaderMap::new();
        assert!(!takes_gzip(&req));
        req.insert(header::ACCEPT_ENCODING, HeaderValue::from_static("gzip;q=0, br"));
        assert!(!takes_gzip(&req), "q=0 refuses it");
        req.insert(header::ACCEPT_ENCODING, HeaderValue::from_static("br, GZIP;q=0.8"));
        assert!(takes_gzip(&req));
        for (i, a) in ASSETS.iter().enumerate() {
            let mut back = Vec::new();
            flate2::read::GzDecoder::new(gzipped(i)).read_to_end(&mut back).unwrap();
            assert_eq!(back, a.body, "{}", a.name);
        }
        let total: usize = (0..ASSETS.len()).map(|i| gzipped(i).len()).sum();
        assert!(total * 2 < page_bytes(), "gzip {total} of {} B", page_bytes());
    }
}
