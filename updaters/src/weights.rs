//! Cost → weight transforms shared by the updaters, and the explorations they weigh.

use crate::error::{Result, UpdaterError};
use direx_core::{LinearBasis, Params, Trial};

/// The explorations ε_k = θ_k − θ_i of `trials`, after checking that every θ_k has θ_i's
/// length ([`trial_fits`]).
pub(crate) fn explorations<'a>(
    theta: &Params,
    trials: impl IntoIterator<Item = &'a Trial>,
) -> Result<Vec<Params>> {
    trials
        .into_iter()
        .map(|t| {
            trial_fits(t, theta.len())?;
            Ok(&t.theta - theta)
        })
        .collect()
}

/// A trial's θ has the `n` parameters of θ_i (a history from elsewhere, e.g. a hand-made
/// snapshot, may not).
pub(crate) fn trial_fits(trial: &Trial, n: usize) -> Result<()> {
    if trial.theta.len() == n {
        Ok(())
    } else {
        Err(UpdaterError::Invalid(direx_core::Invalid::Length {
            what: "a trial's theta",
            expected: n,
            found: trial.theta.len(),
        }))
    }
}

/// A per-step update's basis has one weight per parameter: blocks × kernels = `n`.
pub(crate) fn basis_fits(basis: &dyn LinearBasis, n: usize) -> Result<()> {
    let found = basis.blocks() * basis.per_block();
    if found == n {
        Ok(())
    } else {
        Err(UpdaterError::Invalid(direx_core::Invalid::Length {
            what: "the policy basis",
            expected: n,
            found,
        }))
    }
}

/// Eliteness weights P_k = exp(−h (S_k − min S)/(max S − min S)), normalised to sum 1.
///
/// This is λ chosen from the spread of the costs, as in Theodorou et al.'s reference code
/// (h = 10) and in PI-BB. It is invariant to adding a constant to every cost and to scaling
/// them by a positive factor. Equal costs (zero spread) give uniform weights. The
/// subtraction of the minimum before exponentiating keeps it finite for costs near 1e300.
pub fn eliteness(costs: &[f64], h: f64) -> Vec<f64> {
    let mut w = vec![0.0; costs.len()];
    eliteness_into(costs, h, &mut w);
    w
}

/// [`eliteness`] written into `out` (same length as `costs`), without allocating.
pub fn eliteness_into(costs: &[f64], h: f64, out: &mut [f64]) {
    let min = costs.iter().copied().fold(f64::INFINITY, f64::min);
    let max = costs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    // max − min can overflow to inf for costs of opposite sign near f64::MAX; halving both
    // first keeps the ratio exact.
    let spread = max / 2.0 - min / 2.0;
    if spread > 0.0 && spread.is_finite() {
        let scale = -h / spread;
        for (o, c) in out.iter_mut().zip(costs) {
            *o = (scale * (c / 2.0 - min / 2.0)).exp();
        }
    } else {
        out.fill(1.0);
    }
    normalise(out);
}

/// Divides by the sum (the largest raw weight is 1 here, so the sum is ≥ 1).
pub(crate) fn normalise(w: &mut [f64]) {
    let sum: f64 = w.iter().sum();
    if sum > 0.0 && sum.is_finite() {
        let inv = 1.0 / sum;
        w.iter_mut().for_each(|x| *x *= inv);
    } else if !w.is_empty() {
        let n = w.len() as f64;
        w.iter_mut().for_each(|x| *x = 1.0 / n);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn best_gets_most_and_shape_is_exponential() {
        let w = eliteness(&[0.0, 1.0, 0.5], 10.0);
        let z = 1.0 + (-10.0f64).exp() + (-5.0f64).exp();
        assert!((w[0] - 1.0 / z).abs() < 1e-15);
        assert!((w[1] - (-10.0f64).exp() / z).abs() < 1e-15);
        assert!((w[2] - (-5.0f64).exp() / z).abs() < 1e-15);
    }

    #[test]
    fn weights_that_cannot_be_normalised_become_uniform() {
        let mut w = [f64::NAN, 1.0, 0.5];
        normalise(&mut w);
        assert_eq!(w, [1.0 / 3.0; 3]);
        let mut zero = [0.0, 0.0];
        normalise(&mut zero);
        assert_eq!(zero, [0.5, 0.5]);
        let mut fine = [2.0, 1.0, 1.0];
        normalise(&mut fine);
        assert_eq!(fine, [0.5, 0.25, 0.25]);
        normalise(&mut []);
        // The spread ignores a NaN cost; beside a single other cost it is 0, so every
        // weight is equal and finite (the zero-spread branch, not the fallback above).
        assert_eq!(eliteness(&[f64::NAN, 1.0], 10.0), vec![0.5, 0.5]);
    }

    #[test]
    fn degenerate_inputs_stay_finite() {
        assert_eq!(eliteness(&[3.0, 3.0], 10.0), vec![0.5, 0.5]);
        assert_eq!(eliteness(&[7.0], 10.0), vec![1.0]);
        let w = eliteness(&[1e300, -1e300, 1.7e308], 10.0);
        assert!(w.iter().all(|x| x.is_finite()));
        assert!((w.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        // 1e300 and −1e300 are both near the bottom of a range of 1.7e308.
        assert!((w[0] - w[1]).abs() < 1e-6 && w[2] < 1e-4, "{w:?}");
    }
}
