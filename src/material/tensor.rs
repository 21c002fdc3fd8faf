//! Symmetric second-order tensors stored as six components.
//!
//! The component order is `xx, yy, zz, yz, xz, xy` everywhere in fibersph (the CSV columns, the
//! HDF5 `N×6` datasets and the Mandel vectors below all use it).

use glam::{DMat3, DVec3};
use std::ops::{Add, AddAssign, Mul, Sub};

/// A symmetric 3×3 tensor. Units depend on use (1/s for a strain rate, Pa for a stress).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Sym3 {
    pub xx: f64,
    pub yy: f64,
    pub zz: f64,
    pub yz: f64,
    pub xz: f64,
    pub xy: f64,
}

impl Sym3 {
    pub const ZERO: Sym3 = Sym3 {
        xx: 0.0,
        yy: 0.0,
        zz: 0.0,
        yz: 0.0,
        xz: 0.0,
        xy: 0.0,
    };
    pub const IDENTITY: Sym3 = Sym3 {
        xx: 1.0,
        yy: 1.0,
        zz: 1.0,
        yz: 0.0,
        xz: 0.0,
        xy: 0.0,
    };

    pub fn new(xx: f64, yy: f64, zz: f64, yz: f64, xz: f64, xy: f64) -> Self {
        Sym3 {
            xx,
            yy,
            zz,
            yz,
            xz,
            xy,
        }
    }

    /// Components in the order `xx, yy, zz, yz, xz, xy`.
    pub fn to_array(self) -> [f64; 6] {
        [self.xx, self.yy, self.zz, self.yz, self.xz, self.xy]
    }

    pub fn from_array(a: [f64; 6]) -> Self {
        Sym3::new(a[0], a[1], a[2], a[3], a[4], a[5])
    }

    /// The symmetric part of a general matrix, sym(M) = (M + Mᵀ)/2.
    pub fn sym(m: &DMat3) -> Self {
        // glam is column-major: m.col(j)[i] = M_ij.
        let e = |i: usize, j: usize| m.col(j)[i];
        Sym3::new(
            e(0, 0),
            e(1, 1),
            e(2, 2),
            0.5 * (e(1, 2) + e(2, 1)),
            0.5 * (e(0, 2) + e(2, 0)),
            0.5 * (e(0, 1) + e(1, 0)),
        )
    }

    /// The dyad p ⊗ p.
    #[inline]
    pub fn dyad(p: DVec3) -> Self {
        Sym3::new(
            p.x * p.x,
            p.y * p.y,
            p.z * p.z,
            p.y * p.z,
            p.x * p.z,
            p.x * p.y,
        )
    }

    pub fn to_mat3(self) -> DMat3 {
        DMat3::from_cols(
            DVec3::new(self.xx, self.xy, self.xz),
            DVec3::new(self.xy, self.yy, self.yz),
            DVec3::new(self.xz, self.yz, self.zz),
        )
    }

    #[inline]
    pub fn trace(self) -> f64 {
        self.xx + self.yy + self.zz
    }

    /// Double contraction A:B = A_ij B_ij.
    #[inline]
    pub fn ddot(self, o: Sym3) -> f64 {
        self.xx * o.xx
            + self.yy * o.yy
            + self.zz * o.zz
            + 2.0 * (self.yz * o.yz + self.xz * o.xz + self.xy * o.xy)
    }

    /// The deviatoric part, A − (tr A / 3) I.
    #[inline]
    pub fn dev(self) -> Self {
        let m = self.trace() / 3.0;
        Sym3 {
            xx: self.xx - m,
            yy: self.yy - m,
            zz: self.zz - m,
            ..self
        }
    }

    /// The quadratic form p · A · p.
    #[inline]
    pub fn quad(self, p: DVec3) -> f64 {
        self.xx * p.x * p.x
            + self.yy * p.y * p.y
            + self.zz * p.z * p.z
            + 2.0 * (self.yz * p.y * p.z + self.xz * p.x * p.z + self.xy * p.x * p.y)
    }

    /// The symmetric product A·B + B·A of two symmetric tensors.
    #[inline]
    pub fn sym_product2(self, b: Sym3) -> Self {
        let a = self;
        // (A·B)_ij = Σ_k A_ik B_kj; C = A·B + B·A is symmetric, C_ij = (AB)_ij + (AB)_ji.
        let ab = |i: usize, j: usize| -> f64 { (0..3).map(|k| a.get(i, k) * b.get(k, j)).sum() };
        Sym3::new(
            2.0 * ab(0, 0),
            2.0 * ab(1, 1),
            2.0 * ab(2, 2),
            ab(1, 2) + ab(2, 1),
            ab(0, 2) + ab(2, 0),
            ab(0, 1) + ab(1, 0),
        )
    }

