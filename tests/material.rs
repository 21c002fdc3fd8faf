//! The constitutive model of DESIGN §2 against independent constructions: the pseudo-inverse of
//! the compliance, the isotropic limit, tracelessness, the single-fiber spectrum and the
//! first-increment rule of the regularised update.

use crate::common::*;
use fibersph::material::{
    Anisotropic, FiberPopulation, Fibers, Newtonian, StressUpdate, Sym3, Viscosity,
};
use glam::{DMat3, DVec3};
use nalgebra::Matrix6;

fn aniso(eta11: f64, eta22: f64, eta12: f64) -> Viscosity {
    Viscosity::Anisotropic(Anisotropic::new(eta11, eta22, eta12).unwrap())
}

/// The seed's Eq. 4: the transversely isotropic, incompressible compliance D = S:τ in the fiber
/// frame (fiber on axis 1), with engineering constants E1 = η11, E2 = E3 = η22, G12 = G13 = η12,
/// ν12 = ν13 = 1/2 and ν23 = 1 − η22/(2η11) (incompressibility: every row of the normal block sums
/// to zero), hence G23 = E2/(2(1 + ν23)) = B. Mandel form, order xx, yy, zz, yz, xz, xy.
fn local_compliance(eta11: f64, eta22: f64, eta12: f64) -> Matrix6<f64> {
    let nu23 = 1.0 - eta22 / (2.0 * eta11);
    let b = eta11 * eta22 / (4.0 * eta11 - eta22);
    let mut s = Matrix6::zeros();
    s[(0, 0)] = 1.0 / eta11;
    s[(0, 1)] = -0.5 / eta11;
    s[(0, 2)] = -0.5 / eta11;
    s[(1, 0)] = -0.5 / eta11;
    s[(2, 0)] = -0.5 / eta11;
    s[(1, 1)] = 1.0 / eta22;
    s[(2, 2)] = 1.0 / eta22;
    s[(1, 2)] = -nu23 / eta22;
    s[(2, 1)] = -nu23 / eta22;
    s[(3, 3)] = 1.0 / (2.0 * b);
    s[(4, 4)] = 1.0 / (2.0 * eta12);
    s[(5, 5)] = 1.0 / (2.0 * eta12);
    s
}

/// The compliance rotated to the frame where the fiber is R·e1: S_g(τ) = R S(Rᵀ τ R) Rᵀ, as a
/// Mandel matrix built column by column.
fn rotated_compliance(s: &Matrix6<f64>, r: &DMat3) -> Matrix6<f64> {
    let mut out = Matrix6::zeros();
    for k in 0..6 {
        let tau = Sym3::mandel_basis(k).to_mat3();
        let local = Sym3::sym(&(r.transpose() * tau * *r)).to_mandel();
        let d_local = s * nalgebra::Vector6::from_row_slice(&local);
        let d_local = Sym3::from_mandel([
            d_local[0], d_local[1], d_local[2], d_local[3], d_local[4], d_local[5],
        ]);
        let d = Sym3::sym(&(*r * d_local.to_mat3() * r.transpose())).to_mandel();
        for i in 0..6 {
            out[(i, k)] = d[i];
        }
    }
    out
}

/// Moore–Penrose pseudo-inverse of a symmetric matrix through its eigendecomposition
/// S = Q Λ Qᵀ: S⁺ = Q Λ⁺ Qᵀ, dropping eigenvalues below 1e-12 of the largest (S has exactly one
/// zero eigenvalue, the hydrostatic direction).
fn pseudo_inverse(s: &Matrix6<f64>) -> Matrix6<f64> {
    let e = nalgebra::SymmetricEigen::new(*s);
    let top = e.eigenvalues.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    let inv = e
        .eigenvalues
        .map(|x| if x.abs() > 1e-12 * top { 1.0 / x } else { 0.0 });
    e.eigenvectors * Matrix6::from_diagonal(&inv) * e.eigenvectors.transpose()
}

