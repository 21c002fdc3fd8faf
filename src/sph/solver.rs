//! The explicit SPH step: [`Solver::advance`] calls the passes in order.
//!
//! Per step, with state (x, v, ρ, τ, fibers) at tⁿ:
//! 1. neighbours: Verlet lists rebuilt when the largest displacement (of particles and walls)
//!    exceeds skin/2, otherwise the wall ghosts follow their sources ([`super::boundary`]);
//! 2. gradient pass ([`passes::gradient`]): corrected velocity gradient, kernel correction,
//!    δ-SPH rate, shifting direction, volume error; with the volume-consistency shift on, the
//!    volume pass ([`passes::volume`]) turns the volume error into its shift direction;
//! 3. the time step from the acoustic, viscous and force limits ([`super::timestep`]);
//! 4. material pass ([`passes::material`]): the seed's explicit stress update, affine fibers,
//!    continuity and the penalty pressure; then the wall ghosts' stresses;
//! 5. force pass ([`passes::forces`]): momentum from the antisymmetric corrected pair form,
//!    and the walls' reactions; Coulomb friction relaxes;
//! 6. integration ([`passes::integrate`]): symplectic Euler, particle shifting and the
//!    volume-consistency shift; then the force-controlled tools move and the contact keeps
//!    particles inside the mold.
//!
//! `advance` is the one place where the sequence of passes is written. With
//! `time.integrator = "implicit"` ([`super::implicit`]) steps 4–5 become one velocity solve over
//! the same gradient: the step's limits are the flow's and the fibers', the solved velocity
//! gradient drives the material pass (FΔ = exp(LΔt)) and step 6 is the explicit one's; Coulomb
//! walls repeat the solve over an active set of sliding particles. A domain
//! decomposition would exchange halo particles between steps 1 and 2 (and ghost stresses after
//! 4), without touching the passes themselves.

use super::boundary::Boundary;
use super::config::{ImplicitSettings, Integrator, ShiftVolume, SolverConfig};
use super::domain::Domain;
use super::kernel::with_kernel;
use super::neighbors;
use super::particles::Particles;
use super::passes::{self, forces::ForceParams, gradient::GradientParams, GradientScratch};
use super::state::State;
use super::timestep::{self, Binding, DtLimits, StepInfo};
use crate::config::PreconditionerName;
use crate::material::{Material, Sym3};
use crate::walls::Wall;
use rayon::prelude::*;
use std::time::Instant;

/// Wall-clock seconds spent per stage.
#[derive(Debug, Clone, Copy, Default, serde::Serialize)]
pub struct StageSeconds {
    pub neighbors: f64,
    pub gradient: f64,
    pub material: f64,
    pub forces: f64,
    pub integrate: f64,
    /// Ghost updates and contact.
    pub walls: f64,
}

/// The particle solver: the state, its walls, the settings and each pass's scratch.
pub struct Solver {
    pub state: State,
    pub domain: Domain,
    pub material: Material,
    pub config: SolverConfig,
    pub boundary: Boundary,
    /// What the gradient pass writes besides L (B, δ-SPH rate, shifting direction).
    pub grad: GradientScratch,
    /// σ_i/ρ_i² from the material pass, Pa·m⁶/kg².
    pub s: Vec<Sym3>,
    /// Distance each particle moved in the last integration, m.
    step_move: Vec<f64>,
    /// Σ_j V_j (e_i + e_j) ∇W_ij of the volume-consistency shift, 1/m (empty when it is off).
    vol_grad: Vec<glam::DVec3>,
    /// The step's shift of each particle, m (not written with both shifts off).
    shift_dr: Vec<glam::DVec3>,
    /// The Jacobian det(I + ∇δr) of the step's shift at each particle (empty unless the
    /// shifted volume follows the shift).
    shift_jac: Vec<f64>,
    /// The volume sum χ₀ of the initial lattice ([`super::kernel::lattice_sum`]).
    chi0: f64,
    pub stage: StageSeconds,
    /// The smallest reference density, kg/m³ (reference densities never change).
    rho0_min: f64,
    /// What the last implicit step's solve did (zero for the explicit integrator).
    pub implicit_stats: super::implicit::ImplicitStats,
    /// Why the last step failed (an implicit solve that did not converge within its budget,
    /// after its retries); the run stops on it.
    pub failure: Option<String>,
    /// The implicit step's tangents and history stresses.
    implicit: ImplicitScratch,
    /// Whether a solve of this step used block Jacobi alone because the two-level
    /// preconditioner's coarse matrix did not factor.
    implicit_coarse_fallback: bool,
    /// The pass the step is in (for the error of a panic in it).
    pub pass: &'static str,
}

/// The Coulomb walls' active set in the implicit step stops when no particle changes and no
/// friction load moves by more than this fraction of the largest…
const FRICTION_TOLERANCE: f64 = 0.01;
/// …or after this many passes (solves after the first; the run warns).
const FRICTION_PASSES: u32 = 20;

