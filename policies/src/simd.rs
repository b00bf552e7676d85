//! Which vector instruction set a rollout runs on, chosen at run time.
//!
//! The rollout's transformation systems (see [`crate::dmp`]) run the DOFs in fixed-width
//! lanes: a portable loop for the baseline, and for AVX2 and AVX-512 kernels written with
//! their intrinsics; the best one the CPU offers is picked when the rollout starts. No path
//! fuses a multiply and an add into one rounding (FMA), and every path performs the same
//! operations in the same order, so **all paths give the same bits**: the choice changes
//! speed, never results (tested). A rollout of up to four DOFs runs the portable loop's
//! AVX2 build on either wide set, which is faster for so few lanes than a kernel that
//! transposes tiles of samples.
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
    /// As `avx512` below, on 256-bit vectors.
    #[cfg(all(target_arch = "x86_64", not(feature = "baseline-only")))]
    #[target_feature(enable = "avx2")]
    fn avx2(values: &[f64]) -> bool {
        use std::arch::x86_64::*;
        let zero = _mm256_setzero_pd();
        let mut acc = [zero; 4];
        let blocks = values.chunks_exact(16);
        let tail = blocks.remainder();
        for b in blocks {
            for (j, a) in acc.iter_mut().enumerate() {
                // SAFETY: each load reads 4 of the block's 16 values.
                let v = unsafe { _mm256_loadu_pd(b[4 * j..4 * j + 4].as_ptr()) };
                *a = _mm256_add_pd(*a, _mm256_mul_pd(v, zero));
            }
        }
        let sum = _mm256_add_pd(_mm256_add_pd(acc[0], acc[1]), _mm256_add_pd(acc[2], acc[3]));
        let mut lanes = [0.0f64; 4];
        // SAFETY: `lanes` holds 4 values.
        unsafe { _mm256_storeu_pd(lanes.as_mut_ptr(), sum) };
        lanes.iter().all(|v| *v == 0.0) && plain(tail)
    }
    /// x · 0 is 0 for a finite x and NaN otherwise, and a sum with a NaN is NaN: four
    /// running sums of x · 0 over whole vectors, the tail by `plain`.
    #[cfg(all(target_arch = "x86_64", not(feature = "baseline-only")))]
    #[target_feature(enable = "avx512f")]
    fn avx512(values: &[f64]) -> bool {
        use std::arch::x86_64::*;
        let zero = _mm512_setzero_pd();
        let mut acc = [zero; 4];
        let blocks = values.chunks_exact(32);
        let tail = blocks.remainder();
        for b in blocks {
            for (j, a) in acc.iter_mut().enumerate() {
                // SAFETY: each load reads 8 of the block's 32 values.
                let v = unsafe { _mm512_loadu_pd(b[8 * j..8 * j + 8].as_ptr()) };
                *a = _mm512_add_pd(*a, _mm512_mul_pd(v, zero));
            }
        }
        let sum = _mm512_add_pd(_mm512_add_pd(acc[0], acc[1]), _mm512_add_pd(acc[2], acc[3]));
        let mut lanes = [0.0f64; 8];
        // SAFETY: `lanes` holds 8 values.
        unsafe { _mm512_storeu_pd(lanes.as_mut_ptr(), sum) };
        lanes.iter().all(|v| *v == 0.0) && plain(tail)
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

#[cfg(test)]
mod tests {
    use super::*;

    /// A single NaN or infinity anywhere (in a whole vector block or in the tail) is found
    /// on every instruction set; all-finite values (zeros of both signs included) pass.
    #[test]
    fn every_non_finite_value_is_found_on_every_instruction_set() {
        for isa in Isa::available() {
            for n in [0usize, 1, 7, 31, 32, 33, 100, 1000] {
                let mut v: Vec<f64> = (0..n).map(|i| (i as f64 - 50.0) * 1e300).collect();
                if n > 2 {
                    v[1] = -0.0;
                }
                assert!(all_finite(isa, &v), "{isa:?} {n}");
                for i in 0..n {
                    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
                        let keep = v[i];
                        v[i] = bad;
                        assert!(!all_finite(isa, &v), "{isa:?} {n} at {i}: {bad}");
                        v[i] = keep;
                    }
                }
            }
        }
    }
}
