//! `fibersph report DIR`: PNG pictures of a finished (or interrupted) particle run for a report:
//! the history curves from `history.csv`; field pictures of the last snapshot (bottom and side
//! views of speed, pressure, |p2| with orientation glyphs, and a11, interpolated on the
//! pictures' pixels, see [`crate::output::views`]); the flow-front progression (fill time); for
//! disk fills the bottom views at 17% and 63% fill (seed Figs. 7-9). `report --compare` puts
//! several runs side by side on one colour scale.

use crate::error::{Error, Result};
use crate::output::interp::SnapshotFields;
use crate::output::plot::{xy_chart, Curve};
use crate::output::snapshot::{list_snapshots, require_snapshots, Snapshot};
use crate::output::views::{self, Look, Picture, Quantity};
use plotters::prelude::*;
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
    report_with(dir, &[])
}

/// [`report`] with further views of the last snapshot (`report --view`).
pub fn report_with(dir: &Path, extra: &[Look]) -> Result<Vec<PathBuf>> {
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
    written.extend(last_snapshot_views(dir, &out, extra)?);
    if written.is_empty() {
        return Err(Error::Usage(format!(
            "{}: history.csv has no columns to draw",
            dir.display()
        )));
    }
    Ok(written)
}

/// The snapshot of `snaps` nearest in time to `tc`, with every snapshot's time.
fn nearest_snapshot(snaps: &[(u64, PathBuf)], times: &[f64], tc: f64) -> usize {
    (0..times.len())
        .min_by(|&a, &b| (times[a] - tc).abs().total_cmp(&(times[b] - tc).abs()))
        .unwrap_or(0)
        .min(snaps.len().saturating_sub(1))
}

/// Every snapshot's time, s (reading each file).
fn snapshot_times(snaps: &[(u64, PathBuf)]) -> Result<Vec<f64>> {
    snaps
        .iter()
        .map(|(_, p)| Ok(Snapshot::read(p)?.time))
        .collect()
}

/// Bottom views of a disk fill at 17% and 63% fill, coloured by speed, pressure and |p2| (with
/// the orientation glyphs), from the snapshots nearest in time (seed Figs. 7-9).
fn disk_views(dir: &Path, out: &Path, t: &[f64], fill: &[f64]) -> Result<Vec<PathBuf>> {
    let snaps = list_snapshots(dir);
    if snaps.is_empty() {
        return Ok(Vec::new());
    }
    let times = snapshot_times(&snaps)?;
    let mut written = Vec::new();
    for (label, f0) in [("17", 0.17), ("63", 0.63)] {
        let Some(tc) = crossing(t, fill, f0) else {
            continue;
        };
        let (_, path) = &snaps[nearest_snapshot(&snaps, &times, tc)];
        let snap = Snapshot::read(path)?;
        let fields = SnapshotFields::new(&snap, path)?;
        let when = format!(
            "t = {:.3} s, fill {:.0}%",
            snap.time,
            100.0 * interpolate(t, fill, snap.time)
        );
        written.extend(field_pictures(
            out,
            &format!("disk_{{q}}_{label}.png"),
            &fields,
            &[Look::Bottom],
            &when,
        )?);
    }
    Ok(written)
}

/// The time at which `fill` first reaches `x0` (linear in the history rows).
fn crossing(t: &[f64], fill: &[f64], x0: f64) -> Option<f64> {
    (1..fill.len())
        .find(|&k| fill[k - 1] < x0 && fill[k] >= x0)
        .map(|k| t[k])
}

/// The quantities a run's pictures show: speed and pressure, and with fibers |p2| (with
/// glyphs) and a11.
fn quantities(f: &SnapshotFields) -> Vec<Quantity> {
    let mut q = vec![Quantity::Speed, Quantity::Pressure];
    if f.has_fibers {
        q.extend([Quantity::P2, Quantity::A11]);
    }
    q
}

/// The colour scale of `q` (None: the picture's own): orientation measures on [0, 1].
fn fixed_range(q: Quantity) -> Option<(f64, f64)> {
    matches!(q, Quantity::P2 | Quantity::A11).then_some((0.0, 1.0))
}

fn quantity_title(q: Quantity) -> &'static str {
    match q {
        Quantity::Speed => "speed",
        Quantity::Pressure => "pressure",
        Quantity::P2 => "orientation |p2| and principal direction",
        Quantity::A11 => "orientation a11",
    }
}

