//! Learner bookkeeping with small stand-in parts (the real ones live in other crates).

use direx_core::*;
use nalgebra::{DMatrix, DVector};
use rand::Rng;

/// y(t) = θ₀ + θ₁ t sampled at t = 0.1 … 1.0.
struct Line;

impl Policy for Line {
    fn n_params(&self) -> usize {
        2
    }
    fn plan(&self, theta: &Params) -> Result<Plan> {
        let time: Vec<f64> = (1..=10).map(|k| k as f64 / 10.0).collect();
        let y = DMatrix::from_fn(10, 1, |k, _| theta[0] + theta[1] * time[k]);
        Ok(Plan {
            phase: time.iter().map(|t| 1.0 - t).collect(),
            velocity: DMatrix::from_element(10, 1, theta[1]),
            acceleration: DMatrix::zeros(10, 1),
            position: y,
            time,
        })
    }
}

/// Per-step cost (y − 1)², terminal cost y(T)².
struct Target;

impl Task for Target {
    fn run(&self, plan: &Plan, _theta: &Params, _rng: &mut StreamRng) -> Result<Outcome> {
        let costs = plan.position.iter().map(|y| (y - 1.0).powi(2)).collect();
        Ok(Outcome::new(costs, plan.position[plan.len() - 1].powi(2))
            .with_phase(plan.phase.clone()))
    }
}

/// θ_i plus uniform noise in [−0.5, 0.5).
struct Jitter;

impl Explorer for Jitter {
    fn propose(&mut self, ctx: &ExploreContext<'_>, rng: &mut StreamRng) -> Result<Explored> {
        let eps = DVector::from_fn(ctx.theta.len(), |_, _| {
            (rng.next_u64() as f64 / u64::MAX as f64) - 0.5
        });
        Ok(Explored {
            theta: ctx.theta + eps,
            kind: Exploration::Random,
        })
    }
}

/// θ_{i+1} = θ of the best trial among the N_b best.
struct Greedy;

impl Updater for Greedy {
    fn update(&mut self, ctx: &UpdateContext<'_>) -> Result<Params> {
        Ok(ctx.history.best(ctx.n_best)[0].theta.clone())
    }
}

/// Counts its updates, so snapshots must carry its state; `batch` trials per iteration.
struct Counting {
    updates: u64,
    batch: usize,
}

impl Updater for Counting {
    fn batch(&self) -> usize {
        self.batch
    }
    fn update(&mut self, ctx: &UpdateContext<'_>) -> Result<Params> {
        self.updates += 1;
        let mut theta = ctx.history.best(1)[0].theta.clone();
        theta[0] += 1e-3 * self.updates as f64;
        Ok(theta)
    }
    fn save_state(&self) -> serde_json::Value {
        serde_json::json!(self.updates)
    }
    fn restore_state(&mut self, state: &serde_json::Value) -> Result<()> {
        self.updates = state.as_u64().unwrap_or(0);
        Ok(())
    }
}

/// Always fails.
struct Broken;

impl Updater for Broken {
    fn update(&mut self, _ctx: &UpdateContext<'_>) -> Result<Params> {
        Err(Error::InvalidSetting {
            name: "lambda",
            requirement: "> 0",
            value: -1.0,
        })
    }
}

fn learner(seed: u64) -> Learner {
    Learner::builder()
        .policy(Line)
        .explorer(Jitter)
        .updater(Greedy)
        .task(Target)
        .theta_1(DVector::from_vec(vec![0.0, 0.0]))
        .seed(seed)
        .n_best(3)
        .build()
        .unwrap()
}

#[test]
fn assembled_learner_runs_and_improves() {
    let mut l = learner(7);
    let start = l.evaluate().unwrap().total();
    for _ in 0..60 {
        l.step().unwrap();
    }
    assert_eq!(l.history().len(), 60);
    assert_eq!(l.iteration(), 61);
    let end = l.evaluate().unwrap().total();
    assert!(end < 0.2 * start, "policy cost {start} -> {end}");
}