/// The implicit step's per-particle buffers during a solve, bytes: the scratch below (the
/// Mandel tangent 288, history stress 48, force and right-hand side 48, diagonal block 72), v⁰
/// and v¹ 48, the solve's wall-motion terms and the stick continuation of σ_h 272, the
/// right-hand side, iterate and result copy (72) and the workspace of CG (96) or BiCGSTAB (216),
/// the operator's application buffers 312 (the continuation's force included), block Jacobi's
/// inverses 72 and the result 24.
const IMPLICIT_BYTES_PER_PARTICLE: usize = 456 + 48 + 272 + 288 + 312 + 72 + 24;

/// The implicit step's per-particle buffers.
#[derive(Default)]
struct ImplicitScratch {
    c: Vec<super::implicit::Mandel>,
    hist: Vec<Sym3>,
    force: Vec<glam::DVec3>,
    rhs: Vec<glam::DVec3>,
    diag: Vec<glam::DMat3>,
    /// The Coulomb walls' friction loads on the sliding particles (N; empty without).
    friction_load: Vec<glam::DVec3>,
    /// Hourglass control's pair viscosities of this step (Pa·s; empty without hourglass
    /// control, or before the step's first solve, which computes them for its re-solves and
    /// its reactions: they are read from the step's start).
    hourglass: Vec<f64>,
}

/// How to reproduce a run from a snapshot: the state and the counters a snapshot stores.
pub struct Resume {
    pub particles: Particles,
    pub time: f64,
    pub step: u64,
    pub rebuilds: u64,
    pub leaks: u64,
    pub wall_corrections: u64,
    /// The force-controlled walls' state, one per wall.
    pub wall_force_state: Vec<crate::walls::ForceState>,
    /// Where the stored run built its lists last (None: rebuild them now, with reordering,
    /// as writing a snapshot does, [`Solver::resync`]).
    pub build: Option<BuildState>,
}

/// What a solver's neighbour lists and wall ghosts were built from: with it a stored state
/// resumes with the very lists and ghosts its run had, so that it continues that run bitwise
/// from any step (not only from one that rebuilt them, as a scheduled snapshot does).
#[derive(Debug, Clone, PartialEq)]
pub struct BuildState {
    /// Particle positions at the last build, m (in the particles' order).
    pub x: Vec<glam::DVec3>,
    /// Time of the last build, s.
    pub time: f64,
    /// The force-controlled walls' state at the last build, one per wall.
    pub wall_force_state: Vec<crate::walls::ForceState>,
    /// λ_min, λ_max of each particle from its fibers at the last build, Pa·s.
    pub lambda_min: Vec<f64>,
    pub lambda_max: Vec<f64>,
    /// List rebuilds since the last reordering one.
    pub rebuilds_since_reorder: u32,
}

fn rho0_min(p: &Particles) -> f64 {
    p.rho0.iter().copied().fold(f64::INFINITY, f64::min)
}

impl Solver {
    pub fn new(
        particles: Particles,
        domain: Domain,
        material: Material,
        config: SolverConfig,
    ) -> Solver {
        Solver::with_walls(particles, domain, material, config, Vec::new())
    }

    /// A solver with mold walls and tools.
    pub fn with_walls(
        particles: Particles,
        domain: Domain,
        material: Material,
        config: SolverConfig,
        walls: Vec<Wall>,
    ) -> Solver {
        let n = particles.len();
        let mut particles = particles;
        let boundary = Boundary::new(walls, &mut particles);
        let chi0 =
            with_kernel!(config.kernel, K => super::kernel::lattice_sum::<K>(config.h, config.dx));
        let mut s = Solver {
            rho0_min: rho0_min(&particles),
            state: State {
                particles,
                ..State::default()
            },
            boundary,
            domain,
            material,
            config,
            grad: GradientScratch::new(n),
            s: vec![Sym3::ZERO; n],
            step_move: vec![0.0; n],
            vol_grad: Vec::new(),
            shift_dr: Vec::new(),
            shift_jac: Vec::new(),
            chi0,
            stage: StageSeconds::default(),
            implicit_stats: Default::default(),
            implicit_coarse_fallback: false,
            failure: None,
            implicit: ImplicitScratch::default(),
            pass: "setup",
        };
        s.rebuild(true);
        s.refresh_stress_state();
        s
    }

    /// Marks the start of pass `name` of the step (a panic in it is reported with its name),
    /// and injects the fault `FIBERSPH_INJECT_PANIC=PASS:STEP` names, for the reliability
    /// tests: a panic in a worker thread of that pass at that step (1-based).
    fn enter(&mut self, name: &'static str) {
        self.pass = name;
        if let Some(fault) = crate::error::injected_fault(name, self.state.step + 1) {
            let n = self.state.particles.len().max(2);
            (0..n).into_par_iter().for_each(|i| {
                if i == n / 2 {
                    panic!("{fault}");
                }
            });
        }
    }

    /// The particles.
    pub fn particles(&self) -> &Particles {
        &self.state.particles
    }

    /// The walls.
    pub fn walls(&self) -> &[Wall] {
        &self.boundary.walls
    }

    /// Simulated time, s.
    pub fn time(&self) -> f64 {
        self.state.time
    }

    /// Kernel support 2h plus the skin, m.
    pub fn list_radius(&self) -> f64 {
        self.config.list_radius()
    }

    /// The penalty sound speed c = √(K/(Sρ0)), m/s.
    pub fn sound_speed(&self) -> f64 {
        (self.material.bulk_modulus / (self.config.mass_scaling * self.rho0_min)).sqrt()
    }

