//! Rendering a posed [`Mesh`]: the cartoon model (shaded regions, irises,
//! optional wireframe, like the paper's Fig. 7), texture mode (the keyframe
//! warped piecewise-affinely, a photo-real head for a few bits per frame)
//! and the side-by-side view with the tracked points.

use crate::model::{Mesh, Region};
use crate::palette::Palette;
use crate::raster::{self, Accum};
use fap::{FcpSet, Point};
use image::{DynamicImage, RgbImage};
use std::collections::HashSet;

/// Options shared by the renderers.
#[derive(Debug, Clone, PartialEq)]
pub struct RenderOptions {
    /// Draw the triangle edges over the result.
    pub wireframe: bool,
    /// Colour of the wireframe.
    pub wire_colour: [u8; 3],
    /// Grey level of the mouth cavity in texture mode (the keyframe has no
    /// texture for the inside of a closed mouth).
    pub cavity: u8,
    /// The cartoon's region colours: the keyframe's tones when there is one.
    pub palette: Palette,
}

impl Default for RenderOptions {
    fn default() -> Self {
        RenderOptions { wireframe: false, wire_colour: [30, 30, 30], cavity: 60, palette: Palette::default() }
    }
}

/// Stock colour of a region in the cartoon (when no keyframe gives its tones).
pub fn region_colour(r: Region) -> [u8; 3] {
    match r {
        Region::Background => [52, 60, 78],
        Region::Skin => [238, 190, 160],
        Region::Nose => [226, 172, 142],
        Region::UpperLip => [178, 70, 82],
        Region::LowerLip => [198, 88, 98],
        Region::MouthInside => [72, 18, 28],
        Region::EyeWhite => [246, 244, 238],
        Region::Brow => [86, 58, 40],
    }
}

const IRIS: [u8; 3] = [84, 120, 160];
const PUPIL: [u8; 3] = [18, 18, 24];

fn mix(a: [u8; 3], b: [u8; 3], t: f32) -> [u8; 3] {
    let t = t.clamp(0.0, 1.0);
    [0, 1, 2].map(|c| (f32::from(a[c]) + (f32::from(b[c]) - f32::from(a[c])) * t + 0.5) as u8)
}

/// A plane `f(x, y) = a*x + b*y + c` through three values at three points.
fn plane(v: [Point; 3], f: [f32; 3]) -> Option<[f32; 3]> {
    let d = (v[1][0] - v[0][0]) * (v[2][1] - v[0][1]) - (v[2][0] - v[0][0]) * (v[1][1] - v[0][1]);
    if d.abs() < 1e-12 || !d.is_finite() {
        return None;
    }
    let (d1, d2) = (f[1] - f[0], f[2] - f[0]);
    let a = (d1 * (v[2][1] - v[0][1]) - d2 * (v[1][1] - v[0][1])) / d;
    let b = (d2 * (v[1][0] - v[0][0]) - d1 * (v[2][0] - v[0][0])) / d;
    Some([a, b, f[0] - a * v[0][0] - b * v[0][1]])
}

fn tri(mesh: &Mesh, t: [u16; 3]) -> [Point; 3] {
    t.map(|i| mesh.vertices[usize::from(i)])
}

/// Renders the cartoon model at `width` x `height` (the mesh is scaled from
/// its own frame size): skin, nose, lips and mouth Gouraud-shaded, eye whites
/// with irises and pupils clipped by the lids, brows, and the background.
pub fn cartoon(mesh: &Mesh, width: u32, height: u32, opts: &RenderOptions) -> RgbImage {
    let mesh =
        if (width, height) == (mesh.width, mesh.height) { mesh.clone() } else { mesh.scaled(width, height) };
    let topo = &mesh.topology;
    let mut acc = Accum::new(width, height);
    for (t, &region) in topo.triangles.iter().zip(&topo.regions) {
        let v = tri(&mesh, *t);
        let base = opts.palette.colour(region);
        match region {
            Region::EyeWhite => {
                let irises = mesh.irises;
                acc.fill(v, |x, y| {
                    let i = irises
                        .iter()
                        .min_by(|a, b| {
                            let da = (a.centre[0] - x).powi(2) + (a.centre[1] - y).powi(2);
                            let db = (b.centre[0] - x).powi(2) + (b.centre[1] - y).powi(2);
                            da.total_cmp(&db)
                        })
                        .copied()
                        .unwrap_or(irises[0]);
                    let d = ((i.centre[0] - x).powi(2) + (i.centre[1] - y).powi(2)).sqrt();
                    let c = mix(base, IRIS, i.radius - d + 0.5);
                    mix(c, PUPIL, i.radius * 0.42 - d + 0.5)
                });
            }
            Region::Background => {
                // A vertical gradient: one colour per row, cached across the row.
                let h = height.max(1) as f32;
                let mut row = (f32::NAN, base);
                acc.fill(v, |_, y| {
                    if row.0 != y {
                        row = (y, mix(base, [24, 28, 38], y / h));
                    }
                    row.1
                });
            }
            _ => {
                let s = t.map(|i| topo.shade[usize::from(i)]);
                match plane(v, s) {
                    Some(pl) => acc.fill(v, |x, y| {
                        let k = (pl[0] * x + pl[1] * y + pl[2]).clamp(0.0, 1.0);
                        base.map(|c| (f32::from(c) * k) as u8)
                    }),
                    None => acc.fill(v, |_, _| base),
                }
            }
        }
    }
    let mut img = acc.to_image();
    if opts.wireframe {
        wireframe(&mut img, &mesh, opts.wire_colour);
    }
    img
}

