//! Particle sets: real particles, virtual particles and boundary faces.

use tsph_kernels::Real;
use tsph_kernels::nalgebra::SVector;

/// Positions (m) and volumes `Ω = m/ρ` (mᴰ, per unit thickness in 2D and
/// per unit section in 1D) of one particle set, in the reference
/// configuration.
#[derive(Clone, Debug, PartialEq)]
pub struct ParticleSet<T, const D: usize> {
    /// Reference positions (m).
    pub positions: Vec<SVector<T, D>>,
    /// Volumes (mᴰ).
    pub volumes: Vec<T>,
}

impl<T: Real, const D: usize> ParticleSet<T, D> {
    /// Number of particles.
    pub fn len(&self) -> usize {
        self.positions.len()
    }
    /// True when the set has no particle.
    pub fn is_empty(&self) -> bool {
        self.positions.is_empty()
    }
    /// Sum of the volumes (mᴰ).
    pub fn total_volume(&self) -> T {
        self.volumes.iter().fold(T::zero(), |a, b| a + *b)
    }
}

/// A flat piece of the boundary, used for the external power `∮ t·v dA`:
/// the real particles on it with their share of its area and its outward
/// unit normal.
#[derive(Clone, Debug, PartialEq)]
pub struct Face<T, const D: usize> {
    /// A name such as `x_min` (the side of a generated box).
    pub name: String,
    /// Outward unit normal.
    pub normal: SVector<T, D>,
    /// Real particle indices on the face.
    pub particles: Vec<usize>,
    /// Each particle's share of the face measure (m^(D−1); 1 in 1D).
    pub measures: Vec<T>,
}

/// The two particle sets of Taylor-SPH and the boundary description.
#[derive(Clone, Debug, PartialEq)]
pub struct Particles<T, const D: usize> {
    /// Real particles: carry the state.
    pub real: ParticleSet<T, D>,
    /// Virtual particles: carry the half-step values only.
    pub virt: ParticleSet<T, D>,
    /// Boundary faces (may be empty for point sets without a geometry).
    pub faces: Vec<Face<T, D>>,
    /// The smallest real-particle spacing `Δx` (m), for the smoothing length
    /// and the time step.
    pub spacing: T,
    /// Lattice spacing per axis (m), `spacing` on every axis for unstructured
    /// sets.
    pub spacings: SVector<T, D>,
}

/// Errors in a lattice or point-set description.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
pub enum GeometryError {
    /// Fewer than two real particles along an axis.
    #[error("axis {axis}: {count} real particles; at least 2 per axis are needed")]
    TooFewParticles {
        /// The axis.
        axis: usize,
        /// The count given.
        count: usize,
    },
    /// The box has no extent along an axis.
    #[error("axis {axis}: the box must have max > min (got {min} .. {max})")]
    EmptyExtent {
        /// The axis.
        axis: usize,
        /// Lower bound (m).
        min: f64,
        /// Upper bound (m).
        max: f64,
    },
    /// A point set without real or without virtual particles.
    #[error("the point set has no {set} particle; Taylor-SPH needs both sets")]
    EmptySet {
        /// `real` or `virtual`.
        set: &'static str,
    },
    /// A particle with a non-finite position or a volume that is not > 0.
    #[error("{set} particle {index}: {what}")]
    BadParticle {
        /// `real` or `virtual`.
        set: &'static str,
        /// Its index in the set (0-based).
        index: usize,
        /// What is wrong.
        what: String,
    },
    /// A face whose name is not a side of the dimension.
    #[error("face `{name}` is not one of {allowed}")]
    FaceName {
        /// The name given.
        name: String,
        /// The names allowed.
        allowed: String,
    },
    /// A face whose particles do not lie on one plane normal to its axis.
    #[error(
        "face `{name}`: real particle {index} is {offset} m off the plane of the face's first particle (the face's particles must share their coordinate along its normal)"
    )]
    FaceNotPlanar {
        /// The face.
        name: String,
        /// The offending real particle.
        index: usize,
        /// Its distance from the plane (m).
        offset: f64,
    },
    /// A face measure that is not ≥ 0 and finite.
    #[error(
        "face `{name}`: the measure of real particle {index} is {value}; it must be >= 0 and finite"
    )]
    FaceMeasure {
        /// The face.
        name: String,
        /// The real particle.
        index: usize,
        /// The value given.
        value: f64,
    },
    /// Real particles so far apart that no particle has a neighbour.
    #[error("no two real particles are close enough to define a spacing")]
    NoSpacing,
}

