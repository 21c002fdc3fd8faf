//! The simulation box and periodic wrapping (minimum image).

use glam::DVec3;

/// An axis-aligned box, periodic along any axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Domain {
    /// Lower corner, m.
    pub min: DVec3,
    /// Upper corner, m.
    pub max: DVec3,
    /// Periodic along x, y, z.
    pub periodic: [bool; 3],
}

impl Domain {
    pub fn size(&self) -> DVec3 {
        self.max - self.min
    }

    /// The separation x_i − x_j under the minimum-image convention.
    #[inline(always)]
    pub fn separation(&self, xi: DVec3, xj: DVec3) -> DVec3 {
        let mut d = xi - xj;
        let l = self.max - self.min;
        for a in 0..3 {
            if self.periodic[a] {
                let half = 0.5 * l[a];
                if d[a] > half {
                    d[a] -= l[a];
                } else if d[a] < -half {
                    d[a] += l[a];
                }
            }
        }
        d
    }

    /// Wraps a position back into the box along periodic axes.
    #[inline]
    pub fn wrap(&self, mut x: DVec3) -> DVec3 {
        let l = self.max - self.min;
        for a in 0..3 {
            if self.periodic[a] {
                if x[a] < self.min[a] {
                    x[a] += l[a];
                } else if x[a] >= self.max[a] {
                    x[a] -= l[a];
                }
            }
        }
        x
    }
}
