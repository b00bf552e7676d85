//! Which vector instruction set a rollout runs on, chosen at run time.
//!
//! The rollout's transformation systems (see [`crate::dmp`]) run the DOFs in fixed-width
//! lanes, written as plain loops; the same code is compiled once per instruction set and the
//! best one the CPU offers is picked when the rollout starts. No path fuses a multiply and an
//! add into one rounding (FMA), and every path sums in the same order, so **all paths give
//! the same bits**: the choice changes speed, never results (tested).
//!
//! The cargo feature `baseline-only` of `direx-policies` removes the wider paths, for
//! targets where run-time detection is unwanted; results are the same.

/// An instruction set a rollout can run on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Isa {
    /// The target's baseline (SSE2 on x86-64): always available.
    Baseline,
    /// AVX2 (256-bit vectors), x86-64 only.
    Avx2,
    /// AVX-512F (512-bit vectors), x86-64 only.
    Avx512,
}

impl Isa {
    /// Every instruction set this CPU and build can run, baseline first.
    pub fn available() -> Vec<Isa> {
        [Isa::Baseline, Isa::Avx2, Isa::Avx512]
            .into_iter()
            .filter(|i| i.is_available())
            .collect()
    }

    /// The widest available instruction set, which rollouts use.
    pub fn best() -> Isa {
        if Isa::Avx512.is_available() {
            Isa::Avx512
        } else if Isa::Avx2.is_available() {
            Isa::Avx2
        } else {
            Isa::Baseline
        }
    }

    /// Whether this CPU and build can run `self`.
    pub fn is_available(self) -> bool {
        match self {
            Isa::Baseline => true,
            #[cfg(all(target_arch = "x86_64", not(feature = "baseline-only")))]
            Isa::Avx2 => std::arch::is_x86_feature_detected!("avx2"),
            #[cfg(all(target_arch = "x86_64", not(feature = "baseline-only")))]
            Isa::Avx512 => std::arch::is_x86_feature_detected!("avx512f"),
            #[allow(unreachable_patterns)]
            _ => false,
        }
    }
}

/// Whether every value is finite, on `isa` (which the caller has checked is available):
/// blocks without an early exit, so that the test runs on vector lanes.
pub(crate) fn all_finite(isa: Isa, values: &[f64]) -> bool {
    #[inline(always)]
    fn plain(values: &[f64]) -> bool {
        values
            .chunks(512)
            .all(|c| c.iter().fold(true, |ok, v| ok & v.is_finite()))
    }
    #[cfg(all(target_arch = "x86_64", not(feature = "baseline-only")))]
    #[target_feature(enable = "avx2")]
    fn avx2(values: &[f64]) -> bool {
        plain(values)
    }
    #[cfg(all(target_arch = "x86_64", not(feature = "baseline-only")))]
    #[target_feature(enable = "avx512f")]
    fn avx512(values: &[f64]) -> bool {
        plain(values)
    }
    match isa {
        #[cfg(all(target_arch = "x86_64", not(feature = "baseline-only")))]
        // SAFETY: the caller checked that `isa` is available on this CPU.
        Isa::Avx512 => unsafe { avx512(values) },
        #[cfg(all(target_arch = "x86_64", not(feature = "baseline-only")))]
        // SAFETY: as above.
        Isa::Avx2 => unsafe { avx2(values) },
        _ => plain(values),
    }
}
