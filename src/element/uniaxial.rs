//! Uniaxial stress along an axis n: the stretch rate n·D·n is prescribed and the incompressible
//! rest of D is solved so that τ is proportional to dev(n⊗n), i.e. σ = τ − P I = σ_nn n⊗n with
//! P = t·τ·t for any t ⊥ n (P is the Lagrange multiplier of incompressibility).
//!
//! The traceless D is written in an orthonormal deviatoric basis E1…E5 with
//! E1 = √(3/2)(n⊗n − I/3); D:E1 is fixed by the rate and the four conditions τ:Ek = 0, k = 2…5,
//! are linear in the other four components for a fixed orientation state. The regularised update
//! needs the end-of-increment orientation, which depends on D: a fixed-point iteration settles it.

use super::{advance, exp3};
use crate::material::{FiberPopulation, FiberUpdate, Material, StressUpdate, Sym3};
use glam::{DMat3, DVec3};

pub(super) struct Solution {
    pub d: Sym3,
    pub f_inc: DMat3,
    pub pressure: f64,
}

fn sym_dyad(a: DVec3, b: DVec3) -> Sym3 {
    Sym3::new(
        a.x * b.x,
        a.y * b.y,
        a.z * b.z,
        0.5 * (a.y * b.z + a.z * b.y),
        0.5 * (a.x * b.z + a.z * b.x),
        0.5 * (a.x * b.y + a.y * b.x),
    )
}

/// The deviatoric basis adapted to the axis.
fn basis(n: DVec3) -> [Sym3; 5] {
    let t1 = n.any_orthonormal_vector();
    let t2 = n.cross(t1);
    let r2 = std::f64::consts::SQRT_2;
    [
        (Sym3::dyad(n) - Sym3::IDENTITY * (1.0 / 3.0)) * (1.5f64).sqrt(),
        (Sym3::dyad(t1) - Sym3::dyad(t2)) * (1.0 / r2),
        sym_dyad(n, t1) * r2,
        sym_dyad(n, t2) * r2,
        sym_dyad(t1, t2) * r2,
    ]
}

#[allow(clippy::too_many_arguments)]
pub(super) fn solve(
    material: &Material,
    update: StressUpdate,
    first: bool,
    tau0: Sym3,
    start: &FiberPopulation,
    end: &mut FiberPopulation,
    fiber_update: FiberUpdate,
    axis: DVec3,
    rate: f64,
    dt: f64,
) -> Result<Solution, String> {
    let e = basis(axis);
    let d1 = rate * (1.5f64).sqrt();
    // Initial guess for the end state: the start state.
    advance(start, end, &DMat3::IDENTITY, FiberUpdate::Frozen);
    let mut d = e[0] * d1;
    let max_iter = if update.needs_end_state() && fiber_update == FiberUpdate::Affine {
        100
    } else {
        1
    };
    for _ in 0..max_iter {
        let g = |x: Sym3| {
            update.stress(
                &material.viscosity,
                first,
                tau0,
                start.view(),
                end.view(),
                x,
            )
        };
        let b = g(Sym3::ZERO);
        let cols: Vec<Sym3> = e.iter().map(|&ek| g(ek) - b).collect();
        let m = nalgebra::Matrix4::from_fn(|j, k| cols[k + 1].ddot(e[j + 1]));
        let rhs = nalgebra::Vector4::from_fn(|j, _| -(b + cols[0] * d1).ddot(e[j + 1]));
        let x = m.lu().solve(&rhs).ok_or_else(|| {
            "the uniaxial-stress system is singular for this orientation state".to_string()
        })?;
        let mut next = e[0] * d1;
        for k in 0..4 {
            next += e[k + 1] * x[k];
        }
        let change = (next - d).norm();
        d = next;
        let f_inc = exp3(&(d.to_mat3() * dt));
        advance(start, end, &f_inc, fiber_update);
        if change <= 1e-14 * d.norm() {
            break;
        }
    }
    let f_inc = exp3(&(d.to_mat3() * dt));
    advance(start, end, &f_inc, fiber_update);
    let tau = update.stress(
        &material.viscosity,
        first,
        tau0,
        start.view(),
        end.view(),
        d,
    );
    let t1 = axis.any_orthonormal_vector();
    Ok(Solution {
        d,
        f_inc,
        pressure: tau.quad(t1),
    })
}