/// Draws every mesh edge once.
pub fn wireframe(img: &mut RgbImage, mesh: &Mesh, colour: [u8; 3]) {
    let mut seen = HashSet::new();
    for t in &mesh.topology.triangles {
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            if seen.insert((a.min(b), a.max(b))) {
                raster::line(img, mesh.vertices[usize::from(a)], mesh.vertices[usize::from(b)], colour, 0.8);
            }
        }
    }
}

/// A keyframe prepared for fast bilinear sampling (grey or RGB).
#[derive(Debug, Clone)]
pub struct Texture {
    width: u32,
    height: u32,
    channels: usize,
    data: Vec<u8>,
}

impl Texture {
    /// Takes a decoded image; grey images stay one channel (the synth and
    /// real clips are grey), everything else becomes RGB.
    pub fn from_image(img: &DynamicImage) -> Self {
        match img {
            DynamicImage::ImageLuma8(g) => {
                Texture { width: g.width(), height: g.height(), channels: 1, data: g.as_raw().clone() }
            }
            other => {
                let rgb = other.to_rgb8();
                Texture { width: rgb.width(), height: rgb.height(), channels: 3, data: rgb.into_raw() }
            }
        }
    }

    /// Width in pixels.
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Height in pixels.
    pub fn height(&self) -> u32 {
        self.height
    }

    /// Bilinear sample at a pixel position (clamped to the edges), with
    /// 8-bit fixed-point weights: this is the inner loop of texture mode.
    #[inline]
    pub(crate) fn sample(&self, x: f32, y: f32) -> [u8; 3] {
        let (w, h) = (self.width as usize, self.height as usize);
        let x = x.clamp(0.0, (w - 1) as f32);
        let y = y.clamp(0.0, (h - 1) as f32);
        let (x0, y0) = (x as usize, y as usize);
        let fx = ((x - x0 as f32) * 256.0) as u32;
        let fy = ((y - y0 as f32) * 256.0) as u32;
        let dx = usize::from(x0 + 1 < w);
        let dy = if y0 + 1 < h { w } else { 0 };
        let ch = self.channels;
        let i = y0 * w + x0;
        let d = &self.data;
        let mix = |a: u8, b: u8, c: u8, e: u8| {
            let top = u32::from(a) * (256 - fx) + u32::from(b) * fx;
            let bot = u32::from(c) * (256 - fx) + u32::from(e) * fx;
            ((top * (256 - fy) + bot * fy + 32768) >> 16) as u8
        };
        if ch == 1 {
            let v = mix(d[i], d[i + dx], d[i + dy], d[i + dy + dx]);
            [v; 3]
        } else {
            let (i, dx, dy) = (i * 3, dx * 3, dy * 3);
            [0, 1, 2].map(|c| mix(d[i + c], d[i + dx + c], d[i + dy + c], d[i + dy + dx + c]))
        }
    }
}

/// Texture mode: warps `keyframe` (the first frame, in which `neutral` was
/// built) onto the posed `mesh`, triangle by triangle with one affine map
/// each, at `width` x `height`. The mouth inside is painted as a cavity.
pub fn textured(
    mesh: &Mesh,
    neutral: &Mesh,
    keyframe: &Texture,
    width: u32,
    height: u32,
    opts: &RenderOptions,
) -> RgbImage {
    textured_with(mesh, neutral, keyframe, width, height, opts, &[])
}

/// Another picture for some triangles: an appearance patch of the mouth or
/// an eye (`crate::bank`) drawn instead of the keyframe there.
#[derive(Debug, Clone, Copy)]
pub struct Overlay<'a> {
    /// The picture.
    pub texture: &'a Texture,
    /// Per mesh vertex, where it lies in `texture` (its pixels).
    pub coords: &'a [Point],
    /// Per triangle, whether this overlay draws it.
    pub triangles: &'a [bool],
}

