//! Every rule of the pendulum's and the cup's settings at its boundary: the last value
//! accepted and the first refused, each refusal naming the setting it breaks; and how
//! stored learner settings without the later rules are read.

use direx_core::Invalid;
use direx_tasks::TaskError;
use direx_tasks::cup::CupConfig;
use direx_tasks::pendulum::PendulumConfig;

/// The name of the setting `result` refuses, or `None` when it is accepted.
fn refused<T>(result: Result<T, TaskError>) -> Option<&'static str> {
    match result {
        Ok(_) => None,
        Err(TaskError::Invalid(Invalid::Setting { name, .. })) => Some(name),
        Err(other) => panic!("not a setting's error: {other}"),
    }
}

/// Each case: a label, a change to the default settings that is still valid, and one just
/// past the rule, with the setting the refusal must name.
type Case<C> = (&'static str, fn(&mut C), fn(&mut C), &'static str);

fn check_cases<C: Default>(cases: &[Case<C>], check: impl Fn(C) -> Option<&'static str>) {
    assert_eq!(check(C::default()), None, "the defaults are valid");
    for (label, ok, bad, name) in cases {
        let mut c = C::default();
        ok(&mut c);
        assert_eq!(check(c), None, "{label}: the boundary value is refused");
        let mut c = C::default();
        bad(&mut c);
        assert_eq!(check(c), Some(*name), "{label}: the value past it");
    }
}

#[test]
fn each_pendulum_setting_is_refused_just_past_its_rule() {
    let cases: &[Case<PendulumConfig>] = &[
        (
            "plant m_r",
            |c| c.plant.m_r = 1e-9,
            |c| c.plant.m_r = 0.0,
            "m_r",
        ),
        ("plant k", |c| c.plant.k = 0.0, |c| c.plant.k = -1e-9, "k"),
        (
            "plant zeta",
            |c| c.plant.zeta = 0.0,
            |c| c.plant.zeta = -1e-9,
            "zeta",
        ),
        ("plant m", |c| c.plant.m = 1e-9, |c| c.plant.m = 0.0, "m"),
        ("plant l", |c| c.plant.l = 1e-9, |c| c.plant.l = 0.0, "l"),
        ("plant g", |c| c.plant.g = 0.0, |c| c.plant.g = -1e-9, "g"),
        (
            "model m_r",
            |c| c.model.m_r = 1e-9,
            |c| c.model.m_r = 0.0,
            "m_r",
        ),
        (
            "model zeta",
            |c| c.model.zeta = 0.0,
            |c| c.model.zeta = -1e-9,
            "zeta",
        ),
        ("model m", |c| c.model.m = 1e-9, |c| c.model.m = 0.0, "m"),
        (
            "model l",
            |c| c.model.l = 1e-9,
            |c| c.model.l = f64::NAN,
            "l",
        ),
        ("model g", |c| c.model.g = 0.0, |c| c.model.g = -1e-9, "g"),
        // The plant may be a free mass; the model's ILC divides by its stiffness.
        (
            "model k",
            |c| c.model.k = 1e-9,
            |c| c.model.k = 0.0,
            "model k",
        ),
        ("side", |c| c.side = 1e-9, |c| c.side = 0.0, "side"),
        ("speed", |c| c.speed = 1e-9, |c| c.speed = 0.0, "speed"),
        ("hold", |c| c.hold = 0.0, |c| c.hold = -1e-9, "hold"),
        (
            "samples",
            |c| {
                c.samples = 2;
                c.kernels = 2;
                c.ilc_lead = 1;
            },
            |c| {
                c.samples = 1;
                c.kernels = 1;
            },
            "samples",
        ),
        // 7071² ≤ 5e7 < 7072².
        (
            "samples × samples",
            |c| c.samples = 7071,
            |c| c.samples = 7072,
            "samples × samples",
        ),
        (
            "sample_dt",
            |c| c.sample_dt = 1e-3,
            |c| c.sample_dt = 0.0,
            "sample_dt",
        ),
        (
            "steps_per_sample",
            |c| c.steps_per_sample = 1,
            |c| c.steps_per_sample = 0,
            "steps_per_sample",
        ),
        // 300 × 33333 ≤ 1e7 < 300 × 33334.
        (
            "samples × steps_per_sample",
            |c| c.steps_per_sample = 33_333,
            |c| c.steps_per_sample = 33_334,
            "samples × steps_per_sample",
        ),
        (
            "kernels >= 2",
            |c| c.kernels = 2,
            |c| c.kernels = 1,
            "kernels",
        ),
        (
            "kernels <= samples",
            |c| c.kernels = 300,
            |c| c.kernels = 301,
            "kernels",
        ),
        (
            "kernel_width",
            |c| c.kernel_width = 1e-3,
            |c| c.kernel_width = 0.0,
            "kernel_width",
        ),
        // σ = kernel_width × 2.99 s / 39: 1/(2σ²) overflows below σ ≈ 7.5e-155.
        (
            "kernel_width × sample_dt",
            |c| c.kernel_width = 1e-150,
            |c| c.kernel_width = 1e-160,
            "kernel_width × sample_dt",
        ),
        (
            "ilc_q_cutoff",
            |c| c.ilc_q_cutoff = Some(1e-9),
            |c| c.ilc_q_cutoff = Some(0.0),
            "ilc_q_cutoff",
        ),
        (
            "ilc_regularisation",
            |c| c.ilc_regularisation = Some(1e-9),
            |c| c.ilc_regularisation = Some(0.0),
            "ilc_regularisation",
        ),
        (
            "ilc_l1_epsilon",
            |c| c.ilc_l1_epsilon = Some(1e-9),
            |c| c.ilc_l1_epsilon = Some(0.0),
            "ilc_l1_epsilon",
        ),
        (
            "ilc_lead",
            |c| c.ilc_lead = 299,
            |c| c.ilc_lead = 300,
            "ilc_lead",
        ),
    ];
    check_cases(cases, |c| refused(c.check()));
    // No cut-off, no λ and no ε are settings of their own, not errors.
    let c = PendulumConfig {
        ilc_q_cutoff: None,
        ilc_regularisation: None,
        ilc_l1_epsilon: None,
        ..PendulumConfig::default()
    };
    assert_eq!(refused(c.check()), None);
}

