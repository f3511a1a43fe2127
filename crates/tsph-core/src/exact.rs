//! An exact sum of `f64` values: the correctly rounded result of the
//! infinitely precise sum, whatever the order the terms arrive in.
//!
//! Every reduction of the energy account goes through it, so that a sum
//! does not depend on how its terms are split between threads or between
//! the ranks of a distributed run: each part accumulates its own terms
//! exactly, the accumulators are added limb by limb (integer additions,
//! associative), and the total is rounded once. A fixed-order fold cannot
//! be split between ranks without changing its bits; this sum can.
//!
//! Written here because no kept crate offers a mergeable, serialisable
//! exact accumulator (`accurate`'s and `xsum`'s are neither mergeable
//! across processes nor small). The method is the "large superaccumulator"
//! of Neal (2015, arXiv:1505.05571) with 32-bit digits held in `i64`
//! limbs: a term adds three signed digits, a carry pass runs every 2³⁰
//! terms, and the value is rounded to nearest-even once, at the end.

/// Bits per digit.
const DIGIT: u32 = 32;
/// Digits covering every finite `f64`: the value is
/// `Σ limbs[k] · 2^(32k − 1074)`, and a term's 53-bit mantissa shifted by
/// up to 31 bits spans three digits from the one of its exponent.
pub const LIMBS: usize = 2047 / DIGIT as usize + 3;
/// Terms between carry passes: each adds less than 2³² to a limb, so a
/// limb stays below 2⁶² in magnitude.
const CARRY_EVERY: u32 = 1 << 30;

/// The exact running sum of `f64` terms (see the module docs). Non-finite
/// terms are remembered: the total is NaN after a NaN or after both
/// infinities, otherwise the infinity seen.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ExactSum {
    limbs: [i64; LIMBS],
    /// Terms added since the last carry pass.
    pending: u32,
    /// Bit 0: a NaN was added; bit 1: +∞; bit 2: −∞.
    special: u8,
}

impl Default for ExactSum {
    fn default() -> Self {
        Self::new()
    }
}

impl ExactSum {
    /// The empty sum (zero).
    pub const fn new() -> Self {
        Self {
            limbs: [0; LIMBS],
            pending: 0,
            special: 0,
        }
    }

    /// Adds `x` exactly.
    #[inline]
    pub fn add(&mut self, x: f64) {
        let bits = x.to_bits();
        let e = ((bits >> 52) & 0x7ff) as u32;
        if e == 0x7ff {
            self.special |= if x.is_nan() {
                1
            } else if x > 0.0 {
                2
            } else {
                4
            };
            return;
        }
        let mut m = bits & ((1u64 << 52) - 1);
        if e > 0 {
            m |= 1u64 << 52;
        }
        if m == 0 {
            return;
        }
        // x = ±m · 2^(p − 1074)
        let p = e.max(1) - 1;
        let k = (p / DIGIT) as usize;
        let v = (m as u128) << (p % DIGIT);
        let mask = (1u128 << DIGIT) - 1;
        let d = [
            (v & mask) as i64,
            ((v >> DIGIT) & mask) as i64,
            (v >> (2 * DIGIT)) as i64,
        ];
        let l = &mut self.limbs[k..k + 3];
        if bits >> 63 == 1 {
            l[0] -= d[0];
            l[1] -= d[1];
            l[2] -= d[2];
        } else {
            l[0] += d[0];
            l[1] += d[1];
            l[2] += d[2];
        }
        self.pending += 1;
        if self.pending == CARRY_EVERY {
            self.carry();
        }
    }

    /// Adds every term of `other` (exact: limb-wise integer additions).
    pub fn merge(&mut self, other: &ExactSum) {
        let mut o = other.clone();
        o.carry();
        self.carry();
        for (a, b) in self.limbs.iter_mut().zip(&o.limbs) {
            *a += b;
        }
        self.special |= o.special;
        self.carry();
    }

    /// Propagates carries so that every limb but the last lies in
    /// `[0, 2³²)`; the last carries the sign. The value is unchanged.
    fn carry(&mut self) {
        for k in 0..LIMBS - 1 {
            let c = self.limbs[k] >> DIGIT;
            self.limbs[k] -= c << DIGIT;
            self.limbs[k + 1] += c;
        }
        self.pending = 0;
    }

    /// The limbs after a carry pass and the non-finite flags: what a
    /// distributed reduction sends. [`ExactSum::from_parts`] rebuilds it.
    pub fn parts(&self) -> ([i64; LIMBS], u8) {
        let mut s = self.clone();
        s.carry();
        (s.limbs, s.special)
    }

    /// An accumulator from [`ExactSum::parts`] (or from limb-wise sums of
    /// several, each limb below 2⁶² in magnitude).
    pub fn from_parts(limbs: [i64; LIMBS], special: u8) -> Self {
        let mut s = Self {
            limbs,
            pending: 0,
            special,
        };
        s.carry();
        s
    }

