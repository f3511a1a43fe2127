//! The step's hot stages compiled twice: for the portable x86-64 baseline
//! (SSE2) and for AVX2 with FMA, the copy chosen at run time; and on a CPU
//! with AVX-512F both steps' interior runs in 512-bit vectors too
//! ([`Isa::Avx512`], `scheme/wide.rs`), and the hourglass sweep in a third
//! copy that sums runs of 32, 16 or 8 rows in hand-written 512-bit
//! vectors (`Hourglass::accelerate`, `scheme::wide_control`).
//!
//! A build for the machine (`-C target-cpu=x86-64-v3`) ran the viscoplastic
//! step 1.10–1.27 times faster and gave the same bits in every output of
//! every shipped scene (`scripts/native-check`): Rust neither contracts a
//! product and a sum into an FMA nor reorders a sum, so the wider
//! registers change the instructions and not the arithmetic. The default
//! build must run on any x86-64, so `dispatched!` compiles each hot
//! stage (the real sources, the two steps, the hourglass sweep) twice,
//! once under `#[target_feature(enable = "avx2,fma")]`, and calls that copy
//! where the CPU has both. The stage's rayon closures are defined inside
//! the copy and inherit its features, so the loops themselves are
//! compiled for AVX2 (a feature on a wrapper would reach only what is
//! inlined into it, and rayon's closures are not).
//!
//! `TSPH_ISA=portable` in the environment (read once; the widest set the
//! CPU has is the default) makes every stage take the portable copy, and
//! `TSPH_ISA=avx2` the AVX2 copies without the 512-bit runs, so a user
//! can measure what each gives; tests switch with [`choose`] and compare
//! the copies bit for bit (`crates/tsph-validation/tests/isa.rs`). Other
//! targets than x86-64 have one copy.
//!
//! The workspace's `unsafe` is the call of a `#[target_feature]` function,
//! which may be called only where the features are present (the AVX2
//! copies behind [`avx2`], the 512-bit runs behind [`avx512`]), and the
//! 512-bit runs' unaligned loads and stores (`scheme/wide.rs`).

use std::sync::atomic::{AtomicU8, Ordering};

/// The instruction sets a stage can run with.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Isa {
    /// The x86-64 baseline (SSE2), or the only copy on other targets.
    Portable,
    /// AVX2 and FMA (x86-64 only).
    Avx2,
    /// The AVX2 copies, both steps' interior runs of a 2D plane strain
    /// step in double precision in 512-bit vectors, and the hourglass
    /// sweep's AVX-512F copy (AVX-512F, x86-64 only).
    Avx512,
}

impl Isa {
    /// The name `tsph bench` reports and `TSPH_ISA` takes.
    pub fn name(self) -> &'static str {
        match self {
            Isa::Portable => "portable",
            Isa::Avx2 => "avx2",
            Isa::Avx512 => "avx512",
        }
    }
}

/// The instruction set the stages run with in this process: the one
/// [`choose`] set, else the one `TSPH_ISA` names ([`requested`]), else the
/// widest set the CPU runs (decided at the first call).
pub fn isa() -> Isa {
    match CHOSEN.load(Ordering::Relaxed) {
        PORTABLE => Isa::Portable,
        AVX2 => Isa::Avx2,
        AVX512 => Isa::Avx512,
        _ => {
            // a value `requested` refuses leaves the choice to the CPU
            let isa = match requested() {
                Ok(Some(isa)) => isa,
                _ => detected(),
            };
            CHOSEN.store(code(isa), Ordering::Relaxed);
            isa
        }
    }
}

/// What `TSPH_ISA` asks for: `None` where it is unset (the CPU decides),
/// [`Isa::Portable`] for `portable`, [`Isa::Avx2`] for `avx2`,
/// [`Isa::Avx512`] for `avx512`. `Err` with the message for any other
/// value, and for a set this CPU lacks (`tsph` refuses to start with it;
/// [`isa`] leaves the choice to the CPU).
pub fn requested() -> Result<Option<Isa>, String> {
    let Some(value) = std::env::var_os("TSPH_ISA") else {
        return Ok(None);
    };
    let isa = match value.to_str() {
        Some("portable") => Isa::Portable,
        Some("avx2") => Isa::Avx2,
        Some("avx512") => Isa::Avx512,
        _ => {
            return Err(format!(
                "TSPH_ISA={}: not an instruction set of the step (allowed: portable, avx2, avx512, or unset for the CPU's best)",
                value.to_string_lossy()
            ));
        }
    };
    if runs(isa) {
        Ok(Some(isa))
    } else {
        Err(format!(
            "TSPH_ISA={}: this CPU lacks it (it runs: {}; or leave TSPH_ISA unset)",
            isa.name(),
            runnable()
        ))
    }
}

/// The sets this CPU runs, as `TSPH_ISA` names them.
fn runnable() -> String {
    [Isa::Portable, Isa::Avx2, Isa::Avx512]
        .into_iter()
        .filter(|&i| runs(i))
        .map(Isa::name)
        .collect::<Vec<_>>()
        .join(", ")
}

/// Makes every stage from now on take the copy for `isa`, in every thread
/// (for tests and measurements: the copies give the same bits, so a
/// stage that reads the choice while it changes is still right). `Err`
/// with the choice unchanged for a set this CPU lacks.
pub fn choose(isa: Isa) -> Result<(), Isa> {
    if !runs(isa) {
        return Err(isa);
    }
    CHOSEN.store(code(isa), Ordering::Relaxed);
    Ok(())
}