#[test]
fn first_n_best_trials_keep_theta_1() {
    let mut l = learner(3);
    for i in 1..=3 {
        let p = l.ask().unwrap();
        assert_eq!(p.iteration, i);
        let out = Target
            .run(&p.plan, &p.theta, &mut StreamId::ORIGIN.rng(Purpose::Task))
            .unwrap();
        l.tell(p.id, out).unwrap();
        if i < 3 {
            assert_eq!(l.theta(), l.theta_1(), "after trial {i}");
        }
    }
    // After N_b = 3 trials the greedy update moves to the best trial so far.
    assert_ne!(l.theta(), l.theta_1());
    assert_eq!(l.theta(), &l.history().best(1)[0].theta);
}

#[test]
fn ask_tell_by_hand_equals_step() {
    let mut a = learner(11);
    let mut b = learner(11);
    for _ in 0..25 {
        a.step().unwrap();
        let p = b.ask().unwrap();
        let mut rng = StreamId {
            seed: 11,
            series: 0,
            iteration: p.iteration as u64,
            slot: p.slot as u64,
        }
        .rng(Purpose::Task);
        let out = Target.run(&p.plan, &p.theta, &mut rng).unwrap();
        b.tell(p.id, out).unwrap();
    }
    assert_eq!(a.history(), b.history());
    assert_eq!(a.theta(), b.theta());
    let c = {
        let mut c = learner(12);
        for _ in 0..25 {
            c.step().unwrap();
        }
        c
    };
    assert_ne!(a.history().trials()[0].theta, c.history().trials()[0].theta);
}

#[test]
fn tell_errors_are_typed_and_change_nothing() {
    let mut l = learner(1);
    let p = l.ask().unwrap();
    let good = Outcome::new(vec![1.0; 10], 0.0);
    let before = l.snapshot();

    let unknown = ProposalId {
        series: 0,
        index: 5,
    };
    assert!(
        matches!(l.tell(unknown, good.clone()), Err(Error::UnknownProposal(id)) if id == unknown)
    );
    let foreign = ProposalId {
        series: 9,
        index: 0,
    };
    assert!(matches!(
        l.tell(foreign, good.clone()),
        Err(Error::ForeignProposal { expected: 0, .. })
    ));
    let nan = Outcome::new(vec![1.0, f64::NAN], 0.0);
    assert!(matches!(
        l.tell(p.id, nan),
        Err(Error::InvalidOutcome {
            problem: OutcomeProblem::NotFinite { index: 1, .. },
            ..
        })
    ));
    assert!(matches!(
        l.tell(p.id, Outcome::new(vec![], 0.0)),
        Err(Error::InvalidOutcome {
            problem: OutcomeProblem::NoSteps,
            ..
        })
    ));
    let short_phase = Outcome::new(vec![1.0; 10], 0.0).with_phase(vec![0.5; 3]);
    assert!(matches!(
        l.tell(p.id, short_phase),
        Err(Error::InvalidOutcome {
            problem: OutcomeProblem::PhaseLength {
                steps: 10,
                phase: 3
            },
            ..
        })
    ));
    let bad_signal = Outcome::new(vec![1.0; 10], 0.0)
        .with_signal("e", Signal::new(vec![0.0, 1.0], DMatrix::zeros(3, 2)));
    assert!(matches!(
        l.tell(p.id, bad_signal),
        Err(Error::InvalidOutcome {
            problem: OutcomeProblem::SignalShape {
                stamps: 2,
                rows: 3,
                ..
            },
            ..
        })
    ));
    assert_eq!(l.snapshot(), before, "failed tells changed the learner");

    l.tell(p.id, good.clone()).unwrap();
    assert!(matches!(l.tell(p.id, good), Err(Error::AlreadyTold(id)) if id == p.id));
    assert_eq!(l.history().len(), 1);
}