/// Names of the sides of a generated box, `[axis][0 = min, 1 = max]`.
pub const SIDE_NAMES: [[&str; 2]; 3] = [["x_min", "x_max"], ["y_min", "y_max"], ["z_min", "z_max"]];

impl<T: Real, const D: usize> Particles<T, D> {
    /// A structured layout on the box `[min, max]`: real particles on the
    /// lattice nodes, `counts[d]` of them along axis `d` (ends included), and
    /// virtual particles at the cell centres, `counts[d] − 1` along each axis
    /// (the paper's 50/49 in 1D and 21×41 / 20×40 for the half square).
    ///
    /// Volumes: a virtual particle has the cell volume `Π Δ_d`; a real
    /// particle `Π w_d` with `w_d = Δ_d`, halved on a side (so both sets
    /// fill exactly the box). Faces carry the trapezoid weights of the
    /// particles on them.
    pub fn lattice(
        min: SVector<T, D>,
        max: SVector<T, D>,
        counts: [usize; D],
    ) -> Result<Self, GeometryError> {
        let mut dx = SVector::<T, D>::zeros();
        for d in 0..D {
            if counts[d] < 2 {
                return Err(GeometryError::TooFewParticles {
                    axis: d,
                    count: counts[d],
                });
            }
            if !(max[d] > min[d]) {
                return Err(GeometryError::EmptyExtent {
                    axis: d,
                    min: min[d].to_f64(),
                    max: max[d].to_f64(),
                });
            }
            dx[d] = (max[d] - min[d]) / T::of_usize(counts[d] - 1);
        }
        let half = T::of(0.5);
        let node = |d: usize, i: usize| {
            if i == 0 || i + 1 == counts[d] {
                dx[d] * half
            } else {
                dx[d]
            }
        };
        let coord = |d: usize, i: usize| {
            if i + 1 == counts[d] {
                max[d]
            } else {
                min[d] + dx[d] * T::of_usize(i)
            }
        };
        let n_real: usize = counts.iter().product();
        let mut real = ParticleSet {
            positions: Vec::with_capacity(n_real),
            volumes: Vec::with_capacity(n_real),
        };
        let mut idx = [0usize; D];
        for _ in 0..n_real {
            let mut p = SVector::<T, D>::zeros();
            let mut v = T::one();
            for d in 0..D {
                p[d] = coord(d, idx[d]);
                v *= node(d, idx[d]);
            }
            real.positions.push(p);
            real.volumes.push(v);
            odometer(&mut idx, &counts);
        }
        let vcounts: [usize; D] = std::array::from_fn(|d| counts[d] - 1);
        let n_virt: usize = vcounts.iter().product();
        let cell = (0..D).fold(T::one(), |a, d| a * dx[d]);
        let mut virt = ParticleSet {
            positions: Vec::with_capacity(n_virt),
            volumes: vec![cell; n_virt],
        };
        let mut idx = [0usize; D];
        for _ in 0..n_virt {
            let mut p = SVector::<T, D>::zeros();
            for d in 0..D {
                p[d] = min[d] + dx[d] * (T::of_usize(idx[d]) + half);
            }
            virt.positions.push(p);
            odometer(&mut idx, &vcounts);
        }
        let flat = |c: &[usize; D]| {
            let mut k = 0;
            for d in (0..D).rev() {
                k = k * counts[d] + c[d];
            }
            k
        };
        let mut faces = Vec::new();
        for axis in 0..D {
            for side in 0..2 {
                let mut normal = SVector::<T, D>::zeros();
                normal[axis] = if side == 0 { -T::one() } else { T::one() };
                let mut particles = Vec::new();
                let mut measures = Vec::new();
                let mut c = [0usize; D];
                for _ in 0..n_real {
                    let on = if side == 0 {
                        c[axis] == 0
                    } else {
                        c[axis] + 1 == counts[axis]
                    };
                    if on {
                        particles.push(flat(&c));
                        let mut m = T::one();
                        for d in 0..D {
                            if d != axis {
                                m *= node(d, c[d]);
                            }
                        }
                        measures.push(m);
                    }
                    odometer(&mut c, &counts);
                }
                faces.push(Face {
                    name: SIDE_NAMES[axis][side].to_string(),
                    normal,
                    particles,
                    measures,
                });
            }
        }
        let spacing = (0..D).fold(dx[0], |a, d| a.min(dx[d]));
        Ok(Self {
            real,
            virt,
            faces,
            spacing,
            spacings: dx,
        })
    }