/// True when the stages run their AVX2 copies ([`isa`]: [`Isa::Avx2`] or
/// [`Isa::Avx512`]).
#[inline]
pub fn avx2() -> bool {
    isa() != Isa::Portable
}

/// True when the steps' interior runs take 512-bit vectors
/// ([`isa`] is [`Isa::Avx512`]).
#[inline]
pub fn avx512() -> bool {
    isa() == Isa::Avx512
}

/// The choice: [`PORTABLE`], [`AVX2`], [`AVX512`] or not made yet.
static CHOSEN: AtomicU8 = AtomicU8::new(u8::MAX);
const PORTABLE: u8 = 0;
const AVX2: u8 = 1;
const AVX512: u8 = 2;

fn code(isa: Isa) -> u8 {
    match isa {
        Isa::Portable => PORTABLE,
        Isa::Avx2 => AVX2,
        Isa::Avx512 => AVX512,
    }
}

/// Whether this CPU runs `isa`: AVX2 and FMA for [`Isa::Avx2`], those
/// and AVX-512F for [`Isa::Avx512`].
fn runs(isa: Isa) -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::is_x86_feature_detected as has;
        let avx2 = has!("avx2") && has!("fma");
        match isa {
            Isa::Portable => true,
            Isa::Avx2 => avx2,
            Isa::Avx512 => avx2 && has!("avx512f"),
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        isa == Isa::Portable
    }
}

/// The widest set this CPU runs.
fn detected() -> Isa {
    [Isa::Avx512, Isa::Avx2]
        .into_iter()
        .find(|&i| runs(i))
        .unwrap_or(Isa::Portable)
}

/// A stage compiled twice ([`crate::isa`]): a free function generic over
/// `<T: Real, const D: usize>`, or a `&mut self` method compiled three
/// times, with the names of its copies and the lanes each takes
/// (`fn name / name_avx2 / name_avx512 / name_portable(&mut self, ...)
/// lanes(narrow, wide) wide_when(condition) { ... }`: the body sees
/// `const LANES`, `wide` in the AVX-512F copy and `narrow` in the others;
/// the AVX-512F copy runs where the condition, an expression of `self`,
/// holds too, the AVX2 copy elsewhere on such a CPU).
/// Every parameter is a plain identifier; the stage returns nothing. A
/// free function may start with `when(condition);`, an expression of its
/// parameters: the AVX2 copy runs only where it holds too (where it was
/// measured to pay).
macro_rules! dispatched {
    ($(#[$attr:meta])* $vis:vis fn $name:ident<T: Real, const D: usize>($($arg:ident: $ty:ty),* $(,)?) $body:block) => {
        $crate::isa::dispatched! {
            when(true);
            $(#[$attr])* $vis fn $name<T: Real, const D: usize>($($arg: $ty),*) $body
        }
    };
    (when($when:expr); $(#[$attr:meta])* $vis:vis fn $name:ident<T: Real, const D: usize>($($arg:ident: $ty:ty),* $(,)?) $body:block) => {
        $(#[$attr])*
        $vis fn $name<T: Real, const D: usize>($($arg: $ty),*) {
            #[cfg(target_arch = "x86_64")]
            #[target_feature(enable = "avx2,fma")]
            fn avx2<T: Real, const D: usize>($($arg: $ty),*) $body
            #[inline(always)]
            fn portable<T: Real, const D: usize>($($arg: $ty),*) $body
            #[cfg(target_arch = "x86_64")]
            if $crate::isa::avx2() && $when {
                // SAFETY: `isa::avx2` is true only on a CPU with AVX2 and
                // FMA, the features `avx2` is compiled with
                #[allow(unsafe_code)]
                return unsafe { avx2::<T, D>($($arg),*) };
            }
            portable::<T, D>($($arg),*)
        }
    };
    ($(#[$attr:meta])* $vis:vis fn $name:ident / $avx2:ident / $avx512:ident / $portable:ident (&mut $this:ident $(, $arg:ident: $ty:ty)* $(,)?) lanes($narrow:expr, $wide:expr) wide_when($when:expr) $body:block) => {
        $(#[$attr])*
        $vis fn $name(&mut $this, $($arg: $ty),*) {
            #[cfg(target_arch = "x86_64")]
            match $crate::isa::isa() {
                // SAFETY: as in the free form; `isa` is `Avx512` only on a
                // CPU with AVX-512F as well
                #[allow(unsafe_code)]
                $crate::isa::Isa::Avx512 if $when => return unsafe { $this.$avx512($($arg),*) },
                #[allow(unsafe_code)]
                $crate::isa::Isa::Avx512 | $crate::isa::Isa::Avx2 => {
                    return unsafe { $this.$avx2($($arg),*) }
                }
                $crate::isa::Isa::Portable => {}
            }
            $this.$portable($($arg),*)
        }
        /// The AVX2 copy of the method above.
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx2,fma")]
        fn $avx2(&mut $this, $($arg: $ty),*) {
            const LANES: usize = $narrow;
            $body
        }
        /// The AVX-512F copy of the method above.
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx2,fma,avx512f")]
        fn $avx512(&mut $this, $($arg: $ty),*) {
            const LANES: usize = $wide;
            $body
        }
        /// The portable copy of the method above.
        #[inline(always)]
        fn $portable(&mut $this, $($arg: $ty),*) {
            const LANES: usize = $narrow;
            $body
        }
    };
}
pub(crate) use dispatched;
