//! Material-point driver: one material point through a sequence of loading segments
//! (the seed paper's single-element checks, Figs. 1–5).
//!
//! Each increment: the incremental deformation gradient FΔ = exp(L Δt) (exact for a constant
//! L, so the affine fiber update reproduces p(t) = exp(Lt)p0/|exp(Lt)p0| to round-off), the fiber
//! update, the time-discrete stress update of [`crate::material::StressUpdate`] with ΔE/Δt = D,
//! and the penalty pressure P = −K(J − 1). A uniaxial-stress segment solves the incompressible
//! rest of D every increment so that every stress component but σ_nn vanishes; its pressure is
//! then the Lagrange multiplier of incompressibility (J stays 1).

mod uniaxial;

use crate::error::{Error, Result};
use crate::material::{
    penalty_pressure, FiberPopulation, FiberUpdate, Fibers, Material, StressUpdate, Sym3,
};
use crate::scene::{ElementSetup, Loading, Scene, SceneSetup};
use glam::{DMat3, DVec3};

/// The state after one increment (one CSV row).
#[derive(Debug, Clone)]
pub struct Row {
    /// Increment number, from 1.
    pub step: u64,
    /// Segment index, from 0.
    pub segment: usize,
    /// Time at the end of the increment, s.
    pub t: f64,
    /// Total deformation gradient.
    pub f: DMat3,
    /// Volume ratio det F.
    pub j: f64,
    /// Pressure, Pa (positive in compression).
    pub pressure: f64,
    /// Deviatoric stress, Pa.
    pub tau: Sym3,
    /// Strain rate of the increment, 1/s.
    pub d: Sym3,
    /// Orientation tensor after the increment (`None` without fibers).
    pub a2: Option<Sym3>,
    /// Fiber directions after the increment.
    pub fibers: Vec<DVec3>,
    /// Accumulated strain of the measured component (see [`Measure`]).
    pub strain: f64,
    /// Stress-to-strain-rate ratio of the measured component, Pa·s (NaN if none).
    pub apparent_viscosity: f64,
}

/// What each segment's stress-to-strain-rate ratio measures.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Measure {
    /// σ_nn/ε̇_nn under uniaxial stress along n; strain ∫|ε̇| dt.
    Uniaxial { axis: DVec3 },
    /// τ_ij/(2D_ij) = τ_ij/γ̇ for a shear; strain γ = ∫2|D_ij| dt.
    Shear { i: usize, j: usize },
    /// (τ_nn − τ_mm)/D_nn for an extension; strain ∫|D_nn| dt.
    Normal { n: usize, m: usize },
    /// Purely volumetric D: no ratio; strain ∫|tr D| dt.
    Volumetric,
}

impl Measure {
    /// Picks the measure for a segment's loading.
    pub fn for_loading(loading: &Loading) -> Measure {
        match *loading {
            Loading::UniaxialStress { axis, .. } => Measure::Uniaxial { axis },
            Loading::VelocityGradient(l) => {
                let d = Sym3::sym(&l);
                let dev = d.dev();
                let (mut bi, mut bj, mut off) = (0, 1, 0.0f64);
                for (i, j) in [(0, 1), (0, 2), (1, 2)] {
                    if d.get(i, j).abs() > off {
                        (bi, bj, off) = (i, j, d.get(i, j).abs());
                    }
                }
                let diag = (0..3).map(|k| dev.get(k, k).abs()).fold(0.0, f64::max);
                if off == 0.0 && diag == 0.0 {
                    return Measure::Volumetric;
                }
                if off > diag {
                    return Measure::Shear { i: bi, j: bj };
                }
                let n = (0..3).fold(0, |b, k| {
                    if d.get(k, k).abs() > d.get(b, b).abs() {
                        k
                    } else {
                        b
                    }
                });
                let s = d.get(n, n).signum();
                let m = (0..3)
                    .filter(|&k| k != n)
                    .fold(None, |b: Option<usize>, k| match b {
                        Some(b) if s * d.get(b, b) <= s * d.get(k, k) => Some(b),
                        _ => Some(k),
                    })
                    .expect("two other axes");
                Measure::Normal { n, m }
            }
        }
    }