    /// The sum rounded to the nearest `f64` (ties to even); ±∞ beyond the
    /// largest finite value; `+0.0` for an exact zero.
    pub fn value(&self) -> f64 {
        match self.special {
            0 => {}
            2 => return f64::INFINITY,
            4 => return f64::NEG_INFINITY,
            _ => return f64::NAN,
        }
        let mut s = self.clone();
        s.carry();
        let negative = s.limbs[LIMBS - 1] < 0;
        if negative {
            for l in s.limbs.iter_mut() {
                *l = -*l;
            }
            s.carry();
        }
        let Some(h) = s.limbs.iter().rposition(|&l| l != 0) else {
            return 0.0;
        };
        // the top three digits (at least 65 significant bits when h ≥ 2),
        // the digits below folded into a sticky bit
        let base = h.max(2) - 2;
        let l = |k: usize| s.limbs[k] as u128;
        let mut top = (l(base + 2) << (2 * DIGIT)) | (l(base + 1) << DIGIT) | l(base);
        if s.limbs[..base].iter().any(|&x| x != 0) {
            top |= 1;
        }
        // one rounding: u128 → f64 is round-to-nearest-even; the scaling
        // by a power of two is exact (the result is normal whenever top
        // needed rounding, see the tests)
        let scaled = top as f64 * pow2(DIGIT as i32 * base as i32 - 1074);
        if negative { -scaled } else { scaled }
    }
}

/// `2^e` for `−1074 ≤ e ≤ 1023`, built from its bits.
fn pow2(e: i32) -> f64 {
    if e >= -1022 {
        f64::from_bits(((e + 1023) as u64) << 52)
    } else {
        f64::from_bits(1u64 << (e + 1074))
    }
}

/// The exact sum of `terms`, rounded once.
pub fn exact_sum(terms: impl IntoIterator<Item = f64>) -> f64 {
    let mut s = ExactSum::new();
    for x in terms {
        s.add(x);
    }
    s.value()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A small deterministic generator (SplitMix64).
    fn rng(seed: &mut u64) -> u64 {
        *seed = seed.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = *seed;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    #[test]
    fn cancellation_that_a_fold_loses_is_kept() {
        assert_eq!(exact_sum([1e16, 1.0, -1e16]), 1.0);
        assert_eq!(exact_sum([1.0, 1e100, 1.0, -1e100]), 2.0);
        assert_eq!(exact_sum([0.1, 0.2, -0.3]), exact_sum([-0.3, 0.2, 0.1]));
        assert_eq!(exact_sum([]), 0.0);
        assert_eq!(exact_sum([-0.0]), 0.0);
        assert_eq!(exact_sum([f64::MAX, f64::MAX]), f64::INFINITY);
        assert_eq!(exact_sum([f64::MAX, f64::MAX, -f64::MAX]), f64::MAX);
        assert!(exact_sum([1.0, f64::NAN]).is_nan());
        assert!(exact_sum([f64::INFINITY, f64::NEG_INFINITY]).is_nan());
        assert_eq!(exact_sum([f64::NEG_INFINITY, 3.0]), f64::NEG_INFINITY);
        let tiny = f64::from_bits(1);
        assert_eq!(exact_sum([tiny, tiny, tiny]), f64::from_bits(3));
        assert_eq!(
            exact_sum([f64::MIN_POSITIVE, -tiny]),
            f64::from_bits((1 << 52) - 1)
        );
    }

    #[test]
    fn the_sum_is_the_correctly_rounded_exact_sum() {
        // terms k · 2^-40 with |k| < 2^62 sum exactly in i128; the i128 →
        // f64 conversion rounds once, to nearest-even, and the scaling by
        // 2^-40 is exact: an independent reference
        let mut seed = 7u64;
        for case in 0..200 {
            let n = 1 + case * 13;
            let ks: Vec<i64> = (0..n)
                .map(|_| {
                    let shift = rng(&mut seed) % 62;
                    let k = (rng(&mut seed) >> 2) as i64 >> shift;
                    if rng(&mut seed) & 1 == 1 { -k } else { k }
                })
                .collect();
            let scale = pow2(-40);
            // each term exactly representable: keep 53 significant bits
            let terms: Vec<f64> = ks.iter().map(|&k| (k as f64) * scale).collect();
            let exact: i128 = terms.iter().map(|&t| (t / scale) as i128).sum();
            let reference = exact as f64 * scale;
            assert_eq!(exact_sum(terms.iter().copied()), reference, "case {case}");
        }
    }

    #[test]
    fn order_and_splitting_do_not_change_a_bit() {
        let mut seed = 11u64;
        let terms: Vec<f64> = (0..10_000)
            .map(|_| {
                let x = (rng(&mut seed) as f64 / u64::MAX as f64 - 0.5) * 1e3;
                x * pow2((rng(&mut seed) % 80) as i32 - 40)
            })
            .collect();
        let whole = exact_sum(terms.iter().copied());
        let reversed = exact_sum(terms.iter().rev().copied());
        assert_eq!(whole.to_bits(), reversed.to_bits());
        for parts in [2, 3, 7] {
            let mut total = ExactSum::new();
            for chunk in terms.chunks(terms.len().div_ceil(parts)) {
                let mut s = ExactSum::new();
                chunk.iter().for_each(|&x| s.add(x));
                let (limbs, special) = s.parts();
                total.merge(&ExactSum::from_parts(limbs, special));
            }
            assert_eq!(total.value().to_bits(), whole.to_bits(), "{parts} parts");
        }
        // and agrees with a compensated sum to its accuracy
        let naive: f64 = terms.iter().sum();
        assert!((naive - whole).abs() <= 1e-9 * terms.iter().map(|x| x.abs()).sum::<f64>());
    }

    #[test]
    fn many_terms_pass_the_carry_threshold_exactly() {
        let mut s = ExactSum::new();
        s.pending = CARRY_EVERY - 3;
        for _ in 0..10 {
            s.add(f64::MAX / 4.0);
            s.add(-f64::MAX / 4.0);
            s.add(0.5);
        }
        assert_eq!(s.value(), 5.0);
    }
}