    /// An unstructured layout: real and virtual particle sets given by the
    /// caller (e.g. read from a file) and the boundary faces as `(side name,
    /// real particle indices, their face measures)`. Side names are those of
    /// [`SIDE_NAMES`] (they give the outward normal, and select the side in
    /// boundary groups and for mirrors); a face's particles must share their
    /// coordinate along its normal. `spacing` is the smallest distance
    /// between two real particles (for the smoothing length and the time
    /// step); the kernel is round (`spacings` = `spacing` on every axis).
    pub fn from_points(
        real: ParticleSet<T, D>,
        virt: ParticleSet<T, D>,
        faces: Vec<(String, Vec<usize>, Vec<T>)>,
    ) -> Result<Self, GeometryError> {
        for (set, s) in [("real", &real), ("virtual", &virt)] {
            if s.is_empty() {
                return Err(GeometryError::EmptySet { set });
            }
            for (index, (x, v)) in s.positions.iter().zip(&s.volumes).enumerate() {
                if !x.iter().all(|c| c.is_finite()) {
                    return Err(GeometryError::BadParticle {
                        set,
                        index,
                        what: "position is not finite".into(),
                    });
                }
                if !(*v > T::zero() && v.is_finite()) {
                    return Err(GeometryError::BadParticle {
                        set,
                        index,
                        what: format!("volume {} must be > 0 and finite", v.to_f64()),
                    });
                }
            }
        }
        let spacing = nearest_spacing(&real.positions).ok_or(GeometryError::NoSpacing)?;
        let allowed: Vec<&str> = SIDE_NAMES[..D].iter().flatten().copied().collect();
        let mut out_faces = Vec::new();
        for (name, particles, measures) in faces {
            let Some(k) = allowed.iter().position(|n| *n == name) else {
                return Err(GeometryError::FaceName {
                    name,
                    allowed: allowed.join(", "),
                });
            };
            if let Some(&bad) = particles.iter().find(|&&i| i >= real.len()) {
                return Err(GeometryError::BadParticle {
                    set: "real",
                    index: bad,
                    what: format!(
                        "is on face `{name}` but there are {} real particles",
                        real.len()
                    ),
                });
            }
            if particles.is_empty() || particles.len() != measures.len() {
                continue;
            }
            let (axis, side) = (k / 2, k % 2);
            let mut normal = SVector::<T, D>::zeros();
            normal[axis] = if side == 1 { T::one() } else { -T::one() };
            let at = real.positions[particles[0]][axis];
            for (&i, &m) in particles.iter().zip(&measures) {
                let off = (real.positions[i][axis] - at).abs();
                if off > spacing * T::of(1e-6) {
                    return Err(GeometryError::FaceNotPlanar {
                        name,
                        index: i,
                        offset: off.to_f64(),
                    });
                }
                if !(m >= T::zero() && m.is_finite()) {
                    return Err(GeometryError::FaceMeasure {
                        name,
                        index: i,
                        value: m.to_f64(),
                    });
                }
            }
            out_faces.push(Face {
                name,
                normal,
                particles,
                measures,
            });
        }
        Ok(Self {
            real,
            virt,
            faces: out_faces,
            spacing,
            spacings: SVector::repeat(spacing),
        })
    }

