//! Particle storage as structure of arrays. One routine, [`Particles::permute`], reorders every
//! field; nothing else reorders.

use crate::material::{Fibers, Sym3};
use glam::{DMat3, DVec3};

/// All per-particle state. Fiber storage is empty for materials without fibers.
#[derive(Debug, Clone, Default)]
pub struct Particles {
    /// Position, m.
    pub x: Vec<DVec3>,
    /// Velocity, m/s.
    pub v: Vec<DVec3>,
    /// Mass, kg (physical; mass scaling acts on inertia only).
    pub m: Vec<f64>,
    /// Density, kg/m³.
    pub rho: Vec<f64>,
    /// Reference density, kg/m³ (J = rho0/rho).
    pub rho0: Vec<f64>,
    /// Deviatoric stress, Pa.
    pub tau: Vec<Sym3>,
    /// Pressure, Pa (positive in compression).
    pub p: Vec<f64>,
    /// Fiber directions, `np` per particle, contiguous.
    pub fiber_dir: Vec<DVec3>,
    /// Fiber weights, `np` per particle.
    pub fiber_w: Vec<f64>,
    /// Fibers per particle.
    pub np: usize,
    /// Stable particle ids.
    pub id: Vec<u64>,
    /// Largest Mandel stiffness eigenvalue of the particle's orientation state, Pa·s
    /// (refreshed at every neighbour-list rebuild).
    pub lambda_max: Vec<f64>,
    /// Smallest Mandel stiffness eigenvalue on the deviatoric strain rates, Pa·s: the modulus
    /// of the hourglass control (refreshed with `lambda_max`).
    pub lambda_min: Vec<f64>,
    /// Acceleration of the last step, m/s².
    pub a: Vec<DVec3>,
    /// Velocity gradient L = ∂v/∂x of the last step, 1/s.
    pub l: Vec<DMat3>,
    /// Stick fraction of each particle at each wall (`walls` per particle; Coulomb walls
    /// relax it so that the wall shear traction stays at μ × the normal traction).
    pub wall_beta: Vec<f64>,
    /// Walls per particle in `wall_beta`.
    pub walls: usize,
}

impl Particles {
    /// Particles at rest stress-free at positions `x` with velocities `v`, each of mass `mass`
    /// (kg) and reference density `rho0` (kg/m³), starting at density `rho`, with `np` fibers each
    /// (`fiber_dir`, `fiber_w`: `np` per particle, contiguous). Ids follow the input order.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        x: Vec<DVec3>,
        v: Vec<DVec3>,
        mass: f64,
        rho0: f64,
        rho: Vec<f64>,
        np: usize,
        fiber_dir: Vec<DVec3>,
        fiber_w: Vec<f64>,
    ) -> Particles {
        let n = x.len();
        debug_assert!(
            v.len() == n && rho.len() == n && fiber_dir.len() == n * np && fiber_w.len() == n * np
        );
        Particles {
            x,
            v,
            m: vec![mass; n],
            rho,
            rho0: vec![rho0; n],
            tau: vec![Sym3::ZERO; n],
            p: vec![0.0; n],
            fiber_dir,
            fiber_w,
            np,
            id: (0..n as u64).collect(),
            lambda_max: vec![0.0; n],
            lambda_min: vec![0.0; n],
            a: vec![DVec3::ZERO; n],
            l: vec![DMat3::ZERO; n],
            wall_beta: Vec::new(),
            walls: 0,
        }
    }

    pub fn len(&self) -> usize {
        self.x.len()
    }

    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }

    /// The fibers of particle i.
    #[inline]
    pub fn fibers(&self, i: usize) -> Fibers<'_> {
        let r = i * self.np..(i + 1) * self.np;
        Fibers {
            directions: &self.fiber_dir[r.clone()],
            weights: &self.fiber_w[r],
        }
    }

    /// J = ρ0/ρ of particle i.
    #[inline]
    pub fn j(&self, i: usize) -> f64 {
        self.rho0[i] / self.rho[i]
    }

    /// Reorders every field so that new index k holds old particle `perm[k]`.
    pub fn permute(&mut self, perm: &[u32]) {
        fn apply<T: Clone>(v: &mut Vec<T>, perm: &[u32]) {
            if v.is_empty() {
                return;
            }
            let out: Vec<T> = perm.iter().map(|&k| v[k as usize].clone()).collect();
            *v = out;
        }
        fn apply_blocks<T: Copy>(v: &mut Vec<T>, perm: &[u32], n: usize) {
            if n == 0 || v.is_empty() {
                return;
            }
            let mut out = Vec::with_capacity(v.len());
            for &k in perm {
                let k = k as usize;
                out.extend_from_slice(&v[k * n..(k + 1) * n]);
            }
            *v = out;
        }
        assert_eq!(
            perm.len(),
            self.len(),
            "a permutation covers every particle"
        );
        apply(&mut self.x, perm);
        apply(&mut self.v, perm);
        apply(&mut self.m, perm);
        apply(&mut self.rho, perm);
        apply(&mut self.rho0, perm);
        apply(&mut self.tau, perm);
        apply(&mut self.p, perm);
        apply(&mut self.id, perm);
        apply(&mut self.lambda_max, perm);
        apply(&mut self.lambda_min, perm);
        apply(&mut self.a, perm);
        apply(&mut self.l, perm);
        apply_blocks(&mut self.fiber_dir, perm, self.np);
        apply_blocks(&mut self.fiber_w, perm, self.np);
        apply_blocks(&mut self.wall_beta, perm, self.walls);
    }

    /// Bytes of particle storage (for the memory estimate): x, v, a; m, ρ, ρ0, P, λ_max, λ_min;
    /// τ; id; one wall's stick fraction; L; the fibers.
    pub fn bytes_per_particle(np: usize) -> usize {
        3 * 24 + 6 * 8 + 48 + 8 + 8 + 72 + np * 32
    }
}
