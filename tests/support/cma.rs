//! CMA-ES through the learner on standard test functions: the harness shared by
//! `tests/cmaes.rs` and `examples/cma_benchmarks.rs`.

use direx_core::{Learner, Outcome, Params, Plan, Policy, StreamRng, Task};
use direx_explorers::GaussianConfig;
use direx_updaters::CmaEsConfig;
use nalgebra::DMatrix;

/// A standard test function of θ.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Function {
    /// f = Σ x_i².
    Sphere,
    /// f = Σ 10^{6(i−1)/(n−1)} x_i² (condition 1e6).
    Ellipsoid,
    /// f = Σ 100 (x_{i+1} − x_i²)² + (1 − x_i)².
    Rosenbrock,
}

impl Function {
    /// f(x).
    pub fn eval(self, x: &[f64]) -> f64 {
        let n = x.len();
        match self {
            Function::Sphere => x.iter().map(|v| v * v).sum(),
            Function::Ellipsoid => x
                .iter()
                .enumerate()
                .map(|(i, v)| {
                    let e = if n > 1 {
                        6.0 * i as f64 / (n - 1) as f64
                    } else {
                        0.0
                    };
                    10f64.powf(e) * v * v
                })
                .sum(),
            Function::Rosenbrock => x
                .windows(2)
                .map(|w| 100.0 * (w[1] - w[0] * w[0]).powi(2) + (1.0 - w[0]).powi(2))
                .sum(),
        }
    }

    /// The start point of the reference measurements: all ones, or 0 for Rosenbrock.
    pub fn start(self, n: usize) -> Params {
        match self {
            Function::Rosenbrock => Params::zeros(n),
            _ => Params::from_element(n, 1.0),
        }
    }
}

/// θ itself is the plan (one sample, n DOFs).
pub struct Direct(pub usize);

impl Policy for Direct {
    fn n_params(&self) -> usize {
        self.0
    }
    fn plan(&self, theta: &Params) -> direx_core::Result<Plan> {
        let row = DMatrix::from_row_slice(1, self.0, theta.as_slice());
        Ok(Plan {
            time: vec![0.0],
            phase: vec![1.0],
            velocity: DMatrix::zeros(1, self.0),
            acceleration: DMatrix::zeros(1, self.0),
            position: row,
        })
    }
}

/// The cost of a trial is f(θ) (one step, no terminal cost), shifted by `offset` and passed
/// through `transform`.
pub struct Objective {
    /// The test function.
    pub function: Function,
    /// f is evaluated at θ − offset.
    pub offset: Params,
    /// A strictly increasing map of f (identity for the plain function).
    pub transform: fn(f64) -> f64,
}

impl Task for Objective {
    fn run(
        &self,
        _plan: &Plan,
        theta: &Params,
        _rng: &mut StreamRng,
    ) -> direx_core::Result<Outcome> {
        let x = theta - &self.offset;
        Ok(Outcome::new(
            vec![(self.transform)(self.function.eval(x.as_slice()))],
            0.0,
        ))
    }
}

/// A learner running CMA-ES (`config`) on `task` from `start`, series `seed`.
pub fn learner(task: Objective, start: Params, config: CmaEsConfig, seed: u64) -> Learner {
    let n = start.len();
    Learner::builder()
        .policy(Direct(n))
        .explorer(GaussianConfig::isotropic(n, 1.0).check().unwrap())
        .updater(config.check(n).unwrap())
        .task(task)
        .theta_1(start)
        .n_best(1)
        .seed(seed)
        .build()
        .unwrap()
}

/// Evaluations until some trial reaches f ≤ `target`, or `None` within `budget`.
pub fn evaluations_to(
    function: Function,
    n: usize,
    config: CmaEsConfig,
    seed: u64,
    target: f64,
    budget: usize,
) -> Option<usize> {
    let task = Objective {
        function,
        offset: Params::zeros(n),
        transform: |f| f,
    };
    let mut l = learner(task, function.start(n), config, seed);
    for k in 1..=budget {
        let told = l.step().unwrap();
        if told.total <= target {
            return Some(k);
        }
    }
    None
}

/// The median of `v` (the middle one of an odd count, the mean of the two middle ones
/// otherwise), with unsuccessful runs (`None`) counted as larger than every success.
pub fn median(v: &[Option<usize>]) -> Option<f64> {
    let mut s: Vec<usize> = v.iter().map(|x| x.unwrap_or(usize::MAX)).collect();
    s.sort_unstable();
    let m = s.len() / 2;
    let (a, b) = if s.len() % 2 == 1 {
        (s[m], s[m])
    } else {
        (s[m - 1], s[m])
    };
    (b != usize::MAX).then(|| (a as f64 + b as f64) / 2.0)
}