#[test]
fn asking_beyond_the_batch_is_an_error() {
    let mut l = learner(1);
    l.ask().unwrap();
    assert!(matches!(
        l.ask(),
        Err(Error::BatchFull {
            iteration: 1,
            batch: 1
        })
    ));
}

#[test]
fn failing_update_rolls_back() {
    let mut l = Learner::builder()
        .policy(Line)
        .explorer(Jitter)
        .updater(Broken)
        .task(Target)
        .theta_1(DVector::zeros(2))
        .n_best(1)
        .build()
        .unwrap();
    let p = l.ask().unwrap();
    let before = l.snapshot();
    let err = l.tell(p.id, Outcome::new(vec![1.0], 0.0)).unwrap_err();
    assert!(matches!(err, Error::InvalidSetting { name: "lambda", .. }));
    assert_eq!(l.snapshot(), before);
    assert_eq!(l.pending().len(), 1);
}

#[test]
fn batches_record_in_slot_order_whatever_the_tell_order() {
    let build = || {
        Learner::builder()
            .policy(Line)
            .explorer(Jitter)
            .updater(Counting {
                updates: 0,
                batch: 3,
            })
            .task(Target)
            .theta_1(DVector::zeros(2))
            .n_best(2)
            .seed(5)
            .build()
            .unwrap()
    };
    let (mut a, mut b) = (build(), build());
    for _ in 0..4 {
        let pa: Vec<_> = (0..3).map(|_| a.ask().unwrap()).collect();
        let pb: Vec<_> = (0..3).map(|_| b.ask().unwrap()).collect();
        let run = |p: &Proposal| {
            Target
                .run(&p.plan, &p.theta, &mut StreamId::ORIGIN.rng(Purpose::Task))
                .unwrap()
        };
        for p in &pa {
            a.tell(p.id, run(p)).unwrap();
        }
        for p in pb.iter().rev() {
            b.tell(p.id, run(p)).unwrap();
        }
    }
    assert_eq!(a.history(), b.history());
    assert_eq!(a.history().len(), 12);
    assert_eq!(a.iteration(), 5);
}

#[test]
fn snapshot_restores_mid_iteration_and_continues_identically() {
    let build = || {
        Learner::builder()
            .policy(Line)
            .explorer(Jitter)
            .updater(Counting {
                updates: 0,
                batch: 2,
            })
            .task(Target)
            .theta_1(DVector::zeros(2))
            .n_best(2)
            .seed(9)
    };
    let mut straight = build().build().unwrap();
    let mut first = build().build().unwrap();
    for _ in 0..7 {
        straight.step().unwrap();
        first.step().unwrap();
    }
    // Mid-iteration: one proposal asked and not told when the "crash" happens.
    let asked = first.ask().unwrap();
    let json = serde_json::to_string(&first.snapshot()).unwrap();
    drop(first);
    let snap: Snapshot = serde_json::from_str(&json).unwrap();
    let mut resumed = build().restore(snap).build().unwrap();
    assert_eq!(resumed.pending()[0], &asked);
    let out = Target
        .run(
            &asked.plan,
            &asked.theta,
            &mut StreamId {
                seed: 9,
                series: 0,
                iteration: asked.iteration as u64,
                slot: asked.slot as u64,
            }
            .rng(Purpose::Task),
        )
        .unwrap();
    resumed.tell(asked.id, out).unwrap();
    for _ in 0..8 {
        straight.step().unwrap();
    }
    for _ in 0..7 {
        resumed.step().unwrap();
    }
    assert_eq!(straight.history(), resumed.history());
    assert_eq!(straight.theta(), resumed.theta());
}

#[test]
fn cancelled_proposal_is_reissued_identically() {
    let mut l = learner(4);
    let p = l.ask().unwrap();
    l.cancel(p.id).unwrap();
    let q = l.ask().unwrap();
    assert_eq!(p, q);
}

