//! What a run reports of the solver's state: energies, momentum, volume error, wall forces, the
//! particle arrangement (pairing, clumping, pieces) and the first unphysical particle.

use super::boundary::GhostSource;
use super::kernel::{lattice_sum, with_kernel, Kernel};
use super::pairs::{for_each_pair, Fluid, NeighborSource};
use super::passes::shifting::complete;
use super::reduce::{det_sum, det_sum_vec};
use super::solver::Solver;
use crate::material::Sym3;
use glam::DVec3;
use rayon::prelude::*;

/// h|∇C| below which [`Solver::volume_sum`] counts a particle as interior (a free-surface
/// particle has 0.3–0.7; 90% of the disk's interior particles are below 0.04).
pub const INTERIOR_GRAD: f64 = 0.05;

impl Solver {
    /// Kinetic energy ½ Σ S m |v|², J (with the scaled inertia that the run integrates).
    pub fn kinetic_energy(&self) -> f64 {
        let p = &self.state.particles;
        0.5 * self.config.mass_scaling * det_sum(p.len(), |i| p.m[i] * p.v[i].length_squared())
    }

    /// Linear momentum Σ m v, kg·m/s (physical mass).
    pub fn momentum(&self) -> DVec3 {
        let p = &self.state.particles;
        det_sum_vec(p.len(), |i| p.v[i] * p.m[i])
    }

    /// Σ m |v|, kg·m/s: the scale against which momentum drift is measured.
    pub fn momentum_scale(&self) -> f64 {
        let p = &self.state.particles;
        det_sum(p.len(), |i| p.m[i] * p.v[i].length())
    }

    /// Viscous power Σ V_i τ_i : D_i, W.
    pub fn viscous_power(&self) -> f64 {
        let p = &self.state.particles;
        det_sum(p.len(), |i| {
            p.m[i] / p.rho[i] * p.tau[i].ddot(Sym3::sym(&p.l[i]))
        })
    }

    /// Relative volume error (Σ m/ρ − Σ m/ρ0)/Σ m/ρ0.
    pub fn volume_error(&self) -> f64 {
        let p = &self.state.particles;
        let v = det_sum(p.len(), |i| p.m[i] / p.rho[i]);
        let v0 = det_sum(p.len(), |i| p.m[i] / p.rho0[i]);
        (v - v0) / v0
    }

    /// Largest |J − 1| over the particles.
    pub fn max_volume_strain(&self) -> f64 {
        let p = &self.state.particles;
        (0..p.len())
            .into_par_iter()
            .map(|i| (p.j(i) - 1.0).abs())
            .reduce(|| 0.0, f64::max)
    }

    /// The largest speed, m/s.
    pub fn max_speed(&self) -> f64 {
        self.state
            .particles
            .v
            .iter()
            .map(|v| v.length())
            .fold(0.0, f64::max)
    }

    /// Total reaction force on each wall from the last force pass, N.
    pub fn wall_forces(&self) -> Vec<DVec3> {
        self.boundary.wall_forces(self.state.particles.len())
    }

    /// The force the fluid exerts against the motion of the moving walls, N: the sum over
    /// moving walls of −F·v̂, given the walls' reaction forces `forces` ([`Self::wall_forces`]).
    pub fn press_force(&self, forces: &[DVec3]) -> f64 {
        self.boundary.press_force(forces, self.state.time)
    }

    /// Particle-arrangement diagnostics for pairing and voids: (smallest pair distance / dx,
    /// relative spread std/mean of the neighbour counts within 2h over the particles whose
    /// neighbourhood is complete (tr M > 2.7), fraction of particles whose nearest neighbour is
    /// closer than dx/2). Pairing and clumping show as a small first and a large third value;
    /// clumps and voids as a large second one.
    pub fn arrangement(&self) -> (f64, f64, f64) {
        let h2 = (2.0 * self.config.h).powi(2);
        let p = &self.state.particles;
        let lists = &self.state.lists;
        let b = &self.grad.b;
        let per: Vec<(f64, Option<usize>)> = (0..p.len())
            .into_par_iter()
            .map(|i| {
                let mut dmin = f64::INFINITY;
                let mut count = 0usize;
                for &j in lists.of(i) {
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
                let full = b[i].determinant() > 0.0 && complete(&b[i].transpose().inverse());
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
        let p = &self.state.particles;
        let mut parent: Vec<usize> = (0..p.len()).collect();
        fn root(parent: &mut [usize], mut a: usize) -> usize {
            while parent[a] != a {
                parent[a] = parent[parent[a]];
                a = parent[a];
            }
            a
        }
        for i in 0..p.len() {
            for &j in self.state.lists.of(i) {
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

    /// The mean volume sum of the interior, χ/χ₀ with χ = Σ_j V_j W_ij (the particle, its fluid
    /// neighbours and its wall ghosts) and χ₀ its value on the initial lattice, over the particles
    /// whose neighbourhood is not truncated (h|∇C| < [`INTERIOR_GRAD`]); 1 when the particles'
    /// volumes m/ρ tile the space they occupy, below 1 for a cloud that has dilated
    /// ([`super::passes::volume`]); NaN without interior particles.
    pub fn volume_sum(&self) -> f64 {
        with_kernel!(self.config.kernel, K => self.volume_sum_with::<K>())
    }

    fn volume_sum_with<K: Kernel>(&self) -> f64 {
        let h = self.config.h;
        let p = &self.state.particles;
        let b = &self.boundary;
        let fluid = Fluid::new(p, &[], &[]);
        let gsrc = GhostSource::new(&b.ghosts, p);
        let chi0 = lattice_sum::<K>(h, self.config.dx);
        let per: Vec<Option<f64>> = (0..p.len())
            .into_par_iter()
            .map(|i| {
                let xi = p.x[i];
                let mut chi = fluid.vol(i) * K::w(0.0, h);
                let mut grad_c = DVec3::ZERO;
                let mut add = |r: DVec3, r2: f64, f: f64, vol: f64| {
                    chi += vol * K::w(r2.sqrt(), h);
                    grad_c += r * (f * vol);
                };
                for_each_pair::<K, _>(
                    &fluid,
                    self.state.lists.of(i),
                    xi,
                    &self.domain,
                    h,
                    |j, r, r2, f| add(r, r2, f, fluid.vol(j)),
                );
                if !b.ghosts.is_empty() {
                    for_each_pair::<K, _>(
                        &gsrc,
                        b.ghost_lists.of(i),
                        xi,
                        &self.domain,
                        h,
                        |k, r, r2, f| add(r, r2, f, gsrc.vol(k)),
                    );
                }
                (h * grad_c.length() < INTERIOR_GRAD).then_some(chi / chi0)
            })
            .collect();
        let inner: Vec<f64> = per.into_iter().flatten().collect();
        if inner.is_empty() {
            return f64::NAN;
        }
        inner.iter().sum::<f64>() / inner.len() as f64
    }

    /// Mean number of neighbours inside the kernel support (excluding the particle itself).
    pub fn neighbors_in_support(&self) -> f64 {
        let r2 = (2.0 * self.config.h).powi(2);
        let p = &self.state.particles;
        let lists = &self.state.lists;
        let total: usize = (0..p.len())
            .into_par_iter()
            .map(|i| {
                lists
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
        let p = &self.state.particles;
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
