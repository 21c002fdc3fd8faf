//! Smoothing kernels in 3-D, support radius 2h. Kernels are stateless zero-sized types: the
//! smoothing length is passed in, and the hot loops are monomorphised per kernel.

use std::f64::consts::PI;

/// Runs `$body` with the type `$k` set to the kernel named by `$name` (a [`KernelName`]): the
/// one place where a kernel name becomes a monomorphised kernel type.
macro_rules! with_kernel {
    ($name:expr, $k:ident => $body:expr) => {
        match $name {
            $crate::sph::kernel::KernelName::WendlandC2 => {
                type $k = $crate::sph::kernel::WendlandC2;
                $body
            }
            $crate::sph::kernel::KernelName::CubicSpline => {
                type $k = $crate::sph::kernel::CubicSpline;
                $body
            }
        }
    };
}
pub(crate) use with_kernel;

/// A radial smoothing kernel W(r, h) with compact support 2h.
pub trait Kernel: Copy + Send + Sync + 'static {
    /// The scene name of the kernel.
    const NAME: &'static str;
    /// W(r, h), 1/m³.
    fn w(r: f64, h: f64) -> f64;
    /// (dW/dr)/r, 1/m⁵: the kernel gradient is ∇W(x) = x · f(|x|, h). Finite at r = 0.
    fn f(r: f64, h: f64) -> f64;
    /// Support radius, m.
    #[inline]
    fn support(h: f64) -> f64 {
        2.0 * h
    }
}

/// Wendland C2 (Wendland 1995; Dehnen & Aly 2012, Table 1): W = (21/16πh³)(1 − q/2)⁴(2q + 1),
/// q = r/h < 2. Positive Fourier transform: no pairing instability at any neighbour count.
#[derive(Debug, Clone, Copy, Default)]
pub struct WendlandC2;

impl Kernel for WendlandC2 {
    const NAME: &'static str = "wendland-c2";
    #[inline]
    fn w(r: f64, h: f64) -> f64 {
        let q = r / h;
        if q >= 2.0 {
            return 0.0;
        }
        let t = 1.0 - 0.5 * q;
        let t2 = t * t;
        21.0 / (16.0 * PI * h * h * h) * t2 * t2 * (2.0 * q + 1.0)
    }
    #[inline]
    fn f(r: f64, h: f64) -> f64 {
        let q = r / h;
        if q >= 2.0 {
            return 0.0;
        }
        let t = 1.0 - 0.5 * q;
        // dW/dr = (21/16πh⁴)(−5q)(1 − q/2)³, divided by r = qh.
        -105.0 / (16.0 * PI * h.powi(5)) * t * t * t
    }
}

/// Cubic B-spline M4 (Monaghan & Lattanzio 1985), the seed/Abaqus kernel:
/// W = (1/πh³)[1 − 1.5q² + 0.75q³] for q < 1, (1/πh³)·0.25(2 − q)³ for 1 ≤ q < 2.
#[derive(Debug, Clone, Copy, Default)]
pub struct CubicSpline;

impl Kernel for CubicSpline {
    const NAME: &'static str = "cubic-spline";
    #[inline]
    fn w(r: f64, h: f64) -> f64 {
        let q = r / h;
        let s = 1.0 / (PI * h * h * h);
        if q < 1.0 {
            s * (1.0 - 1.5 * q * q + 0.75 * q * q * q)
        } else if q < 2.0 {
            let t = 2.0 - q;
            s * 0.25 * t * t * t
        } else {
            0.0
        }
    }
    #[inline]
    fn f(r: f64, h: f64) -> f64 {
        let q = r / h;
        let s = 1.0 / (PI * h.powi(5));
        if q < 1.0 {
            s * (-3.0 + 2.25 * q)
        } else if q < 2.0 {
            let t = 2.0 - q;
            -s * 0.75 * t * t / q
        } else {
            0.0
        }
    }
}

pub use crate::config::KernelName;

impl KernelName {
    pub fn as_str(&self) -> &'static str {
        with_kernel!(self, K => K::NAME)
    }

    /// The support radius of the named kernel for smoothing length h, m.
    pub fn support(&self, h: f64) -> f64 {
        with_kernel!(self, K => K::support(h))
    }
}

/// Σ_j dx³ W(|x_j|, h) over a cubic lattice of spacing `dx` (the point itself included): the
/// kernel sum of volumes of a particle in the initial lattice, dimensionless.
pub fn lattice_sum<K: Kernel>(h: f64, dx: f64) -> f64 {
    let n = (K::support(h) / dx).ceil() as i64;
    let mut sum = 0.0;
    for a in -n..=n {
        for b in -n..=n {
            for c in -n..=n {
                let r = ((a * a + b * b + c * c) as f64).sqrt() * dx;
                sum += K::w(r, h);
            }
        }
    }
    sum * dx * dx * dx
}
