//! Exactness of the corrected operators on uniform and jittered point sets,
//! at every target, ends and corners included (property tests), for both
//! kernel shapes.

use proptest::prelude::*;
use tsph_kernels::nalgebra::SVector;
use tsph_kernels::{Correction, KernelShape, Operator, OperatorSettings};

/// A lattice of `n` points on [0, 1] (ends included) with each interior
/// point moved by up to `jitter · Δx`, and trapezoid volumes.
fn lattice_1d(n: usize, jitter: &[f64]) -> (Vec<SVector<f64, 1>>, Vec<f64>) {
    let dx = 1.0 / (n - 1) as f64;
    let mut x: Vec<f64> = (0..n).map(|i| i as f64 * dx).collect();
    for i in 1..n - 1 {
        x[i] += jitter[i % jitter.len()] * dx;
    }
    let vol = (0..n)
        .map(|i| {
            let l = if i > 0 { x[i] - x[i - 1] } else { 0.0 };
            let r = if i + 1 < n { x[i + 1] - x[i] } else { 0.0 };
            0.5 * (l + r)
        })
        .collect();
    (x.into_iter().map(SVector::<f64, 1>::new).collect(), vol)
}

/// Midpoints of consecutive points, each volume the gap.
fn midpoints(x: &[SVector<f64, 1>]) -> (Vec<SVector<f64, 1>>, Vec<f64>) {
    let m = x.windows(2).map(|w| (w[0] + w[1]) * 0.5).collect();
    let v = x.windows(2).map(|w| w[1][0] - w[0][0]).collect();
    (m, v)
}

fn check_exact<const D: usize>(
    src: &[SVector<f64, D>],
    vol: &[f64],
    tgt: &[SVector<f64, D>],
    h: f64,
    a: f64,
    b: SVector<f64, D>,
) -> Result<(), TestCaseError> {
    for shape in [KernelShape::Radial, KernelShape::TensorProduct] {
        check_exact_stretched(src, vol, tgt, h, [1.0; 3], shape, a, b)?;
    }
    Ok(())
}

