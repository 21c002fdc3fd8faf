//! The explicit SPH step.
//!
//! Per step, with state (x, v, ρ, τ, fibers) at tⁿ:
//! 1. neighbours: Verlet lists rebuilt when the largest displacement exceeds skin/2;
//! 2. gradient pass: corrected velocity gradient L_i = G_i M_i⁻¹ with
//!    G_i = Σ_j V_j (v_j − v_i) ⊗ ∇W_ij and M_i = Σ_j V_j (x_j − x_i) ⊗ ∇W_ij (Bonet & Lok 1999,
//!    first-order consistent: exact for linear velocity fields); B_i = M_i⁻ᵀ corrects kernel
//!    gradients; optional δ-SPH density diffusion (Molteni & Colagrossi 2009; Antuono et al.
//!    2010, δ ≈ 0.1);
//! 3. the time step from the acoustic, viscous and force limits (DESIGN §6);
//! 4. material pass: FΔ = I + LΔt + (LΔt)²/2 (second-order consistent), the explicit stress
//!    update τ = η(fibersⁿ) : D of [`crate::material`], the affine fiber update, continuity
//!    ρ ← ρ/det FΔ and the penalty pressure P = −K(ρ0/ρ − 1);
//! 5. force pass: dv_i/dt = (1/S) Σ_j m_j (σ_i/ρ_i² + σ_j/ρ_j²)·∇̃W_ij + g with the
//!    antisymmetric corrected gradient ∇̃W_ij = ½(B_i + B_j)∇W_ij (linear momentum is conserved
//!    to round-off), optional Monaghan (1992) artificial viscosity; S is the mass-scaling
//!    factor;
//! 6. integrate (symplectic Euler): v ← v + aΔt, x ← x + vΔt.
//!
//! Every pass writes only particle i (gather, no locks, no atomics), so results do not depend
//! on the number of threads.

use super::domain::Domain;
use super::kernel::{CubicSpline, Kernel, KernelName, WendlandC2};
use super::neighbors::{self, NeighborList};
use super::particles::Particles;
use crate::material::{FiberUpdate, Material, StressUpdate, Sym3};
use crate::walls::Wall;
use glam::{DMat3, DVec3};
use rayon::prelude::*;
use std::time::Instant;

/// Courant number of the acoustic limit.
pub const C_ACOUSTIC: f64 = 0.25;
/// Coefficient of the viscous limit Δt ≤ C_v ρ h²/μ_eq.
pub const C_VISCOUS: f64 = 0.125;
/// Coefficient of the force limit Δt ≤ C_f √(h/|a|).
pub const C_FORCE: f64 = 0.25;

/// Numerical settings of the particle solver (validated from the scene).
#[derive(Debug, Clone, PartialEq)]
pub struct SolverConfig {
    pub kernel: KernelName,
    /// Initial lattice spacing dx, m.
    pub dx: f64,
    /// Smoothing length h, m (support 2h).
    pub h: f64,
    /// Verlet skin, m.
    pub skin: f64,
    /// Neighbour rebuilds between locality reorders.
    pub reorder_every: u32,
    /// δ-SPH coefficient (0 = off).
    pub density_diffusion: f64,
    /// Monaghan artificial-viscosity α (0 = off).
    pub artificial_viscosity: f64,
    /// Hourglass-control coefficient c_hg (0 = off).
    pub hourglass: f64,
    /// Particle-shifting coefficient A (0 = off): after each step, particles move by
    /// δr = −D ∇C, ∇C = Σ_j V_j ∇W_ij, the Fickian shifting of Lind et al. 2012 (Skillen et
    /// al. 2013, Eq. 23), with the diffusivity D = A h² × rate × Δt (at most
    /// [`SHIFT_MAX_STEP`] h²), the rate given by [`SolverConfig::shifting_rate`]. At a free
    /// surface only along the complete directions ([`shift_direction`]). It keeps the particles
    /// of a stretching flow from pulling into pairs and tearing apart.
    pub shifting: f64,
    /// What sets the shifting rate: the strain rate |D| = (D:D)^½ (Galilean invariant, zero in
    /// a rigid motion) or, as in Lind et al. 2012's D = A h |v| Δt, the speed over h (the speed
    /// relative to the frame, the mold's in a filling).
    pub shifting_rate: ShiftingRate,
    /// Body force per unit mass, m/s².
    pub gravity: DVec3,
    /// Mass scaling S ≥ 1 (inertia × S).
    pub mass_scaling: f64,
    /// Safety factor on the automatic step.
    pub safety: f64,
    /// A fixed step that overrides the automatic one, s.
    pub fixed_dt: Option<f64>,
    pub fiber_update: FiberUpdate,
}

/// The explicit time-step limits, s.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct DtLimits {
    pub acoustic: f64,
    pub viscous: f64,
    pub force: f64,
}

impl DtLimits {
    /// The smallest limit and its name.
    pub fn binding(&self) -> (&'static str, f64) {
        let mut b = ("acoustic", self.acoustic);
        if self.viscous < b.1 {
            b = ("viscous", self.viscous);
        }
        if self.force < b.1 {
            b = ("force", self.force);
        }
        b
    }
}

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

/// What one step did.
#[derive(Debug, Clone, Copy)]
pub struct StepInfo {
    pub dt: f64,
    pub limits: DtLimits,
    pub binding: &'static str,
}

/// The particle solver: particles, neighbour lists and per-step scratch.
pub struct Solver {
    pub particles: Particles,
    pub domain: Domain,
    pub material: Material,
    pub config: SolverConfig,
    pub lists: NeighborList,
    /// Kernel-gradient correction B_i = M_i⁻ᵀ.
    pub b: Vec<DMat3>,
    /// σ_i/ρ_i², Pa·m⁶/kg².
    pub s: Vec<Sym3>,
    /// δ-SPH density rate, kg/m³/s.
    pub drho: Vec<f64>,
    /// −∇C of each particle with a complete neighbourhood (zero at free surfaces), 1/m.
    pub shift: Vec<DVec3>,
    /// M⁻ᵀ of the fluid neighbours alone, for the sources of stick (or Coulomb) ghosts whose
    /// fluid neighbourhood can be inverted; zero otherwise (see [`Self::update_ghost_stress`]).
    stick_mt: Vec<DMat3>,
    /// ∇τ of those particles after the material pass, six components, Pa/m; None for the others.
    stick_grad: Vec<Option<[DVec3; 6]>>,
    /// Distance each particle moved in the last integration, m.
    step_move: Vec<f64>,

    /// Mold walls and tools.
    pub walls: Vec<Wall>,
    /// Mirror ghosts of the particles near walls.
    pub ghosts: Ghosts,
    /// Fluid particle → ghost neighbour lists.
    pub ghost_lists: NeighborList,
    /// Reaction force of each wall from each particle's ghost pairs, N × walls, N.
    pub wall_force: Vec<DVec3>,
    /// Wall displacements when the lists were built, m.
    wall_disp_build: Vec<DVec3>,
    /// Particles pushed back out of a wall, summed over the run.
    pub wall_corrections: u64,
    /// Particles found inside a wall solid or crossing a wall surface, summed over the run.
    pub leaks: u64,
    /// Leaks of the last step.
    pub leaks_last_step: u64,
    pub stage: StageSeconds,
    pub rebuilds: u64,
    pub step: u64,
    pub time: f64,
    rebuilds_since_reorder: u32,
    /// The smallest reference density, kg/m³ (reference densities never change).
    rho0_min: f64,
}

