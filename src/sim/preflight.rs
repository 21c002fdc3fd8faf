//! What a scene will cost before it runs (`fibersph check`): particles, every Δt limit and the
//! binding one, predicted steps and memory.

use super::setup;
use crate::config::Integrator;
use crate::error::Result;
use crate::scene::Scene;
use crate::sph::solver::Solver;
use crate::sph::timestep::{self, Binding, DtLimits, ImplicitLimits};

/// What a scene will cost, before it runs.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Preflight {
    pub particles: usize,
    pub fibers_per_particle: usize,
    pub neighbors_per_particle: f64,
    /// Every explicit limit, s.
    pub dt_limits: DtLimits,
    /// The first step, s.
    pub dt: f64,
    pub binding_limit: Binding,
    pub predicted_steps: u64,
    pub memory_bytes: u64,
    /// Smoothing length, m.
    pub h: f64,
    /// Penalty sound speed, m/s.
    pub sound_speed: f64,
    /// How the penalty bulk modulus and the mass scaling were chosen.
    pub numerics: crate::scene::defaults::Numerics,
    /// The implicit step's limits (with `time.integrator = "implicit"`), s; `dt` and
    /// `binding_limit` are then the implicit step's, and `dt_limits` the explicit step's it
    /// replaces.
    pub implicit_limits: Option<ImplicitLimits>,
    /// The implicit step's start from rest: the steps that grow it from the explicit step
    /// (Δt ≤ t + Δt_explicit) to `dt`, counted in `predicted_steps` (0 otherwise).
    pub start_steps: u64,
    pub warnings: Vec<String>,
}

/// Builds the solver and its pre-flight report.
pub fn preflight(scene: &Scene) -> Result<(Solver, Preflight)> {
    let mut s = setup::solver(scene)?;
    let mut info = s.next_dt();
    let sph = setup::sph_setup(scene)?;
    let end = sph.end;
    let mut warnings = Vec::new();
    let mut implicit_limits = None;
    let mut start_steps = 0;
    if matches!(s.config.integrator, Integrator::Implicit(_)) {
        // The velocity gradient of the initial state (the step's first pass repeats it).
        s.stage_gradient();
        let lim = timestep::implicit_limits(s.particles(), &s.config, s.tool_speed());
        let (binding, dt) = lim.binding();
        let dt = match s.config.fixed_dt {
            Some(dt) => dt,
            None => (s.config.safety * dt).min(end),
        };
        if s.config.fixed_dt.is_none() {
            // t doubles a step from the explicit step until t + Δt_explicit reaches dt.
            let explicit = info.dt;
            start_steps = (dt / explicit).log2().ceil().max(0.0) as u64;
        }
        info.dt = dt;
        info.binding = if s.config.fixed_dt.is_some() {
            Binding::Fixed
        } else {
            binding
        };
        implicit_limits = Some(lim);
        if s.config.mass_scaling > 1.0 {
            warnings.push(format!(
                "time.mass_scaling = {} with the implicit integrator: its step has no viscous limit for mass scaling to raise, and the scaled inertia changes the flow; give time.mass_scaling = 1 (the default for the implicit step)",
                s.config.mass_scaling
            ));
        }
    }
    if s.config.fixed_dt.is_some() && implicit_limits.is_none() {
        let (name, lim) = info.limits.binding();
        if info.dt > lim {
            warnings.push(format!(
                "time.dt = {} s exceeds the {name} limit {lim:e} s by a factor {:.3}: the explicit step may be unstable",
                info.dt,
                info.dt / lim
            ));
        }
    }
    let nb = s.neighbors_in_support();
    let p = s.particles();
    let pf = Preflight {
        particles: p.len(),
        fibers_per_particle: p.np,
        neighbors_per_particle: nb,
        dt_limits: info.limits,
        dt: info.dt,
        binding_limit: info.binding,
        predicted_steps: (end / info.dt).ceil() as u64 + start_steps,
        memory_bytes: setup::memory_estimate(
            p.len(),
            p.np,
            s.boundary.walls.len(),
            s.state.lists.mean_len(),
        ) + s.boundary.ghost_bytes() as u64
            + if implicit_limits.is_some() {
                s.implicit_memory_bytes()
            } else {
                0
            },
        h: s.config.h,
        sound_speed: s.sound_speed(),
        numerics: sph.numerics.clone(),
        implicit_limits,
        start_steps,
        warnings,
    };
    Ok((s, pf))
}

impl std::fmt::Display for Preflight {
    /// The report as `fibersph check` and `fibersph run` print it: the cost in three lines, then
    /// how K and S were chosen.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "particles: {} ({} fibers each), neighbours per particle: {:.1}, h = {:e} m",
            self.particles, self.fibers_per_particle, self.neighbors_per_particle, self.h
        )?;
        writeln!(
            f,
            "dt limits: acoustic {:e} s (c = {:.4e} m/s), viscous {:e} s, force {:e} s",
            self.dt_limits.acoustic, self.sound_speed, self.dt_limits.viscous, self.dt_limits.force
        )?;
        if let Some(lim) = &self.implicit_limits {
            let (name, explicit) = self.dt_limits.binding();
            writeln!(
                f,
                "implicit step limits: flow {:e} s, orientation {:e} s, tool {:e} s; the implicit step {:e} s replaces the explicit {:e} s ({name} limit), {:.1} times larger",
                lim.flow,
                lim.orientation,
                lim.tool,
                self.dt,
                explicit,
                self.dt / explicit
            )?;
            if self.start_steps > 0 {
                writeln!(
                    f,
                    "implicit start: the step grows from the explicit one (dt <= t + dt_explicit), {} steps to reach it",
                    self.start_steps
                )?;
            }
        }
        write!(
            f,
            "dt = {:e} s, binding: {}, predicted steps: {}, memory: {:.1} MB",
            self.dt,
            self.binding_limit,
            self.predicted_steps,
            self.memory_bytes as f64 / 1e6
        )?;
        let why = |c: &crate::scene::defaults::Choice| match &c.derived {
            Some(w) => format!("derived: {w}"),
            None => "given by the scene".to_string(),
        };
        write!(
            f,
            "\nbulk modulus K = {:.4e} Pa ({})\nmass scaling S = {:.4e} ({})",
            self.numerics.bulk_modulus.value,
            why(&self.numerics.bulk_modulus),
            self.numerics.mass_scaling.value,
            why(&self.numerics.mass_scaling)
        )
    }
}
