//! Field pictures of a particle snapshot for `fibersph report`: views along the scene's axes
//! of SPH-interpolated fields on the picture's own pixel grid (no gaps between particles), the
//! part's outline where the fluid ends, the mold and tool outlines from the walls, orientation
//! glyphs, and the fill-time (flow-front progression) picture over a run's snapshots.
//!
//! A view looks along one axis from one side. Each pixel's ray is marched from outside the
//! particles' box in steps of dx/2 until it enters the part (the kernel sum of volumes reaches
//! 1/2, [`crate::output::interp::INSIDE_FILL`]); the fields are sampled half a particle spacing
//! further in, inside the outer particle layer, by the linearly corrected interpolation of
//! [`crate::output::interp`]. A section view samples one plane instead.

use crate::error::{Error, Result};
use crate::material::Sym3;
use crate::output::interp::{Sample, SnapshotFields};
use crate::output::plot::{register_font, FONT};
use glam::DVec3;
use plotters::prelude::*;
use plotters::style::colors::colormaps::{ColorMap, ViridisRGB};
use rayon::prelude::*;
use std::path::Path;

/// Where a picture looks from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Look {
    /// Along +z from below (the mold's floor side): x1 right, x2 up.
    Bottom,
    /// Along −z from above: x1 right, x2 up.
    Top,
    /// Along +y from the −y side: x1 right, x3 up.
    Side,
    /// The plane x_axis = offset (m), seen along that axis.
    Section { axis: usize, offset: f64 },
}

impl Look {
    /// (view axis, image axes u and v, marching from the high side).
    fn axes(self) -> (usize, usize, usize, bool) {
        match self {
            Look::Bottom => (2, 0, 1, false),
            Look::Top => (2, 0, 1, true),
            Look::Side => (1, 0, 2, false),
            Look::Section { axis, .. } => match axis {
                0 => (0, 1, 2, false),
                1 => (1, 0, 2, false),
                _ => (2, 0, 1, false),
            },
        }
    }

    /// Parses `bottom`, `top`, `side` or a section `x1=V`, `x2=V`, `x3=V` (V in m).
    pub fn parse(text: &str) -> std::result::Result<Look, String> {
        let allowed = "allowed: bottom, top, side, or a section plane x1=V, x2=V or x3=V (V in m)";
        match text.trim() {
            "bottom" => Ok(Look::Bottom),
            "top" => Ok(Look::Top),
            "side" => Ok(Look::Side),
            t => {
                let (axis, value) = t
                    .split_once('=')
                    .ok_or_else(|| format!("`{t}` is not a view; {allowed}"))?;
                let axis = match axis.trim() {
                    "x1" => 0,
                    "x2" => 1,
                    "x3" => 2,
                    a => return Err(format!("`{a}` is not an axis; {allowed}")),
                };
                let offset: f64 = value
                    .trim()
                    .parse()
                    .ok()
                    .filter(|v: &f64| v.is_finite())
                    .ok_or_else(|| {
                        format!("`{}` is not a finite number; {allowed}", value.trim())
                    })?;
                Ok(Look::Section { axis, offset })
            }
        }
    }

    /// The look's word in file names.
    pub fn file(self) -> String {
        match self {
            Look::Bottom => "bottom".into(),
            Look::Top => "top".into(),
            Look::Side => "side".into(),
            Look::Section { axis, offset } => {
                format!("section_x{}_{:.3}mm", axis + 1, offset * 1e3)
            }
        }
    }

    pub fn name(self) -> String {
        match self {
            Look::Bottom => "bottom view".into(),
            Look::Top => "top view".into(),
            Look::Side => "side view".into(),
            Look::Section { axis, offset } => {
                format!("section x{} = {:.3} mm", axis + 1, offset * 1e3)
            }
        }
    }
}

/// One pixel of a view.
#[derive(Debug, Clone, Copy)]
pub struct Pixel {
    pub sample: Option<Sample>,
    /// The mold or a tool is there (at the part's mid-depth, or on the section plane).
    pub wall: bool,
}

/// A field drawn from the samples.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Quantity {
    Speed,
    Pressure,
    /// In-plane orientation strength |p2| = √((a_uu − a_vv)² + 4a_uv²) over the picture's axes.
    P2,
    A11,
}