#[test]
fn abandoned_proposal_is_replaced_by_a_fresh_draw_under_a_new_id() {
    let mut l = learner(4);
    let p = l.ask().unwrap();
    l.abandon(p.id).unwrap();
    let q = l.ask().unwrap();
    assert_eq!((q.iteration, q.slot, q.attempt), (p.iteration, p.slot, 1));
    assert_eq!(
        q.id.index,
        p.id.index + 1,
        "an abandoned id is never reused"
    );
    assert_ne!(
        q.theta, p.theta,
        "the next attempt draws from another stream"
    );
    // Telling the abandoned id is refused, and changes nothing.
    let out = Outcome::new(vec![1.0], 0.0);
    assert!(matches!(l.tell(p.id, out.clone()), Err(Error::Abandoned(id)) if id == p.id));
    // A snapshot taken after the abandon continues with the same next draw.
    l.abandon(q.id).unwrap();
    let snap: Snapshot =
        serde_json::from_str(&serde_json::to_string(&l.snapshot()).unwrap()).unwrap();
    let mut resumed = Learner::builder()
        .policy(Line)
        .explorer(Jitter)
        .updater(Greedy)
        .task(Target)
        .restore(snap)
        .build()
        .unwrap();
    let r1 = l.ask().unwrap();
    let r2 = resumed.ask().unwrap();
    assert_eq!(r1, r2);
    assert_eq!(r1.attempt, 2);
    assert_ne!(r1.theta, q.theta);
    l.tell(r1.id, out.clone()).unwrap();
    // The next slot starts again at attempt 0, and told ids stay told.
    let next = l.ask().unwrap();
    assert_eq!(next.attempt, 0);
    assert!(matches!(l.tell(r1.id, out), Err(Error::AlreadyTold(_))));
}

#[test]
fn builder_misuse_is_rejected() {
    let base = || {
        Learner::builder()
            .policy(Line)
            .explorer(Jitter)
            .updater(Greedy)
            .theta_1(DVector::zeros(2))
    };
    let e = Learner::builder()
        .explorer(Jitter)
        .updater(Greedy)
        .theta_1(DVector::zeros(2))
        .build();
    assert!(matches!(e, Err(Error::Missing("policy"))));
    let e = Learner::builder()
        .policy(Line)
        .updater(Greedy)
        .theta_1(DVector::zeros(2))
        .build();
    assert!(matches!(e, Err(Error::Missing("explorer"))));
    let e = Learner::builder()
        .policy(Line)
        .explorer(Jitter)
        .theta_1(DVector::zeros(2))
        .build();
    assert!(matches!(e, Err(Error::Missing("updater"))));
    let e = Learner::builder()
        .policy(Line)
        .explorer(Jitter)
        .updater(Greedy)
        .build();
    assert!(matches!(e, Err(Error::Missing("theta_1"))));
    let e = base().theta_1(DVector::zeros(3)).build();
    assert!(matches!(
        e,
        Err(Error::DimensionMismatch {
            what: "theta_1",
            expected: 2,
            found: 3
        })
    ));
    let e = base().n_best(0).build();
    assert!(matches!(e, Err(Error::InvalidSetting { name: "N_b", .. })));
    let e = base()
        .theta_1(DVector::from_vec(vec![0.0, f64::NAN]))
        .build();
    assert!(matches!(
        e,
        Err(Error::NotFinite {
            what: "theta_1",
            index: 1,
            ..
        })
    ));
    let mut no_task = base().build().unwrap();
    assert!(matches!(no_task.step(), Err(Error::NoTask)));
    assert!(base().build().is_ok());
}

/// Terminal cost = the first draw of the trial's task stream, scaled to [0, 1].
struct Noisy;

