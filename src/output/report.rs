//! `fibersph report DIR`: PNG pictures of a finished (or interrupted) particle run for a report:
//! the history curves from `history.csv` and, for disk-fill scenes, bottom views of the disk
//! coloured by speed and by the in-plane orientation strength |p2| (seed Figs. 7-9).

use crate::error::{Error, Result};
use crate::output::plot::{register_font, xy_chart, Curve, FONT};
use crate::output::snapshot::{list_snapshots, Snapshot};
use plotters::prelude::*;
use plotters::style::colors::colormaps::{ColorMap, ViridisRGB};
use std::path::{Path, PathBuf};

/// The columns of a history.csv: numeric columns by name, and the binding-limit column.
pub struct History {
    pub names: Vec<String>,
    pub columns: Vec<Vec<f64>>,
    pub binding: Vec<String>,
}

impl History {
    /// Reads `DIR/history.csv` (see `crate::sim::history::write_history`).
    pub fn read(path: &Path) -> Result<History> {
        let bad = |m: String| Error::Usage(format!("{}: {m}", path.display()));
        // A file that cannot be read is an I/O failure; one that is not a history is bad input.
        let csv_err = |e: csv::Error| {
            if e.is_io_error() {
                Error::io(path, e.into())
            } else {
                bad(e.to_string())
            }
        };
        let mut rd = csv::Reader::from_path(path).map_err(csv_err)?;
        let names: Vec<String> = rd
            .headers()
            .map_err(csv_err)?
            .iter()
            .map(str::to_string)
            .collect();
        let mut columns = vec![Vec::new(); names.len()];
        let mut binding = Vec::new();
        for (row, rec) in rd.records().enumerate() {
            let rec = rec.map_err(csv_err)?;
            for (k, field) in rec.iter().enumerate() {
                if names[k] == "binding_limit" {
                    binding.push(field.to_string());
                } else {
                    let v = field.parse::<f64>().map_err(|_| {
                        bad(format!(
                            "row {}: `{}` = `{field}` is not a number",
                            row + 1,
                            names[k]
                        ))
                    })?;
                    columns[k].push(v);
                }
            }
        }
        Ok(History {
            names,
            columns,
            binding,
        })
    }

    pub fn get(&self, name: &str) -> Option<&[f64]> {
        self.names
            .iter()
            .position(|n| n == name)
            .map(|k| self.columns[k].as_slice())
    }
}

fn curve(label: &str, color: RGBColor, x: &[f64], y: &[f64], markers: bool) -> Curve {
    Curve {
        label: label.into(),
        color,
        points: x
            .iter()
            .zip(y)
            .filter(|(a, b)| a.is_finite() && b.is_finite())
            .map(|(a, b)| (*a, *b))
            .collect(),
        markers,
    }
}

const BLUE_: RGBColor = RGBColor(0, 70, 200);
const RED_: RGBColor = RGBColor(200, 30, 30);
const GREEN_: RGBColor = RGBColor(0, 140, 0);
const BLACK_: RGBColor = RGBColor(0, 0, 0);

