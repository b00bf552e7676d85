//! Algorithm 1's schedule: a first explorer (ILC) while it keeps lowering the cost, then a
//! second (random) for good.

use crate::error::Result;
use direx_core::validate::{at_least, require};
use direx_core::{Exploration, ExploreContext, Explored, Explorer, History, StreamRng, Trial};
use serde::{Deserialize, Serialize};

/// When [`Scheduled`] hands over from its first explorer to its second.
///
/// Each rule looks only at trials the first explorer produced ([`Exploration::Directed`]),
/// comparing a trial's total cost C with the best C of all trials before it. A first trial
/// has nothing to compare with and never triggers the switch.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SwitchRule {
    /// The paper's: switch as soon as a directed trial's cost is not below the best so far.
    FirstNonDecrease,
    /// Switch after `k` consecutive directed trials that do not lower the best (k ≥ 1);
    /// `Patience(1)` is the paper's rule. For noisy tasks.
    Patience(usize),
    /// Switch as soon as a directed trial lowers the best by less than the fraction `r` of
    /// it (0 ≤ r < 1): C > (1 − r) · best.
    RelativeImprovement(f64),
}

impl SwitchRule {
    fn check(self) -> Result<Self> {
        match self {
            SwitchRule::Patience(k) => {
                at_least("patience", k, 1)?;
            }
            SwitchRule::RelativeImprovement(r) => {
                require(
                    "relative improvement",
                    "in [0, 1)",
                    r,
                    (0.0..1.0).contains(&r),
                )?;
            }
            SwitchRule::FirstNonDecrease => {}
        }
        Ok(self)
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
struct ScheduleState {
    switched: bool,
    stale: usize,
}

/// Runs `first` while its [`SwitchRule`] holds, then `second` for good (Algorithm 1's
/// `use_random`). The history records the iteration of the first trial of `second` as the
/// switch iteration.
pub struct Scheduled {
    first: Box<dyn Explorer>,
    second: Box<dyn Explorer>,
    rule: SwitchRule,
    state: ScheduleState,
}

impl std::fmt::Debug for Scheduled {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Scheduled")
            .field("rule", &self.rule)
            .field("switched", &self.state.switched)
            .finish_non_exhaustive()
    }
}

impl Scheduled {
    /// `first` until `rule` fires, then `second`.
    pub fn new(
        first: impl Explorer + 'static,
        second: impl Explorer + 'static,
        rule: SwitchRule,
    ) -> Result<Self> {
        Self::boxed(Box::new(first), Box::new(second), rule)
    }

    /// [`new`](Self::new) for explorers already boxed (e.g. a task's directed explorer).
    pub fn boxed(
        first: Box<dyn Explorer>,
        second: Box<dyn Explorer>,
        rule: SwitchRule,
    ) -> Result<Self> {
        Ok(Self {
            first,
            second,
            rule: rule.check()?,
            state: ScheduleState::default(),
        })
    }

    /// Whether the switch has happened.
    pub fn switched(&self) -> bool {
        self.state.switched
    }
}

impl Explorer for Scheduled {
    fn propose(
        &mut self,
        ctx: &ExploreContext<'_>,
        rng: &mut StreamRng,
    ) -> direx_core::Result<Explored> {
        if self.state.switched {
            self.second.propose(ctx, rng)
        } else {
            self.first.propose(ctx, rng)
        }
    }

    fn directs(&self) -> bool {
        if self.state.switched {
            self.second.directs()
        } else {
            self.first.directs()
        }
    }

    fn observe(&mut self, trial: &Trial, history: &History) -> direx_core::Result<()> {
        if self.state.switched {
            return self.second.observe(trial, history);
        }
        self.first.observe(trial, history)?;
        if trial.exploration != Exploration::Directed {
            return Ok(());
        }
        let before = history
            .trials()
            .iter()
            .filter(|t| t.id != trial.id)
            .map(|t| t.total)
            .min_by(f64::total_cmp);
        let Some(best) = before else {
            return Ok(());
        };
        let improved = trial.total < best;
        self.state.switched = match self.rule {
            SwitchRule::FirstNonDecrease => !improved,
            SwitchRule::Patience(k) => {
                self.state.stale = if improved { 0 } else { self.state.stale + 1 };
                self.state.stale >= k
            }
            SwitchRule::RelativeImprovement(r) => trial.total > (1.0 - r) * best,
        };
        Ok(())
    }

    fn save_state(&self) -> serde_json::Value {
        serde_json::json!({
            "schedule": self.state,
            "first": self.first.save_state(),
            "second": self.second.save_state(),
        })
    }

    fn restore_state(&mut self, state: &serde_json::Value) -> direx_core::Result<()> {
        if state.is_null() {
            self.state = ScheduleState::default();
            return Ok(());
        }
        self.state = serde_json::from_value(state["schedule"].clone())
            .map_err(|e| direx_core::Error::Snapshot(format!("schedule state: {e}")))?;
        self.first.restore_state(&state["first"])?;
        self.second.restore_state(&state["second"])
    }
}