impl Task for Noisy {
    fn run(&self, _plan: &Plan, _theta: &Params, rng: &mut StreamRng) -> Result<Outcome> {
        Ok(Outcome::new(
            vec![0.0],
            rng.next_u64() as f64 / u64::MAX as f64,
        ))
    }
}

#[test]
fn every_slot_draws_from_the_stream_of_its_own_position() {
    let (seed, series) = (11, 4);
    let mut l = Learner::builder()
        .policy(Line)
        .explorer(Jitter)
        .updater(Counting {
            updates: 0,
            batch: 3,
        })
        .task(Noisy)
        .theta_1(DVector::zeros(2))
        .n_best(1)
        .seed(seed)
        .series(series)
        .build()
        .unwrap();
    for iteration in 1..=3u64 {
        let theta_i = l.theta().clone();
        let stream = |slot: u64| StreamId {
            seed,
            series,
            iteration,
            slot,
        };
        let asked: Vec<Proposal> = (0..3).map(|_| l.ask().unwrap()).collect();
        for (slot, p) in asked.iter().enumerate() {
            // The explorer drew from (seed, series, iteration, slot): Jitter's ε by hand.
            let mut rng = stream(slot as u64).rng(Purpose::Explore);
            let eps: Vec<f64> = (0..2)
                .map(|_| (rng.next_u64() as f64 / u64::MAX as f64) - 0.5)
                .collect();
            assert_eq!(p.theta, &theta_i + DVector::from_vec(eps), "slot {slot}");
            assert!(
                asked[..slot].iter().all(|q| q.theta != p.theta),
                "slot {slot} repeats a draw"
            );
        }
        for p in asked.iter().rev() {
            l.cancel(p.id).unwrap();
        }
        for _ in 0..3 {
            l.step().unwrap();
        }
        let recorded = &l.history().trials()[l.history().len() - 3..];
        for (p, t) in asked.iter().zip(recorded) {
            assert_eq!((p.id, &p.theta), (t.id, &t.theta));
        }
        // The task drew from the same position's task stream.
        for (slot, t) in l.history().trials()[l.history().len() - 3..]
            .iter()
            .enumerate()
        {
            let expect = stream(slot as u64).rng(Purpose::Task).next_u64() as f64 / u64::MAX as f64;
            assert_eq!(
                t.outcome.terminal, expect,
                "iteration {iteration}, slot {slot}"
            );
        }
    }
}

#[test]
fn the_learner_reports_how_it_was_built_and_what_is_pending() {
    let mut l = Learner::builder()
        .policy(Line)
        .boxed_explorer(Box::new(Jitter))
        .boxed_updater(Box::new(Counting {
            updates: 0,
            batch: 3,
        }))
        .task(Target)
        .theta_1(DVector::from_vec(vec![0.5, -0.5]))
        .n_best(4)
        .seed(21)
        .series(6)
        .build()
        .unwrap();
    assert_eq!((l.n_best(), l.batch(), l.seed(), l.series()), (4, 3, 21, 6));
    assert_eq!(l.theta_1().as_slice(), &[0.5, -0.5]);
    let (a, b) = (l.ask().unwrap(), l.ask().unwrap());
    assert_eq!(l.pending().len(), 2);
    assert!(l.told_pending().is_empty());
    let outcome = Outcome::new(vec![0.25, 0.5], 2.0);
    l.tell(b.id, outcome.clone()).unwrap();
    assert_eq!(l.told_pending(), vec![&outcome]);
    assert_eq!(
        l.pending().iter().map(|p| p.id).collect::<Vec<_>>(),
        vec![a.id]
    );
}