#[test]
fn each_cup_setting_is_refused_just_past_its_rule() {
    let cases: &[Case<CupConfig>] = &[
        (
            "demo_duration",
            |c| c.demo_duration = 0.01,
            |c| c.demo_duration = 0.0,
            "demo_duration",
        ),
        ("dt > 0", |c| c.dt = 3e-6, |c| c.dt = 0.0, "dt"),
        // dt in [T₀/1e6, T₀/10] (with a short T₀, so that ω dt stays below 1).
        (
            "dt <= T0 / 10",
            |c| {
                c.demo_duration = 0.3;
                c.dt = c.demo_duration / 10.0;
            },
            |c| {
                c.demo_duration = 0.3;
                c.dt = (c.demo_duration / 10.0).next_up();
            },
            "dt",
        ),
        (
            "dt >= T0 / 1e6",
            |c| c.dt = c.demo_duration / 1e6,
            |c| c.dt = (c.demo_duration / 1e6).next_down(),
            "dt",
        ),
        (
            "kernels >= 2",
            |c| c.kernels = 2,
            |c| c.kernels = 1,
            "kernels",
        ),
        (
            "kernels <= 500",
            |c| c.kernels = 500,
            |c| c.kernels = 501,
            "kernels",
        ),
        (
            "speed_kernels >= 1",
            |c| c.speed_kernels = 1,
            |c| c.speed_kernels = 0,
            "speed_kernels",
        ),
        (
            "speed_kernels <= 200",
            |c| c.speed_kernels = 200,
            |c| c.speed_kernels = 201,
            "speed_kernels",
        ),
        (
            "nu_min > 0",
            |c| c.nu_min = 0.01,
            |c| c.nu_min = 0.0,
            "nu_min",
        ),
        (
            "nu_min >= 0.01",
            |c| c.nu_min = 0.01,
            |c| c.nu_min = 0.009_999,
            "nu_min",
        ),
        (
            "end_phase above 1e-4",
            |c| c.end_phase = 1.000_001e-4,
            |c| c.end_phase = 1e-4,
            "end_phase",
        ),
        (
            "end_phase below 1",
            |c| c.end_phase = 0.999_999,
            |c| c.end_phase = 1.0,
            "end_phase",
        ),
        (
            "settle >= 0",
            |c| c.settle = 0.0,
            |c| c.settle = -1e-9,
            "settle",
        ),
        (
            "settle <= 60",
            |c| c.settle = 60.0,
            |c| c.settle = 60.000_001,
            "settle",
        ),
        (
            "plant zeta >= 0",
            |c| c.plant.zeta = 0.0,
            |c| c.plant.zeta = -1e-9,
            "plant",
        ),
        (
            "plant zeta < 1",
            |c| c.plant.zeta = 0.999_999,
            |c| c.plant.zeta = 1.0,
            "plant",
        ),
        (
            "plant radius",
            |c| c.plant.radius = 0.03,
            |c| c.plant.radius = 0.0,
            "plant",
        ),
        (
            "plant radius finite",
            |c| c.plant.radius = 0.03,
            |c| c.plant.radius = f64::INFINITY,
            "plant",
        ),
        (
            "plant fill",
            |c| c.plant.fill = 1e-6,
            |c| c.plant.fill = 0.0,
            "plant",
        ),
        (
            "plant fill finite",
            |c| c.plant.fill = 10.0,
            |c| c.plant.fill = f64::INFINITY,
            "plant",
        ),
        (
            "model zeta",
            |c| c.model.zeta = 0.5,
            |c| c.model.zeta = 1.0,
            "model",
        ),
        (
            "model radius",
            |c| c.model.radius = 0.03,
            |c| c.model.radius = -0.03,
            "model",
        ),
        (
            "model fill",
            |c| c.model.fill = 0.01,
            |c| c.model.fill = 0.0,
            "model",
        ),
        (
            "gravity",
            |c| c.gravity = 1e-3,
            |c| c.gravity = 0.0,
            "gravity",
        ),
        ("ring", |c| c.ring = 1e-9, |c| c.ring = 0.0, "ring"),
        (
            "sensor_high",
            |c| c.sensor_high = 5.000_001,
            |c| c.sensor_high = 0.0,
            "sensor_high",
        ),
        ("u0 > 0", |c| c.u0 = 1e-9, |c| c.u0 = 0.0, "u0"),
        (
            "u0 < sensor_high",
            |c| c.u0 = 8.999_999,
            |c| c.u0 = 9.0,
            "u0",
        ),
        ("gamma", |c| c.gamma = 1e-9, |c| c.gamma = 0.0, "gamma"),
        ("window", |c| c.window = 1, |c| c.window = 0, "window"),
        (
            "duration_weight",
            |c| c.duration_weight = 1e-9,
            |c| c.duration_weight = 0.0,
            "duration_weight",
        ),
        (
            "ilc_margin",
            |c| c.ilc_margin = 1e-9,
            |c| c.ilc_margin = 0.0,
            "ilc_margin",
        ),
        (
            "ilc_step_limit > 1",
            |c| c.ilc_step_limit = 1.000_001,
            |c| c.ilc_step_limit = 1.0,
            "ilc_step_limit",
        ),
        (
            "ilc_step_limit finite",
            |c| c.ilc_step_limit = 1e300,
            |c| c.ilc_step_limit = f64::INFINITY,
            "ilc_step_limit",
        ),
        (
            "ilc_nu_cap",
            |c| c.ilc_nu_cap = 1e-9,
            |c| c.ilc_nu_cap = 0.0,
            "ilc_nu_cap",
        ),
        (
            "ilc_trust",
            |c| c.ilc_trust = 1e-9,
            |c| c.ilc_trust = 0.0,
            "ilc_trust",
        ),
        (
            "nu_max > 0",
            |c| c.nu_max = 0.2,
            |c| c.nu_max = 0.0,
            "nu_max",
        ),
        // ν_max = ν_min is a valid (if constant) bound.
        (
            "nu_max >= nu_min",
            |c| c.nu_max = 0.2,
            |c| c.nu_max = 0.199_999,
            "nu_max",
        ),
        ("xi_nu", |c| c.xi_nu = 0.0, |c| c.xi_nu = -1e-9, "xi_nu"),
        ("xi_d", |c| c.xi_d = 0.0, |c| c.xi_d = -1e-9, "xi_d"),
        (
            "delta_t",
            |c| c.delta_t = 0.0,
            |c| c.delta_t = -1e-9,
            "delta_t",
        ),
        // ω ≈ 22.7 rad/s for the default liquid: ω dt < 1 needs dt < 0.044 s.
        (
            "plant omega dt",
            |c| c.dt = 0.04,
            |c| c.dt = 0.045,
            "omega * dt",
        ),
        (
            "model omega dt",
            |c| {
                c.dt = 0.04;
                c.model.radius = 0.035;
            },
            |c| {
                // The plant's wider glass is slower: only the model breaks the rule.
                c.dt = 0.04;
                c.plant.radius = 0.35;
                c.model.radius = 0.001;
            },
            "omega * dt",
        ),
    ];
    check_cases(cases, |c| refused(c.check()));
}