/// Writes the report PNGs into `DIR/report/` and returns their paths.
pub fn report(dir: &Path) -> Result<Vec<PathBuf>> {
    let hist_path = dir.join("history.csv");
    if !hist_path.exists() {
        return Err(Error::Usage(format!(
            "{}: no history.csv: not the output folder of a particle run",
            dir.display()
        )));
    }
    let h = History::read(&hist_path)?;
    let out = dir.join("report");
    std::fs::create_dir_all(&out).map_err(|e| Error::io(&out, e))?;
    let mut written = Vec::new();
    let t = h.get("time").unwrap_or(&[]).to_vec();
    let ms: Vec<f64> = t.iter().map(|x| x * 1e3).collect();
    let mut chart = |name: &str, title: &str, ylab: &str, mut curves: Vec<Curve>| -> Result<()> {
        // A reference the scene does not have (NaN, e.g. the force of an anisotropic squeeze)
        // is left out of the legend too.
        curves.retain(|c| !c.points.is_empty());
        if curves.is_empty() {
            return Ok(());
        }
        let path = out.join(name);
        xy_chart(&path, title, "time (ms)", ylab, &curves)?;
        written.push(path);
        Ok(())
    };

    // Kinetic energy against the viscous work done so far (the inertia monitor).
    if let (Some(ke), Some(vp)) = (h.get("kinetic_energy"), h.get("viscous_power")) {
        let mut work = vec![0.0; t.len()];
        for k in 1..t.len() {
            work[k] = work[k - 1] + 0.5 * (vp[k] + vp[k - 1]) * (t[k] - t[k - 1]);
        }
        let uj = |v: &[f64]| -> Vec<f64> { v.iter().map(|x| x * 1e6).collect() };
        chart(
            "energy.png",
            "kinetic energy and viscous work",
            "energy (µJ)",
            vec![
                curve(
                    "kinetic energy (scaled inertia)",
                    BLUE_,
                    &ms,
                    &uj(ke),
                    false,
                ),
                curve("viscous work ∫ σ:D dV dt", RED_, &ms, &uj(&work), false),
            ],
        )?;
        let ratio: Vec<f64> = ke
            .iter()
            .zip(&work)
            .map(|(k, w)| if *w > 0.0 { k / w } else { f64::NAN })
            .collect();
        chart(
            "inertia.png",
            "inertia monitor: kinetic energy / viscous work",
            "ratio (1)",
            vec![curve("kinetic / viscous", BLUE_, &ms, &ratio, false)],
        )?;
    }

    // The step with its binding limit: one marker series per limit.
    if let Some(dt) = h.get("dt") {
        let mut curves = Vec::new();
        for (name, color) in [
            ("acoustic", BLUE_),
            ("viscous", RED_),
            ("force", GREEN_),
            ("fixed", RGBColor(120, 120, 120)),
        ] {
            let pts: Vec<(f64, f64)> = (1..t.len())
                .filter(|&k| h.binding.get(k).map(String::as_str) == Some(name))
                .map(|k| (ms[k], dt[k] * 1e6))
                .collect();
            if !pts.is_empty() {
                curves.push(Curve {
                    label: format!("dt, {name} limit binding"),
                    color,
                    points: pts,
                    markers: true,
                });
            }
        }
        chart(
            "dt.png",
            "time step and its binding limit",
            "dt (µs)",
            curves,
        )?;
    }

    if let Some(f) = h.get("press_force") {
        let mut curves = vec![curve("press force (fibersph)", BLUE_, &ms, f, false)];
        if let Some(e) = h.get("press_force_expected") {
            curves.push(curve("expected (exact solution)", RED_, &ms, e, false));
        }
        chart(
            "press_force.png",
            "force resisting the moving tools",
            "force (N)",
            curves,
        )?;
    }

    if let Some(fill) = h.get("fill_fraction") {
        chart(
            "fill_fraction.png",
            "cavity fill fraction",
            "fill fraction (1)",
            vec![curve("fill fraction", BLUE_, &ms, fill, false)],
        )?;
        if let (Some(r1), Some(r2), Some(re)) = (
            h.get("front_r1"),
            h.get("front_r2"),
            h.get("front_radius_expected"),
        ) {
            let mm = |v: &[f64]| -> Vec<f64> { v.iter().map(|x| x * 1e3).collect() };
            let mut curves = vec![
                curve("front along x1", BLUE_, &ms, &mm(r1), false),
                curve("front along x2", GREEN_, &ms, &mm(r2), false),
            ];
            // The sectors' mean front (histories written since it was added).
            if let Some(mean) = h.get("front_mean") {
                let label = format!(
                    "mean front over {} sectors",
                    crate::analysis::references::disk::FRONT_SECTORS
                );
                curves.push(curve(&label, BLACK_, &ms, &mm(mean), false));
            }
            curves.push(curve(
                "volume conservation √(r_g² + V_in/(πb))",
                RED_,
                &ms,
                &mm(re),
                false,
            ));
            chart(
                "front_radius.png",
                "flow-front radius",
                "radius (mm)",
                curves,
            )?;
        }
        written.extend(disk_views(dir, &out, &t, fill)?);
    }
    if written.is_empty() {
        return Err(Error::Usage(format!(
            "{}: history.csv has no columns to draw",
            dir.display()
        )));
    }
    Ok(written)
}

