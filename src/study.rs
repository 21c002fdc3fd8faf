//! `fibersph study STUDY.toml`: a sweep (cartesian product) over scene overrides of a scene
//! whose metric has a known answer. Each point records its cost (wall seconds, particle-steps,
//! steps) and its error (a metric of summary.json that is the relative error against the
//! scene's reference). The study writes `study.csv`, a log–log chart of error against cost
//! with the Pareto front, and names the cheapest setting that reaches the target error.
//!
//! ```toml
//! scene = "shear-wave"            # built-in name or a path relative to the study file
//! metric = "decay_rate_error"     # a key of summary.json `metrics`
//! target_error = 0.01             # |error| wanted (default 0.01)
//! set = ["time.end=3e-4"]         # overrides applied to every point (optional)
//! record = ["max_speed"]          # further metrics written to study.csv (optional)
//!
//! [[axis]]                        # one axis: a key and its values ...
//! name = "h_factor"
//! key = "sph.h_factor"
//! values = [1.3, 1.6]
//!
//! [[axis]]                        # ... or lists of overrides, for linked keys
//! name = "resolution"
//! labels = ["10/wavelength", "20/wavelength"]
//! values = [["particles.dx=0.002", "geometry.max=[0.012, 0.012, 0.02]"], ["particles.dx=0.001"]]
//! ```