fn check_exact_stretched<const D: usize>(
    src: &[SVector<f64, D>],
    vol: &[f64],
    tgt: &[SVector<f64, D>],
    h: f64,
    stretch: [f64; 3],
    kernel: KernelShape,
    a: f64,
    b: SVector<f64, D>,
) -> Result<(), TestCaseError> {
    let op = Operator::build(
        src,
        vol,
        tgt,
        &OperatorSettings {
            smoothing_length: h,
            support_factor: 2.0,
            correction: Correction::Complete,
            stretch,
            kernel,
            snap: None,
        },
    )
    .map_err(|e| TestCaseError::fail(e.to_string()))?;
    let f: Vec<f64> = src.iter().map(|x| a + b.dot(x)).collect();
    let mut fi = vec![0.0; tgt.len()];
    let mut gi = vec![SVector::<f64, D>::zeros(); tgt.len()];
    let ones = vec![1.0; src.len()];
    let mut pu = vec![0.0; tgt.len()];
    op.interpolate(&ones, 0.0, &mut pu);
    op.interpolate(&f, 0.0, &mut fi);
    op.gradient(&f, &mut gi);
    let scale = a.abs() + b.norm();
    for (i, x) in tgt.iter().enumerate() {
        prop_assert!(
            (pu[i] - 1.0).abs() <= 1e-12,
            "partition of unity at target {i}: {}",
            pu[i]
        );
        // interpolation reproduces constants only: test it on a = const
        let mut gc = vec![SVector::<f64, D>::zeros(); tgt.len()];
        op.gradient(&ones, &mut gc);
        prop_assert!(
            gc[i].norm() * h <= 1e-12,
            "gradient of a constant at target {i}: {}",
            gc[i]
        );
        // the gradient is the sum Σ_J g_IJ f_J, whose terms are 1/Δx
        // larger than the result: its round-off is bounded by ε Σ_J |g_IJ
        // f_J| times the amplification of the weights' own round-off by the
        // correction, measured at up to 90 (an end target of a jittered
        // lattice at h/Δx 0.9, two sources left in its support: error
        // 1.5e-11 against |b| 0.81, in the shrinking of the case in
        // operators.proptest-regressions); the bound takes 1e3, the
        // inversion's own pivot tolerance, and never less than 1e-12 of the
        // field's scale. An operator that misses the linear term is off by
        // O(|b|), 1e8 times more
        let row = op.row(i);
        let terms: f64 = (0..row.len())
            .map(|k| row.gradients[k].norm() * f[row.source(k)].abs())
            .sum();
        let tol = (1e-12 * scale).max(1e3 * f64::EPSILON * terms);
        prop_assert!(
            (gi[i] - b).norm() <= tol,
            "gradient of a linear field at target {i} {x:?} ({kernel:?}): {} vs {b} (bound {tol:e})",
            gi[i]
        );
        let _ = fi[i];
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn corrected_1d_operators_are_exact_both_ways(
        n in 5usize..80,
        h_ratio in 0.9f64..2.0,
        jitter in proptest::collection::vec(-0.3f64..0.3, 1..20),
        a in -10.0f64..10.0,
        b in -10.0f64..10.0,
    ) {
        let (real, rvol) = lattice_1d(n, &jitter);
        let (virt, vvol) = midpoints(&real);
        let dx = 1.0 / (n - 1) as f64;
        let h = h_ratio * dx;
        let b = SVector::<f64, 1>::new(b);
        check_exact(&real, &rvol, &virt, h, a, b)?;
        check_exact(&virt, &vvol, &real, h, a, b)?;
    }

    #[test]
    fn corrected_2d_operators_are_exact_on_jittered_lattices(
        nx in 3usize..12,
        ny in 3usize..12,
        h_ratio in 1.0f64..1.8,
        seed in 0u64..1000,
        b0 in -5.0f64..5.0,
        b1 in -5.0f64..5.0,
    ) {
        let dx = 0.1;
        let mut s = seed.wrapping_add(1);
        let mut rnd = || { s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407); ((s >> 11) as f64 / (1u64 << 53) as f64) - 0.5 };
        let mut real = Vec::new();
        for j in 0..ny { for i in 0..nx {
            let mut p = SVector::<f64, 2>::new(i as f64 * dx, j as f64 * dx);
            if i > 0 && i + 1 < nx { p[0] += 0.4 * dx * rnd(); }
            if j > 0 && j + 1 < ny { p[1] += 0.4 * dx * rnd(); }
            real.push(p);
        }}
        let rvol = vec![dx * dx; real.len()];
        let mut virt = Vec::new();
        for j in 0..ny - 1 { for i in 0..nx - 1 {
            virt.push(SVector::<f64, 2>::new((i as f64 + 0.5) * dx, (j as f64 + 0.5) * dx));
        }}
        let vvol = vec![dx * dx; virt.len()];
        let h = h_ratio * dx;
        let b = SVector::<f64, 2>::new(b0, b1);
        check_exact(&real, &rvol, &virt, h, 1.0, b)?;
        check_exact(&virt, &vvol, &real, h, 1.0, b)?;
    }

    /// A beam-like lattice, spacing 5× larger along x than across, with the
    /// kernel stretched like the lattice: exact for linear fields at every
    /// target (corners included), both ways.
    #[test]
    fn stretched_2d_operators_are_exact_on_anisotropic_lattices(
        nx in 3usize..25,
        ny in 3usize..7,
        aspect in 1.0f64..8.0,
        h_ratio in 1.0f64..1.6,
        seed in 0u64..1000,
        b0 in -5.0f64..5.0,
        b1 in -5.0f64..5.0,
    ) {
        let (dx, dy) = (0.01 * aspect, 0.01);
        let mut s = seed.wrapping_add(7);
        let mut rnd = || { s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407); ((s >> 11) as f64 / (1u64 << 53) as f64) - 0.5 };
        let mut real = Vec::new();
        for j in 0..ny { for i in 0..nx {
            let mut p = SVector::<f64, 2>::new(i as f64 * dx, j as f64 * dy);
            if i > 0 && i + 1 < nx { p[0] += 0.3 * dx * rnd(); }
            if j > 0 && j + 1 < ny { p[1] += 0.3 * dy * rnd(); }
            real.push(p);
        }}
        let rvol = vec![dx * dy; real.len()];
        let mut virt = Vec::new();
        for j in 0..ny - 1 { for i in 0..nx - 1 {
            virt.push(SVector::<f64, 2>::new((i as f64 + 0.5) * dx, (j as f64 + 0.5) * dy));
        }}
        let vvol = vec![dx * dy; virt.len()];
        let stretch = [aspect, 1.0, 1.0];
        let b = SVector::<f64, 2>::new(b0, b1);
        for k in [KernelShape::Radial, KernelShape::TensorProduct] {
            check_exact_stretched(&real, &rvol, &virt, h_ratio * dy, stretch, k, 1.0, b)?;
            check_exact_stretched(&virt, &vvol, &real, h_ratio * dy, stretch, k, 1.0, b)?;
        }
    }
}