    /// Rebuilds the Verlet lists (reordering particles by cell when `reorder`), the wall ghosts
    /// and every particle's λ_min and λ_max.
    fn rebuild(&mut self, reorder: bool) {
        let t0 = Instant::now();
        let radius = self.list_radius();
        let st = &mut self.state;
        if reorder {
            // Sort by cell first, then build the lists once on the reordered particles.
            let grid = neighbors::CellGrid::build(&st.particles.x, &self.domain, radius);
            st.particles.permute(&neighbors::locality_order(&grid));
            st.rebuilds_since_reorder = 0;
        } else {
            st.rebuilds_since_reorder += 1;
        }
        st.lists = neighbors::build_lists(&st.particles.x, &self.domain, radius);
        st.time_build = st.time;
        st.rebuilds += 1;
        self.boundary
            .rebuild(&st.particles, &self.domain, &self.config, st.time);
        let law = self.material.viscosity;
        let p = &mut st.particles;
        let n = p.len();
        if law.uses_fibers() {
            let (lo, hi): (Vec<f64>, Vec<f64>) = (0..n)
                .into_par_iter()
                .map(|i| law.stiffness_range(p.fibers(i)))
                .unzip();
            p.lambda_min = lo;
            p.lambda_max = hi;
        } else {
            // A law without fibers has one stiffness for every state.
            let (lo, hi) = (law.lambda_min_bound(), law.lambda_max_bound());
            p.lambda_min.clear();
            p.lambda_min.resize(n, lo);
            p.lambda_max.clear();
            p.lambda_max.resize(n, hi);
        }
        self.stage.neighbors += t0.elapsed().as_secs_f64();
    }

    /// σ/ρ² and the pressure from the current τ and ρ (after setup or a restart).
    pub fn refresh_stress_state(&mut self) {
        let k = self.material.bulk_modulus;
        let p = &mut self.state.particles;
        for i in 0..p.len() {
            p.p[i] = crate::material::penalty_pressure(k, p.j(i));
            self.s[i] = super::pairs::stress_over_rho2(p.tau[i], p.p[i], p.rho[i]);
        }
    }

    /// The explicit limits for the current state.
    pub fn limits(&self) -> DtLimits {
        timestep::limits(&self.state.particles, &self.config, self.sound_speed())
    }

    /// The step the solver would take now: safety × the binding limit, or the fixed step.
    pub fn next_dt(&self) -> StepInfo {
        timestep::choose(self.limits(), &self.config)
    }

    /// Advances one step of at most `dt_cap` seconds.
    pub fn advance(&mut self, dt_cap: f64) -> StepInfo {
        if let Integrator::Implicit(settings) = self.config.integrator {
            return self.advance_implicit(dt_cap, settings);
        }
        let t = self.state.time;
        self.begin(t);
        self.stage_gradient();
        self.stage_volume();
        let mut info = self.next_dt();
        info.dt = info.dt.min(dt_cap);
        let dt = info.dt;
        self.stage_material(dt, passes::material::MaterialStep::EXPLICIT);
        self.stage_ghost_stress();
        self.stage_forces();
        self.boundary.relax_friction(&mut self.state.particles);
        self.stage_integrate(dt);
        self.end(dt);
        info
    }