impl Quantity {
    pub fn file(self) -> &'static str {
        match self {
            Quantity::Speed => "speed",
            Quantity::Pressure => "pressure",
            Quantity::P2 => "p2",
            Quantity::A11 => "a11",
        }
    }
}

/// The point where a pixel's ray enters the part (the kernel sum of volumes reaches 1/2), with
/// the ray's axis and direction; None where it misses. The ray is marched in steps of dx/2
/// (the sum changes over h ≈ 1.3 dx) from a smoothing length before the column's nearest
/// particles, and the entry refined by bisection to dx/16. Rays whose column holds no particle
/// within the kernel's reach are skipped.
fn entry(f: &SnapshotFields, look: Look, x: DVec3) -> Option<(DVec3, usize, f64)> {
    march(f, look, x, true)
}

/// [`entry`], refined by bisection or not (`refine`: a coverage test needs only the hit).
fn march(
    f: &SnapshotFields,
    look: Look,
    mut x: DVec3,
    refine: bool,
) -> Option<(DVec3, usize, f64)> {
    let (a, u, v, from_high) = look.axes();
    let (dlo, dhi) = f.column_depth(u, v, x[u], x[v])?;
    let (lo, hi) = f.interp.bounds();
    // A smoothing length beyond the lowest (highest) particle that can reach the column the
    // sum is well below 1/2 (it is about 1/2 half a spacing beyond a flat layer's centres).
    let h = f.interp.h();
    let (lo_a, hi_a) = ((dlo - h).max(lo[a] - h), (dhi + h).min(hi[a] + h));
    let step = 0.5 * f.dx;
    let (start, end, dir) = if from_high {
        (hi_a, lo_a, -1.0)
    } else {
        (lo_a, hi_a, 1.0)
    };
    // One ray per pixel (its particles gathered once along the march); the point-wise sum
    // where the domain is periodic along the view axis.
    let mut ray = f.interp.ray(x, a, start, dir);
    let mut inside = |x: DVec3| match &mut ray {
        Some(r) => r.fill_reaches(x[a], crate::output::interp::INSIDE_FILL),
        None => f.interp.fill_reaches(x, crate::output::interp::INSIDE_FILL),
    };
    let mut depth = start;
    while (end - depth) * dir > 0.0 {
        x[a] = depth;
        let hit = inside(x);
        if hit && !refine {
            return Some((x, a, dir));
        }
        if hit {
            // Bisect between the last outside depth and this one.
            let (mut out_d, mut in_d) = (depth - dir * step, depth);
            for _ in 0..3 {
                let m = 0.5 * (out_d + in_d);
                x[a] = m;
                if inside(x) {
                    in_d = m;
                } else {
                    out_d = m;
                }
            }
            x[a] = in_d;
            return Some((x, a, dir));
        }
        depth += dir * step;
    }
    None
}

/// The point of pixel (i, j) of an `nu` × `nv` image over `win`, on the view axis at 0.
fn pixel_point(look: Look, win: Window, nu: usize, nv: usize, i: usize, j: usize) -> DVec3 {
    let (_, u, v, _) = look.axes();
    let mut x = DVec3::ZERO;
    x[u] = win.0 .0 + (i as f64 + 0.5) / nu as f64 * (win.0 .1 - win.0 .0);
    x[v] = win.1 .0 + (j as f64 + 0.5) / nv as f64 * (win.1 .1 - win.1 .0);
    x
}

/// A view's data window, m: ((u_min, u_max), (v_min, v_max)).
pub type Window = ((f64, f64), (f64, f64));

/// Samples a view of `f` on an image of `nu` × `nv` pixels over the data window `win` (rows
/// from low v up), once per view: every quantity's picture of the same view reads the same
/// samples.
pub fn sample_view(
    f: &SnapshotFields,
    look: Look,
    win: Window,
    nu: usize,
    nv: usize,
) -> std::sync::Arc<Vec<Pixel>> {
    let key = format!("{look:?} {win:?} {nu} {nv}");
    if let Some(px) = f.view_cache.lock().ok().and_then(|c| c.get(&key).cloned()) {
        return px;
    }
    let px = std::sync::Arc::new(sample_pixels(f, look, win, nu, nv));
    if let Ok(mut c) = f.view_cache.lock() {
        c.insert(key, px.clone());
    }
    px
}