#[test]
fn corrected_3d_operators_are_exact_at_corners() {
    let n = 4;
    let dx = 0.5;
    let mut real = Vec::new();
    let mut virt = Vec::new();
    for k in 0..n {
        for j in 0..n {
            for i in 0..n {
                real.push(SVector::<f64, 3>::new(i as f64, j as f64, k as f64) * dx);
                if i + 1 < n && j + 1 < n && k + 1 < n {
                    virt.push(
                        SVector::<f64, 3>::new(i as f64 + 0.5, j as f64 + 0.5, k as f64 + 0.5) * dx,
                    );
                }
            }
        }
    }
    let rv = vec![dx.powi(3); real.len()];
    let vv = vec![dx.powi(3); virt.len()];
    let b = SVector::<f64, 3>::new(1.0, -2.0, 0.5);
    check_exact(&real, &rv, &virt, 1.2 * dx, 3.0, b).unwrap();
    check_exact(&virt, &vv, &real, 1.2 * dx, 3.0, b).unwrap();
}

/// The literal eq. (19)–(20) is exact in the interior but not at the ends,
/// where the kernel gradients do not sum to zero; the complete correction is
/// exact everywhere. This is why `Correction::Complete` is the default.
#[test]
fn incomplete_correction_fails_at_the_bar_ends() {
    let (real, rvol) = lattice_1d(50, &[0.0]);
    let (virt, _) = midpoints(&real);
    let settings = |c| OperatorSettings {
        smoothing_length: 1.2 / 49.0,
        support_factor: 2.0,
        correction: c,
        stretch: [1.0; 3],
        kernel: KernelShape::Radial,
        snap: None,
    };
    let f: Vec<f64> = real.iter().map(|x| 2.0 + 3.0 * x[0]).collect();
    let mut g = vec![SVector::<f64, 1>::zeros(); virt.len()];
    let partial = Operator::build(
        &real,
        &rvol,
        &virt,
        &settings(Correction::GradientMatrixOnly),
    )
    .unwrap();
    partial.gradient(&f, &mut g);
    assert!((g[24][0] - 3.0).abs() < 1e-10, "interior is exact");
    assert!((g[0][0] - 3.0).abs() > 0.1, "end is not: {}", g[0][0]);
    let complete = Operator::build(&real, &rvol, &virt, &settings(Correction::Complete)).unwrap();
    complete.gradient(&f, &mut g);
    assert!((g[0][0] - 3.0).abs() < 1e-12);
    let (e0, e1, e2) = complete.consistency_defects(&real, &virt, 2.4 / 49.0);
    assert!(e0 < 1e-13 && e1 < 1e-12 && e2 < 1e-12, "{e0} {e1} {e2}");
}