    /// The plot label of the ratio.
    pub fn label(&self) -> String {
        const X: [&str; 3] = ["1", "2", "3"];
        match *self {
            Measure::Uniaxial { axis } => {
                format!("σnn/Dnn, n = ({:.2}, {:.2}, {:.2})", axis.x, axis.y, axis.z)
            }
            Measure::Shear { i, j } => format!("τ{}{}/(2 D{}{})", X[i], X[j], X[i], X[j]),
            Measure::Normal { n, m } => format!("(τ{0}{0} − τ{1}{1})/D{0}{0}", X[n], X[m]),
            Measure::Volumetric => "pressure".into(),
        }
    }

    fn ratio(&self, tau: Sym3, pressure: f64, d: Sym3, rate: f64) -> f64 {
        match *self {
            Measure::Uniaxial { axis } => (tau.quad(axis) - pressure) / rate,
            Measure::Shear { i, j } => tau.get(i, j) / (2.0 * d.get(i, j)),
            Measure::Normal { n, m } => (tau.get(n, n) - tau.get(m, m)) / d.get(n, n),
            Measure::Volumetric => f64::NAN,
        }
    }

    fn strain_rate(&self, d: Sym3, rate: f64) -> f64 {
        match *self {
            Measure::Uniaxial { .. } => rate.abs(),
            Measure::Shear { i, j } => 2.0 * d.get(i, j).abs(),
            Measure::Normal { n, .. } => d.get(n, n).abs(),
            Measure::Volumetric => d.trace().abs(),
        }
    }
}

/// The result of an element run.
#[derive(Debug, Clone)]
pub struct ElementRun {
    pub rows: Vec<Row>,
    /// The measure of each segment.
    pub measures: Vec<Measure>,
    /// Number of fibers per row (0 without fibers).
    pub fiber_count: usize,
}

/// Runs an element scene.
pub fn run(scene: &Scene) -> Result<ElementRun> {
    let SceneSetup::Element(setup) = &scene.setup else {
        return Err(Error::Usage(format!(
            "`{}` is not an element scene (kind = \"element\")",
            scene.name
        )));
    };
    let (population, fiber_update) = match &scene.fibers {
        Some(f) => (f.population.clone(), f.update),
        None => (
            FiberPopulation {
                directions: vec![],
                weights: vec![],
            },
            FiberUpdate::Frozen,
        ),
    };
    run_element(&scene.material, population, fiber_update, setup)
}