fn sample_pixels(f: &SnapshotFields, look: Look, win: Window, nu: usize, nv: usize) -> Vec<Pixel> {
    let (a, _, _, _) = look.axes();
    let mid = wall_depth(f, look, win);
    (0..nu * nv)
        .into_par_iter()
        .map_init(Vec::new, |buf, k| {
            let mut x = pixel_point(look, win, nu, nv, k % nu, k / nu);
            if let Look::Section { offset, .. } = look {
                x[a] = offset;
                let s = f.sample(x, buf);
                return Pixel {
                    wall: f.in_wall(x),
                    sample: s.inside.then_some(s),
                };
            }
            let mut at_mid = x;
            at_mid[a] = mid;
            let wall = f.in_wall(at_mid);
            let Some((x, a, dir)) = entry(f, look, x) else {
                return Pixel { wall, sample: None };
            };
            // Half a spacing in: inside the outer particle layer.
            let mut y = x;
            y[a] += dir * 0.5 * f.dx;
            let s = f.sample(y, buf);
            let s = if s.inside { s } else { f.sample(x, buf) };
            Pixel {
                wall,
                sample: s.inside.then_some(s),
            }
        })
        .collect()
}

/// Whether each pixel's ray meets the part (the view's coverage), on an `nu` × `nv` image;
/// only the pixels where `test` is true are marched (the others read false).
pub fn coverage(
    f: &SnapshotFields,
    look: Look,
    win: Window,
    nu: usize,
    nv: usize,
    test: &[bool],
) -> Vec<bool> {
    (0..nu * nv)
        .into_par_iter()
        .map(|k| {
            test[k]
                && march(
                    f,
                    look,
                    pixel_point(look, win, nu, nv, k % nu, k / nu),
                    false,
                )
                .is_some()
        })
        .collect()
}

/// The depth along the view axis at which a view draws the walls, m: half a particle spacing
/// inside the layer the view sees (the median entry depth over a 64 × 64 raster of the
/// window), so that a bottom view shows the mold's cavity at its floor even while the charge
/// still stands tall in a reservoir above it; the particles' mid-depth where no ray hits.
fn wall_depth(f: &SnapshotFields, look: Look, win: Window) -> f64 {
    let (a, _, _, _) = look.axes();
    let n = 64;
    let mut depths: Vec<f64> = (0..n * n)
        .into_par_iter()
        .filter_map(|k| {
            march(f, look, pixel_point(look, win, n, n, k % n, k / n), false)
                .map(|(x, a, dir)| x[a] + dir * 0.5 * f.dx)
        })
        .collect();
    if depths.is_empty() {
        let (lo, hi) = f.interp.bounds();
        return 0.5 * (lo[a] + hi[a]);
    }
    depths.sort_by(f64::total_cmp);
    depths[depths.len() / 2]
}

/// Whether each pixel shows a wall (at the depth of [`wall_depth`]).
pub fn wall_mask(f: &SnapshotFields, look: Look, win: Window, nu: usize, nv: usize) -> Vec<bool> {
    let (a, _, _, _) = look.axes();
    let mid = wall_depth(f, look, win);
    (0..nu * nv)
        .into_par_iter()
        .map(|k| {
            let mut x = pixel_point(look, win, nu, nv, k % nu, k / nu);
            x[a] = mid;
            f.in_wall(x)
        })
        .collect()
}

/// The value of `q` at a sample seen in a view with image axes u, v; units of the colour bar.
fn value(q: Quantity, s: &Sample, u: usize, v: usize, p_scale: f64) -> f64 {
    match q {
        Quantity::Speed => s.velocity.length() * 1e3,
        Quantity::Pressure => s.pressure / p_scale,
        Quantity::P2 => {
            let (auu, avv, auv) = (s.a2.get(u, u), s.a2.get(v, v), s.a2.get(u, v));
            ((auu - avv).powi(2) + 4.0 * auv * auv).sqrt()
        }
        Quantity::A11 => s.a2.xx,
    }
}

/// The principal in-plane direction of a2 over the image axes (unit, in (u, v)) and its
/// eigenvalue.
fn in_plane_principal(a: &Sym3, u: usize, v: usize) -> (f64, (f64, f64)) {
    let (auu, avv, auv) = (a.get(u, u), a.get(v, v), a.get(u, v));
    let mean = 0.5 * (auu + avv);
    let r = (0.25 * (auu - avv).powi(2) + auv * auv).sqrt();
    let theta = 0.5 * (2.0 * auv).atan2(auu - avv);
    (mean + r, (theta.cos(), theta.sin()))
}