/// Bottom views of a disk fill at 17% and 63% fill and at the end, coloured by speed and by
/// |p2|, from the snapshots nearest in time.
fn disk_views(dir: &Path, out: &Path, t: &[f64], fill: &[f64]) -> Result<Vec<PathBuf>> {
    let snaps = list_snapshots(dir);
    if snaps.is_empty() {
        return Ok(Vec::new());
    }
    // Snapshot times from the file names' order: read each one's time attribute cheaply by
    // reading the file (snapshots are small for report-sized runs).
    let mut times = Vec::new();
    for (_, p) in &snaps {
        times.push(Snapshot::read(p)?.time);
    }
    let crossing = |x0: f64| -> Option<f64> {
        (1..fill.len())
            .find(|&k| fill[k - 1] < x0 && fill[k] >= x0)
            .map(|k| t[k])
    };
    let mut targets: Vec<(String, f64)> = Vec::new();
    for (label, f) in [("17", 0.17), ("63", 0.63)] {
        if let Some(tc) = crossing(f) {
            targets.push((label.into(), tc));
        }
    }
    targets.push(("end".into(), *times.last().unwrap_or(&0.0)));
    let mut written = Vec::new();
    for (label, tc) in targets {
        let k = (0..times.len())
            .min_by(|&a, &b| {
                (times[a] - tc)
                    .abs()
                    .partial_cmp(&(times[b] - tc).abs())
                    .unwrap_or(std::cmp::Ordering::Equal)
            })
            .unwrap_or(0);
        let snap = Snapshot::read(&snaps[k].1)?;
        let p = &snap.particles;
        // The bottom layer: the lowest quarter of the particles by height.
        let mut zs: Vec<f64> = p.x.iter().map(|x| x.z).collect();
        zs.sort_by(|a, b| a.partial_cmp(b).unwrap_or(std::cmp::Ordering::Equal));
        let zcut = zs[zs.len() / 4];
        let sel: Vec<usize> = (0..p.len()).filter(|&i| p.x[i].z <= zcut).collect();
        let xy: Vec<(f64, f64)> = sel
            .iter()
            .map(|&i| (p.x[i].x * 1e3, p.x[i].y * 1e3))
            .collect();
        let speed: Vec<f64> = sel.iter().map(|&i| p.v[i].length() * 1e3).collect();
        let p2: Vec<f64> = sel
            .iter()
            .map(|&i| {
                if p.np == 0 {
                    0.0
                } else {
                    let a = p.fibers(i).a2();
                    ((a.xx - a.yy).powi(2) + 4.0 * a.xy * a.xy).sqrt()
                }
            })
            .collect();
        let fill_here = interpolate(t, fill, snap.time);
        let when = format!("t = {:.3} s, fill {:.0}%", snap.time, 100.0 * fill_here);
        let vmax = speed.iter().copied().fold(0.0, f64::max).max(1e-12);
        let path = out.join(format!("disk_speed_{label}.png"));
        bottom_view(
            &path,
            &format!("bottom view, speed ({when})"),
            &xy,
            &speed,
            (0.0, vmax),
            "speed |v| (mm/s)",
        )?;
        written.push(path);
        if p.np > 0 {
            let path = out.join(format!("disk_p2_{label}.png"));
            bottom_view(
                &path,
                &format!("bottom view, orientation |p2| ({when})"),
                &xy,
                &p2,
                (0.0, 1.0),
                "|p2| = √((a11−a22)² + 4a12²) (1)",
            )?;
            written.push(path);
        }
    }
    Ok(written)
}

fn interpolate(x: &[f64], y: &[f64], x0: f64) -> f64 {
    for k in 1..x.len() {
        if x[k] >= x0 {
            let s = (x0 - x[k - 1]) / (x[k] - x[k - 1]).max(1e-300);
            return y[k - 1] + s.clamp(0.0, 1.0) * (y[k] - y[k - 1]);
        }
    }
    y.last().copied().unwrap_or(f64::NAN)
}

/// A scatter of points (mm) coloured by `value` on the viridis scale over `range`, with a
/// colour bar labelled `unit`.
fn bottom_view(
    path: &Path,
    title: &str,
    xy: &[(f64, f64)],
    value: &[f64],
    range: (f64, f64),
    unit: &str,
) -> Result<()> {
    register_font();
    let err = |e: String| Error::Plot {
        path: path.to_path_buf(),
        message: e,
    };
    let half = xy
        .iter()
        .map(|p| p.0.abs().max(p.1.abs()))
        .fold(0.0, f64::max)
        * 1.05
        + 1e-9;
    let tmp = super::temp_path(path).with_extension("png");
    {
        let root = BitMapBackend::new(&tmp, (900, 760)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
        let (left, right) = root.split_horizontally(740);
        let mut chart = ChartBuilder::on(&left)
            .margin(20)
            .caption(title, (FONT, 20))
            .x_label_area_size(50)
            .y_label_area_size(60)
            .build_cartesian_2d(-half..half, -half..half)
            .map_err(|e| err(e.to_string()))?;
        chart
            .configure_mesh()
            .x_desc("x1 (mm)")
            .y_desc("x2 (mm)")
            .label_style((FONT, 15))
            .axis_desc_style((FONT, 17))
            .draw()
            .map_err(|e| err(e.to_string()))?;
        let (lo, hi) = range;
        chart
            .draw_series(xy.iter().zip(value).map(|(p, v)| {
                let c = ViridisRGB.get_color_normalized(v.clamp(lo, hi), lo, hi);
                Circle::new(*p, 3, c.filled())
            }))
            .map_err(|e| err(e.to_string()))?;
        let mut bar = ChartBuilder::on(&right)
            .margin_top(60)
            .margin_bottom(70)
            .margin_right(10)
            .y_label_area_size(55)
            .build_cartesian_2d(0.0..1.0, lo..hi)
            .map_err(|e| err(e.to_string()))?;
        bar.configure_mesh()
            .disable_x_mesh()
            .disable_x_axis()
            .y_desc(unit)
            .label_style((FONT, 14))
            .axis_desc_style((FONT, 15))
            .draw()
            .map_err(|e| err(e.to_string()))?;
        let steps = 100;
        bar.draw_series((0..steps).map(|k| {
            let a = lo + (hi - lo) * k as f64 / steps as f64;
            let b = lo + (hi - lo) * (k + 1) as f64 / steps as f64;
            let c = ViridisRGB.get_color_normalized(0.5 * (a + b), lo, hi);
            Rectangle::new([(0.0, a), (1.0, b)], c.filled())
        }))
        .map_err(|e| err(e.to_string()))?;
        root.present().map_err(|e| err(e.to_string()))?;
    }
    std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))
}