fn to_matrix(m: [[f64; 6]; 6]) -> Matrix6<f64> {
    Matrix6::from_fn(|i, j| m[i][j])
}

#[test]
fn stiffness_is_the_pseudo_inverse_of_the_compliance_in_random_frames() {
    let mut r = rng(1);
    let mut worst = 0.0f64;
    for _ in 0..200 {
        let (eta11, eta22, eta12) = viscosities(&mut r);
        let rot = rotation(&mut r);
        let s = rotated_compliance(&local_compliance(eta11, eta22, eta12), &rot);
        let pinv = pseudo_inverse(&s);
        let fiber = FiberPopulation::single(rot * DVec3::X);
        let c = to_matrix(aniso(eta11, eta22, eta12).mandel_stiffness(fiber.view()));
        let diff = (c - pinv).norm() / pinv.norm();
        let b = eta11 * eta22 / (4.0 * eta11 - eta22);
        let spectrum = [2.0 * eta11 / 3.0, 2.0 * b, 2.0 * eta12];
        let kappa = spectrum.iter().fold(0.0f64, |m, x| m.max(*x))
            / spectrum.iter().fold(f64::INFINITY, |m, x| m.min(*x));
        worst = worst.max(diff / kappa);
        // Inverting a matrix of condition number κ loses a factor κ of the f64 round-off
        // (~1e-16): the bar is the 1e-10 wherever κ ≤ 1e6 (η11/η12 up to 1e6 with η22 not
        // near 4η11) and 1e-14·κ beyond.
        let tol = if kappa <= 1e6 { 1e-10 } else { 1e-14 * kappa };
        assert!(
            diff < tol,
            "relative difference {diff:e} (kappa {kappa:e}) for eta = ({eta11}, {eta22}, {eta12})"
        );
        // The Penrose conditions C S C = C, S C S = S, (CS)ᵀ = CS hold independently of any
        // decomposition, to round-off amplified by κ.
        let pen = 1e-14 * kappa.max(10.0);
        assert!((c * s * c - c).norm() < pen * c.norm());
        assert!((s * c * s - s).norm() < pen * s.norm());
        assert!((c * s - (c * s).transpose()).norm() < pen);
    }
    eprintln!("worst relative difference per unit condition number {worst:e}");
}

#[test]
fn single_fiber_spectrum_and_lambda_max() {
    let mut r = rng(2);
    for _ in 0..100 {
        let (eta11, eta22, eta12) = viscosities(&mut r);
        let law = aniso(eta11, eta22, eta12);
        let Viscosity::Anisotropic(a) = law else {
            unreachable!()
        };
        let b = a.b();
        let fiber = FiberPopulation::single(unit(&mut r));
        let m = to_matrix(law.mandel_stiffness(fiber.view()));
        let mut eig: Vec<f64> = m.symmetric_eigenvalues().iter().copied().collect();
        eig.sort_by(f64::total_cmp);
        let mut expected = vec![
            0.0,
            2.0 * eta11 / 3.0,
            2.0 * b,
            2.0 * b,
            2.0 * eta12,
            2.0 * eta12,
        ];
        expected.sort_by(f64::total_cmp);
        let scale = expected[5];
        for (x, y) in eig.iter().zip(&expected) {
            // Eigenvalues of a symmetric matrix are accurate to ~1e-15 of its norm.
            assert!(
                (x - y).abs() < 1e-12 * scale,
                "eigenvalues {eig:?} expected {expected:?}"
            );
        }
        assert!((law.lambda_max(fiber.view()) - scale).abs() < 1e-12 * scale);
        assert!((law.lambda_max_bound() - scale).abs() < 1e-12 * scale);
        // A population's stiffness is a convex combination: λ_max never exceeds the bound.
        let pop = population(&mut r, 7);
        assert!(law.lambda_max(pop.view()) <= law.lambda_max_bound() * (1.0 + 1e-12));
        // λ_min is the smallest deviatoric eigenvalue (expected[1]: expected[0] is the trace
        // mode), attained by one fiber; a population is never softer (λ_min is concave), to the
        // round-off of the 6×6 solve (~1e-15 λ_max, up to 1e-9 λ_min at these ratios).
        let (lmin, _) = law.stiffness_range(fiber.view());
        assert!(
            (lmin - expected[1]).abs() < 1e-12 * scale,
            "{lmin} vs {expected:?}"
        );
        assert!((law.lambda_min_bound() - expected[1]).abs() < 1e-12 * scale);
        assert!(law.stiffness_range(pop.view()).0 >= law.lambda_min_bound() * (1.0 - 1e-9));
    }
}