/// What one field picture shows.
pub struct Picture<'a> {
    pub title: String,
    pub look: Look,
    pub quantity: Quantity,
    pub glyphs: bool,
    pub fields: &'a SnapshotFields,
}

/// A view's data window, m: a square around the particles' box in the image axes, grown by 5%
/// of its largest side and a particle spacing.
pub fn window(f: &SnapshotFields, look: Look) -> Window {
    let (_, u, v, _) = look.axes();
    let (lo, hi) = f.interp.bounds();
    let pad = 0.05 * (hi - lo).max_element() + f.dx;
    // Square, so that the picture keeps the part's proportions.
    let half = 0.5 * (hi[u] - lo[u]).max(hi[v] - lo[v]) + pad;
    let (cu, cv) = (0.5 * (lo[u] + hi[u]), 0.5 * (lo[v] + hi[v]));
    ((cu - half, cu + half), (cv - half, cv + half))
}

/// The colour-bar scale and label of the pressure for values up to `max` Pa.
pub fn pressure_unit(max: f64) -> (f64, &'static str) {
    if max >= 1e6 {
        (1e6, "pressure (MPa)")
    } else if max >= 1e3 {
        (1e3, "pressure (kPa)")
    } else {
        (1.0, "pressure (Pa)")
    }
}

fn unit_label(q: Quantity, p_unit: &'static str) -> &'static str {
    match q {
        Quantity::Speed => "speed |v| (mm/s)",
        Quantity::Pressure => p_unit,
        Quantity::P2 => "|p2| = √((a_uu − a_vv)² + 4a_uv²) (1)",
        Quantity::A11 => "a11 (1)",
    }
}

/// An orientation glyph: its pixel (i, j), the in-plane principal eigenvalue and its unit
/// direction in the image axes.
pub type Glyph = ((usize, usize), f64, (f64, f64));

/// One panel's image: values (NaN where the part is not), the part's and the walls' masks,
/// glyphs (pixel, eigenvalue, unit direction in the image axes), row-major from low v up.
pub struct Image {
    pub nu: usize,
    pub nv: usize,
    pub values: Vec<f64>,
    pub part: Vec<bool>,
    pub wall: Vec<bool>,
    pub glyphs: Vec<Glyph>,
    /// Draw a contour where the value changes between neighbouring part pixels.
    pub contours: bool,
}

/// A panel to draw: its title, image axes (u, v), window and a function that fills its image
/// for the plot's `nu` × `nv` pixels (or fails, naming what it could not read).
pub struct Panel<'a> {
    pub title: String,
    pub axes: (usize, usize),
    pub win: Window,
    pub image: Box<dyn Fn(usize, usize) -> Result<Image> + Sync + 'a>,
}

const PANEL: (u32, u32) = (740, 760);
const BAR_W: u32 = 160;
/// Glyph spacing, pixels.
const GLYPH_CELL: usize = 24;