#[test]
fn a_proposal_asked_before_an_abandoned_one_cannot_be_cancelled() {
    // Cancelling hands the id back to the next ask; after an abandon that would reuse the
    // abandoned proposal's id, which must never happen.
    let mut l = Learner::builder()
        .policy(Line)
        .explorer(Jitter)
        .updater(Counting {
            updates: 0,
            batch: 2,
        })
        .task(Target)
        .theta_1(DVector::zeros(2))
        .build()
        .unwrap();
    let first = l.ask().unwrap();
    let second = l.ask().unwrap();
    l.abandon(second.id).unwrap();
    assert!(matches!(l.cancel(first.id), Err(Error::NotCancellable(id)) if id == first.id));
    let again = l.ask().unwrap();
    assert!(again.id.index > second.id.index);
    assert!(matches!(l.cancel(first.id), Err(Error::NotCancellable(_))));
}

#[test]
fn a_snapshot_whose_pending_proposals_do_not_fit_its_iteration_is_refused() {
    let build = || {
        Learner::builder()
            .policy(Line)
            .explorer(Jitter)
            .updater(Counting {
                updates: 0,
                batch: 3,
            })
            .task(Target)
            .theta_1(DVector::zeros(2))
            .n_best(1)
            .seed(2)
            .series(1)
    };
    let mut l = build().build().unwrap();
    for _ in 0..3 {
        l.step().unwrap();
    }
    // Iteration 2, all three proposals out: a full batch is a valid snapshot.
    for _ in 0..3 {
        l.ask().unwrap();
    }
    let good = l.snapshot();
    assert_eq!(good.pending.len(), 3);
    assert!(build().restore(good.clone()).build().is_ok());
    let refused = |edit: &dyn Fn(&mut Snapshot), why: &str| {
        let mut s = good.clone();
        edit(&mut s);
        let r = build().restore(s).build();
        assert!(matches!(r, Err(Error::Snapshot(_))), "{why}: {:?}", r.err());
    };
    refused(
        &|s| {
            let extra = s.pending[2].clone();
            s.pending.push(extra);
        },
        "more pending than the batch",
    );
    refused(&|s| s.pending.swap(0, 1), "slots out of order");
    refused(
        &|s| s.pending[1].proposal.iteration = 1,
        "another iteration",
    );
    refused(&|s| s.pending[0].proposal.id.series = 9, "another series");
    refused(
        &|s| s.pending[2].proposal.id.index = s.next_index,
        "an id not yet handed out",
    );
    refused(
        &|s| {
            s.pending[1].proposal.id.index = s.pending[0].proposal.id.index;
        },
        "a repeated id",
    );
    let mut s = good.clone();
    s.n_best = 0;
    assert!(matches!(
        build().restore(s).build().err(),
        Some(Error::InvalidSetting { name: "N_b", .. })
    ));
    let mut s = good.clone();
    s.theta = DVector::zeros(3);
    assert!(matches!(
        build().restore(s).build().err(),
        Some(Error::DimensionMismatch { .. })
    ));
}

/// Directs its first `k` proposals (θ_i plus a fixed step, worse or better by turns), then
/// explores at random around θ_i.
struct DirectsFor {
    k: usize,
    seen: usize,
}

impl Explorer for DirectsFor {
    fn propose(&mut self, ctx: &ExploreContext<'_>, rng: &mut StreamRng) -> Result<Explored> {
        if self.seen < self.k {
            let step = if self.seen.is_multiple_of(2) {
                0.3
            } else {
                -0.1
            };
            let last = ctx.history.last().map_or(ctx.theta, |t| &t.theta);
            return Ok(Explored {
                theta: last.add_scalar(step),
                kind: Exploration::Directed,
            });
        }
        Jitter.propose(ctx, rng)
    }
    fn directs(&self) -> bool {
        self.seen < self.k
    }
    fn observe(&mut self, _trial: &Trial, _history: &History) -> Result<()> {
        self.seen += 1;
        Ok(())
    }
}

/// θ_{i+1} = θ_i + (0.01, 0): an update that is easy to tell from any trial's θ.
struct Nudge;

impl Updater for Nudge {
    fn update(&mut self, ctx: &UpdateContext<'_>) -> Result<Params> {
        let mut theta = ctx.theta.clone();
        theta[0] += 0.01;
        Ok(theta)
    }
}