#[test]
fn isotropic_limit_gives_newtonian_stress_for_every_orientation_state() {
    let mut r = rng(3);
    for _ in 0..200 {
        let mu = 10f64.powf(rand::Rng::random_range(&mut r, -1.0..5.0));
        let law = aniso(3.0 * mu, 3.0 * mu, mu);
        let newton = Viscosity::Newtonian(Newtonian::new(mu).unwrap());
        let n = 1 + rand::Rng::random_range(&mut r, 0..12usize);
        let pop = population(&mut r, n);
        let d = strain_rate(&mut r);
        let tau = law.stress(pop.view(), d);
        let expected = d.dev() * (2.0 * mu);
        let empty = Fibers {
            directions: &[],
            weights: &[],
        };
        assert!(
            rel(tau, expected, mu * d.norm()) < 1e-13,
            "{tau:?} vs {expected:?}"
        );
        assert!(rel(newton.stress(empty, d), expected, mu * d.norm()) < 1e-15);
    }
}

#[test]
fn stress_is_traceless_for_compressible_strain_rates() {
    let mut r = rng(4);
    for _ in 0..500 {
        let (eta11, eta22, eta12) = viscosities(&mut r);
        let Viscosity::Anisotropic(a) = aniso(eta11, eta22, eta12) else {
            unreachable!()
        };
        let c_max = a.coefficients().iter().fold(0.0f64, |m, c| m.max(c.abs()));
        let n = 1 + rand::Rng::random_range(&mut r, 0..10usize);
        let pop = population(&mut r, n);
        let mut d = strain_rate(&mut r);
        d.xx += 2.0; // a clearly compressible rate
        let tau = a.stress(pop.view(), d);
        // c1 + 3c2 + 4c3 = 0 and c2 + 3c4 + 2c5 = 0 cancel exactly; what remains is round-off
        // of sums of terms as large as c_max·|D|.
        assert!(
            tau.trace().abs() < 1e-13 * c_max * d.norm(),
            "tr tau = {:e}",
            tau.trace()
        );
    }
}

#[test]
fn a4_contraction_matches_the_explicit_fourth_order_sum() {
    let mut r = rng(5);
    let pop = population(&mut r, 9);
    let d = strain_rate(&mut r);
    let v = pop.view();
    let s = v.a4_ddot(d);
    for i in 0..3 {
        for j in 0..3 {
            let mut e = 0.0;
            for k in 0..3 {
                for l in 0..3 {
                    e += v.a4(i, j, k, l) * d.get(k, l);
                }
            }
            assert!((s.get(i, j) - e).abs() < 1e-14);
        }
    }
    assert!((v.a2().trace() - 1.0).abs() < 1e-15);
}