#[test]
fn a_slosh_mode_at_exactly_one_radian_per_step_is_refused() {
    let omega = direx_tasks::cup::Liquid::default().omega(9.81);
    // The dt nearest 1/ω whose product with ω is exactly 1.
    let dt = [
        1.0 / omega,
        (1.0 / omega).next_up(),
        (1.0 / omega).next_down(),
    ]
    .into_iter()
    .find(|dt| omega * dt == 1.0)
    .expect("a dt with ω dt = 1 exactly");
    let with_dt = |dt: f64| CupConfig {
        dt,
        demo_duration: 1.0,
        ..CupConfig::default()
    };
    assert_eq!(refused(with_dt(dt).check()), Some("omega * dt"));
    assert_eq!(refused(with_dt(dt.next_down()).check()), None);
}

/// Learner settings stored without the rules added later (robot sessions created before
/// them) read as the rules they were created with, the paper's; fresh settings have
/// direx's defaults, and stored keys are read as they are.
#[test]
fn learner_settings_stored_without_the_later_rules_read_as_the_papers() {
    use direx_core::{BeforeNBest, WhileDirected};
    use direx_tasks::experiment::LearnerSettings;
    let mut stored = serde_json::to_value(LearnerSettings::default()).unwrap();
    assert_eq!(stored["before_n_best"], "best");
    assert_eq!(stored["while_directed"], "best");
    let map = stored.as_object_mut().unwrap();
    map.remove("before_n_best");
    map.remove("while_directed");
    let old: LearnerSettings = serde_json::from_value(stored.clone()).unwrap();
    assert_eq!(old.before_n_best, BeforeNBest::Theta1);
    assert_eq!(old.while_directed, WhileDirected::Update);
    stored["while_directed"] = "best".into();
    let explicit: LearnerSettings = serde_json::from_value(stored).unwrap();
    assert_eq!(explicit.while_directed, WhileDirected::BestTrial);
    assert_eq!(explicit.before_n_best, BeforeNBest::Theta1);
}