/// [`textured`] with `overlays` drawn over the triangles they claim (the
/// first claim wins; a claimed mouth inside is textured, not a cavity).
pub fn textured_with(
    mesh: &Mesh,
    neutral: &Mesh,
    keyframe: &Texture,
    width: u32,
    height: u32,
    opts: &RenderOptions,
    overlays: &[Overlay],
) -> RgbImage {
    let mesh =
        if (width, height) == (mesh.width, mesh.height) { mesh.clone() } else { mesh.scaled(width, height) };
    // Texture coordinates live in the keyframe's pixels.
    let src = if (keyframe.width, keyframe.height) == (neutral.width, neutral.height) {
        neutral.clone()
    } else {
        neutral.scaled(keyframe.width, keyframe.height)
    };
    let topo = &mesh.topology;
    let mut acc = Accum::new(width, height);
    let cavity = [opts.cavity; 3];
    for (k, ((t, &region), st)) in
        topo.triangles.iter().zip(&topo.regions).zip(&src.topology.triangles).enumerate()
    {
        let v = tri(&mesh, *t);
        if let Some(o) = overlays.iter().find(|o| o.triangles.get(k).copied().unwrap_or(false)) {
            let s = t.map(|i| o.coords.get(usize::from(i)).copied().unwrap_or([0.0; 2]));
            if let (Some(pu), Some(pv)) = (plane(v, s.map(|p| p[0])), plane(v, s.map(|p| p[1]))) {
                let tex = o.texture;
                acc.fill(v, |x, y| tex.sample(pu[0] * x + pu[1] * y + pu[2], pv[0] * x + pv[1] * y + pv[2]));
            }
            continue;
        }
        if region == Region::MouthInside {
            acc.fill(v, |_, _| cavity);
            continue;
        }
        let s = tri(&src, *st);
        let (Some(pu), Some(pv)) = (plane(v, s.map(|p| p[0])), plane(v, s.map(|p| p[1]))) else {
            continue;
        };
        acc.fill(v, |x, y| keyframe.sample(pu[0] * x + pu[1] * y + pu[2], pv[0] * x + pv[1] * y + pv[2]));
    }
    let mut img = acc.to_image();
    if opts.wireframe {
        wireframe(&mut img, &mesh, opts.wire_colour);
    }
    img
}

/// Draws the tracked points on a copy of `frame` and puts `model` on its
/// right (the paper's Fig. 7); the taller of the two sets the height.
pub fn side_by_side(frame: &RgbImage, points: &FcpSet, model: &RgbImage) -> RgbImage {
    let mut left = frame.clone();
    for p in points {
        for (dx, dy) in [(-2.0, 0.0), (2.0, 0.0), (0.0, -2.0), (0.0, 2.0)] {
            raster::line(&mut left, *p, [p[0] + dx, p[1] + dy], [40, 230, 60], 1.0);
        }
    }
    let (w, h) = (left.width() + model.width(), left.height().max(model.height()));
    let mut out = RgbImage::new(w, h);
    image::imageops::replace(&mut out, &left, 0, 0);
    image::imageops::replace(&mut out, model, i64::from(left.width()), 0);
    out
}

/// An SVG drawing of the mesh, cropped to the face, with region fills and
/// every vertex numbered (index and name): the triangulation's documentation.
pub fn mesh_svg(mesh: &Mesh) -> String {
    use std::fmt::Write as _;
    let topo = &mesh.topology;
    // Crop to the head: every vertex that is not on the frame border.
    let inner: Vec<Point> = mesh
        .vertices
        .iter()
        .zip(&topo.labels)
        .filter(|(_, l)| !l.starts_with("frame"))
        .map(|(p, _)| *p)
        .collect();
    let lo = inner.iter().fold([f32::MAX; 2], |m, p| [m[0].min(p[0]), m[1].min(p[1])]);
    let hi = inner.iter().fold([f32::MIN; 2], |m, p| [m[0].max(p[0]), m[1].max(p[1])]);
    let k = 4.0f32;
    let (ox, oy) = (lo[0] - 10.0, lo[1] - 10.0);
    let (w, h) = ((hi[0] - ox + 10.0) * k, (hi[1] - oy + 10.0) * k);
    let f = |p: Point| ((p[0] - ox) * k, (p[1] - oy) * k);
    let mut s = String::new();
    let _ = writeln!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w:.0}" height="{h:.0}" viewBox="0 0 {w:.0} {h:.0}" font-family="sans-serif">"#
    );
    let _ = writeln!(s, r##"<rect width="100%" height="100%" fill="#fff"/>"##);
    for (t, r) in topo.triangles.iter().zip(&topo.regions) {
        let c = region_colour(*r);
        let pts: Vec<String> = t
            .iter()
            .map(|&i| {
                let (x, y) = f(mesh.vertices[usize::from(i)]);
                format!("{x:.1},{y:.1}")
            })
            .collect();
        let _ = writeln!(
            s,
            r##"<polygon points="{}" fill="rgb({},{},{})" fill-opacity="0.55" stroke="#333" stroke-width="1"/>"##,
            pts.join(" "),
            c[0],
            c[1],
            c[2]
        );
    }
    for (i, (p, l)) in mesh.vertices.iter().zip(&topo.labels).enumerate() {
        let (x, y) = f(*p);
        if x < 0.0 || y < 0.0 || x > w || y > h {
            continue;
        }
        let tied = matches!(topo.rules[i], crate::model::VertexRule::Tied(_));
        let colour = if tied { "#c00" } else { "#036" };
        let _ = writeln!(s, r#"<circle cx="{x:.1}" cy="{y:.1}" r="3" fill="{colour}"/>"#);
        let _ = writeln!(
            s,
            r#"<text x="{:.1}" y="{:.1}" font-size="11" fill="{colour}">{i}:{l}</text>"#,
            x + 4.0,
            y - 3.0
        );
    }
    s.push_str("</svg>\n");
    s
}