#[test]
fn regularised_first_increment_uses_half_start_half_end_stiffness() {
    let mut r = rng(6);
    let law = aniso(1000.0, 30.0, 10.0);
    let start = population(&mut r, 3);
    let mut end = start.clone();
    end.apply_affine(&DMat3::from_cols_array(&[
        1.0, 0.3, 0.0, 0.2, 1.0, 0.1, 0.0, 0.0, 1.0,
    ]));
    let d = strain_rate(&mut r);
    let tau0 = Sym3::new(5.0, -3.0, -2.0, 1.0, 0.5, 4.0);
    let up = StressUpdate::Regularized { xi: 0.4 };
    let s0 = law.stress(start.view(), d);
    let s1 = law.stress(end.view(), d);
    // First increment: ξτ = 0, ξη = 1/2, whatever τ⁰ says.
    let first = up.stress(&law, true, tau0, start.view(), end.view(), d);
    assert!(rel(first, (s0 + s1) * 0.5, s0.norm()) < 1e-14);
    // Later increments: τ¹ = [ξ η⁰ + (1−ξ) η¹]:D/(1−ξ) − ξ/(1−ξ) τ⁰.
    let later = up.stress(&law, false, tau0, start.view(), end.view(), d);
    let expected = (s0 * 0.4 + s1 * 0.6) * (1.0 / 0.6) - tau0 * (0.4 / 0.6);
    assert!(rel(later, expected, s0.norm()) < 1e-14);
    // Explicit: η⁰ : D only.
    let ex = StressUpdate::Explicit.stress(&law, true, tau0, start.view(), end.view(), d);
    assert!(rel(ex, s0, s0.norm()) < 1e-15);
}

#[test]
fn invalid_viscosities_are_rejected_with_the_rule() {
    let e = Anisotropic::new(1000.0, 4000.0, 10.0)
        .unwrap_err()
        .to_string();
    assert_eq!(
        e,
        "`material.eta22` = 4000 is out of range: allowed 0 < eta22 < 4*eta11 = 4000 Pa s (otherwise the compliance is not positive definite)"
    );
    assert!(Anisotropic::new(-1.0, 1.0, 1.0).is_err());
    assert!(Anisotropic::new(1.0, 1.0, 0.0).is_err());
    assert!(Newtonian::new(f64::NAN).is_err());
}

#[test]
fn the_symmetric_eigendecomposition_rebuilds_the_tensor_from_orthonormal_vectors() {
    let mut r = rng(11);
    for _ in 0..100 {
        let a = strain_rate(&mut r);
        let (values, vectors) = a.eigen();
        let mut rebuilt = Sym3::ZERO;
        for (l, e) in values.iter().zip(vectors) {
            // A e = λ e, |e| = 1, and Σ λ e ⊗ e = A, to round-off of entries of order 1.
            assert!((a.mul_vec(e) - e * *l).length() < 1e-12);
            assert!((e.length() - 1.0).abs() < 1e-12);
            rebuilt += Sym3::dyad(e) * *l;
        }
        assert!((rebuilt - a).norm() < 1e-12, "{a:?} from {values:?}");
        assert!((vectors[0].dot(vectors[1])).abs() < 1e-12);
    }
}

// Sym3 identities (moved from the library's unit tests: one test binary).
#[test]
fn sym3_product_matches_matrix_product() {
    let a = Sym3::new(1.0, 2.0, 3.0, 0.4, -0.5, 0.6);
    let b = Sym3::new(-1.0, 0.5, 2.0, 0.1, 0.7, -0.3);
    let m = a.to_mat3() * b.to_mat3() + b.to_mat3() * a.to_mat3();
    let c = a.sym_product2(b);
    let d = Sym3::sym(&m);
    for (x, y) in c.to_array().iter().zip(d.to_array()) {
        assert!((x - y).abs() < 1e-14);
    }
}

#[test]
fn sym3_mandel_round_trip_and_ddot() {
    let a = Sym3::new(1.0, 2.0, 3.0, 0.4, -0.5, 0.6);
    let b = Sym3::new(-1.0, 0.5, 2.0, 0.1, 0.7, -0.3);
    let ma = a.to_mandel();
    let mb = b.to_mandel();
    let dot: f64 = ma.iter().zip(mb).map(|(x, y)| x * y).sum();
    assert!((dot - a.ddot(b)).abs() < 1e-14);
    let back = Sym3::from_mandel(ma);
    assert!((back - a).norm() < 1e-15);
}