/// Runs the element driver on explicit inputs.
pub fn run_element(
    material: &Material,
    mut fibers: FiberPopulation,
    fiber_update: FiberUpdate,
    setup: &ElementSetup,
) -> Result<ElementRun> {
    let has_fibers = !fibers.is_empty();
    let total: u64 = setup.segments.iter().map(|s| s.steps).sum();
    let mut rows = Vec::with_capacity(total as usize);
    let mut measures = Vec::with_capacity(setup.segments.len());
    let mut f = DMat3::IDENTITY;
    let mut tau = Sym3::ZERO;
    let mut t = 0.0;
    let mut strain = 0.0;
    let mut step: u64 = 0;
    let mut end = fibers.clone();
    for (si, seg) in setup.segments.iter().enumerate() {
        let measure = Measure::for_loading(&seg.loading);
        measures.push(measure);
        let dt = seg.duration / seg.steps as f64;
        let fixed_inc = match seg.loading {
            Loading::VelocityGradient(l) => Some((exp3(&(l * dt)), Sym3::sym(&l))),
            Loading::UniaxialStress { .. } => None,
        };
        for k in 0..seg.steps {
            step += 1;
            let first = step == 1;
            let (f_inc, d, rate, pressure_override) = match (fixed_inc, seg.loading) {
                (Some((f_inc, d)), _) => {
                    advance(&fibers, &mut end, &f_inc, fiber_update);
                    (f_inc, d, 0.0, None)
                }
                (None, Loading::UniaxialStress { axis, rate }) => {
                    let sol = uniaxial::solve(
                        material,
                        setup.update,
                        first,
                        tau,
                        &fibers,
                        &mut end,
                        fiber_update,
                        axis,
                        rate,
                        dt,
                    )
                    .map_err(|m| Error::Diverged {
                        step,
                        time: t + dt,
                        message: m,
                    })?;
                    (sol.f_inc, sol.d, rate, Some(sol.pressure))
                }
                (None, Loading::VelocityGradient(_)) => {
                    unreachable!("velocity gradients are precomputed")
                }
            };
            tau = setup.update.stress(
                &material.viscosity,
                first,
                tau,
                fibers.view(),
                end.view(),
                d,
            );
            f = f_inc * f;
            std::mem::swap(&mut fibers, &mut end);
            // Exact time of the increment end without accumulating round-off over segments.
            t = setup.segments[..si].iter().map(|s| s.duration).sum::<f64>() + (k + 1) as f64 * dt;
            let j = f.determinant();
            let pressure =
                pressure_override.unwrap_or_else(|| penalty_pressure(material.bulk_modulus, j));
            strain += measure.strain_rate(d, rate) * dt;
            let row = Row {
                step,
                segment: si,
                t,
                f,
                j,
                pressure,
                tau,
                d,
                a2: has_fibers.then(|| fibers.view().a2()),
                fibers: fibers.directions.clone(),
                strain,
                apparent_viscosity: measure.ratio(tau, pressure, d, rate),
            };
            check_finite(&row)?;
            rows.push(row);
        }
    }
    Ok(ElementRun {
        rows,
        measures,
        fiber_count: fibers.len(),
    })
}

/// The fiber state at the end of an increment, written into `end`.
pub(crate) fn advance(
    start: &FiberPopulation,
    end: &mut FiberPopulation,
    f_inc: &DMat3,
    update: FiberUpdate,
) {
    end.directions.clear();
    end.directions.extend_from_slice(&start.directions);
    end.weights.clear();
    end.weights.extend_from_slice(&start.weights);
    if update == FiberUpdate::Affine {
        end.apply_affine(f_inc);
    }
}

fn check_finite(r: &Row) -> Result<()> {
    let bad = |what: &str| Error::Diverged {
        step: r.step,
        time: r.t,
        message: format!("{what} is not finite"),
    };
    if !r.tau.is_finite() {
        return Err(bad("the deviatoric stress"));
    }
    if !r.f.is_finite() || !r.j.is_finite() || !r.pressure.is_finite() {
        return Err(bad("the deformation gradient or pressure"));
    }
    if r.fibers.iter().any(|p| !p.is_finite()) {
        return Err(bad("a fiber direction"));
    }
    Ok(())
}

/// The matrix exponential exp(M) (nalgebra's Padé approximant with scaling and squaring).
pub fn exp3(m: &DMat3) -> DMat3 {
    let n = nalgebra::Matrix3::from_fn(|i, j| m.col(j)[i]);
    let e = n.exp();
    let col = |j: usize| DVec3::new(e[(0, j)], e[(1, j)], e[(2, j)]);
    DMat3::from_cols(col(0), col(1), col(2))
}

/// The stress of the explicit update for a row: η(previous fibers) : D. Exposed for checks.
pub fn explicit_stress(material: &Material, previous: Fibers<'_>, d: Sym3) -> Sym3 {
    StressUpdate::Explicit.stress(
        &material.viscosity,
        false,
        Sym3::ZERO,
        previous,
        previous,
        d,
    )
}