/// Mirror ghost particles (see [`crate::walls`]): one per (particle, wall) pair within
/// 2h + skin of the wall at the last list build.
#[derive(Debug, Clone, Default)]
pub struct Ghosts {
    /// Source particle.
    pub src: Vec<u32>,
    /// Wall index.
    pub wall: Vec<u16>,
    pub x: Vec<DVec3>,
    pub v: Vec<DVec3>,
    /// Wall normal at the source's closest point, into the fluid (R = I − 2nn reflects).
    pub n: Vec<DVec3>,
    /// σ/ρ² of the ghost.
    pub s: Vec<Sym3>,
    /// Kernel-gradient correction of the ghost (R B_src R).
    pub b: Vec<DMat3>,
    /// Velocity gradient of the ghost's mirrored field (stick −L R, slip R L R).
    pub l: Vec<DMat3>,
    /// Stick fraction β (1 stick, 0 slip; between for Coulomb friction).
    pub beta: Vec<f64>,
    /// Ghost volume (and mass) per unit source volume: the mirror map's Jacobian
    /// ([`crate::walls::Wall::ghost_volume_ratio`]).
    pub jac: Vec<f64>,
    /// Symmetry images (bit k: the k-th symmetry wall) applied after the wall's mirror; 0 for
    /// a plain ghost. An image is the ghost seen in the mirror planes of the part, the method
    /// of images for orthogonal planes (corners where a symmetry plane meets another wall).
    pub images: Vec<u8>,
    /// The symmetry images' reflection R_S (identity for a plain ghost).
    pub reflect: Vec<DMat3>,
    /// The source's distance from the ghost's wall, m (the primary ghost is 2d behind it).
    pub dist: Vec<f64>,
}

impl Ghosts {
    pub fn len(&self) -> usize {
        self.src.len()
    }

    pub fn is_empty(&self) -> bool {
        self.src.is_empty()
    }
}

/// What sets the particle-shifting rate ([`SolverConfig::shifting_rate`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ShiftingRate {
    /// The strain rate |D|, 1/s (the default).
    Strain,
    /// The speed over the smoothing length |v|/h, 1/s.
    Speed,
}

/// tr M above which a particle's neighbourhood counts as complete (3 when full): it shifts
/// freely, and counts in the neighbour-count spread.
const SHIFT_TRACE: f64 = 2.7;

/// Below [`SHIFT_TRACE`] a particle shifts only along the eigenvectors of sym M whose eigenvalue
/// exceeds this (1 in a complete neighbourhood, about ½ in every direction at a free surface).
/// Measured on the stretching bar (A = 100): 0.5–0.7 keep it in one piece with 1.6–4.3% close
/// pairs, 0.8 with 11%, 0.9 lets it tear.
const SHIFT_SURFACE_EIGEN: f64 = 0.7;

/// Largest shifting diffusivity of one step, × h². The explicit shift overshoots above about
/// h² per step (the stretching bar breaks up at 1.8 h²; at 0.9 h² it pairs 10%).
const SHIFT_MAX_STEP: f64 = 0.5;

/// Direction and size of a particle's shift per unit diffusivity, 1/m: −∇C where the
/// neighbourhood is complete; in an incomplete one (a free surface, tr M ≤ [`SHIFT_TRACE`])
/// only its components along the directions in which M is still complete, so that shifting
/// does not pull particles off the surface (Lind et al. 2012 shift free-surface particles only
/// tangentially).
fn shift_direction(mm: DMat3, grad_c: DVec3) -> DVec3 {
    if complete(&mm) {
        return -grad_c;
    }
    let (values, vectors) = Sym3::sym(&mm).eigen();
    values
        .iter()
        .zip(vectors)
        .filter(|(l, _)| **l > SHIFT_SURFACE_EIGEN)
        .map(|(_, e)| e * -e.dot(grad_c))
        .sum()
}

/// Whether a neighbourhood with the matrix M is complete: tr M > [`SHIFT_TRACE`].
fn complete(mm: &DMat3) -> bool {
    mm.x_axis.x + mm.y_axis.y + mm.z_axis.z > SHIFT_TRACE
}

/// Stick ghosts of particles closer to the wall than this (× dx: the first layer, at dx/2 on a
/// lattice) take the quadratic velocity extension.
const STICK_QUADRATIC_DISTANCE: f64 = 0.6;

/// The quadratic extension's change to the mirror velocity, at most this fraction of |v_i − v_w|.
const STICK_QUADRATIC_CAP: f64 = 0.5;

/// A ghost's contact test in a step.
enum Probed {
    /// An image in a symmetry plane: its source's plain ghost is tested.
    Image,
    /// Too far from its wall to reach it in the step.
    Far,
    /// Probed: whether the step's motion crossed the wall, and the probe at the end.
    Near(bool, crate::walls::Probe),
}

/// Distance below which a particle is pushed back out of a wall, as a fraction of dx.
const CONTACT_GAP: f64 = 0.1;

/// Chunk size of the deterministic reductions.
const REDUCE_CHUNK: usize = 4096;

/// Σ f(i) for i < n, with rounding that does not depend on the thread count: fixed chunks,
/// summed in order.
pub fn det_sum(n: usize, f: impl Fn(usize) -> f64 + Sync) -> f64 {
    let parts: Vec<f64> = (0..n.div_ceil(REDUCE_CHUNK))
        .into_par_iter()
        .map(|c| {
            (c * REDUCE_CHUNK..((c + 1) * REDUCE_CHUNK).min(n))
                .map(&f)
                .sum::<f64>()
        })
        .collect();
    parts.iter().sum()
}

/// The vector version of [`det_sum`].
pub fn det_sum_vec(n: usize, f: impl Fn(usize) -> DVec3 + Sync) -> DVec3 {
    let parts: Vec<DVec3> = (0..n.div_ceil(REDUCE_CHUNK))
        .into_par_iter()
        .map(|c| {
            (c * REDUCE_CHUNK..((c + 1) * REDUCE_CHUNK).min(n))
                .map(&f)
                .sum::<DVec3>()
        })
        .collect();
    parts.iter().copied().sum()
}

fn par_max<T: Sync>(v: &[T], f: impl Fn(&T) -> f64 + Sync + Send) -> f64 {
    v.par_iter().map(f).reduce(|| 0.0, f64::max)
}

/// σ/ρ² of a particle (or ghost) from its deviatoric stress, pressure and density, with
/// σ = τ − P I ([`Material::cauchy`]).
#[inline(always)]
fn stress_over_rho2(tau: Sym3, pressure: f64, rho: f64) -> Sym3 {
    Material::cauchy(tau, pressure) * (1.0 / (rho * rho))
}

/// Hourglass control for one pair (per unit mass of i): a Morris-type viscosity μ_hg acting only
/// on the part of the velocity difference that the pair's mean gradient does not explain,
/// `resid` = (v_j − v_i) + ½(L_i + L_j)(x_i − x_j). Zero for linear fields, it damps the modes
/// the corrected gradient cannot see; antisymmetric in i ↔ j. `fr` = (dW/dr)/r.
#[inline(always)]
fn hourglass_term(resid: DVec3, mu_hg: f64, m_j: f64, rho_i: f64, rho_j: f64, fr: f64) -> DVec3 {
    resid * (-2.0 * mu_hg * m_j / (rho_i * rho_j) * fr)
}