    /// The face called `name`, if any.
    pub fn face(&self, name: &str) -> Option<&Face<T, D>> {
        self.faces.iter().find(|f| f.name == name)
    }
}

fn odometer<const D: usize>(idx: &mut [usize; D], counts: &[usize; D]) {
    for d in 0..D {
        idx[d] += 1;
        if idx[d] < counts[d] {
            return;
        }
        idx[d] = 0;
    }
}

/// The smallest distance between two of `points` (m), by a cell list with
/// cells of the mean spacing; `None` if no point has a neighbour within two
/// mean spacings.
fn nearest_spacing<T: Real, const D: usize>(points: &[SVector<T, D>]) -> Option<T> {
    if points.len() < 2 {
        return None;
    }
    let (mut lo, mut hi) = (points[0], points[0]);
    for p in points {
        lo = lo.inf(p);
        hi = hi.sup(p);
    }
    let ext = hi - lo;
    let measure = ext
        .iter()
        .filter(|e| **e > T::zero())
        .fold(T::one(), |a, e| a * *e);
    let dims = ext.iter().filter(|e| **e > T::zero()).count().max(1);
    let mean = (measure / T::of(points.len() as f64)).powf(T::one() / T::of(dims as f64));
    let radius = mean * T::of(2.0);
    let grid = tsph_kernels::CellList::new(points, radius);
    let mut best: Option<T> = None;
    let mut nb = Vec::new();
    for (i, x) in points.iter().enumerate() {
        grid.within(x, radius, &mut nb);
        for &j in &nb {
            if j as usize != i {
                let d = (points[j as usize] - x).norm();
                if d > T::zero() && best.is_none_or(|b| d < b) {
                    best = Some(d);
                }
            }
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_counts_and_volumes() {
        let p =
            Particles::<f64, 1>::lattice(SVector::from([0.0]), SVector::from([1.0]), [50]).unwrap();
        assert_eq!((p.real.len(), p.virt.len()), (50, 49));
        assert!((p.real.total_volume() - 1.0).abs() < 1e-14);
        assert!((p.virt.total_volume() - 1.0).abs() < 1e-14);
        assert_eq!(p.real.positions[49][0], 1.0);
        let q = Particles::<f64, 2>::lattice(
            SVector::from([0.0, 0.0]),
            SVector::from([0.5, 1.0]),
            [21, 41],
        )
        .unwrap();
        assert_eq!((q.real.len(), q.virt.len()), (861, 800));
        assert!((q.real.total_volume() - 0.5).abs() < 1e-14);
        let f = q.face("y_min").unwrap();
        assert_eq!(f.particles.len(), 21);
        let m: f64 = f.measures.iter().sum();
        assert!((m - 0.5).abs() < 1e-14);
        let b = Particles::<f64, 2>::lattice(
            SVector::from([0.0, -0.01]),
            SVector::from([1.0, 0.01]),
            [21, 3],
        )
        .unwrap();
        assert_eq!((b.real.len(), b.virt.len()), (63, 40));
        assert!((b.spacing - 0.01).abs() < 1e-15);
        assert!(
            Particles::<f64, 1>::lattice(SVector::from([0.0]), SVector::from([1.0]), [1]).is_err()
        );
    }
}