/// Plain SPH (`Correction::None`, eq. 15 and the raw kernel gradient):
/// on a uniform lattice the interior reproduces a linear gradient only to
/// the kernel sum's consistency error, and at the ends, where half the
/// support is missing, the interpolation of a constant falls to 0.72 and
/// the gradient of a linear field is 41 instead of 3 (measured at
/// h/Δx = 1.2). The documented use of
/// this option is that comparison (classical SPH), not production runs.
#[test]
fn uncorrected_operators_lose_consistency_at_the_ends() {
    let (real, rvol) = lattice_1d(50, &[0.0]);
    let (virt, _) = midpoints(&real);
    let s = OperatorSettings {
        smoothing_length: 1.2 / 49.0,
        support_factor: 2.0,
        correction: Correction::None,
        stretch: [1.0; 3],
        kernel: KernelShape::Radial,
        snap: None,
    };
    let plain = Operator::build(&real, &rvol, &virt, &s).unwrap();
    let ones = vec![1.0; real.len()];
    let mut u = vec![0.0; virt.len()];
    plain.interpolate(&ones, 0.0, &mut u);
    eprintln!("plain SPH: Ĩ1 = {} (interior), {} (end)", u[24], u[0]);
    assert!((u[24] - 1.0).abs() < 1e-2, "interior: {}", u[24]);
    assert!(u[0] < 0.8, "end: the support is cut, {}", u[0]);
    let f: Vec<f64> = real.iter().map(|x| 2.0 + 3.0 * x[0]).collect();
    let mut g = vec![SVector::<f64, 1>::zeros(); virt.len()];
    plain.gradient(&f, &mut g);
    eprintln!(
        "plain SPH: ∇̃(2 + 3x) = {} (interior), {} (end)",
        g[24][0], g[0][0]
    );
    // measured −1.6 % in the interior at h/Δx = 1.2: not exact, unlike the
    // corrected operators (1e-10 above), but small
    let interior = (g[24][0] - 3.0).abs() / 3.0;
    assert!(interior > 1e-3 && interior < 5e-2, "interior: {}", g[24][0]);
    assert!((g[0][0] - 3.0).abs() > 1.0, "end: {}", g[0][0]);
}

#[test]
fn isolated_target_is_an_error_not_a_panic() {
    let src = vec![SVector::<f64, 1>::new(0.0), SVector::<f64, 1>::new(0.1)];
    let tgt = vec![SVector::<f64, 1>::new(5.0)];
    let err = Operator::build(
        &src,
        &[0.1, 0.1],
        &tgt,
        &OperatorSettings {
            smoothing_length: 0.1,
            support_factor: 2.0,
            correction: Correction::Complete,
            stretch: [1.0; 3],
            kernel: KernelShape::Radial,
            snap: None,
        },
    )
    .unwrap_err();
    assert!(err.to_string().contains("no source particle"), "{err}");
}

/// Rows stored once per distinct pattern are the rows that were computed:
/// on a 2D lattice with a stretch (the cantilever's kind of set) every row
/// of the shared operator equals, bit for bit, the one-target operator
/// built for that target alone. The lattice keeps fewer patterns than
/// rows (measured 391 for 800 rows: at 40 × 20 most rows lie near a face,
/// whose rows differ; bound 60 %), a jittered set one per row (800; bound
/// above 90 %).
#[test]
fn shared_row_patterns_are_the_computed_rows_bit_for_bit() {
    let (nx, ny) = (41usize, 21usize);
    let (dx, dy) = (1.0 / (nx - 1) as f64, 0.5 / (ny - 1) as f64);
    let lattice = |jitter: f64| -> Vec<SVector<f64, 2>> {
        let mut out = Vec::new();
        for j in 0..ny {
            for i in 0..nx {
                // a deterministic wobble, zero on the faces
                let inner = i > 0 && j > 0 && i + 1 < nx && j + 1 < ny;
                let w = if inner {
                    jitter * ((7 * i + 13 * j) % 11) as f64 / 11.0
                } else {
                    0.0
                };
                out.push(SVector::from([(i as f64 + w) * dx, (j as f64 - w) * dy]));
            }
        }
        out
    };
    let centres: Vec<SVector<f64, 2>> = (0..ny - 1)
        .flat_map(|j| {
            (0..nx - 1).map(move |i| SVector::from([(i as f64 + 0.5) * dx, (j as f64 + 0.5) * dy]))
        })
        .collect();
    let settings = OperatorSettings {
        stretch: [1.0, dy / dx, 1.0],
        ..OperatorSettings::isotropic(1.2 * dx)
    };
    for (jitter, most_patterns) in [(0.0, 0.6), (0.2, 1.0)] {
        let src = lattice(jitter);
        let vol = vec![dx * dy; src.len()];
        let op = Operator::build(&src, &vol, &centres, &settings).expect("builds");
        let bits = |x: f64| x.to_bits();
        for (i, t) in centres.iter().enumerate() {
            let alone = Operator::build(&src, &vol, &[*t], &settings).expect("builds");
            let (a, b) = (op.row(i), alone.row(0));
            assert_eq!(a.len(), b.len());
            for k in 0..a.len() {
                assert_eq!(a.source(k), b.source(k));
                assert_eq!(bits(a.weights[k]), bits(b.weights[k]), "row {i}");
                for d in 0..2 {
                    assert_eq!(bits(a.gradients[k][d]), bits(b.gradients[k][d]), "row {i}");
                }
            }
        }
        let share = op.n_patterns() as f64 / op.n_targets() as f64;
        eprintln!(
            "jitter {jitter}: {} patterns for {} rows",
            op.n_patterns(),
            op.n_targets()
        );
        assert!(share <= most_patterns, "jitter {jitter}: {share}");
        if jitter > 0.0 {
            assert!(share > 0.9, "{share}");
        }
    }
}