    /// The implicit step (backward Euler in velocity, [`super::implicit`]): the gradient pass
    /// at the start of the step, the step from the flow and orientation limits, the velocity
    /// solve (retried with a quarter of the step when CG does not converge), then the material
    /// pass with the solved velocity gradient (FΔ = exp(LΔt)) and the integration.
    fn advance_implicit(&mut self, dt_cap: f64, settings: ImplicitSettings) -> StepInfo {
        let t = self.state.time;
        self.begin(t);
        self.stage_gradient();
        self.stage_volume();
        let limits = self.limits();
        let (mut binding, lim) =
            timestep::implicit_limits(&self.state.particles, &self.config, self.tool_speed())
                .binding();
        let mut dt = match self.config.fixed_dt {
            Some(dt) => {
                binding = Binding::Fixed;
                dt
            }
            None => {
                // From rest the flow and orientation limits are infinite: the step grows from
                // the explicit one, t + Δt_explicit (restart-safe: a function of the state).
                let start = t + timestep::choose(limits, &self.config).dt;
                if start < self.config.safety * lim {
                    binding = Binding::Start;
                    start
                } else {
                    self.config.safety * lim
                }
            }
        };
        dt = dt.min(dt_cap);
        let t0 = Instant::now();
        let v0 = self.state.particles.v.clone();
        let mut v1 = v0.clone();
        let mut retries = 0;
        let (mut applications, mut apply_seconds) = (0, 0.0);
        let result = loop {
            v1.copy_from_slice(&v0);
            let r = self.implicit_solve(dt, settings, &v0, &mut v1);
            let info = match &r {
                Ok(info) | Err(info) => info,
            };
            applications += info.applications;
            apply_seconds += info.apply_seconds;
            match r {
                Ok(info) => break Ok(info),
                Err(_) if retries < settings.retries => {
                    retries += 1;
                    dt *= 0.25;
                }
                Err(info) => break Err(info),
            }
        };
        let (mut info, converged) = match result {
            Ok(info) => (info, true),
            Err(info) => (info, false),
        };
        // Coulomb walls: an active set over the solve, each pass with the ghost maps of the
        // new stick fractions and the sliding particles' friction loads, warm-started from the
        // last solve, until no particle changes and no load moves by more than
        // FRICTION_TOLERANCE of the largest ([`Boundary::coulomb_pass`]). The step keeps the
        // set and the loads of its last converged solve, and the walls carry those loads.
        let coulomb = self.boundary.has_coulomb_walls();
        let nw = self.boundary.walls.len();
        let mut load = vec![glam::DVec3::ZERO; if coulomb { v0.len() * nw } else { 0 }];
        let (mut friction_passes, mut friction_settled) = (0u32, true);
        let mut reaction_seconds = 0.0;
        let mut reactions = None;
        while converged && reactions.is_none() {
            let t1 = Instant::now();
            let (l, wall_force) = self.implicit_reactions(&v1);
            reaction_seconds += t1.elapsed().as_secs_f64();
            if !self.boundary.ghosts.is_empty() {
                self.boundary.wall_force = wall_force;
            }
            if !coulomb {
                reactions = Some(l);
                break;
            }
            // The set and the loads the last solve used: the step keeps them when it stops.
            let (beta_used, load_used) = (self.state.particles.wall_beta.clone(), load.clone());
            let (changed, moved) =
                self.boundary
                    .coulomb_pass(&mut self.state.particles, &v1, t, &mut load);
            let settled = !changed && moved < FRICTION_TOLERANCE;
            let mut stop = settled || friction_passes == FRICTION_PASSES;
            if !stop {
                let v_used = v1.clone();
                friction_passes += 1;
                let sc = &mut self.implicit.friction_load;
                sc.clear();
                sc.extend(
                    load.chunks_exact(nw)
                        .map(|c| c.iter().copied().sum::<glam::DVec3>()),
                );
                self.boundary.update_kinematics(
                    &self.state.particles,
                    &self.domain,
                    self.config.dx,
                    t,
                );
                let r = self.implicit_solve(dt, settings, &v0, &mut v1);
                let (Ok(next) | Err(next)) = r;
                applications += next.applications;
                apply_seconds += next.apply_seconds;
                match r {
                    Ok(_) => info = next,
                    // A re-solve that does not converge: the last converged solve stands,
                    // with its set (the step is counted as not settled).
                    Err(_) => {
                        v1 = v_used;
                        stop = true;
                    }
                }
            }
            if stop {
                friction_settled = settled;
                if self.state.particles.wall_beta != beta_used {
                    self.state.particles.wall_beta = beta_used;
                    self.boundary.update_kinematics(
                        &self.state.particles,
                        &self.domain,
                        self.config.dx,
                        t,
                    );
                }
                // The walls carry the reaction of the loads the solve used.
                for (f, l) in self.boundary.wall_force.iter_mut().zip(&load_used) {
                    *f -= *l;
                }
                reactions = Some(l);
                break;
            }
        }
        self.implicit.friction_load.clear();
        self.implicit.hourglass.clear();
        self.implicit_stats = super::implicit::ImplicitStats {
            iterations: info.iterations,
            residual: info.rel_residual,
            seconds: t0.elapsed().as_secs_f64(),
            retries,
            applications,
            apply_seconds,
            coarse_fallback: std::mem::take(&mut self.implicit_coarse_fallback),
            friction_passes,
            friction_settled,
        };
        if !converged {
            self.failure = Some(format!(
                "the implicit solve did not converge: relative residual {:e} after {} iterations (time.cg_max_iterations = {}, time.cg_tolerance = {:e}), retried {} times down to dt = {:e} s",
                info.rel_residual,
                info.iterations,
                settings.max_iterations,
                settings.tolerance,
                retries,
                dt
            ));
            return StepInfo {
                dt: 0.0,
                limits,
                binding,
            };
        }
        self.stage.forces += t0.elapsed().as_secs_f64() - reaction_seconds;
        self.stage.gradient += reaction_seconds;
        // The solved velocity's gradient drives the material pass; the kick adds the solved
        // change of velocity.
        {
            let p = &mut self.state.particles;
            p.l = reactions.expect("a converged solve's reactions");
            for ((a, v1), v0) in p.a.iter_mut().zip(&v1).zip(&v0) {
                *a = (*v1 - *v0) / dt;
            }
        }
        self.stage_material(
            dt,
            passes::material::MaterialStep {
                update: settings.update,
                first: self.state.step == 0,
                exact: true,
            },
        );
        self.stage_integrate(dt);
        self.end(dt);
        StepInfo {
            dt,
            limits,
            binding,
        }
    }

