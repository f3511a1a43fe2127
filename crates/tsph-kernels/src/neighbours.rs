//! Fixed-radius neighbour search over fixed (reference) positions.
//!
//! Written by hand rather than taken from a k-d tree crate: the Lagrangian
//! kernel queries each reference configuration exactly once, with one radius,
//! and a uniform cell list does that in O(N) with results in a deterministic
//! order (sorted by source index), which the operators need so that every run
//! and every thread count gives bit-identical weights.

use crate::Real;
use nalgebra::SVector;

/// A uniform cell list over a fixed set of points.
#[derive(Clone, Debug)]
pub struct CellList<T, const D: usize> {
    origin: SVector<T, D>,
    cell: T,
    dims: [usize; D],
    /// `starts[c]..starts[c + 1]` indexes `indices` for cell `c`.
    starts: Vec<usize>,
    indices: Vec<u32>,
    points: Vec<SVector<T, D>>,
}

impl<T: Real, const D: usize> CellList<T, D> {
    /// Bins `points` into cubic cells of side `cell_size` (m), normally the
    /// search radius.
    ///
    /// # Panics
    /// If `cell_size` is not positive or a coordinate is not finite (the
    /// callers validate their input), or if there are more than `u32::MAX`
    /// points.
    pub fn new(points: &[SVector<T, D>], cell_size: T) -> Self {
        assert!(cell_size > T::zero(), "cell size must be positive");
        assert!(points.len() < u32::MAX as usize, "too many points");
        let mut lo = SVector::<T, D>::repeat(T::zero());
        let mut hi = SVector::<T, D>::repeat(T::zero());
        if let Some(p0) = points.first() {
            lo = *p0;
            hi = *p0;
        }
        for p in points {
            for d in 0..D {
                assert!(p[d].is_finite(), "non-finite coordinate");
                lo[d] = lo[d].min(p[d]);
                hi[d] = hi[d].max(p[d]);
            }
        }
        // At most about two cells per point: a radius tiny against the
        // extent (or a few points far apart) would otherwise ask for more
        // cells than memory holds. Larger cells find the same neighbours
        // (the query reaches as many cells as the radius needs, and sorts).
        let max_cells = 2.0 * points.len() as f64 + 64.0;
        let cells_along = |cell: T, d: usize| ((hi[d] - lo[d]) / cell).floor().to_f64() + 1.0;
        let mut cell_size = cell_size;
        while (0..D).map(|d| cells_along(cell_size, d)).product::<f64>() > max_cells {
            cell_size = cell_size + cell_size;
        }
        let mut dims = [1usize; D];
        for d in 0..D {
            dims[d] = (cells_along(cell_size, d) as usize).max(1);
        }
        let ncell: usize = dims.iter().product();
        let mut counts = vec![0usize; ncell + 1];
        let cell_of: Vec<usize> = points
            .iter()
            .map(|p| Self::flat(&dims, &Self::coords(&lo, cell_size, &dims, p)))
            .collect();
        for &c in &cell_of {
            counts[c + 1] += 1;
        }
        for c in 0..ncell {
            counts[c + 1] += counts[c];
        }
        let mut fill = counts.clone();
        let mut indices = vec![0u32; points.len()];
        for (i, &c) in cell_of.iter().enumerate() {
            indices[fill[c]] = i as u32;
            fill[c] += 1;
        }
        Self {
            origin: lo,
            cell: cell_size,
            dims,
            starts: counts,
            indices,
            points: points.to_vec(),
        }
    }

    fn coords(lo: &SVector<T, D>, cell: T, dims: &[usize; D], p: &SVector<T, D>) -> [usize; D] {
        let mut c = [0usize; D];
        for d in 0..D {
            let x = ((p[d] - lo[d]) / cell).floor().to_f64();
            c[d] = if x < 0.0 {
                0
            } else {
                (x as usize).min(dims[d] - 1)
            };
        }
        c
    }

    fn flat(dims: &[usize; D], c: &[usize; D]) -> usize {
        let mut k = 0;
        for d in (0..D).rev() {
            k = k * dims[d] + c[d];
        }
        k
    }

    /// Appends to `out` the indices of all points within `radius` (inclusive)
    /// of `x`, in increasing index order. `radius` may exceed the cell size.
    pub fn within(&self, x: &SVector<T, D>, radius: T, out: &mut Vec<u32>) {
        let start = out.len();
        let r2 = radius * radius;
        let reach = (radius / self.cell).ceil().to_f64() as i64;
        let mut lo = [0usize; D];
        let mut hi = [0usize; D];
        for d in 0..D {
            let c = ((x[d] - self.origin[d]) / self.cell).floor().to_f64() as i64;
            let a = (c - reach).max(0);
            let b = (c + reach).min(self.dims[d] as i64 - 1);
            if a > b {
                return;
            }
            lo[d] = a as usize;
            hi[d] = b as usize;
        }
        let mut c = lo;
        loop {
            let k = Self::flat(&self.dims, &c);
            for &j in &self.indices[self.starts[k]..self.starts[k + 1]] {
                if (self.points[j as usize] - x).norm_squared() <= r2 {
                    out.push(j);
                }
            }
            // odometer over the cell box
            let mut d = 0;
            loop {
                if d == D {
                    out[start..].sort_unstable();
                    return;
                }
                if c[d] < hi[d] {
                    c[d] += 1;
                    break;
                }
                c[d] = lo[d];
                d += 1;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_brute_force_in_2d() {
        let mut pts = Vec::new();
        let mut s = 12345u64;
        for _ in 0..500 {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let a = (s >> 11) as f64 / (1u64 << 53) as f64;
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let b = (s >> 11) as f64 / (1u64 << 53) as f64;
            pts.push(SVector::<f64, 2>::new(a * 3.0, b));
        }
        let cl = CellList::new(&pts, 0.1);
        for (i, x) in pts.iter().enumerate().step_by(7) {
            for radius in [0.05, 0.1, 0.23] {
                let mut got = Vec::new();
                cl.within(x, radius, &mut got);
                let want: Vec<u32> = (0..pts.len() as u32)
                    .filter(|&j| (pts[j as usize] - x).norm() <= radius)
                    .collect();
                assert_eq!(got, want, "point {i}, radius {radius}");
            }
        }
    }

    #[test]
    fn a_radius_tiny_against_the_extent_needs_no_more_cells_than_points() {
        let pts = vec![
            SVector::<f64, 2>::new(0.0, 0.0),
            SVector::<f64, 2>::new(1e300, -1e300),
            SVector::<f64, 2>::new(1.0, 0.0),
        ];
        let cl = CellList::new(&pts, 5e-324);
        assert!(cl.starts.len() <= 2 * pts.len() + 65);
        let mut got = Vec::new();
        cl.within(&pts[0], 1.0, &mut got);
        assert_eq!(got, vec![0, 2]);
    }

    #[test]
    fn query_outside_the_cloud() {
        let pts = vec![SVector::<f64, 1>::new(0.0), SVector::<f64, 1>::new(1.0)];
        let cl = CellList::new(&pts, 0.5);
        let mut got = Vec::new();
        cl.within(&SVector::<f64, 1>::new(-10.0), 1.0, &mut got);
        assert!(got.is_empty());
        cl.within(&SVector::<f64, 1>::new(1.4), 0.5, &mut got);
        assert_eq!(got, vec![1]);
    }
}