/// With the separations snapped to the lattice ([`OperatorSettings::snap`]
/// at half the spacing, where the cell centres lie off the particles) the
/// interior rows of a stretched 2D lattice come out bitwise equal: far
/// fewer patterns than without, and the targets of a lattice row's
/// interior form runs ([`Operator::run_row`]) of consecutive targets that
/// the steps sum together. The snapped operator is still consistent
/// (weights summing to one, gradients exact for a linear field, to
/// round-off) and within round-off of the unsnapped one. Measured on
/// 40 × 20 centres: 294 patterns unsnapped (no target in a run of 4), 9
/// snapped (80 % in runs: the rest lie within the support of a face);
/// the bounds are 20 patterns and 70 %. Mutation: a pitch of the full
/// spacing snaps nothing (the real–virtual offsets are half-integers) and
/// fails both.
#[test]
fn snapped_lattice_rows_share_one_pattern_in_runs() {
    let (nx, ny) = (41usize, 21usize);
    let (dx, dy) = (1.0 / (nx - 1) as f64, 0.5 / (ny - 1) as f64);
    let src: Vec<SVector<f64, 2>> = (0..ny)
        .flat_map(|j| {
            (0..nx).map(move |i| SVector::from([0.1 + i as f64 * dx, 0.3 + j as f64 * dy]))
        })
        .collect();
    let tgt: Vec<SVector<f64, 2>> = (0..ny - 1)
        .flat_map(|j| {
            (0..nx - 1).map(move |i| {
                SVector::from([0.1 + (i as f64 + 0.5) * dx, 0.3 + (j as f64 + 0.5) * dy])
            })
        })
        .collect();
    let vol = vec![dx * dy; src.len()];
    let settings = |snap: Option<[f64; 3]>| OperatorSettings {
        stretch: [1.0, dy / dx, 1.0],
        snap,
        ..OperatorSettings::isotropic(1.2 * dx)
    };
    let in_runs = |op: &Operator<f64, 2>| {
        let n = op.n_targets();
        let runs = (0..n / 4)
            .filter(|c| op.run_row(c * 4, 4).is_some())
            .count();
        (runs * 4) as f64 / n as f64
    };
    let plain = Operator::build(&src, &vol, &tgt, &settings(None)).expect("builds");
    let snap = Operator::build(&src, &vol, &tgt, &settings(Some([dx / 2.0, dy / 2.0, 1.0])))
        .expect("builds");
    eprintln!(
        "patterns {} unsnapped, {} snapped; in runs {:.2} / {:.2}",
        plain.n_patterns(),
        snap.n_patterns(),
        in_runs(&plain),
        in_runs(&snap)
    );
    assert!(snap.n_patterns() <= 20, "{}", snap.n_patterns());
    assert!(in_runs(&snap) >= 0.7, "{}", in_runs(&snap));
    // consistent, and within round-off of the unsnapped operator
    let f = |x: &SVector<f64, 2>| 2.0 + 3.0 * x[0] - 5.0 * x[1];
    for i in 0..tgt.len() {
        let (a, b) = (snap.row(i), plain.row(i));
        assert_eq!(a.len(), b.len());
        let mut gi = SVector::<f64, 2>::zeros();
        for k in 0..a.len() {
            assert_eq!(a.source(k), b.source(k));
            assert!((a.weights[k] - b.weights[k]).abs() < 1e-13, "row {i}");
            assert!(
                (a.gradients[k] - b.gradients[k]).norm() < 1e-10 / dx,
                "row {i}"
            );
            gi += a.gradients[k] * f(&src[a.source(k)]);
        }
        // Shepard-normalised: exact for constants; corrected gradients:
        // exact for linear fields
        let one: f64 = a.weights.iter().sum();
        assert!((one - 1.0).abs() < 1e-14, "row {i}: {one}");
        assert!(
            (gi - SVector::from([3.0, -5.0])).norm() < 1e-9,
            "row {i}: {gi}"
        );
    }
}