/// The field pictures' panels: one per picture, values in the colour bar's unit.
pub fn field_panels<'a>(pics: &'a [Picture<'a>], p_scale: f64) -> Vec<Panel<'a>> {
    // Pictures side by side that look the same way share one window, so that their parts are
    // drawn to one scale at one place.
    let shared = (pics.len() > 1 && pics.iter().all(|p| p.look == pics[0].look)).then(|| {
        let wins: Vec<Window> = pics.iter().map(|p| window(p.fields, p.look)).collect();
        let lo = |f: fn(&Window) -> f64| wins.iter().map(f).fold(f64::INFINITY, f64::min);
        let hi = |f: fn(&Window) -> f64| wins.iter().map(f).fold(f64::NEG_INFINITY, f64::max);
        let (u0, u1) = (lo(|w| w.0 .0), hi(|w| w.0 .1));
        let (v0, v1) = (lo(|w| w.1 .0), hi(|w| w.1 .1));
        let half = 0.5 * (u1 - u0).max(v1 - v0);
        let (cu, cv) = (0.5 * (u0 + u1), 0.5 * (v0 + v1));
        ((cu - half, cu + half), (cv - half, cv + half))
    });
    pics.iter()
        .map(|pic| {
            let (_, u, v, _) = pic.look.axes();
            let win = shared.unwrap_or_else(|| window(pic.fields, pic.look));
            Panel {
                title: pic.title.clone(),
                axes: (u, v),
                win,
                image: Box::new(move |nu, nv| {
                    // Sampled at half the picture's resolution in each direction (a quarter of
                    // the rays; about 7 samples a particle spacing at the disk's 4 across) and
                    // drawn bilinearly between samples inside the part, nearest at its edge.
                    let (nu2, nv2) = (nu.div_ceil(2), nv.div_ceil(2));
                    let px = sample_view(pic.fields, pic.look, win, nu2, nv2);
                    let coarse: Vec<f64> = px
                        .iter()
                        .map(|p| {
                            p.sample
                                .map_or(f64::NAN, |s| value(pic.quantity, &s, u, v, p_scale))
                        })
                        .collect();
                    let map = |i: usize, n: usize, n2: usize| {
                        ((i as f64 + 0.5) * n2 as f64 / n as f64 - 0.5).clamp(0.0, (n2 - 1) as f64)
                    };
                    let mut values = vec![f64::NAN; nu * nv];
                    let mut part = vec![false; nu * nv];
                    let mut wall = vec![false; nu * nv];
                    for j in 0..nv {
                        let y = map(j, nv, nv2);
                        for i in 0..nu {
                            let x = map(i, nu, nu2);
                            let near = y.round() as usize * nu2 + x.round() as usize;
                            let k = j * nu + i;
                            wall[k] = px[near].wall;
                            part[k] = px[near].sample.is_some();
                            if !part[k] {
                                continue;
                            }
                            let (i0, j0) = (x.floor() as usize, y.floor() as usize);
                            let (i1, j1) = ((i0 + 1).min(nu2 - 1), (j0 + 1).min(nv2 - 1));
                            let (fx, fy) = (x - i0 as f64, y - j0 as f64);
                            let c = [
                                coarse[j0 * nu2 + i0],
                                coarse[j0 * nu2 + i1],
                                coarse[j1 * nu2 + i0],
                                coarse[j1 * nu2 + i1],
                            ];
                            values[k] = if c.iter().all(|c| c.is_finite()) {
                                (c[0] * (1.0 - fx) + c[1] * fx) * (1.0 - fy)
                                    + (c[2] * (1.0 - fx) + c[3] * fx) * fy
                            } else {
                                coarse[near]
                            };
                        }
                    }
                    let mut glyphs = Vec::new();
                    if pic.glyphs {
                        for j in (GLYPH_CELL / 2..nv).step_by(GLYPH_CELL) {
                            for i in (GLYPH_CELL / 2..nu).step_by(GLYPH_CELL) {
                                let near = map(j, nv, nv2).round() as usize * nu2
                                    + map(i, nu, nu2).round() as usize;
                                if let Some(s) = px[near].sample {
                                    let (lam, d) = in_plane_principal(&s.a2, u, v);
                                    glyphs.push(((i, j), lam, d));
                                }
                            }
                        }
                    }
                    Ok(Image {
                        nu,
                        nv,
                        values,
                        part,
                        wall,
                        glyphs,
                        contours: false,
                    })
                }),
            }
        })
        .collect()
}

/// Draws field pictures side by side into one PNG with one colour scale: `range`, or the
/// pictures' own (from 0 for speed).
pub fn draw(path: &Path, pics: &[Picture], range: Option<(f64, f64)>) -> Result<()> {
    let pmax = pics
        .iter()
        .flat_map(|p| p.fields.pressure.iter())
        .fold(0.0_f64, |a, b| a.max(b.abs()));
    let (p_scale, p_unit) = pressure_unit(pmax);
    let q = pics.first().map_or(Quantity::Speed, |p| p.quantity);
    let from_zero = matches!(q, Quantity::Speed);
    draw_panels(
        path,
        &field_panels(pics, p_scale),
        unit_label(q, p_unit),
        range,
        from_zero,
    )
}

/// Draws `panels` side by side into one PNG (written atomically) with one shared colour bar
/// labelled `unit` over `range` (None: the panels' values' range, from 0 when `from_zero`).
pub fn draw_panels(
    path: &Path,
    panels: &[Panel],
    unit: &str,
    range: Option<(f64, f64)>,
    from_zero: bool,
) -> Result<()> {
    register_font();
    let err = |e: String| Error::Plot {
        path: path.to_path_buf(),
        message: e,
    };
    if panels.is_empty() {
        return Err(err("no picture to draw".into()));
    }
    let n = panels.len() as u32;
    let tmp = super::temp_path(path).with_extension("png");
    {
        let root = BitMapBackend::new(&tmp, (PANEL.0 * n + BAR_W, PANEL.1)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
        let (left, bar_area) = root.split_horizontally(PANEL.0 * n);
        let areas = left.split_evenly((1, n as usize));
        let mut drawn = Vec::new();
        for (panel, area) in panels.iter().zip(&areas) {
            let (u, v) = panel.axes;
            let win = panel.win;
            let mut chart = ChartBuilder::on(area)
                .margin(20)
                .caption(&panel.title, (FONT, if n > 1 { 16 } else { 19 }))
                .x_label_area_size(50)
                .y_label_area_size(60)
                .build_cartesian_2d(
                    win.0 .0 * 1e3..win.0 .1 * 1e3,
                    win.1 .0 * 1e3..win.1 .1 * 1e3,
                )
                .map_err(|e| err(e.to_string()))?;
            chart
                .configure_mesh()
                .disable_mesh()
                .x_desc(format!("x{} (mm)", u + 1))
                .y_desc(format!("x{} (mm)", v + 1))
                .label_style((FONT, 15))
                .axis_desc_style((FONT, 17))
                .draw()
                .map_err(|e| err(e.to_string()))?;
            let (xr, yr) = chart.plotting_area().get_pixel_range();
            let (nu, nv) = ((xr.end - xr.start) as usize, (yr.end - yr.start) as usize);
            drawn.push((xr.start, yr.end - 1, (panel.image)(nu, nv)?));
        }
        let finite = || {
            drawn
                .iter()
                .flat_map(|d| d.2.values.iter().copied())
                .filter(|x| x.is_finite())
        };
        let (lo, hi) = range.unwrap_or_else(|| {
            let lo = if from_zero {
                0.0
            } else {
                finite().fold(f64::INFINITY, f64::min)
            };
            let hi = finite().fold(f64::NEG_INFINITY, f64::max);
            if !(lo.is_finite() && hi.is_finite()) {
                (0.0, 1.0)
            } else if hi - lo <= 1e-9 * hi.abs().max(lo.abs()) {
                let pad = 0.5 * hi.abs().max(1e-12);
                (lo - pad, hi + pad)
            } else {
                (lo, hi)
            }
        });
        for (x0, y0, im) in &drawn {
            let (nu, nv) = (im.nu, im.nv);
            let at = |m: &[bool], i: isize, j: isize| {
                i >= 0
                    && j >= 0
                    && (i as usize) < nu
                    && (j as usize) < nv
                    && m[j as usize * nu + i as usize]
            };
            let edge = |m: &[bool], i: isize, j: isize| {
                let c = at(m, i, j);
                at(m, i + 1, j) != c
                    || at(m, i - 1, j) != c
                    || at(m, i, j + 1) != c
                    || at(m, i, j - 1) != c
            };
            for j in 0..nv {
                for i in 0..nu {
                    let (ii, jj, k) = (i as isize, j as isize, j * nu + i);
                    let color = if im.part[k] && edge(&im.part, ii, jj) {
                        RGBColor(0, 0, 0)
                    } else if im.part[k] {
                        let contour = im.contours
                            && [(1, 0), (0, 1)].iter().any(|&(di, dj)| {
                                let (i2, j2) = (i + di, j + dj);
                                i2 < nu
                                    && j2 < nv
                                    && im.part[j2 * nu + i2]
                                    && im.values[j2 * nu + i2] != im.values[k]
                            });
                        if contour {
                            RGBColor(0, 0, 0)
                        } else {
                            let c =
                                ViridisRGB.get_color_normalized(im.values[k].clamp(lo, hi), lo, hi);
                            RGBColor(c.0, c.1, c.2)
                        }
                    } else if im.wall[k] && edge(&im.wall, ii, jj) {
                        RGBColor(90, 90, 90)
                    } else if im.wall[k] {
                        RGBColor(205, 205, 205)
                    } else {
                        continue;
                    };
                    root.draw_pixel((x0 + i as i32, y0 - j as i32), &color)
                        .map_err(|e| err(e.to_string()))?;
                }
            }
            // The principal in-plane direction, a white segment of length ∝ its eigenvalue
            // (1: 0.9 of a glyph cell).
            for &((i, j), lam, (cu, cv)) in &im.glyphs {
                let half = 0.45 * GLYPH_CELL as f64 * lam.clamp(0.0, 1.0);
                let (cx, cy) = ((x0 + i as i32) as f64, (y0 - j as i32) as f64);
                root.draw(&PathElement::new(
                    vec![
                        (
                            (cx - half * cu).round() as i32,
                            (cy + half * cv).round() as i32,
                        ),
                        (
                            (cx + half * cu).round() as i32,
                            (cy - half * cv).round() as i32,
                        ),
                    ],
                    RGBColor(255, 255, 255).stroke_width(2),
                ))
                .map_err(|e| err(e.to_string()))?;
            }
        }
        colour_bar(&bar_area, (lo, hi), unit).map_err(|e| err(e.to_string()))?;
        root.present().map_err(|e| err(e.to_string()))?;
    }
    std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))
}