    /// The solved velocity's gradient L¹ (its walls' motion included) and the walls' reactions
    /// per particle and wall (N) to the end-of-step stress C : D¹ + σ_h, with hourglass
    /// control's share carried through L (its T/V at v¹ and L¹).
    fn implicit_reactions(&self, v1: &[glam::DVec3]) -> (Vec<glam::DMat3>, Vec<glam::DVec3>) {
        let n = self.state.particles.len();
        let mut l = vec![glam::DMat3::ZERO; n];
        let mut wall_force = vec![glam::DVec3::ZERO; n * self.boundary.walls.len()];
        with_kernel!(self.config.kernel, K => {
            let pairs = self.implicit_pairs::<K>();
            let mut l0 = vec![glam::DMat3::ZERO; n];
            pairs.gradient(v1, &mut l);
            pairs.wall_gradient(&mut l0);
            for (l, l0) in l.iter_mut().zip(&l0) {
                *l += *l0;
            }
            if !self.boundary.ghosts.is_empty() {
                // The walls' reaction to the solved end-of-step stress C : D¹ + σ_h, with
                // hourglass control's share carried through L (its T/V at v¹ and L¹).
                let sc = &self.implicit;
                let mut s1: Vec<glam::DMat3> = (0..n)
                    .map(|i| {
                        (sc.hist[i] + super::implicit::mandel_apply(&sc.c[i], Sym3::sym(&l[i])))
                            .to_mat3()
                    })
                    .collect();
                // The stick continuation's share of the fluid stress (hourglass T/V excluded).
                pairs.continuation_reactions(&s1, self.boundary.walls.len(), &mut wall_force);
                // The ghosts' hydrostatic pressure.
                pairs.hydrostatic_reactions(
                    self.config.gravity,
                    self.boundary.walls.len(),
                    &mut wall_force,
                );
                // The pair viscosities the step's solves used.
                let mu_hg = &sc.hourglass;
                if !mu_hg.is_empty() {
                    let mut d = vec![glam::DVec3::ZERO; n];
                    let mut hg_t = vec![glam::DMat3::ZERO; n];
                    pairs.hourglass(mu_hg, v1, &l, true, &mut d, &mut hg_t);
                    for (s, t) in s1.iter_mut().zip(&hg_t) {
                        *s += *t;
                    }
                    // Its ghost pairs' direct share.
                    pairs.hourglass_wall_reactions(
                        mu_hg,
                        v1,
                        &l,
                        self.boundary.walls.len(),
                        &mut wall_force,
                    );
                }
                pairs.wall_reactions(&s1, self.boundary.walls.len(), &mut wall_force);
            }
        });
        (l, wall_force)
    }

    /// One implicit solve over `dt` (s) from the velocities `v0` (m/s) into `v1` (its warm
    /// start on entry).
    fn implicit_solve(
        &mut self,
        dt: f64,
        settings: ImplicitSettings,
        v0: &[glam::DVec3],
        v1: &mut [glam::DVec3],
    ) -> Result<super::implicit::SolveInfo, super::implicit::SolveInfo> {
        self.enter("implicit solve");
        let affine = self.config.fiber_update == crate::material::FiberUpdate::Affine;
        // The scratch is taken out for the solve, so that the operator can borrow the solver.
        let mut scratch = std::mem::take(&mut self.implicit);
        let sc = &mut scratch;
        let st = &self.state;
        let p = &st.particles;
        super::implicit::tangents(
            p,
            &self.material,
            settings.update,
            st.step == 0,
            affine,
            dt,
            &mut sc.c,
            &mut sc.hist,
        );
        let inertia = self.config.mass_scaling / dt;
        let g = self.config.gravity;
        let n = p.len();
        sc.force.resize(n, glam::DVec3::ZERO);
        sc.rhs.resize(n, glam::DVec3::ZERO);
        sc.diag.resize(n, glam::DMat3::ZERO);
        let b = &self.boundary;
        let fallback;
        let result = with_kernel!(self.config.kernel, K => {
            let pairs = self.implicit_pairs::<K>();
            // The walls' motion: L gains l0 = Σ_g V_g c_g ⊗ B∇W, and σ¹ gains C : sym(l0).
            let mut l0 = vec![glam::DMat3::ZERO; n];
            if !b.ghosts.is_empty() {
                pairs.wall_gradient(&mut l0);
            }
            let mut hist: Vec<glam::DMat3> = sc
                .hist
                .iter()
                .zip(&sc.c)
                .zip(&l0)
                .map(|((h, c), l0)| (*h + super::implicit::mandel_apply(c, Sym3::sym(l0))).to_mat3())
                .collect();
            // The stick continuation of σ_h (hourglass control's T/V is not a stress of the
            // fluid and is not continued).
            let mut cont0 = vec![glam::DVec3::ZERO; n];
            pairs.continuation_force(&hist, &mut cont0);
            // Hourglass control at the explicit step's mode-scaled viscosity, its sensor read
            // at the step's start; its residuals of the walls' motion alone (v = 0, L = l0) go
            // to the right-hand side.
            if sc.hourglass.is_empty() {
                sc.hourglass = self.implicit_hourglass(&pairs);
            }
            let mu_hg = &sc.hourglass;
            let mut d0 = vec![glam::DVec3::ZERO; n];
            if !mu_hg.is_empty() && !b.ghosts.is_empty() {
                let mut t0 = vec![glam::DMat3::ZERO; n];
                pairs.hourglass(
                    mu_hg,
                    &vec![glam::DVec3::ZERO; n],
                    &l0,
                    true,
                    &mut d0,
                    &mut t0,
                );
                for (h, t) in hist.iter_mut().zip(&t0) {
                    *h += *t;
                }
            }
            pairs.force(&hist, &mut sc.force);
            // The wall ghosts' hydrostatic pressure (Adami's term of the explicit step's).
            pairs.hydrostatic_force(g, &mut sc.force);
            // M v⁰ S/Δt + M g + f(σ_h): gravity on the physical mass.
            for (k, rhs) in sc.rhs.iter_mut().enumerate() {
                *rhs = v0[k] * (p.m[k] * inertia) + g * p.m[k] + sc.force[k] + d0[k] + cont0[k];
            }
            for (rhs, f) in sc.rhs.iter_mut().zip(&sc.friction_load) {
                *rhs += *f;
            }
            pairs.diagonal(&sc.c, mu_hg, inertia, &mut sc.diag);
            let op = super::implicit::ViscousOperator::new(&pairs, &sc.c, mu_hg, inertia);
            let two_level = match settings.preconditioner {
                crate::config::PreconditionerName::TwoLevel => super::coarse::TwoLevel::new(
                    &pairs,
                    &sc.diag,
                    &sc.c,
                    mu_hg,
                    inertia,
                    super::coarse::COARSE_CELL * self.config.h,
                ),
                crate::config::PreconditionerName::Jacobi => None,
            };
            let (tol, budget) = (settings.tolerance, settings.max_iterations);
            fallback = two_level.is_none()
                && settings.preconditioner == crate::config::PreconditionerName::TwoLevel;
            match &two_level {
                Some(pre) => super::implicit::solve(&op, pre, &sc.rhs, v1, tol, budget),
                None => {
                    let pre = super::implicit::BlockJacobi::new(&sc.diag);
                    super::implicit::solve(&op, &pre, &sc.rhs, v1, tol, budget)
                }
            }
        });
        self.implicit = scratch;
        self.implicit_coarse_fallback |= fallback;
        result
    }