use crate::error::{Error, Result};
use crate::output::plot::{register_font, FONT};
use crate::output::write_atomic;
use crate::sim::reporter::{Event, Reporter};
use plotters::prelude::*;
use serde::Deserialize;
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct StudyFile {
    scene: String,
    #[serde(default)]
    description: Option<String>,
    metric: String,
    #[serde(default)]
    target_error: Option<f64>,
    #[serde(default)]
    set: Vec<String>,
    #[serde(default)]
    record: Vec<String>,
    axis: Vec<AxisFile>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct AxisFile {
    name: String,
    #[serde(default)]
    key: Option<String>,
    values: Vec<toml::Value>,
    #[serde(default)]
    labels: Option<Vec<String>>,
}

/// One axis after validation: labels and the overrides of each value.
struct Axis {
    name: String,
    labels: Vec<String>,
    sets: Vec<Vec<String>>,
}

/// The result of one point.
#[derive(Debug, Clone)]
pub struct Point {
    pub labels: Vec<String>,
    /// `Ok((signed error, wall seconds, particle-steps, steps))` or the failure.
    pub outcome: std::result::Result<(f64, f64, f64, u64), String>,
    /// The study's `record` metrics of the run (None where the run has no such number).
    pub extra: Vec<Option<f64>>,
}

/// What a study did.
pub struct StudyOutcome {
    pub axes: Vec<String>,
    /// The names of the further metrics of each point.
    pub record: Vec<String>,
    pub points: Vec<Point>,
    pub target_error: f64,
    /// Index of the cheapest point with |error| ≤ target.
    pub recommended: Option<usize>,
}

impl StudyFile {
    /// The |error| wanted (default 0.01).
    fn target(&self) -> f64 {
        self.target_error.unwrap_or(0.01)
    }
}

impl StudyOutcome {
    /// The outcome of `points` of the study `file` over `axes`, with its recommended point.
    fn of(file: &StudyFile, axes: &[Axis], points: Vec<Point>) -> StudyOutcome {
        let target = file.target();
        StudyOutcome {
            axes: axes.iter().map(|a| a.name.clone()).collect(),
            record: file.record.clone(),
            recommended: recommend(&points, target),
            points,
            target_error: target,
        }
    }
}

fn parse(path: &Path) -> Result<(StudyFile, Vec<Axis>)> {
    let text = crate::scene::read_text(path)?;
    let display = path.display().to_string();
    let de = toml::Deserializer::parse(&text).map_err(|e| Error::Syntax {
        source_name: display.clone(),
        message: e.to_string(),
    })?;
    let file: StudyFile = serde_path_to_error::deserialize(de).map_err(|e| Error::Invalid {
        path: e.path().to_string(),
        message: e.inner().to_string(),
    })?;
    if file.axis.is_empty() {
        return Err(Error::invalid(
            "axis",
            "a study needs at least one [[axis]]",
        ));
    }
    let target = file.target();
    if !(target > 0.0 && target.is_finite()) {
        return Err(Error::range("target_error", target, "a number > 0"));
    }
    let mut axes = Vec::new();
    for (k, a) in file.axis.iter().enumerate() {
        let at = format!("axis[{k}]");
        if a.values.is_empty() {
            return Err(Error::invalid(
                format!("{at}.values"),
                "needs at least one value",
            ));
        }
        let mut sets = Vec::new();
        let mut labels = Vec::new();
        for (j, v) in a.values.iter().enumerate() {
            match (&a.key, v) {
                (Some(key), v) if !v.is_array() => {
                    sets.push(vec![format!("{key}={v}")]);
                    labels.push(match v {
                        toml::Value::String(s) => s.clone(),
                        other => other.to_string(),
                    });
                }
                (None, toml::Value::Array(list)) => {
                    let mut s = Vec::new();
                    for item in list {
                        match item {
                            toml::Value::String(o) => s.push(o.clone()),
                            _ => {
                                return Err(Error::invalid(
                                    format!("{at}.values[{j}]"),
                                    "without `key`, each value is a list of \"KEY=VALUE\" overrides",
                                ))
                            }
                        }
                    }
                    labels.push(s.join(" "));
                    sets.push(s);
                }
                _ => {
                    return Err(Error::invalid(
                        format!("{at}.values[{j}]"),
                        "with `key`, each value is a scalar; without it, a list of \"KEY=VALUE\" overrides",
                    ))
                }
            }
        }
        if let Some(l) = &a.labels {
            if l.len() != sets.len() {
                return Err(Error::invalid(
                    format!("{at}.labels"),
                    format!("has {} labels for {} values", l.len(), sets.len()),
                ));
            }
            labels = l.clone();
        }
        axes.push(Axis {
            name: a.name.clone(),
            labels,
            sets,
        });
    }
    Ok((file, axes))
}

/// Runs the study at `path`, at most `max_points` points (in order, the first axis varying
/// slowest), writing into `out`.
pub fn run(
    path: &Path,
    out: &Path,
    threads: usize,
    max_points: usize,
    reporter: &dyn Reporter,
) -> Result<StudyOutcome> {
    let say = |line: String| reporter.report(Event::Line(&line));
    let (file, axes) = parse(path)?;
    let scene_ref = scene_ref(path, &file.scene);
    // Each point's scene is loaded when the point runs: one that does not load is recorded
    // as failed, with its reason, and the study goes on ([`validate`] checks them all without
    // running any).
    let mut combos: Vec<Vec<usize>> = vec![Vec::new()];
    for a in &axes {
        combos = combos
            .into_iter()
            .flat_map(|c| {
                (0..a.sets.len()).map(move |j| {
                    let mut c = c.clone();
                    c.push(j);
                    c
                })
            })
            .collect();
    }
    combos.truncate(max_points.max(1));
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    say(format!(
        "study {}: {} points of `{}`, metric `{}`{}",
        path.display(),
        combos.len(),
        file.scene,
        file.metric,
        file.description
            .as_ref()
            .map(|d| format!(" — {d}"))
            .unwrap_or_default()
    ));
    let mut points = Vec::new();
    for (n, c) in combos.iter().enumerate() {
        let mut sets = file.set.clone();
        let mut labels = Vec::new();
        for (a, &j) in axes.iter().zip(c) {
            sets.extend(a.sets[j].iter().cloned());
            labels.push(a.labels[j].clone());
        }
        let started = Instant::now();
        let mut extra = vec![None; file.record.len()];
        let outcome = (|| -> std::result::Result<(f64, f64, f64, u64), String> {
            let scene = crate::scene::load(&scene_ref, &sets).map_err(|e| e.to_string())?;
            let o = crate::sim::run::run(
                &scene,
                &crate::sim::run::RunOptions {
                    out: None,
                    threads,
                    restart: None,
                    stop: None,
                },
            )
            .map_err(|e| e.to_string())?;
            let err = o.summary["metrics"][file.metric.as_str()]
                .as_f64()
                .ok_or_else(|| format!("the run has no metric `{}`", file.metric))?;
            for (x, key) in extra.iter_mut().zip(&file.record) {
                *x = o.summary["metrics"][key.as_str()].as_f64();
            }
            let steps = o.solver.state.step;
            let particles = o.solver.particles().len() as u64;
            Ok((
                err,
                started.elapsed().as_secs_f64(),
                (particles * steps) as f64,
                steps,
            ))
        })();
        match &outcome {
            Ok((e, w, _, s)) => say(format!(
                "  [{}/{}] {}: error {:+.3e}, {:.1} s, {} steps",
                n + 1,
                combos.len(),
                labels.join(", "),
                e,
                w,
                s
            )),
            Err(why) => say(format!(
                "  [{}/{}] {}: FAILED: {why}",
                n + 1,
                combos.len(),
                labels.join(", ")
            )),
        }
        points.push(Point {
            labels,
            outcome,
            extra,
        });
        // The record so far, so that a long study can be read while it runs.
        write_csv(
            &out.join("study.csv"),
            &StudyOutcome::of(&file, &axes, points.clone()),
        )?;
    }
    let outcome = StudyOutcome::of(&file, &axes, points);
    write_csv(&out.join("study.csv"), &outcome)?;
    chart(&out.join("study.png"), &file, &outcome)?;
    say_outcome(&outcome, &say);
    say(format!(
        "wrote {} and {}",
        out.join("study.csv").display(),
        out.join("study.png").display()
    ));
    Ok(outcome)
}

/// The cheapest (in wall time) point whose |error| is within the target.
fn recommend(points: &[Point], target: f64) -> Option<usize> {
    points
        .iter()
        .enumerate()
        .filter_map(|(k, p)| p.outcome.as_ref().ok().map(|o| (k, o)))
        .filter(|(_, o)| o.0.abs() <= target)
        .min_by(|a, b| {
            a.1 .1
                .partial_cmp(&b.1 .1)
                .unwrap_or(std::cmp::Ordering::Equal)
        })
        .map(|(k, _)| k)
}

/// Prints the recommended point (or that none reached the target).
fn say_outcome(outcome: &StudyOutcome, say: &dyn Fn(String)) {
    let target = outcome.target_error;
    match outcome.recommended {
        Some(k) => {
            let p = &outcome.points[k];
            let (e, w, _, _) = p.outcome.clone().expect("recommended points succeeded");
            say(format!(
                "recommended for |error| <= {target}: {} (error {e:+.3e}, {w:.1} s)",
                outcome
                    .axes
                    .iter()
                    .zip(&p.labels)
                    .map(|(a, l)| format!("{a} = {l}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            ));
        }
        None => say(format!("no point reached |error| <= {target}")),
    }
}

/// The scene a study at `path` names: a built-in scene's name as it is, a file relative to the
/// study's folder.
fn scene_ref(path: &Path, scene: &str) -> String {
    if crate::scene::builtin::find(scene).is_some() {
        scene.to_string()
    } else {
        let base = path.parent().unwrap_or(Path::new("."));
        base.join(scene).to_string_lossy().into_owned()
    }
}

/// Reads and validates the study at `path` without running it: its own fields, and every
/// point's scene with its overrides. Returns the number of points.
pub fn validate(path: &Path) -> Result<usize> {
    let (file, axes) = parse(path)?;
    let scene_ref = scene_ref(path, &file.scene);
    let mut combos: Vec<Vec<String>> = vec![file.set.clone()];
    for a in &axes {
        combos = combos
            .into_iter()
            .flat_map(|c| {
                a.sets.iter().map(move |s| {
                    let mut c = c.clone();
                    c.extend(s.iter().cloned());
                    c
                })
            })
            .take(10_000)
            .collect();
    }
    for sets in &combos {
        crate::scene::load(&scene_ref, sets)?;
    }
    Ok(combos.len())
}

/// `fibersph study STUDY.toml --chart-only`: redraws `study.png` from the `study.csv` that a
/// run of the same study wrote into `out`, without running any point (a chart after a change of
/// its drawing, or of a study whose points took hours). The CSV's axis columns must be the
/// study's axes, in order, and each row's labels one of its axes' labels; a point's
/// `particle_steps` and `steps` may be empty.
pub fn redraw(path: &Path, out: &Path, reporter: &dyn Reporter) -> Result<StudyOutcome> {
    let say = |line: String| reporter.report(Event::Line(&line));
    let (file, axes) = parse(path)?;
    let csv_path = out.join("study.csv");
    if !csv_path.is_file() {
        return Err(Error::invalid(
            "--chart-only",
            format!(
                "{} does not exist; run the study first, or give the folder it wrote with --out",
                csv_path.display()
            ),
        ));
    }
    let text = std::fs::read_to_string(&csv_path).map_err(|e| Error::io(&csv_path, e))?;
    let bad = |row: usize, message: String| Error::Invalid {
        path: format!("{} row {row}", csv_path.display()),
        message,
    };
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .from_reader(text.as_bytes());
    let mut rows = reader.records();
    let header = match rows.next() {
        Some(Ok(h)) => h,
        Some(Err(e)) => return Err(bad(1, e.to_string())),
        None => return Err(bad(1, "the file is empty; it needs a header row".into())),
    };
    let names: Vec<String> = axes.iter().map(|a| a.name.clone()).collect();
    let expected = csv_header(&names, &file.record);
    let got: Vec<&str> = header.iter().collect();
    if got != expected {
        return Err(bad(
            1,
            format!(
                "the header is `{}`; this study's is `{}` (was the CSV written by another study?)",
                got.join(","),
                expected.join(",")
            ),
        ));
    }
    let n_axes = axes.len();
    let mut points = Vec::new();
    for (k, rec) in rows.enumerate() {
        let row = k + 2;
        let rec = rec.map_err(|e| bad(row, e.to_string()))?;
        if rec.len() != expected.len() {
            return Err(bad(
                row,
                format!(
                    "has {} fields; the header has {}",
                    rec.len(),
                    expected.len()
                ),
            ));
        }
        let labels: Vec<String> = rec.iter().take(n_axes).map(String::from).collect();
        for (a, l) in axes.iter().zip(&labels) {
            if !a.labels.contains(l) {
                return Err(bad(
                    row,
                    format!(
                        "`{l}` is not a value of axis `{}` (its values: {})",
                        a.name,
                        a.labels.join(", ")
                    ),
                ));
            }
        }
        let number = |col: usize| -> Result<f64> {
            let field = &rec[col];
            field
                .trim()
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| {
                    bad(
                        row,
                        format!("`{}` = `{field}` is not a finite number", expected[col]),
                    )
                })
        };
        let outcome = match &rec[n_axes] {
            "ok" => {
                // The chart reads the error and the wall time; the counts may be empty (NaN
                // and 0 here), as in a table transcribed from a report.
                let counted = |col: usize| -> Result<Option<f64>> {
                    if rec[col].trim().is_empty() {
                        Ok(None)
                    } else {
                        number(col).map(Some)
                    }
                };
                let steps = counted(n_axes + 5)?;
                if let Some(n) = steps.filter(|n| *n < 0.0 || n.fract() != 0.0) {
                    return Err(bad(row, format!("`steps` = {n} is not a count")));
                }
                let wall = number(n_axes + 3)?;
                if wall <= 0.0 {
                    return Err(bad(
                        row,
                        format!("`wall_seconds` = {wall}; the chart's log axis needs > 0"),
                    ));
                }
                Ok((
                    number(n_axes + 1)?,
                    wall,
                    counted(n_axes + 4)?.unwrap_or(f64::NAN),
                    steps.map_or(0, |n| n as u64),
                ))
            }
            "failed" => Err(rec[n_axes + 6].to_string()),
            other => {
                return Err(bad(
                    row,
                    format!("`status` = `{other}`; allowed: ok, failed"),
                ))
            }
        };
        // A recorded metric is empty where the run had none, else a number.
        let extra = (0..file.record.len())
            .map(|j| {
                let col = n_axes + 7 + j;
                if rec[col].trim().is_empty() {
                    Ok(None)
                } else {
                    number(col).map(Some)
                }
            })
            .collect::<Result<Vec<_>>>()?;
        points.push(Point {
            labels,
            outcome,
            extra,
        });
    }
    if points.is_empty() {
        return Err(bad(2, "the file has no points".into()));
    }
    let outcome = StudyOutcome::of(&file, &axes, points);
    chart(&out.join("study.png"), &file, &outcome)?;
    say(format!(
        "study {}: {} points read from {}",
        path.display(),
        outcome.points.len(),
        csv_path.display()
    ));
    say_outcome(&outcome, &say);
    say(format!("wrote {}", out.join("study.png").display()));
    Ok(outcome)
}

/// The points on the Pareto front (no other point is both cheaper and more accurate), by cost.
pub fn pareto(points: &[(f64, f64)]) -> Vec<usize> {
    let mut order: Vec<usize> = (0..points.len()).collect();
    order.sort_by(|&a, &b| {
        points[a]
            .0
            .partial_cmp(&points[b].0)
            .unwrap_or(std::cmp::Ordering::Equal)
    });
    let mut best = f64::INFINITY;
    let mut front = Vec::new();
    for k in order {
        if points[k].1 < best {
            best = points[k].1;
            front.push(k);
        }
    }
    front
}

/// The columns of `study.csv`: the axes, the outcome, the recorded metrics.
fn csv_header(axes: &[String], record: &[String]) -> Vec<String> {
    let mut header = axes.to_vec();
    header.extend(
        [
            "status",
            "error",
            "abs_error",
            "wall_seconds",
            "particle_steps",
            "steps",
            "reason",
        ]
        .map(String::from),
    );
    header.extend(record.iter().cloned());
    header
}

fn write_csv(path: &Path, o: &StudyOutcome) -> Result<()> {
    let mut w = csv::Writer::from_writer(Vec::new());
    let header = csv_header(&o.axes, &o.record);
    // The CSV is encoded in memory, then written atomically: an encoding failure is a failure of
    // the run (exit status 1), not bad input.
    let io = |e: csv::Error| Error::io(path, e.into());
    w.write_record(&header).map_err(io)?;
    for p in &o.points {
        let mut rec = p.labels.clone();
        match &p.outcome {
            Ok((e, s, ps, n)) => rec.extend([
                "ok".to_string(),
                format!("{e:.9e}"),
                format!("{:.9e}", e.abs()),
                format!("{s:.3}"),
                format!("{ps:.0}"),
                n.to_string(),
                String::new(),
            ]),
            Err(why) => rec.extend([
                "failed".to_string(),
                String::new(),
                String::new(),
                String::new(),
                String::new(),
                String::new(),
                why.clone(),
            ]),
        }
        rec.extend(
            p.extra
                .iter()
                .map(|x| x.map(|v| format!("{v:.9e}")).unwrap_or_default()),
        );
        w.write_record(&rec).map_err(io)?;
    }
    let bytes = w
        .into_inner()
        .map_err(|e| Error::io(path, e.into_error()))?;
    write_atomic(path, |f| f.write_all(&bytes))
}

/// A log axis tick's label: the 1, 2 and 5 of each decade (the others stay unlabelled, so
/// that labels do not overlap).
fn log_tick(v: f64, fmt: impl Fn(f64) -> String) -> String {
    if v.is_nan() || v <= 0.0 {
        return String::new();
    }
    let decade = 10f64.powf(v.log10().floor());
    let m = v / decade;
    [1.0, 2.0, 5.0]
        .iter()
        .find(|&&d| (m - d).abs() < 1e-6 * d)
        .map_or(String::new(), |&d| {
            let x = d * decade;
            // Round away the float noise of the decade (e.g. 0.30000000000000004).
            fmt((x * 1e12).round() / 1e12)
        })
}

/// Log–log chart of |error| against wall seconds, the Pareto front joined.
fn chart(path: &Path, file: &StudyFile, o: &StudyOutcome) -> Result<()> {
    register_font();
    let err = |e: String| Error::Plot {
        path: path.to_path_buf(),
        message: e,
    };
    let ok: Vec<(usize, (f64, f64))> = o
        .points
        .iter()
        .enumerate()
        .filter_map(|(k, p)| {
            p.outcome
                .as_ref()
                .ok()
                .map(|r| (k, (r.1, r.0.abs().max(1e-16))))
        })
        .collect();
    let tmp = crate::output::temp_path(path).with_extension("png");
    {
        let root = BitMapBackend::new(&tmp, (960, 680)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
        let xs = ok.iter().map(|p| p.1 .0);
        let ys = ok.iter().map(|p| p.1 .1).chain([o.target_error]);
        let (x0, x1) = xs.fold((f64::INFINITY, 0.0f64), |a, x| (a.0.min(x), a.1.max(x)));
        let (y0, y1) = ys.fold((f64::INFINITY, 0.0f64), |a, y| (a.0.min(y), a.1.max(y)));
        let (x0, x1) = if x0.is_finite() {
            (x0 / 1.5, x1 * 4.0)
        } else {
            (0.1, 10.0)
        };
        let (y0, y1) = if y0.is_finite() {
            (y0 / 2.0, y1 * 2.0)
        } else {
            (1e-3, 1.0)
        };
        let mut c = ChartBuilder::on(&root)
            .margin(20)
            .caption(
                format!("{}: |{}| against cost", file.scene, file.metric),
                (FONT, 22),
            )
            .x_label_area_size(50)
            .y_label_area_size(80)
            .build_cartesian_2d((x0..x1).log_scale(), (y0..y1).log_scale())
            .map_err(|e| err(e.to_string()))?;
        c.configure_mesh()
            .light_line_style(WHITE)
            .x_label_formatter(&|v| log_tick(*v, |v| format!("{v}")))
            .y_label_formatter(&|v| log_tick(*v, |v| format!("{v:.0e}")))
            .x_desc("wall time per run (s, this machine)")
            .y_desc(format!("|{}| (1)", file.metric))
            .label_style((FONT, 15))
            .axis_desc_style((FONT, 17))
            .draw()
            .map_err(|e| err(e.to_string()))?;
        let blue = RGBColor(0, 70, 200);
        let red = RGBColor(200, 30, 30);
        c.draw_series(ok.iter().map(|p| Circle::new(p.1, 5, blue.filled())))
            .map_err(|e| err(e.to_string()))?
            .label("study points")
            .legend(move |(x, y)| Circle::new((x + 10, y), 5, blue.filled()));
        let pts: Vec<(f64, f64)> = ok.iter().map(|p| p.1).collect();
        let front: Vec<(f64, f64)> = pareto(&pts).into_iter().map(|k| pts[k]).collect();
        c.draw_series(LineSeries::new(front.clone(), red.stroke_width(2)))
            .map_err(|e| err(e.to_string()))?
            .label("Pareto front")
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], red.stroke_width(2)));
        c.draw_series(
            front
                .iter()
                .map(|p| Circle::new(*p, 7, red.stroke_width(2))),
        )
        .map_err(|e| err(e.to_string()))?;
        c.draw_series(LineSeries::new(
            vec![(x0, o.target_error), (x1, o.target_error)],
            BLACK.stroke_width(1),
        ))
        .map_err(|e| err(e.to_string()))?
        .label(format!("target |error| = {}", o.target_error))
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK));
        if let Some(r) = o.recommended.and_then(|r| ok.iter().find(|p| p.0 == r)) {
            let green = RGBColor(0, 150, 0);
            c.draw_series(std::iter::once(Circle::new(r.1, 11, green.stroke_width(3))))
                .map_err(|e| err(e.to_string()))?
                .label(format!(
                    "recommended: the cheapest with |error| <= {}",
                    o.target_error
                ))
                .legend(move |(x, y)| Circle::new((x + 10, y), 6, green.stroke_width(3)));
        }
        // Each point's label names every axis with its value, placed beside the point where it
        // overlaps no other label or marker (candidates around the point, then farther out
        // with a leader line).
        let font = (FONT, 12).into_font();
        let (xr, yr) = c.plotting_area().get_pixel_range();
        let screen: Vec<(i32, i32)> = ok.iter().map(|p| c.backend_coord(&p.1)).collect();
        let mut taken: Vec<(i32, i32, i32, i32)> = screen
            .iter()
            .map(|&(x, y)| (x - 7, y - 7, x + 7, y + 7))
            .collect();
        let overlaps = |a: &(i32, i32, i32, i32), b: &(i32, i32, i32, i32)| {
            a.0 < b.2 && b.0 < a.2 && a.1 < b.3 && b.1 < a.3
        };
        // The legend goes to the plot's corner that covers the fewest points, and labels keep
        // out of it.
        let mut legend_texts = vec![
            "study points".to_string(),
            "Pareto front".to_string(),
            format!("target |error| = {}", o.target_error),
        ];
        if o.recommended.is_some() {
            legend_texts.push(format!(
                "recommended: the cheapest with |error| <= {}",
                o.target_error
            ));
        }
        let legend_font = TextStyle::from((FONT, 15).into_font());
        let mut legend_w = 0;
        for t in &legend_texts {
            let (w, _) = root
                .estimate_text_size(t, &legend_font)
                .map_err(|e| err(e.to_string()))?;
            legend_w = legend_w.max(w as i32);
        }
        // Marker, gaps and frame (plotters' legend layout, with a few pixels to spare).
        let (legend_w, legend_h) = (legend_w + 50, 22 * legend_texts.len() as i32 + 16);
        // Where plotters puts it may be a few pixels off the estimate: keep labels clear by 12.
        let slack = 12;
        let corners = [
            (
                SeriesLabelPosition::UpperRight,
                (xr.end - legend_w, yr.start),
            ),
            (SeriesLabelPosition::UpperLeft, (xr.start, yr.start)),
            (
                SeriesLabelPosition::LowerRight,
                (xr.end - legend_w, yr.end - legend_h),
            ),
            (
                SeriesLabelPosition::LowerLeft,
                (xr.start, yr.end - legend_h),
            ),
        ];
        let (legend_at, legend_box) = corners
            .iter()
            .map(|(pos, (x, y))| {
                let b = (
                    x - slack,
                    y - slack,
                    x + legend_w + slack,
                    y + legend_h + slack,
                );
                (pos.clone(), b)
            })
            .min_by_key(|(_, b)| taken.iter().filter(|t| overlaps(t, b)).count())
            .expect("four corners");
        taken.push(legend_box);
        for (n, (k, _)) in ok.iter().enumerate() {
            let text: String = o
                .axes
                .iter()
                .zip(&o.points[*k].labels)
                .map(|(a, l)| format!("{a} = {l}"))
                .collect::<Vec<_>>()
                .join(", ");
            let (w, h) = root
                .estimate_text_size(&text, &TextStyle::from(font.clone()))
                .map_err(|e| err(e.to_string()))?;
            let (w, h) = (w as i32, h as i32);
            let (px, py) = screen[n];
            // The first place, nearest first, that overlaps nothing; where every place
            // overlaps something, the one that overlaps least (in pixels).
            let overlap = |a: &(i32, i32, i32, i32), b: &(i32, i32, i32, i32)| -> i64 {
                let wx = (a.2.min(b.2) - a.0.max(b.0)).max(0) as i64;
                let wy = (a.3.min(b.3) - a.1.max(b.1)).max(0) as i64;
                wx * wy
            };
            // (box, leader line, overlap in pixels)
            type Place = ((i32, i32, i32, i32), bool, i64);
            let mut best: Option<Place> = None;
            'search: for dist in [10, 24, 40, 60, 90, 130] {
                for (dx, dy) in [
                    (dist, -h / 2),
                    (-w - dist, -h / 2),
                    (-w / 2, -h - dist),
                    (-w / 2, dist),
                    (dist, -h - dist / 2),
                    (dist, dist / 2),
                    (-w - dist, -h - dist / 2),
                    (-w - dist, dist / 2),
                ] {
                    let b = (px + dx, py + dy, px + dx + w, py + dy + h);
                    let inside =
                        b.0 >= xr.start && b.2 <= xr.end && b.1 >= yr.start && b.3 <= yr.end;
                    if !inside {
                        continue;
                    }
                    let score: i64 = taken.iter().map(|t| overlap(t, &b)).sum();
                    if best.is_none_or(|(_, _, s)| score < s) {
                        best = Some((b, dist > 10, score));
                    }
                    if score == 0 {
                        break 'search;
                    }
                }
            }
            let (b, leader) = best.map_or(
                ((px + 10, py - h / 2, px + 10 + w, py + h / 2), false),
                |(b, l, _)| (b, l),
            );
            if leader {
                let (lx, ly) = ((b.0 + b.2) / 2, (b.1 + b.3) / 2);
                let (ex, ey) = (
                    lx.clamp(b.0, b.2).min(b.2).max(b.0),
                    if ly > py { b.1 } else { b.3 },
                );
                root.draw(&PathElement::new(
                    vec![(px, py), (ex, ey)],
                    RGBColor(150, 150, 150),
                ))
                .map_err(|e| err(e.to_string()))?;
            }
            root.draw(&Text::new(text, (b.0, b.1), font.clone()))
                .map_err(|e| err(e.to_string()))?;
            taken.push(b);
        }
        c.configure_series_labels()
            .position(legend_at)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font((FONT, 15))
            .draw()
            .map_err(|e| err(e.to_string()))?;
        root.present().map_err(|e| err(e.to_string()))?;
    }
    std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))
}

/// The default output folder of a study: `runs/studies/NAME`.
pub fn default_out(path: &Path) -> PathBuf {
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "study".into());
    PathBuf::from("runs").join("studies").join(stem)
}
