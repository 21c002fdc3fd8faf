//! Viscous constitutive laws: the transversely isotropic fiber-suspension law of the seed paper
//! and the isotropic Newtonian fluid.

use super::fibers::Fibers;
use super::tensor::Sym3;
use crate::error::{Error, Result};

/// The largest viscosity a scene may set, Pa·s (far above any polymer melt; keeps every
/// derived coefficient finite).
pub const MAX_VISCOSITY: f64 = 1e15;

/// Transversely isotropic, incompressible viscous law of the seed paper ("Anisotropic Viscous
/// Flow Simulation in Abaqus", Eq. 5), averaged over a fiber population:
///
/// τ = c1 a4:D + c2 [a tr D + (a:D) I] + 2c3 (a·D + D·a) + c4 (tr D) I + 2c5 D,
///
/// c1 = 4(A − η12), c2 = 4(A − η11/3), c3 = η12 − B, c4 = 4(5η11/18 − A), c5 = B,
/// A = η11²/(4η11 − η22), B = η11η22/(4η11 − η22).
///
/// For one fiber this stiffness is exactly the Moore–Penrose pseudo-inverse of the seed's Eq. 4
/// compliance on the deviatoric space (a test checks it). τ is traceless for every D: the law
/// has no bulk viscosity. The average is over stiffnesses (iso-strain-rate).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Anisotropic {
    /// Axial extensional viscosity η11, Pa·s.
    pub eta11: f64,
    /// Transverse extensional viscosity η22, Pa·s.
    pub eta22: f64,
    /// Axial shear viscosity η12, Pa·s.
    pub eta12: f64,
    c: [f64; 5],
    a: f64,
    b: f64,
}

impl Anisotropic {
    /// Validates η11, η12 > 0 and 0 < η22 < 4η11 (the compliance is positive definite only
    /// there) and precomputes the coefficients.
    pub fn new(eta11: f64, eta22: f64, eta12: f64) -> Result<Self> {
        for (name, v) in [("eta11", eta11), ("eta22", eta22), ("eta12", eta12)] {
            if !(v > 0.0 && v <= MAX_VISCOSITY) {
                return Err(Error::range(
                    format!("material.{name}"),
                    v,
                    format!("0 < {name} <= {MAX_VISCOSITY:e} Pa s"),
                ));
            }
        }
        if eta22 >= 4.0 * eta11 {
            return Err(Error::range(
                "material.eta22",
                eta22,
                format!("0 < eta22 < 4*eta11 = {} Pa s (otherwise the compliance is not positive definite)", fmt_num(4.0 * eta11)),
            ));
        }
        let den = 4.0 * eta11 - eta22;
        let a = eta11 * eta11 / den;
        let b = eta11 * eta22 / den;
        let c = [
            4.0 * (a - eta12),
            4.0 * (a - eta11 / 3.0),
            eta12 - b,
            4.0 * (5.0 * eta11 / 18.0 - a),
            b,
        ];
        Ok(Anisotropic {
            eta11,
            eta22,
            eta12,
            c,
            a,
            b,
        })
    }

    /// A = η11²/(4η11 − η22), Pa·s (peak effective viscosity in simple shear, DESIGN §3).
    pub fn a(&self) -> f64 {
        self.a
    }

    /// B = η11η22/(4η11 − η22) = η23, the transverse shear viscosity, Pa·s.
    pub fn b(&self) -> f64 {
        self.b
    }

    /// The coefficients c1…c5 of seed Eq. 5, Pa·s.
    pub fn coefficients(&self) -> [f64; 5] {
        self.c
    }

    /// Deviatoric stress τ (Pa) for the strain rate `d` (1/s) and the fiber population.
    #[inline]
    pub fn stress(&self, fibers: Fibers<'_>, d: Sym3) -> Sym3 {
        let [c1, c2, c3, c4, c5] = self.c;
        let (a, a4d) = fibers.a2_and_a4_ddot(d);
        let trd = d.trace();
        let ad = a.ddot(d);
        a4d * c1
            + (a * trd + Sym3::IDENTITY * ad) * c2
            + a.sym_product2(d) * (2.0 * c3)
            + Sym3::IDENTITY * (c4 * trd)
            + d * (2.0 * c5)
    }

    /// Upper bound of the largest Mandel stiffness eigenvalue over every orientation state:
    /// 2·max(η11/3, B, η12), Pa·s. It is attained for aligned fibers; the stiffness of a
    /// population is a convex combination of single-fiber stiffnesses, whose spectrum is
    /// {0, 2η11/3, 2B, 2B, 2η12, 2η12} (DESIGN §2).
    pub fn lambda_max_bound(&self) -> f64 {
        2.0 * (self.eta11 / 3.0).max(self.b).max(self.eta12)
    }