#[test]
fn while_the_explorer_directs_the_policy_is_the_best_trial_or_the_update() {
    for rule in [WhileDirected::BestTrial, WhileDirected::Update] {
        let mut l = Learner::builder()
            .policy(Line)
            .explorer(DirectsFor { k: 6, seen: 0 })
            .updater(Nudge)
            .task(Target)
            .theta_1(DVector::from_vec(vec![0.0, 0.0]))
            .n_best(3)
            .while_directed(rule)
            .build()
            .unwrap();
        assert_eq!(l.while_directed(), rule);
        let mut before = l.theta().clone();
        for trial in 1..=9 {
            l.step().unwrap();
            let best = l.history().best(1)[0].theta.clone();
            let nudged = {
                let mut t = before.clone();
                t[0] += 0.01;
                t
            };
            // Before N_b = 3 trials the best trial (the before-N_b rule); trials 3–6 are
            // directed (the sixth one's θ_{i+1} is computed before the explorer sees it);
            // from trial 7 the updater.
            let want = if trial < 3 || (rule == WhileDirected::BestTrial && trial <= 6) {
                best
            } else {
                nudged
            };
            assert_eq!(l.theta(), &want, "{rule}, after trial {trial}");
            before = l.theta().clone();
        }
    }
    assert_eq!(
        "best".parse::<WhileDirected>().unwrap(),
        WhileDirected::BestTrial
    );
    assert_eq!(
        "update".parse::<WhileDirected>().unwrap(),
        WhileDirected::Update
    );
    let e = "literal".parse::<WhileDirected>().unwrap_err().to_string();
    assert!(e.contains("best, update"), "{e}");
    assert_eq!(WhileDirected::default(), WhileDirected::BestTrial);
    for rule in [WhileDirected::BestTrial, WhileDirected::Update] {
        assert_eq!(rule.to_string().parse::<WhileDirected>().unwrap(), rule);
        assert_eq!(
            serde_json::to_value(rule).unwrap(),
            serde_json::json!(rule.name())
        );
    }
}

/// Fails from its `fail_from`-th run on (counting from 1), as a simulation that blows up.
struct FailsLater {
    runs: std::sync::atomic::AtomicUsize,
    fail_from: usize,
}

impl Task for FailsLater {
    fn run(&self, plan: &Plan, theta: &Params, rng: &mut StreamRng) -> Result<Outcome> {
        let n = self.runs.fetch_add(1, std::sync::atomic::Ordering::SeqCst) + 1;
        if n >= self.fail_from {
            return Err(Error::NotFinite {
                what: "the simulated path",
                index: 0,
                value: f64::NAN,
            });
        }
        Target.run(plan, theta, rng)
    }
}

#[test]
fn a_failing_rollout_in_a_series_names_the_series_the_trial_and_the_stage() {
    let build = |fail_from| {
        Learner::builder()
            .policy(Line)
            .explorer(Jitter)
            .updater(Greedy)
            .task(FailsLater {
                runs: 0.into(),
                fail_from,
            })
            .theta_1(DVector::from_vec(vec![0.0, 0.0]))
            .series(4)
            .build()
            .unwrap()
    };
    // Each trial runs the task twice: the trial, then the policy's evaluation. The 5th run
    // is trial 3's rollout, the 6th its evaluation.
    for (fail_from, stage) in [
        (5, "the trial's rollout"),
        (6, "the policy's evaluation after it"),
    ] {
        let err = run_series(&mut build(fail_from), 10, 0, &()).unwrap_err();
        let text = err.to_string();
        assert!(
            text.starts_with(&format!("series 4, trial 3 ({stage}): ")),
            "{text}"
        );
        assert!(text.contains("the simulated path"), "{text}");
        assert!(matches!(err, Error::InSeries { trial: 3, .. }), "{err:?}");
    }
}