    /// Hourglass control's viscosity per pair of `pairs` for the implicit step, Pa·s (empty
    /// without hourglass control): the explicit step's mode-scaled viscosity with its sensor
    /// read from the step's start, the velocities and their gradients now
    /// ([`super::implicit::Pairs::hourglass_weights`]).
    fn implicit_hourglass<K: super::kernel::Kernel>(
        &self,
        pairs: &super::implicit::Pairs<'_, K>,
    ) -> Vec<f64> {
        if self.config.hourglass > 0.0 {
            let p = &self.state.particles;
            pairs.hourglass_weights(
                self.config.hourglass,
                &p.v,
                &p.l,
                &p.lambda_min,
                &p.lambda_max,
            )
        } else {
            Vec::new()
        }
    }

    /// The implicit step's memory beyond the explicit run's, bytes: its pair lists and their
    /// largest transient while built ([`super::implicit::Pairs::heap_bytes`], counted on the
    /// particles now), hourglass control's pair viscosities, the two-level preconditioner's
    /// set-up at its peak ([`super::coarse::memory_bytes`]), and its per-particle buffers during
    /// a solve, [`IMPLICIT_BYTES_PER_PARTICLE`].
    pub fn implicit_memory_bytes(&self) -> u64 {
        let two_level = matches!(
            self.config.integrator,
            Integrator::Implicit(ImplicitSettings {
                preconditioner: PreconditionerName::TwoLevel,
                ..
            })
        );
        let (held, transient, pairs, fluid_pairs, coarse) = with_kernel!(self.config.kernel, K => {
            let p = self.implicit_pairs::<K>();
            let (held, transient) = p.heap_bytes();
            let coarse = if two_level {
                let cell = super::coarse::COARSE_CELL * self.config.h;
                super::coarse::memory_bytes(&p, self.config.hourglass > 0.0, cell)
            } else {
                0
            };
            (held, transient, p.hourglass_pair_count(), p.pair_count(), coarse)
        });
        // Hourglass control's pair viscosities (8 bytes a fluid or ghost pair, and as much
        // again in their rows while built), held through the solve, and an application's
        // ghost velocities and gradients (96 bytes a ghost) and ghost pair terms (24 bytes a
        // ghost pair).
        let hourglass = if self.config.hourglass > 0.0 {
            16 * pairs + 96 * self.boundary.ghosts.len() + 24 * (pairs - fluid_pairs)
        } else {
            0
        };
        let n = self.state.particles.len();
        // Coulomb walls: the loads and the last solve's loads and stick fractions per particle
        // × wall, the loads' sums and the last solve's velocities per particle.
        let friction = if self.boundary.has_coulomb_walls() {
            (2 * 24 + 8) * self.boundary.walls.len() * n + 2 * 24 * n
        } else {
            0
        };
        (held + transient + hourglass + friction + coarse + IMPLICIT_BYTES_PER_PARTICLE * n) as u64
    }