/// The rows a rank builds ([`Operator::build_rows`]) are the whole
/// operator's rows bit for bit, the others are empty and hold no pairs,
/// and [`Operator::readers`] of a few sources marks exactly the rows that
/// read one of them (compared with the whole operator's rows), on a
/// stretched jittered lattice for both kernel shapes. Mutation: readers
/// that ignore the stretch mark other rows and fail the comparison.
#[test]
fn rows_built_alone_are_the_whole_operators_rows() {
    let (nx, ny) = (31usize, 17usize);
    let (dx, dy) = (1.0 / (nx - 1) as f64, 0.4 / (ny - 1) as f64);
    let src: Vec<SVector<f64, 2>> = (0..ny)
        .flat_map(|j| {
            (0..nx).map(move |i| {
                let w = 0.2 * ((5 * i + 3 * j) % 7) as f64 / 7.0;
                SVector::from([(i as f64 + w) * dx, (j as f64 - w) * dy])
            })
        })
        .collect();
    let vol = vec![dx * dy; src.len()];
    let tgt: Vec<SVector<f64, 2>> = (0..ny - 1)
        .flat_map(|j| {
            (0..nx - 1).map(move |i| SVector::from([(i as f64 + 0.5) * dx, (j as f64 + 0.5) * dy]))
        })
        .collect();
    let snaps = [None, Some([dx / 2.0, dy / 2.0, 1.0])];
    for (kernel, snap) in [KernelShape::Radial, KernelShape::TensorProduct]
        .into_iter()
        .flat_map(|k| snaps.map(|s| (k, s)))
    {
        let settings = OperatorSettings {
            stretch: [1.0, dy / dx, 1.0],
            kernel,
            snap,
            ..OperatorSettings::isotropic(1.2 * dx)
        };
        let whole = Operator::build(&src, &vol, &tgt, &settings).expect("builds");
        let wanted: Vec<bool> = (0..tgt.len()).map(|i| i % 3 == 1 || i < 40).collect();
        let some =
            Operator::build_rows(&src, &vol, &tgt, &settings, Some(&wanted)).expect("builds");
        assert_eq!(some.n_targets(), whole.n_targets());
        let mut pairs = 0;
        for (i, &w) in wanted.iter().enumerate() {
            let (a, b) = (some.row(i), whole.row(i));
            if !w {
                assert!(a.is_empty(), "row {i} was not asked for");
                continue;
            }
            pairs += b.len();
            assert_eq!(a.len(), b.len());
            for k in 0..a.len() {
                assert_eq!(a.source(k), b.source(k));
                assert_eq!(a.weights[k].to_bits(), b.weights[k].to_bits());
                for d in 0..2 {
                    assert_eq!(a.gradients[k][d].to_bits(), b.gradients[k][d].to_bits());
                }
            }
        }
        assert_eq!(some.n_pairs(), pairs);
        assert!(some.bytes() < whole.bytes());
        // a corner, an edge and an interior source
        let of = [0, nx / 2, (ny / 2) * nx + nx / 2];
        let readers = Operator::readers(&src, &tgt, &settings, &of);
        let expected: Vec<bool> = (0..tgt.len())
            .map(|i| {
                let r = whole.row(i);
                (0..r.len()).any(|k| of.contains(&r.source(k)))
            })
            .collect();
        assert_eq!(readers, expected, "{kernel:?}");
        assert!(readers.iter().filter(|&&r| r).count() >= 3);
    }
}