#[inline(always)]
fn outer(a: DVec3, b: DVec3) -> DMat3 {
    DMat3::from_cols(a * b.x, a * b.y, a * b.z)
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
        let nw = walls.len();
        let mut particles = particles;
        particles.walls = nw;
        particles.wall_beta = (0..n)
            .flat_map(|_| {
                walls.iter().map(|w| {
                    if w.contact == crate::walls::ContactLaw::Slip {
                        0.0
                    } else {
                        1.0
                    }
                })
            })
            .collect();
        let mut s = Solver {
            wall_disp_build: vec![DVec3::ZERO; nw],
            wall_force: vec![DVec3::ZERO; n * nw],
            walls,
            ghosts: Ghosts::default(),
            ghost_lists: NeighborList::default(),
            wall_corrections: 0,
            leaks: 0,
            leaks_last_step: 0,
            particles,
            domain,
            material,
            config,
            lists: NeighborList::default(),
            b: vec![DMat3::IDENTITY; n],
            s: vec![Sym3::ZERO; n],
            drho: vec![0.0; n],
            shift: vec![DVec3::ZERO; n],
            stick_mt: vec![DMat3::ZERO; n],
            stick_grad: vec![None; n],
            step_move: vec![0.0; n],
            stage: StageSeconds::default(),
            rebuilds: 0,
            step: 0,
            time: 0.0,
            rebuilds_since_reorder: 0,
            rho0_min: 0.0,
        };
        s.rho0_min = s
            .particles
            .rho0
            .iter()
            .copied()
            .fold(f64::INFINITY, f64::min);
        s.rebuild(true);
        s.refresh_stress_state();
        s
    }

    /// Kernel support 2h plus the skin, m.
    pub fn list_radius(&self) -> f64 {
        2.0 * self.config.h + self.config.skin
    }

    /// The penalty sound speed c = √(K/(Sρ0)), m/s.
    pub fn sound_speed(&self) -> f64 {
        (self.material.bulk_modulus / (self.config.mass_scaling * self.rho0_min)).sqrt()
    }

    /// Rebuilds the Verlet lists (reordering particles by cell every few rebuilds) and refreshes
    /// every particle's λ_max.
    fn rebuild(&mut self, reorder: bool) {
        let t0 = Instant::now();
        let radius = self.list_radius();
        if reorder {
            // Sort by cell first, then build the lists once on the reordered particles.
            let grid = neighbors::CellGrid::build(&self.particles.x, &self.domain, radius);
            self.particles.permute(&neighbors::locality_order(&grid));
            self.rebuilds_since_reorder = 0;
        } else {
            self.rebuilds_since_reorder += 1;
        }
        self.lists = neighbors::build_lists(&self.particles.x, &self.domain, radius);
        self.rebuilds += 1;
        self.build_ghosts();
        let law = self.material.viscosity;
        let p = &self.particles;
        let lam: Vec<f64> = if law.uses_fibers() {
            (0..p.len())
                .into_par_iter()
                .map(|i| law.lambda_max(p.fibers(i)))
                .collect()
        } else {
            vec![law.lambda_max_bound(); p.len()]
        };
        self.particles.lambda_max = lam;
        self.stage.neighbors += t0.elapsed().as_secs_f64();
    }

    /// Creates a ghost for every particle within 2h + skin of a wall and the fluid → ghost
    /// lists.
    fn build_ghosts(&mut self) {
        let t = self.time;
        let reach = 2.0 * self.config.h + self.config.skin;
        let mut g = Ghosts::default();
        if !self.walls.is_empty() {
            let x = &self.particles.x;
            let walls = &self.walls;
            let found: Vec<Vec<(u32, u16)>> = x
                .par_chunks(REDUCE_CHUNK)
                .enumerate()
                .map(|(c, ch)| {
                    let mut out = Vec::new();
                    for (k, xi) in ch.iter().enumerate() {
                        for (w, wall) in walls.iter().enumerate() {
                            if wall.probe(*xi, t).distance < reach {
                                out.push(((c * REDUCE_CHUNK + k) as u32, w as u16));
                            }
                        }
                    }
                    out
                })
                .collect();
            let sym: Vec<usize> = (0..walls.len()).filter(|&w| walls[w].symmetry).collect();
            for (i, w) in found.into_iter().flatten() {
                g.src.push(i);
                g.wall.push(w);
                g.images.push(0);
                if sym.is_empty() {
                    continue;
                }
                // Images in the symmetry planes that the ghost is near, each set once: a ghost
                // of symmetry plane k only takes the planes after k.
                let wall = &walls[w as usize];
                let pr = wall.probe(x[i as usize], t);
                let first = sym
                    .iter()
                    .position(|&s| s == w as usize)
                    .map_or(0, |k| k + 1);
                let mut stack = vec![(x[i as usize] - pr.normal * (2.0 * pr.distance), 0u8, first)];
                while let Some((xg, set, from)) = stack.pop() {
                    for (k, &s) in sym.iter().enumerate().skip(from) {
                        let ps = walls[s].probe(xg, t);
                        if ps.distance.abs() < reach {
                            let next = set | (1u8 << k);
                            g.src.push(i);
                            g.wall.push(w);
                            g.images.push(next);
                            stack.push((xg - ps.normal * (2.0 * ps.distance), next, k + 1));
                        }
                    }
                }
            }
            let n = g.src.len();
            g.x = vec![DVec3::ZERO; n];
            g.v = vec![DVec3::ZERO; n];
            g.n = vec![DVec3::ZERO; n];
            g.s = vec![Sym3::ZERO; n];
            g.b = vec![DMat3::IDENTITY; n];
            g.l = vec![DMat3::ZERO; n];
            g.beta = vec![1.0; n];
            g.jac = vec![1.0; n];
            g.reflect = vec![DMat3::IDENTITY; n];
            g.dist = vec![0.0; n];
        }
        self.ghosts = g;
        self.update_ghost_kinematics();
        self.ghost_lists = neighbors::build_cross_lists(
            &self.particles.x,
            &self.ghosts.x,
            &self.domain,
            self.list_radius(),
        );
        for (w, wall) in self.walls.iter().enumerate() {
            self.wall_disp_build[w] = wall.displacement(t);
        }
    }

    /// Ghost positions, velocities and reflections from their sources at the current time.
    fn update_ghost_kinematics(&mut self) {
        if self.ghosts.is_empty() {
            return;
        }
        let t = self.time;
        let (walls, p, domain) = (&self.walls, &self.particles, &self.domain);
        let g = &mut self.ghosts;
        let (src, wall, images) = (&g.src, &g.wall, &g.images);
        let nw = walls.len();
        let sym: Vec<&crate::walls::Wall> = walls.iter().filter(|w| w.symmetry).collect();
        let first_layer = STICK_QUADRATIC_DISTANCE * self.config.dx;
        g.x.par_iter_mut()
            .zip(g.v.par_iter_mut())
            .zip(g.n.par_iter_mut())
            .zip(g.beta.par_iter_mut())
            .zip(g.jac.par_iter_mut())
            .zip(g.reflect.par_iter_mut())
            .zip(g.dist.par_iter_mut())
            .enumerate()
            .for_each(|(k, ((((((x, v), normal), beta), jac), reflect), dist))| {
                let i = src[k] as usize;
                let w = &walls[wall[k] as usize];
                let pr = w.probe(p.x[i], t);
                *jac = w.ghost_volume_ratio(p.x[i], &pr, t);
                let n = pr.normal;
                *x = domain.wrap(p.x[i] - n * (2.0 * pr.distance));
                let vw = w.velocity(t);
                // Stick: the mirror extension 2v_w − v_i, exact for a linear profile. For the
                // first layer, the quadratic through the wall velocity, v_i and the particle's
                // normal derivative L_i n adds 2(d L_i n − (v_i − v_w)); that term is capped at
                // half of |v_i − v_w| (uncapped it diverges where L_i is poor, at contact lines).
                let w_rel = p.v[i] - vw;
                let mut stick = vw - w_rel;
                if pr.distance < first_layer {
                    let c = (p.l[i] * n * pr.distance - w_rel) * 2.0;
                    let cap = STICK_QUADRATIC_CAP * w_rel.length();
                    let cl = c.length();
                    stick += if cl > cap { c * (cap / cl) } else { c };
                }
                let slip = p.v[i] - n * (2.0 * (p.v[i] - vw).dot(n));
                *beta = p.wall_beta[i * nw + wall[k] as usize];
                *v = stick * *beta + slip * (1.0 - *beta);
                *normal = n;
                *dist = pr.distance;
                *reflect = DMat3::IDENTITY;
                if images[k] != 0 {
                    // The ghost's images in the (static) symmetry planes, in their order.
                    let mut xg = p.x[i] - n * (2.0 * pr.distance);
                    for (b, s) in sym.iter().enumerate() {
                        if images[k] & (1 << b) != 0 {
                            let ps = s.probe(xg, t);
                            xg -= ps.normal * (2.0 * ps.distance);
                            *v -= ps.normal * (2.0 * v.dot(ps.normal));
                            *reflect =
                                (DMat3::IDENTITY - outer(ps.normal, ps.normal) * 2.0) * *reflect;
                        }
                    }
                    *x = domain.wrap(xg);
                }
            });
    }

    /// ∇τ at the sources of stick (or Coulomb) ghosts after the material pass, into
    /// `stick_grad` (see [`Self::update_ghost_stress`]); M⁻ᵀ comes from the gradient pass.
    fn stick_stress_gradients<K: Kernel>(&mut self) {
        let h = self.config.h;
        let r2max = K::support(h) * K::support(h);
        let (p, lists, domain, mt) = (&self.particles, &self.lists, &self.domain, &self.stick_mt);
        let vol: Vec<f64> = p.m.par_iter().zip(&p.rho).map(|(m, r)| m / r).collect();
        self.stick_grad
            .par_iter_mut()
            .enumerate()
            .for_each(|(i, out)| {
                if mt[i] == DMat3::ZERO {
                    *out = None;
                    return;
                }
                let (xi, ti) = (p.x[i], p.tau[i]);
                let mut sums = [DVec3::ZERO; 6];
                for &j in lists.of(i) {
                    let j = j as usize;
                    let r = domain.separation(xi, p.x[j]);
                    let r2 = r.length_squared();
                    if r2 >= r2max {
                        continue;
                    }
                    let grad = r * (K::f(r2.sqrt(), h) * vol[j]);
                    let d = p.tau[j] - ti;
                    for (c, s) in [d.xx, d.yy, d.zz, d.yz, d.xz, d.xy]
                        .iter()
                        .zip(sums.iter_mut())
                    {
                        *s += grad * *c;
                    }
                }
                *out = Some(sums.map(|s| mt[i] * s));
            });
    }

    /// Ghost stresses from their sources after the material pass.
    ///
    /// A stick ghost's deviatoric stress continues its source's linearly, with the gradient of
    /// the deviatoric stress at the source from its fluid neighbours only, under the first-order
    /// kernel correction of that truncated neighbourhood (Bonet & Lok 1999):
    /// ∇τ_c = M⁻ᵀ Σ_j V_j (τ_j − τ_i)_c ∇W_ij for the six components c (xx, yy, zz, yz, xz, xy),
    /// M = −Σ_j V_j r_ij ⊗ ∇W_ij, Pa/m. M comes from the gradient pass; the sums run after the
    /// material pass (with the previous step's stress, from the gradient pass, the isotropic
    /// disk front led by +5.5% at 63% fill instead of +1%). Where the neighbourhood is
    /// too thin for M to be inverted safely (det M < (1/2)³, a contact line or a lone particle),
    /// the ghost takes −RτR.
    fn update_ghost_stress(&mut self) {
        if self.ghosts.is_empty() {
            return;
        }
        match self.config.kernel {
            KernelName::WendlandC2 => self.stick_stress_gradients::<WendlandC2>(),
            KernelName::CubicSpline => self.stick_stress_gradients::<CubicSpline>(),
        }
        let grads = &self.stick_grad;
        let gvec = self.config.gravity;
        let (p, b) = (&self.particles, &self.b);
        let g = &mut self.ghosts;
        let (src, x, normal) = (&g.src, &g.x, &g.n);
        g.s.par_iter_mut()
            .zip(g.b.par_iter_mut())
            .zip(g.l.par_iter_mut())
            .enumerate()
            .for_each(|(k, ((s, bg), lg))| {
                let i = src[k] as usize;
                let rk = DMat3::IDENTITY - outer(normal[k], normal[k]) * 2.0;
                let reflected = Sym3::sym(&(rk * p.tau[i].to_mat3() * rk));
                // Stick: −RτR; slip: RτR; Coulomb blends them with the stick fraction β.
                let beta = g.beta[k];
                // Stick: the source's stress continued linearly to the primary ghost, where its
                // gradient is known; −RτR (even shear, odd normal components) otherwise.
                let stick = match grads[i] {
                    Some(gr) => {
                        let dx = normal[k] * (-2.0 * g.dist[k]);
                        let c = gr.map(|v| v.dot(dx));
                        p.tau[i] + Sym3::new(c[0], c[1], c[2], c[3], c[4], c[5])
                    }
                    None => reflected * -1.0,
                };
                let tau = stick * beta + reflected * (1.0 - beta);
                // Adami et al. (2012), Eq. 27, for a wall at rest or moving uniformly.
                let dxg = x[k] - p.x[i];
                let pg = p.p[i] + p.rho[i] * gvec.dot(dxg);
                let rs = g.reflect[k];
                let rt = rs.transpose();
                let tau = if g.images[k] != 0 {
                    Sym3::sym(&(rs * tau.to_mat3() * rt))
                } else {
                    tau
                };
                *s = stress_over_rho2(tau, pg, p.rho[i]);
                *bg = rs * rk * b[i] * rk * rt;
                *lg = rs * ((p.l[i] * rk) * (-beta) + (rk * p.l[i] * rk) * (1.0 - beta)) * rt;
            });
    }

    /// Pushes particles that came closer than the contact gap back out of the walls, removes
    /// their approach velocity, and counts particles found inside a wall or crossing one.
    /// `wall_move` is how far each wall moved in the step, m.
    fn contact(&mut self, dt: f64, wall_move: &[f64]) {
        if self.ghosts.is_empty() {
            self.leaks_last_step = 0;
            return;
        }
        let t = self.time;
        let gap = CONTACT_GAP * self.config.dx;
        let mut leaks = 0u64;
        // The probes and crossing tests of every plain ghost (images share their source's),
        // in parallel; the corrections below are applied in ghost order, and a particle moved by
        // an earlier correction is probed again.
        // The crossing test runs from the unwrapped start of the step's motion.
        let test = |w: &Wall, x: DVec3, v: DVec3| (w.crosses(x - v * dt, x, t), w.probe(x, t));
        let (walls, p, g) = (&self.walls, &self.particles, &self.ghosts);
        // A ghost's distance at the start of the step less the particle's and the wall's motion
        // bounds the distance now (the signed distance changes by at most the displacement):
        // beyond the gap the particle can neither touch nor cross that wall, and is not probed.
        let tests: Vec<Probed> = (0..g.len())
            .into_par_iter()
            .map(|k| {
                let i = g.src[k] as usize;
                let w = g.wall[k] as usize;
                if g.images[k] != 0 {
                    Probed::Image
                } else if g.dist[k] - self.step_move[i] - wall_move[w] > gap {
                    Probed::Far
                } else {
                    let (crossed, pr) = test(&walls[w], p.x[i], p.v[i]);
                    Probed::Near(crossed, pr)
                }
            })
            .collect();
        let mut moved = std::collections::HashSet::new();
        for (k, found) in tests.into_iter().enumerate() {
            let i = self.ghosts.src[k] as usize;
            let w = &self.walls[self.ghosts.wall[k] as usize];
            let (crossed, pr) = match found {
                Probed::Image => continue,
                _ if moved.contains(&i) => test(w, self.particles.x[i], self.particles.v[i]),
                Probed::Far => continue,
                Probed::Near(crossed, pr) => (crossed, pr),
            };
            if pr.distance < gap {
                moved.insert(i);
                if pr.distance < 0.0 || crossed {
                    leaks += 1;
                }
                self.particles.x[i] += pr.normal * (gap - pr.distance);
                let vw = w.velocity(t);
                let vn = (self.particles.v[i] - vw).dot(pr.normal);
                if vn < 0.0 {
                    self.particles.v[i] -= pr.normal * vn;
                }
                self.wall_corrections += 1;
            } else if crossed {
                leaks += 1;
            }
        }
        self.leaks_last_step = leaks;
        self.leaks += leaks;
    }

    /// Updates every particle's stick fraction at the Coulomb walls it has a ghost at.
    fn relax_friction(&mut self) {
        if !self
            .walls
            .iter()
            .any(|w| w.contact == crate::walls::ContactLaw::Coulomb)
        {
            return;
        }
        let nw = self.walls.len();
        for k in 0..self.ghosts.len() {
            let w = &self.walls[self.ghosts.wall[k] as usize];
            if w.contact != crate::walls::ContactLaw::Coulomb || self.ghosts.images[k] != 0 {
                continue;
            }
            let i = self.ghosts.src[k] as usize;
            let slot = i * nw + self.ghosts.wall[k] as usize;
            // The normal of this step's ghost update (the particle has not moved since).
            let next = w.relax_stick_fraction(
                self.particles.wall_beta[slot],
                self.wall_force[slot],
                self.ghosts.n[k],
            );
            self.particles.wall_beta[slot] = next;
        }
    }

    /// Total reaction force on each wall from the last force pass, N.
    pub fn wall_forces(&self) -> Vec<DVec3> {
        let nw = self.walls.len();
        (0..nw)
            .map(|w| det_sum_vec(self.particles.len(), |i| self.wall_force[i * nw + w]))
            .collect()
    }

    /// The force the fluid exerts against the motion of the moving walls, N: the sum over
    /// moving walls of −F·v̂, given the walls' reaction forces `forces` ([`Self::wall_forces`]).
    pub fn press_force(&self, forces: &[DVec3]) -> f64 {
        self.walls
            .iter()
            .zip(forces)
            .map(|(w, f)| {
                let v = w.velocity(self.time);
                if v.length() > 0.0 {
                    -f.dot(v.normalize())
                } else {
                    0.0
                }
            })
            .sum()
    }

    /// σ/ρ² and the pressure from the current τ and ρ (after setup or a restart).
    pub fn refresh_stress_state(&mut self) {
        let k = self.material.bulk_modulus;
        let p = &mut self.particles;
        for i in 0..p.len() {
            p.p[i] = crate::material::penalty_pressure(k, p.j(i));
            self.s[i] = stress_over_rho2(p.tau[i], p.p[i], p.rho[i]);
        }
    }

    /// The explicit limits for the current state.
    pub fn limits(&self) -> DtLimits {
        let p = &self.particles;
        let h = self.config.h;
        let vmax = par_max(&p.v, |v| v.length());
        let amax = par_max(&p.a, |a| a.length());
        let c = self.sound_speed() * (1.0 + 1.2 * self.config.artificial_viscosity);
        let acoustic = C_ACOUSTIC * h / (c + vmax);
        let s = self.config.mass_scaling;
        let viscous = (0..p.len())
            .into_par_iter()
            .map(|i| 2.0 * C_VISCOUS * s * p.rho[i] * h * h / p.lambda_max[i])
            .reduce(|| f64::INFINITY, f64::min);
        let force = if amax > 0.0 {
            C_FORCE * (h / amax).sqrt()
        } else {
            f64::INFINITY
        };
        DtLimits {
            acoustic,
            viscous,
            force,
        }
    }

    /// The step the solver would take now: safety × the binding limit, or the fixed step.
    pub fn next_dt(&self) -> StepInfo {
        let limits = self.limits();
        let (binding, lim) = limits.binding();
        let dt = self.config.fixed_dt.unwrap_or(self.config.safety * lim);
        StepInfo {
            dt,
            limits,
            binding: if self.config.fixed_dt.is_some() {
                "fixed"
            } else {
                binding
            },
        }
    }

    /// Advances one step of at most `dt_cap` seconds.
    pub fn advance(&mut self, dt_cap: f64) -> StepInfo {
        let wall_start: Vec<DVec3> = self
            .walls
            .iter()
            .map(|w| w.displacement(self.time))
            .collect();
        let disp = {
            let t0 = Instant::now();
            let d = neighbors::max_displacement(&self.lists, &self.particles.x, &self.domain);
            self.stage.neighbors += t0.elapsed().as_secs_f64();
            d
        };
        let wall_disp = self
            .walls
            .iter()
            .zip(&self.wall_disp_build)
            .map(|(w, d0)| (w.displacement(self.time) - *d0).length())
            .fold(0.0, f64::max);
        if 2.0 * (disp + wall_disp) > self.config.skin {
            let reorder = self.rebuilds_since_reorder + 1 >= self.config.reorder_every;
            self.rebuild(reorder);
        } else {
            let t0 = Instant::now();
            self.update_ghost_kinematics();
            self.stage.walls += t0.elapsed().as_secs_f64();
        }
        self.stage_gradient();
        let mut info = self.next_dt();
        info.dt = info.dt.min(dt_cap);
        self.material_pass(info.dt);
        let t0 = Instant::now();
        self.update_ghost_stress();
        self.stage.walls += t0.elapsed().as_secs_f64();
        self.stage_forces();
        self.relax_friction();
        self.integrate(info.dt);
        let t0 = Instant::now();
        if self
            .walls
            .iter()
            .any(|w| matches!(w.motion, crate::walls::Motion::Force { .. }))
        {
            let forces = self.wall_forces();
            for (w, f) in self.walls.iter_mut().zip(forces) {
                if let crate::walls::Motion::Force { axis, .. } = w.motion {
                    w.control(-f.dot(axis), info.dt);
                }
            }
        }
        self.time += info.dt;
        let wall_move: Vec<f64> = self
            .walls
            .iter()
            .zip(&wall_start)
            .map(|(w, d0)| (w.displacement(self.time) - *d0).length())
            .collect();
        self.contact(info.dt, &wall_move);
        self.time -= info.dt;
        self.stage.walls += t0.elapsed().as_secs_f64();
        self.step += 1;
        self.time += info.dt;
        info
    }

    /// Rebuilds the lists with reordering, exactly as a restart does, so that a run continued
    /// from a snapshot written now repeats this run bitwise.
    pub fn resync(&mut self) {
        self.rebuild(true);
    }

    /// The state of the run now, as a snapshot (see [`crate::output::snapshot`]).
    pub fn snapshot(&self, index: u64, scene: &str) -> crate::output::snapshot::Snapshot {
        crate::output::snapshot::Snapshot {
            time: self.time,
            step: self.step,
            index,
            scene: scene.to_string(),
            version: env!("CARGO_PKG_VERSION").to_string(),
            particles: self.particles.clone(),
            wall_names: self.walls.iter().map(|w| w.name.clone()).collect(),
            wall_displacement: self
                .walls
                .iter()
                .map(|w| w.displacement(self.time))
                .collect(),
            wall_force_state: self.walls.iter().map(|w| w.force_state).collect(),
            leaks: self.leaks,
            wall_corrections: self.wall_corrections,
            rebuilds: self.rebuilds,
            history: Vec::new(),
            history_width: 0,
        }
    }

    /// Continues from a snapshot of a run of the same scene: replaces the particles, the clock,
    /// the counters and the force-controlled walls' state, then rebuilds as [`Self::resync`].
    pub fn restore(&mut self, snap: &crate::output::snapshot::Snapshot) -> crate::Result<()> {
        let bad = |message: String| crate::Error::Usage(message);
        if snap.wall_names.len() != self.walls.len() {
            return Err(bad(format!(
                "the snapshot has {} walls, the scene {}: restart with the scene the run used",
                snap.wall_names.len(),
                self.walls.len()
            )));
        }
        if snap.particles.np != self.particles.np {
            return Err(bad(format!(
                "the snapshot has {} fibers per particle, the scene {}: restart with the scene the run used",
                snap.particles.np, self.particles.np
            )));
        }
        let n = snap.particles.len();
        self.particles = snap.particles.clone();
        self.b = vec![DMat3::IDENTITY; n];
        self.s = vec![Sym3::ZERO; n];
        self.drho = vec![0.0; n];
        self.shift = vec![DVec3::ZERO; n];
        self.stick_mt = vec![DMat3::ZERO; n];
        self.stick_grad = vec![None; n];
        self.step_move = vec![0.0; n];
        self.wall_force = vec![DVec3::ZERO; n * self.walls.len()];
        for (w, fs) in self.walls.iter_mut().zip(&snap.wall_force_state) {
            w.force_state = *fs;
        }
        self.time = snap.time;
        self.step = snap.step;
        self.leaks = snap.leaks;
        self.wall_corrections = snap.wall_corrections;
        self.rebuilds = snap.rebuilds;
        self.rho0_min = self
            .particles
            .rho0
            .iter()
            .copied()
            .fold(f64::INFINITY, f64::min);
        // The pressure and σ/ρ² are the snapshot's until the next material pass rewrites them.
        self.rebuild(true);
        Ok(())
    }

    /// Stage: neighbour lists rebuilt unconditionally (benchmarks).
    pub fn stage_neighbors(&mut self) {
        self.rebuild(false);
    }

    /// Stage: the gradient pass.
    pub fn stage_gradient(&mut self) {
        match self.config.kernel {
            KernelName::WendlandC2 => self.gradient_pass::<WendlandC2>(),
            KernelName::CubicSpline => self.gradient_pass::<CubicSpline>(),
        }
    }

    /// Stage: the material pass with step `dt`.
    pub fn stage_material(&mut self, dt: f64) {
        self.material_pass(dt);
    }

    /// Stage: the force pass.
    pub fn stage_forces(&mut self) {
        match self.config.kernel {
            KernelName::WendlandC2 => self.force_pass::<WendlandC2>(),
            KernelName::CubicSpline => self.force_pass::<CubicSpline>(),
        }
    }

    /// Stage: the integration with step `dt`.
    pub fn stage_integrate(&mut self, dt: f64) {
        self.integrate(dt);
    }

    fn gradient_pass<K: Kernel>(&mut self) {
        let t0 = Instant::now();
        let h = self.config.h;
        let r2max = K::support(h) * K::support(h);
        let delta = self.config.density_diffusion;
        let dcoef = 2.0 * delta * h * self.sound_speed();
        let p = &mut self.particles;
        let (lists, domain, gl, gh) = (&self.lists, &self.domain, &self.ghost_lists, &self.ghosts);
        let (x, v, m, rho) = (&p.x, &p.v, &p.m, &p.rho);
        let shifting = self.config.shifting > 0.0;
        // The sources of stick (or Coulomb) ghosts, which need their fluid-only M.
        let mut wanted = vec![false; x.len()];
        for (src, beta) in gh.src.iter().zip(&gh.beta) {
            if *beta > 0.0 {
                wanted[*src as usize] = true;
            }
        }
        p.l.par_iter_mut()
            .zip(self.b.par_iter_mut())
            .zip(self.drho.par_iter_mut())
            .zip(self.shift.par_iter_mut())
            .zip(self.stick_mt.par_iter_mut())
            .enumerate()
            .for_each(|(i, ((((l, b), dr), sh), mt))| {
                let (xi, vi, ri) = (x[i], v[i], rho[i]);
                let mut g = DMat3::ZERO;
                let mut mm = DMat3::ZERO;
                let mut diff = 0.0;
                let mut grad_c = DVec3::ZERO;
                for &j in lists.of(i) {
                    let j = j as usize;
                    let r = domain.separation(xi, x[j]);
                    let r2 = r.length_squared();
                    if r2 >= r2max {
                        continue;
                    }
                    let f = K::f(r2.sqrt(), h);
                    let grad = r * f;
                    let vol = m[j] / rho[j];
                    g += outer((v[j] - vi) * vol, grad);
                    mm += outer(r * -vol, grad);
                    grad_c += grad * vol;
                    // ψ_ij·∇W_ij with ψ_ij = 2(ρ_j − ρ_i)(x_j − x_i)/r²: (x_j − x_i)·∇W = −r²f.
                    diff -= vol * (rho[j] - ri) * f;
                }
                *mt = if wanted[i] && mm.determinant() >= 0.125 {
                    mm.inverse().transpose()
                } else {
                    DMat3::ZERO
                };
                if !gh.is_empty() {
                    for &k in gl.of(i) {
                        let k = k as usize;
                        let r = domain.separation(xi, gh.x[k]);
                        let r2 = r.length_squared();
                        if r2 >= r2max {
                            continue;
                        }
                        let src = gh.src[k] as usize;
                        let grad = r * K::f(r2.sqrt(), h);
                        let vol = m[src] * gh.jac[k] / rho[src];
                        g += outer((gh.v[k] - vi) * vol, grad);
                        mm += outer(r * -vol, grad);
                        grad_c += grad * vol;
                    }
                }
                let det = mm.determinant();
                let minv = if det > 1e-2 {
                    mm.inverse()
                } else {
                    DMat3::IDENTITY
                };
                *l = g * minv;
                *b = minv.transpose();
                *dr = dcoef * diff;
                *sh = if shifting {
                    shift_direction(mm, grad_c)
                } else {
                    DVec3::ZERO
                };
            });
        self.stage.gradient += t0.elapsed().as_secs_f64();
    }

    fn material_pass(&mut self, dt: f64) {
        let t0 = Instant::now();
        let law = self.material.viscosity;
        let k = self.material.bulk_modulus;
        let affine = self.config.fiber_update == FiberUpdate::Affine;
        let np = self.particles.np;
        let p = &mut self.particles;
        let (l, rho0, drho) = (&p.l, &p.rho0, &self.drho);
        let per_particle = |i: usize,
                            tau: &mut Sym3,
                            pr: &mut f64,
                            rho: &mut f64,
                            s: &mut Sym3,
                            dirs: &mut [DVec3],
                            w: &[f64]| {
            let li = l[i];
            let d = Sym3::sym(&li);
            let ldt = li * dt;
            let finc = DMat3::IDENTITY + ldt + ldt * ldt * 0.5;
            // Explicit (VUMAT-style) update: the stiffness of the fibers at the start of the step.
            let start = crate::material::Fibers {
                directions: dirs,
                weights: w,
            };
            *tau = StressUpdate::Explicit.stress(&law, false, *tau, start, start, d);
            if affine {
                crate::material::fibers::affine_update(dirs, &finc);
            }
            *rho = *rho / finc.determinant() + dt * drho[i];
            *pr = crate::material::penalty_pressure(k, rho0[i] / *rho);
            *s = stress_over_rho2(*tau, *pr, *rho);
        };
        let base = p
            .tau
            .par_iter_mut()
            .zip(p.p.par_iter_mut())
            .zip(p.rho.par_iter_mut())
            .zip(self.s.par_iter_mut());
        if np == 0 {
            base.enumerate().for_each(|(i, (((tau, pr), rho), s))| {
                per_particle(i, tau, pr, rho, s, &mut [], &[])
            });
        } else {
            base.zip(p.fiber_dir.par_chunks_mut(np))
                .zip(p.fiber_w.par_chunks(np))
                .enumerate()
                .for_each(|(i, (((((tau, pr), rho), s), dirs), w))| {
                    per_particle(i, tau, pr, rho, s, dirs, w)
                });
        }
        self.stage.material += t0.elapsed().as_secs_f64();
    }

    fn force_pass<K: Kernel>(&mut self) {
        let t0 = Instant::now();
        let h = self.config.h;
        let r2max = K::support(h) * K::support(h);
        let inv_s = 1.0 / self.config.mass_scaling;
        let g = self.config.gravity;
        let alpha = self.config.artificial_viscosity;
        let c = self.sound_speed();
        let eps = 0.01 * h * h;
        let c_hg = self.config.hourglass;
        let lam = &self.particles.lambda_max;
        let lgrad = &self.particles.l;
        let mut acc = std::mem::take(&mut self.particles.a);
        let mut wf = std::mem::take(&mut self.wall_force);
        let nw = self.walls.len();
        let (p, lists, domain, b, s) =
            (&self.particles, &self.lists, &self.domain, &self.b, &self.s);
        let (gl, gh) = (&self.ghost_lists, &self.ghosts);
        let (x, v, m, rho) = (&p.x, &p.v, &p.m, &p.rho);
        if nw > 0 {
            wf.par_chunks_mut(nw).enumerate().for_each(|(i, f)| {
                f.iter_mut().for_each(|x| *x = DVec3::ZERO);
                let (xi, si, bi) = (x[i], s[i], b[i]);
                for &k in gl.of(i) {
                    let k = k as usize;
                    let r = domain.separation(xi, gh.x[k]);
                    let r2 = r.length_squared();
                    if r2 >= r2max {
                        continue;
                    }
                    let src = gh.src[k] as usize;
                    let fr = K::f(r2.sqrt(), h);
                    let gt = (bi + gh.b[k]) * (0.5 * (r * fr));
                    // The same pair terms as between fluid particles (the ghost carries its
                    // source's density and λ_max, and its mass times the mirror Jacobian).
                    let mg = m[src] * gh.jac[k];
                    let mut term = (si + gh.s[k]).mul_vec(gt) * mg;
                    if c_hg > 0.0 {
                        let resid = (gh.v[k] - v[i]) + (lgrad[i] + gh.l[k]) * (r * 0.5);
                        let mu = 0.25 * c_hg * (lam[i] + lam[src]);
                        term += hourglass_term(resid, mu, mg, rho[i], rho[src], fr);
                    }
                    // Force on particle i from the ghost; the wall takes the opposite.
                    f[gh.wall[k] as usize] -= term * m[i];
                }
            });
        }
        acc.par_iter_mut().enumerate().for_each(|(i, a)| {
            let (xi, vi, si, bi) = (x[i], v[i], s[i], b[i]);
            let mut sum = DVec3::ZERO;
            for &j in lists.of(i) {
                let j = j as usize;
                let r = domain.separation(xi, x[j]);
                let r2 = r.length_squared();
                if r2 >= r2max {
                    continue;
                }
                let fr = K::f(r2.sqrt(), h);
                // Antisymmetric corrected gradient ½(B_i + B_j)∇W.
                let gt = (bi + b[j]) * (0.5 * (r * fr));
                sum += (si + s[j]).mul_vec(gt) * m[j];
                if c_hg > 0.0 {
                    let resid = (v[j] - vi) + (lgrad[i] + lgrad[j]) * (r * 0.5);
                    let mu = 0.25 * c_hg * (lam[i] + lam[j]);
                    sum += hourglass_term(resid, mu, m[j], rho[i], rho[j], fr);
                }
                if alpha > 0.0 {
                    let vr = (vi - v[j]).dot(r);
                    if vr < 0.0 {
                        let mu = h * vr / (r2 + eps);
                        let pi = -alpha * c * mu / (0.5 * (rho[i] + rho[j]));
                        sum -= gt * (m[j] * pi);
                    }
                }
            }
            if nw > 0 {
                let wsum: DVec3 = wf[i * nw..(i + 1) * nw].iter().copied().sum();
                sum -= wsum / m[i];
            }
            *a = sum * inv_s + g;
        });
        self.particles.a = acc;
        self.wall_force = wf;
        self.stage.forces += t0.elapsed().as_secs_f64();
    }

    fn integrate(&mut self, dt: f64) {
        let t0 = Instant::now();
        let domain = self.domain;
        let h = self.config.h;
        let a_shift = self.config.shifting;
        let rate_of = self.config.shifting_rate;
        let p = &mut self.particles;
        let lgrad = &p.l;
        p.v.par_iter_mut()
            .zip(p.x.par_iter_mut())
            .zip(p.a.par_iter())
            .zip(self.shift.par_iter())
            .zip(self.step_move.par_iter_mut())
            .enumerate()
            .for_each(|(i, ((((v, x), a), sh), moved))| {
                *v += *a * dt;
                let mut next = *x + *v * dt;
                if a_shift > 0.0 {
                    // The shifting rate, 1/s, and the step's diffusivity A h² × rate × Δt, m²
                    // (at most SHIFT_MAX_STEP h²).
                    let rate = match rate_of {
                        ShiftingRate::Strain => Sym3::sym(&lgrad[i]).norm(),
                        ShiftingRate::Speed => v.length() / h,
                    };
                    next += *sh * ((a_shift * rate * dt).min(SHIFT_MAX_STEP) * h * h);
                }
                *moved = (next - *x).length();
                *x = domain.wrap(next);
            });
        self.stage.integrate += t0.elapsed().as_secs_f64();
    }

    /// Kinetic energy ½ Σ S m |v|², J (with the scaled inertia that the run integrates).
    pub fn kinetic_energy(&self) -> f64 {
        let p = &self.particles;
        0.5 * self.config.mass_scaling * det_sum(p.len(), |i| p.m[i] * p.v[i].length_squared())
    }

    /// Linear momentum Σ m v, kg·m/s (physical mass).
    pub fn momentum(&self) -> DVec3 {
        let p = &self.particles;
        det_sum_vec(p.len(), |i| p.v[i] * p.m[i])
    }

    /// Viscous power Σ V_i τ_i : D_i, W.
    pub fn viscous_power(&self) -> f64 {
        let p = &self.particles;
        det_sum(p.len(), |i| {
            p.m[i] / p.rho[i] * p.tau[i].ddot(Sym3::sym(&p.l[i]))
        })
    }

    /// Relative volume error (Σ m/ρ − Σ m/ρ0)/Σ m/ρ0.
    pub fn volume_error(&self) -> f64 {
        let p = &self.particles;
        let v = det_sum(p.len(), |i| p.m[i] / p.rho[i]);
        let v0 = det_sum(p.len(), |i| p.m[i] / p.rho0[i]);
        (v - v0) / v0
    }

    /// Largest |J − 1| over the particles.
    pub fn max_volume_strain(&self) -> f64 {
        let p = &self.particles;
        (0..p.len())
            .into_par_iter()
            .map(|i| (p.j(i) - 1.0).abs())
            .reduce(|| 0.0, f64::max)
    }

    /// Mean number of neighbours inside the kernel support (excluding the particle itself).
    /// Particle-arrangement diagnostics for pairing and voids: (smallest pair distance / dx,
    /// relative spread std/mean of the neighbour counts within 2h over the particles whose
    /// neighbourhood is complete (tr M > 2.7), fraction of particles whose nearest neighbour is
    /// closer than dx/2). Pairing and clumping show as a small first and a large third value;
    /// clumps and voids as a large second one.
    pub fn arrangement(&self) -> (f64, f64, f64) {
        let h2 = (2.0 * self.config.h).powi(2);
        let p = &self.particles;
        let per: Vec<(f64, Option<usize>)> = (0..p.len())
            .into_par_iter()
            .map(|i| {
                let mut dmin = f64::INFINITY;
                let mut count = 0usize;
                for &j in self.lists.of(i) {
                    let d2 = self
                        .domain
                        .separation(p.x[i], p.x[j as usize])
                        .length_squared();
                    dmin = dmin.min(d2);
                    if d2 < h2 {
                        count += 1;
                    }
                }
                // B = M⁻ᵀ: M from the inverse.
                let full =
                    self.b[i].determinant() > 0.0 && complete(&self.b[i].transpose().inverse());
                (dmin.sqrt(), full.then_some(count))
            })
            .collect();
        let dmin = per.iter().map(|x| x.0).fold(f64::INFINITY, f64::min);
        let close = per.iter().filter(|x| x.0 < 0.5 * self.config.dx).count() as f64
            / per.len().max(1) as f64;
        let counts: Vec<f64> = per.iter().filter_map(|x| x.1).map(|c| c as f64).collect();
        let n = counts.len().max(1) as f64;
        let mean = counts.iter().sum::<f64>() / n;
        let var = counts.iter().map(|c| (c - mean).powi(2)).sum::<f64>() / n;
        (
            dmin / self.config.dx,
            if mean > 0.0 { var.sqrt() / mean } else { 0.0 },
            close,
        )
    }

    /// The number of pieces the fluid is in: groups of particles connected through pairs closer
    /// than the kernel support (union–find over the neighbour lists). A fill starts as one; a
    /// flow that tears it (the tensile instability of a stretching bar) leaves several.
    pub fn fragments(&self) -> usize {
        let support = self.config.kernel.support(self.config.h);
        let p = &self.particles;
        let mut parent: Vec<usize> = (0..p.len()).collect();
        fn root(parent: &mut [usize], mut a: usize) -> usize {
            while parent[a] != a {
                parent[a] = parent[parent[a]];
                a = parent[a];
            }
            a
        }
        for i in 0..p.len() {
            for &j in self.lists.of(i) {
                let j = j as usize;
                if self.domain.separation(p.x[i], p.x[j]).length() < support {
                    let (a, b) = (root(&mut parent, i), root(&mut parent, j));
                    if a != b {
                        parent[a] = b;
                    }
                }
            }
        }
        (0..p.len()).filter(|&i| root(&mut parent, i) == i).count()
    }

    pub fn neighbors_in_support(&self) -> f64 {
        let r2 = (2.0 * self.config.h).powi(2);
        let p = &self.particles;
        let total: usize = (0..p.len())
            .into_par_iter()
            .map(|i| {
                self.lists
                    .of(i)
                    .iter()
                    .filter(|&&j| {
                        self.domain
                            .separation(p.x[i], p.x[j as usize])
                            .length_squared()
                            < r2
                    })
                    .count()
            })
            .sum();
        total as f64 / p.len().max(1) as f64
    }

    /// The first particle whose state is non-finite or has exploded (speed above 100 times the
    /// sound speed, or a volume ratio J outside [0.01, 100]), and what is wrong with it.
    pub fn find_unphysical(&self) -> Option<(usize, String)> {
        let p = &self.particles;
        let vlim = 100.0 * self.sound_speed();
        let bad = |i: usize| -> Option<String> {
            if !p.v[i].is_finite() {
                return Some("velocity is not finite".into());
            }
            if !p.x[i].is_finite() {
                return Some("position is not finite".into());
            }
            if !(p.rho[i].is_finite() && p.tau[i].is_finite()) {
                return Some("density or stress is not finite".into());
            }
            let speed = p.v[i].length();
            if speed > vlim {
                return Some(format!(
                    "speed {speed:e} m/s exceeds 100 x the sound speed ({vlim:e} m/s)"
                ));
            }
            let j = p.j(i);
            if !(0.01..=100.0).contains(&j) {
                return Some(format!("volume ratio J = {j:e} is outside [0.01, 100]"));
            }
            None
        };
        (0..p.len())
            .into_par_iter()
            .find_map_first(|i| bad(i).map(|w| (i, w)))
    }
}