    /// Lower bound of the smallest deviatoric Mandel stiffness eigenvalue over every
    /// orientation state: 2·min(η11/3, B, η12), Pa·s. A population's stiffness is a convex
    /// combination of single-fiber ones and λ_min is concave, so no state is softer.
    pub fn lambda_min_bound(&self) -> f64 {
        2.0 * (self.eta11 / 3.0).min(self.b).min(self.eta12)
    }
}

/// Isotropic Newtonian fluid, τ = 2μ dev D (Pa), viscosity μ in Pa·s.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Newtonian {
    /// Shear viscosity μ, Pa·s.
    pub viscosity: f64,
}

impl Newtonian {
    pub fn new(viscosity: f64) -> Result<Self> {
        if !(viscosity > 0.0 && viscosity <= MAX_VISCOSITY) {
            return Err(Error::range(
                "material.viscosity",
                viscosity,
                format!("0 < viscosity <= {MAX_VISCOSITY:e} Pa s"),
            ));
        }
        Ok(Newtonian { viscosity })
    }

    #[inline]
    pub fn stress(&self, d: Sym3) -> Sym3 {
        d.dev() * (2.0 * self.viscosity)
    }
}

/// The viscous law of a material; dispatched by a `match`, never through a trait object.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Viscosity {
    Newtonian(Newtonian),
    Anisotropic(Anisotropic),
}

impl Viscosity {
    /// Deviatoric stress τ (Pa) for strain rate `d` (1/s). The fibers are ignored by the
    /// Newtonian law.
    #[inline]
    pub fn stress(&self, fibers: Fibers<'_>, d: Sym3) -> Sym3 {
        match self {
            Viscosity::Newtonian(n) => n.stress(d),
            Viscosity::Anisotropic(a) => a.stress(fibers, d),
        }
    }

    /// True if the law depends on fiber orientation.
    pub fn uses_fibers(&self) -> bool {
        matches!(self, Viscosity::Anisotropic(_))
    }

    /// The 6×6 Mandel stiffness matrix of τ(D) for this orientation state (row-major).
    pub fn mandel_stiffness(&self, fibers: Fibers<'_>) -> [[f64; 6]; 6] {
        let mut m = [[0.0; 6]; 6];
        for k in 0..6 {
            let col = self.stress(fibers, Sym3::mandel_basis(k)).to_mandel();
            for (i, row) in m.iter_mut().enumerate() {
                row[k] = col[i];
            }
        }
        m
    }

    /// Largest eigenvalue of the Mandel stiffness for this orientation state, Pa·s. The
    /// viscous time step uses μ_eq = λ_max/2 (DESIGN §6).
    pub fn lambda_max(&self, fibers: Fibers<'_>) -> f64 {
        self.stiffness_range(fibers).1
    }

    /// The smallest and the largest eigenvalue of the Mandel stiffness on the deviatoric strain
    /// rates (the trace mode I, which τ ignores, excluded), (λ_min, λ_max), Pa·s. Every
    /// deviatoric mode's stiffness (its Rayleigh quotient D:C:D / D:D) lies between the two; for
    /// one fiber λ_min = 2·min(η11/3, B, η12) (DESIGN §2), and a population's λ_min is at least
    /// the smallest single-fiber one (λ_min is concave). Newtonian: both 2μ.
    pub fn stiffness_range(&self, fibers: Fibers<'_>) -> (f64, f64) {
        match self {
            Viscosity::Newtonian(n) => (2.0 * n.viscosity, 2.0 * n.viscosity),
            Viscosity::Anisotropic(_) => {
                let m = self.mandel_stiffness(fibers);
                let mat = nalgebra::Matrix6::from_fn(|i, j| 0.5 * (m[i][j] + m[j][i]));
                let mut eig: [f64; 6] = mat.symmetric_eigenvalues().into();
                eig.sort_by(f64::total_cmp);
                // C·I = 0 exactly (c1 + 3c2 + 4c3 = c2 + 3c4 + 2c5 = 0), and C is positive
                // definite on the deviatoric space, so the smallest eigenvalue (round-off of
                // λ_max) is the trace mode and the next is λ_min.
                (eig[1], eig[5])
            }
        }
    }

    /// Upper bound of λ_max over every orientation state, Pa·s.
    pub fn lambda_max_bound(&self) -> f64 {
        match self {
            Viscosity::Newtonian(n) => 2.0 * n.viscosity,
            Viscosity::Anisotropic(a) => a.lambda_max_bound(),
        }
    }

    /// Lower bound of λ_min over every orientation state, Pa·s.
    pub fn lambda_min_bound(&self) -> f64 {
        match self {
            Viscosity::Newtonian(n) => 2.0 * n.viscosity,
            Viscosity::Anisotropic(a) => a.lambda_min_bound(),
        }
    }
}

/// Formats a number for messages: shortest round-trip form.
pub(crate) fn fmt_num(v: f64) -> String {
    format!("{v}")
}