/// One PNG per quantity and look, named by `pattern` with `{q}` the quantity (and `{look}` the
/// look), of one snapshot's fields.
fn field_pictures(
    out: &Path,
    pattern: &str,
    f: &SnapshotFields,
    looks: &[Look],
    when: &str,
) -> Result<Vec<PathBuf>> {
    let mut written = Vec::new();
    for &look in looks {
        for q in quantities(f) {
            let name = pattern
                .replace("{q}", q.file())
                .replace("{look}", &look.file());
            let path = out.join(name);
            let pic = Picture {
                title: format!("{}, {} ({when})", look.name(), quantity_title(q)),
                look,
                quantity: q,
                glyphs: q == Quantity::P2,
                fields: f,
            };
            views::draw(&path, &[pic], fixed_range(q))?;
            written.push(path);
        }
    }
    Ok(written)
}

/// Field pictures of the last snapshot seen from below and from the side (and in the `extra`
/// looks), and for a run whose
/// part changes shape (any run with walls or a free surface) the flow-front progression from
/// below over every snapshot.
fn last_snapshot_views(dir: &Path, out: &Path, extra: &[Look]) -> Result<Vec<PathBuf>> {
    let snaps = list_snapshots(dir);
    let Some((_, last)) = snaps.last() else {
        return Ok(Vec::new());
    };
    let snap = Snapshot::read(last)?;
    let f = SnapshotFields::new(&snap, last)?;
    let when = format!("t = {:.3} s", snap.time);
    let mut written = field_pictures(
        out,
        "view_{look}_{q}.png",
        &f,
        &[&[Look::Bottom, Look::Side][..], extra].concat(),
        &when,
    )?;
    let periodic = f.interp.domain().periodic.iter().all(|p| *p);
    if !periodic && snaps.len() >= 3 {
        let paths: Vec<PathBuf> = snaps.iter().map(|(_, p)| p.clone()).collect();
        let path = out.join("fill_time_bottom.png");
        let panel = views::fill_time_panel(
            &paths,
            &f,
            Look::Bottom,
            format!(
                "bottom view, fill time: a contour at each of the {} snapshots' fronts",
                paths.len()
            ),
        );
        views::draw_panels(&path, &[panel], "fill time (s)", None, false)?;
        written.push(path);
    }
    Ok(written)
}

/// `fibersph report --compare`: the runs' bottom views side by side, one figure per quantity
/// on one shared colour scale, at 63% fill where every run has reached it (disk fills), else
/// at each run's last snapshot. Returns the files written into `out`.
pub fn compare(dirs: &[PathBuf], out: &Path) -> Result<Vec<PathBuf>> {
    if dirs.len() < 2 {
        return Err(Error::Usage(format!(
            "report --compare: {} run folder(s) given; compare needs two or more",
            dirs.len()
        )));
    }
    let mut fields = Vec::new();
    let mut labels = Vec::new();
    for dir in dirs {
        let snaps = require_snapshots(dir)?;
        let hist = dir.join("history.csv");
        let h = if hist.exists() {
            Some(History::read(&hist)?)
        } else {
            None
        };
        let times = snapshot_times(&snaps)?;
        let mut k = snaps.len() - 1;
        let mut label = String::new();
        if let Some(h) = &h {
            if let (Some(t), Some(fill)) = (h.get("time"), h.get("fill_fraction")) {
                if let Some(tc) = crossing(t, fill, 0.63) {
                    k = nearest_snapshot(&snaps, &times, tc);
                }
                label = format!(", fill {:.0}%", 100.0 * interpolate(t, fill, times[k]));
            }
        }
        let path = &snaps[k].1;
        let snap = Snapshot::read(path)?;
        let name = dir.file_name().map_or_else(
            || dir.display().to_string(),
            |n| n.to_string_lossy().into_owned(),
        );
        labels.push(format!("{name}: t = {:.3} s{label}", snap.time));
        fields.push(SnapshotFields::new(&snap, path)?);
    }
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    // Speed and pressure of every run; the orientation of the runs with fibers (an isotropic
    // run has none to show).
    let fibers = fields.iter().filter(|f| f.has_fibers).count();
    let mut qs = vec![Quantity::Speed, Quantity::Pressure];
    if fibers > 0 {
        qs.extend([Quantity::P2, Quantity::A11]);
    }
    let mut written = Vec::new();
    for q in qs {
        let orientation = matches!(q, Quantity::P2 | Quantity::A11);
        let pics: Vec<Picture> = fields
            .iter()
            .zip(&labels)
            .filter(|(f, _)| f.has_fibers || !orientation)
            .map(|(f, l)| Picture {
                title: format!("{l}, {}", quantity_title(q)),
                look: Look::Bottom,
                quantity: q,
                glyphs: q == Quantity::P2,
                fields: f,
            })
            .collect();
        let path = out.join(format!("compare_{}.png", q.file()));
        views::draw(&path, &pics, fixed_range(q))?;
        written.push(path);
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