    /// Component (i, j), indices 0..3.
    #[inline]
    pub fn get(self, i: usize, j: usize) -> f64 {
        match (i, j) {
            (0, 0) => self.xx,
            (1, 1) => self.yy,
            (2, 2) => self.zz,
            (1, 2) | (2, 1) => self.yz,
            (0, 2) | (2, 0) => self.xz,
            (0, 1) | (1, 0) => self.xy,
            _ => panic!("Sym3 index ({i}, {j}) out of range"),
        }
    }

    /// The product A·x with a vector.
    #[inline(always)]
    pub fn mul_vec(self, x: DVec3) -> DVec3 {
        DVec3::new(
            self.xx * x.x + self.xy * x.y + self.xz * x.z,
            self.xy * x.x + self.yy * x.y + self.yz * x.z,
            self.xz * x.x + self.yz * x.y + self.zz * x.z,
        )
    }

    /// Frobenius norm √(A:A).
    pub fn norm(self) -> f64 {
        self.ddot(self).sqrt()
    }

    /// Eigenvalues and unit eigenvectors, in matching order (nalgebra's symmetric
    /// eigendecomposition).
    pub fn eigen(self) -> ([f64; 3], [DVec3; 3]) {
        let e = nalgebra::Matrix3::from_fn(|i, j| self.get(i, j)).symmetric_eigen();
        let vec = |k: usize| {
            let c = e.eigenvectors.column(k);
            DVec3::new(c[0], c[1], c[2])
        };
        (
            [e.eigenvalues[0], e.eigenvalues[1], e.eigenvalues[2]],
            [vec(0), vec(1), vec(2)],
        )
    }

    /// Eigenvalues sorted from the largest down, with their unit eigenvectors; each vector's
    /// largest-magnitude component is made positive (ties to the first), so the same tensor
    /// always gives the same signs. For an orientation tensor a2 the first pair is the
    /// principal fiber direction and its share.
    pub fn principal(self) -> ([f64; 3], [DVec3; 3]) {
        let (val, vec) = self.eigen();
        let mut order = [0usize, 1, 2];
        order.sort_by(|&a, &b| val[b].total_cmp(&val[a]));
        let fix = |v: DVec3| {
            let a = v.abs();
            let k = if a.x >= a.y && a.x >= a.z {
                0
            } else if a.y >= a.z {
                1
            } else {
                2
            };
            if v[k] < 0.0 {
                -v
            } else {
                v
            }
        };
        (order.map(|k| val[k]), order.map(|k| fix(vec[k])))
    }

    pub fn is_finite(self) -> bool {
        self.to_array().iter().all(|v| v.is_finite())
    }

    /// Mandel vector `[xx, yy, zz, √2 yz, √2 xz, √2 xy]`: the double contraction becomes the
    /// Euclidean dot product, so a fourth-order map is a symmetric 6×6 matrix.
    pub fn to_mandel(self) -> [f64; 6] {
        let r = std::f64::consts::SQRT_2;
        [
            self.xx,
            self.yy,
            self.zz,
            r * self.yz,
            r * self.xz,
            r * self.xy,
        ]
    }

    pub fn from_mandel(m: [f64; 6]) -> Self {
        let r = std::f64::consts::FRAC_1_SQRT_2;
        Sym3::new(m[0], m[1], m[2], r * m[3], r * m[4], r * m[5])
    }

    /// The orthonormal Mandel basis tensor number k (0..6).
    pub fn mandel_basis(k: usize) -> Self {
        let mut m = [0.0; 6];
        m[k] = 1.0;
        Sym3::from_mandel(m)
    }
}

impl Add for Sym3 {
    type Output = Sym3;
    #[inline]
    fn add(self, o: Sym3) -> Sym3 {
        Sym3::new(
            self.xx + o.xx,
            self.yy + o.yy,
            self.zz + o.zz,
            self.yz + o.yz,
            self.xz + o.xz,
            self.xy + o.xy,
        )
    }
}

impl AddAssign for Sym3 {
    #[inline]
    fn add_assign(&mut self, o: Sym3) {
        *self = *self + o;
    }
}

impl Sub for Sym3 {
    type Output = Sym3;
    #[inline]
    fn sub(self, o: Sym3) -> Sym3 {
        self + o * -1.0
    }
}

impl Mul<f64> for Sym3 {
    type Output = Sym3;
    #[inline]
    fn mul(self, s: f64) -> Sym3 {
        Sym3::new(
            self.xx * s,
            self.yy * s,
            self.zz * s,
            self.yz * s,
            self.xz * s,
            self.xy * s,
        )
    }
}