    /// The implicit operator's view of the particles now: the lists, the gradient pass's kernel
    /// corrections and the wall ghosts.
    fn implicit_pairs<K: super::kernel::Kernel>(&self) -> super::implicit::Pairs<'_, K> {
        let b = &self.boundary;
        super::implicit::Pairs::new(
            &self.state.particles,
            &self.grad.b,
            &self.state.lists,
            &b.ghosts,
            &b.ghost_lists,
            &self.domain,
            self.config.h,
        )
        .with_stick_continuation(&self.grad.stick_mt)
    }

    /// The fastest a tool (a moving wall) can move, m/s: its prescribed motion's top speed.
    pub fn tool_speed(&self) -> f64 {
        self.boundary
            .walls
            .iter()
            .map(|w| w.motion.max_speed())
            .fold(0.0, f64::max)
    }

    /// The start of a step at time `t` (s): the walls move, and the lists are rebuilt where the
    /// particles and walls moved more than half the skin (otherwise the ghosts follow).
    fn begin(&mut self, t: f64) {
        self.enter("neighbours");
        let wall_disp = self.boundary.begin_step(t);
        let disp = {
            let t0 = Instant::now();
            let st = &self.state;
            let d = neighbors::max_displacement(&st.lists, &st.particles.x, &self.domain);
            self.stage.neighbors += t0.elapsed().as_secs_f64();
            d
        };
        if 2.0 * (disp + wall_disp) > self.config.skin {
            let reorder = self.state.rebuilds_since_reorder + 1 >= self.config.reorder_every;
            self.rebuild(reorder);
        } else {
            let t0 = Instant::now();
            self.boundary
                .update_kinematics(&self.state.particles, &self.domain, self.config.dx, t);
            self.stage.walls += t0.elapsed().as_secs_f64();
        }
    }

    /// Stage: the wall ghosts' stresses after the material pass.
    fn stage_ghost_stress(&mut self) {
        self.enter("wall stress");
        let t0 = Instant::now();
        let st = &self.state;
        let b = &mut self.boundary;
        with_kernel!(self.config.kernel, K => b.ghosts.update_stress::<K>(
            &st.particles,
            &st.lists,
            &b.ghost_lists,
            &self.domain,
            self.config.h,
            self.config.gravity,
            &self.grad.b,
            &self.grad.stick_mt,
            &mut b.stick,
        ));
        self.stage.walls += t0.elapsed().as_secs_f64();
    }

    /// The end of a step of `dt` (s): the force-controlled tools move, the contact keeps the
    /// particles inside the mold, the clock advances.
    fn end(&mut self, dt: f64) {
        self.enter("walls");
        let t = self.state.time;
        let t0 = Instant::now();
        let n = self.state.particles.len();
        self.boundary.control_tools(n, dt);
        let t1 = t + dt;
        self.boundary.contact(
            &mut self.state.particles,
            &self.step_move,
            self.config.dx,
            dt,
            t1,
        );
        self.stage.walls += t0.elapsed().as_secs_f64();
        self.state.step += 1;
        self.state.time = t1;
    }

    /// Rebuilds the lists with reordering, exactly as a restart does, so that a run continued
    /// from a snapshot written now repeats this run bitwise.
    pub fn resync(&mut self) {
        self.rebuild(true);
    }

    /// Continues from a stored state of a run of the same scene: replaces the particles, the
    /// clock, the counters and the force-controlled walls' state, clears the scratch, then
    /// rebuilds as [`Self::resync`]. The pressure and σ/ρ² are the stored ones until the next
    /// material pass rewrites them.
    pub fn resume(&mut self, r: Resume) {
        let n = r.particles.len();
        self.state.particles = r.particles;
        self.grad = GradientScratch::new(n);
        self.s = vec![Sym3::ZERO; n];
        self.step_move = vec![0.0; n];
        self.boundary.reset(n);
        for (w, fs) in self.boundary.walls.iter_mut().zip(r.wall_force_state) {
            w.force_state = fs;
        }
        self.state.time = r.time;
        self.state.step = r.step;
        self.boundary.leaks = r.leaks;
        self.boundary.wall_corrections = r.wall_corrections;
        self.state.rebuilds = r.rebuilds;
        self.rho0_min = rho0_min(&self.state.particles);
        match r.build {
            Some(b) => self.rebuild_as(b),
            None => self.rebuild(true),
        }
    }

    /// What the current lists and ghosts were built from ([`BuildState`]).
    pub fn build_state(&self) -> BuildState {
        let p = &self.state.particles;
        BuildState {
            x: self.state.lists.x_build.clone(),
            time: self.state.time_build,
            wall_force_state: self.boundary.force_state_build.clone(),
            lambda_min: p.lambda_min.clone(),
            lambda_max: p.lambda_max.clone(),
            rebuilds_since_reorder: self.state.rebuilds_since_reorder,
        }
    }

    /// Builds the lists and ghosts from `b` as the stored run built them (no reordering, the
    /// rebuild counter unchanged): the fluid lists from the positions at that build, the ghosts
    /// from them with the walls where they were then, λ from the fibers then. The ghosts'
    /// kinematics follow the particles now at the next step's start, as they did in that run.
    fn rebuild_as(&mut self, b: BuildState) {
        let radius = self.list_radius();
        let st = &mut self.state;
        st.lists = neighbors::build_lists(&b.x, &self.domain, radius);
        st.time_build = b.time;
        st.rebuilds_since_reorder = b.rebuilds_since_reorder;
        let now: Vec<_> = self.boundary.walls.iter().map(|w| w.force_state).collect();
        for (w, fs) in self.boundary.walls.iter_mut().zip(&b.wall_force_state) {
            w.force_state = *fs;
        }
        let mut then = st.particles.clone();
        then.x = b.x;
        self.boundary
            .rebuild(&then, &self.domain, &self.config, b.time);
        for (w, fs) in self.boundary.walls.iter_mut().zip(now) {
            w.force_state = fs;
        }
        st.particles.lambda_min = b.lambda_min;
        st.particles.lambda_max = b.lambda_max;
    }

    /// Stage: neighbour lists rebuilt unconditionally (benchmarks).
    pub fn stage_neighbors(&mut self) {
        self.rebuild(false);
    }

    /// Stage: the gradient pass.
    pub fn stage_gradient(&mut self) {
        self.enter("gradient");
        let t0 = Instant::now();
        let params = GradientParams {
            h: self.config.h,
            diffusion: 2.0 * self.config.density_diffusion * self.config.h * self.sound_speed(),
            shifting: self.config.shifting > 0.0,
            volume: self.config.volume_shifting > 0.0,
            follow: self.config.shift_volume == ShiftVolume::Follow
                && (self.config.shifting > 0.0 || self.config.volume_shifting > 0.0),
            chi0: self.chi0,
        };
        let st = &mut self.state;
        let b = &self.boundary;
        with_kernel!(self.config.kernel, K => passes::gradient::gradient::<K>(
            &mut st.particles,
            &st.lists,
            &self.domain,
            &b.ghosts,
            &b.ghost_lists,
            params,
            &mut self.grad,
        ));
        self.stage.gradient += t0.elapsed().as_secs_f64();
    }

    /// Stage: the material pass with step `dt` (s), integrated as `step` says.
    pub fn stage_material(&mut self, dt: f64, step: passes::material::MaterialStep) {
        self.enter("material");
        let t0 = Instant::now();
        let affine = self.config.fiber_update == crate::material::FiberUpdate::Affine;
        passes::material::material(
            &mut self.state.particles,
            &mut self.s,
            &self.grad.drho,
            &self.material,
            affine,
            step,
            dt,
        );
        self.stage.material += t0.elapsed().as_secs_f64();
    }

    /// Stage: the force pass.
    pub fn stage_forces(&mut self) {
        self.enter("forces");
        let t0 = Instant::now();
        let params = ForceParams {
            h: self.config.h,
            inv_s: 1.0 / self.config.mass_scaling,
            gravity: self.config.gravity,
            alpha: self.config.artificial_viscosity,
            sound_speed: self.sound_speed(),
            hourglass: self.config.hourglass,
        };
        let st = &mut self.state;
        let b = &mut self.boundary;
        let nw = b.walls.len();
        with_kernel!(self.config.kernel, K => passes::forces::forces::<K>(
            &mut st.particles,
            &self.s,
            &self.grad.b,
            &st.lists,
            &self.domain,
            &b.ghosts,
            &b.ghost_lists,
            &mut b.wall_force,
            nw,
            params,
        ));
        self.stage.forces += t0.elapsed().as_secs_f64();
    }

    /// Stage: the volume-consistency gradient ([`passes::volume`]), when it is on.
    pub fn stage_volume(&mut self) {
        self.enter("volume");
        if self.config.volume_shifting <= 0.0 {
            self.vol_grad.clear();
            return;
        }
        let t0 = Instant::now();
        let st = &self.state;
        let b = &self.boundary;
        self.vol_grad.resize(st.particles.len(), glam::DVec3::ZERO);
        with_kernel!(self.config.kernel, K => passes::volume::volume_gradient::<K>(
            &st.particles,
            &self.grad.vol_err,
            &st.lists,
            &self.domain,
            &b.ghosts,
            &b.ghost_lists,
            self.config.h,
            &mut self.vol_grad,
        ));
        self.stage.gradient += t0.elapsed().as_secs_f64();
    }

    /// Stage: the integration with step `dt`: the kick and the shifts, the shift's Jacobian
    /// (when a shift is on and the shifted volume follows it), then the drift.
    pub fn stage_integrate(&mut self, dt: f64) {
        self.enter("integrate");
        let t0 = Instant::now();
        let shifted = passes::integrate::kick(
            &mut self.state.particles,
            &self.grad.shift,
            &self.vol_grad,
            &mut self.shift_dr,
            &self.config,
            dt,
        );
        if shifted {
            self.boundary.clamp_shift(
                &self.state.particles,
                &mut self.shift_dr,
                self.config.dx,
                dt,
            );
        }
        if shifted && self.config.shift_volume == ShiftVolume::Follow {
            let st = &self.state;
            with_kernel!(self.config.kernel, K => passes::shifting::shift_jacobian::<K>(
                &st.particles,
                &self.shift_dr,
                &self.grad.fluid_minv,
                &st.lists,
                &self.domain,
                self.config.h,
                &mut self.shift_jac,
            ));
        } else {
            self.shift_jac.clear();
        }
        passes::integrate::drift(
            &mut self.state.particles,
            shifted,
            &self.shift_dr,
            &self.shift_jac,
            &mut self.step_move,
            &self.domain,
            dt,
        );
        self.stage.integrate += t0.elapsed().as_secs_f64();
    }
}