/// A vertical viridis colour bar over `range`, labelled `unit`.
pub fn colour_bar<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    range: (f64, f64),
    unit: &str,
) -> std::result::Result<(), String> {
    let (lo, hi) = range;
    let mut bar = ChartBuilder::on(area)
        .margin_top(60)
        .margin_bottom(70)
        .margin_right(10)
        .y_label_area_size(55)
        .build_cartesian_2d(0.0..1.0, lo..hi)
        .map_err(|e| e.to_string())?;
    bar.configure_mesh()
        .disable_x_mesh()
        .disable_x_axis()
        .y_desc(unit)
        .label_style((FONT, 14))
        .axis_desc_style((FONT, 15))
        .draw()
        .map_err(|e| e.to_string())?;
    let steps = 100;
    bar.draw_series((0..steps).map(|k| {
        let a = lo + (hi - lo) * k as f64 / steps as f64;
        let b = lo + (hi - lo) * (k + 1) as f64 / steps as f64;
        let c = ViridisRGB.get_color_normalized(0.5 * (a + b), lo, hi);
        Rectangle::new([(0.0, a), (1.0, b)], c.filled())
    }))
    .map_err(|e| e.to_string())?;
    Ok(())
}

/// The flow-front progression of a run seen in `look`: each pixel coloured by its fill time,
/// the time of the first snapshot whose part covers it, with a contour at every snapshot's
/// front. `snaps` are the run's snapshot files in time order; `last` is the last one's fields
/// (its window and walls frame the picture). Snapshots are read one at a time.
pub fn fill_time_panel<'a>(
    snaps: &'a [std::path::PathBuf],
    last: &'a SnapshotFields,
    look: Look,
    title: String,
) -> Panel<'a> {
    let (_, u, v, _) = look.axes();
    let win = window(last, look);
    Panel {
        title,
        axes: (u, v),
        win,
        image: Box::new(move |nu, nv| {
            // At half the picture's resolution in each direction (a quarter of the rays),
            // each pixel reading its half-resolution neighbour.
            let (nu2, nv2) = (nu.div_ceil(2), nv.div_ceil(2));
            let mut t = vec![f64::NAN; nu2 * nv2];
            for path in snaps {
                // A snapshot that cannot be read is the picture's error (it would leave a
                // front out), named with its file.
                let snap = crate::output::snapshot::Snapshot::read(path)?;
                let f = SnapshotFields::new(&snap, path)?;
                // Only the pixels not covered yet are tested (a covered pixel keeps its
                // first time).
                let open: Vec<bool> = t.iter().map(|x| x.is_nan()).collect();
                for (k, hit) in coverage(&f, look, win, nu2, nv2, &open)
                    .into_iter()
                    .enumerate()
                {
                    if hit {
                        t[k] = f.time;
                    }
                }
            }
            let t: Vec<f64> = (0..nu * nv)
                .map(|k| t[(k / nu) / 2 * nu2 + (k % nu) / 2])
                .collect();
            Ok(Image {
                nu,
                nv,
                part: t.iter().map(|x| x.is_finite()).collect(),
                values: t,
                wall: wall_mask(last, look, win, nu, nv),
                glyphs: Vec::new(),
                contours: true,
            })
        }),
    }
}
