//! The trial log: one JSON line per trial, in job order whatever thread ran which job.

use direx_core::{Exploration, Observer, TrialEvent};
use std::collections::BTreeMap;
use std::io::Write;
use std::sync::Mutex;

/// An [`Observer`] that writes one JSON line per trial: `learner`, `series`, `trial`
/// (1-based), `iteration`, `exploration` (`directed`, `random` or `exploit`), `total`,
/// `parts` (the trial's named cost parts) and `policy_total` (the cost of the policy after
/// it). Lines of a job are buffered until it ends, and jobs are written in job order, so
/// the file is the same on any number of threads.
pub struct TrialLog {
    labels: Vec<String>,
    per: usize,
    state: Mutex<LogState>,
}

struct LogState {
    writer: Box<dyn Write + Send>,
    open: BTreeMap<usize, String>,
    done: BTreeMap<usize, String>,
    next: usize,
    error: Option<std::io::Error>,
}

impl TrialLog {
    /// A log of a run of `learners` (names, in run order) with `series` series each.
    pub fn new(writer: Box<dyn Write + Send>, learners: Vec<String>, series: usize) -> Self {
        Self {
            labels: learners,
            per: series.max(1),
            state: Mutex::new(LogState {
                writer,
                open: BTreeMap::new(),
                done: BTreeMap::new(),
                next: 0,
                error: None,
            }),
        }
    }

    /// Flushes what is left and reports the first write error, if any.
    pub fn finish(self) -> std::io::Result<()> {
        let mut state = self.state.into_inner().unwrap_or_else(|p| p.into_inner());
        if let Some(e) = state.error.take() {
            return Err(e);
        }
        let rest: Vec<String> = std::mem::take(&mut state.done).into_values().collect();
        for text in rest {
            state.writer.write_all(text.as_bytes())?;
        }
        state.writer.flush()
    }
}

/// The log's name for how a trial's θ was produced.
fn exploration_name(kind: Exploration) -> &'static str {
    match kind {
        Exploration::Directed => "directed",
        Exploration::Random => "random",
        Exploration::Exploit => "exploit",
        _ => "other",
    }
}

impl Observer for TrialLog {
    fn trial(&self, e: &TrialEvent<'_>) {
        let parts: serde_json::Map<String, serde_json::Value> = e
            .parts
            .iter()
            .map(|p| (p.name.clone(), serde_json::json!(p.value)))
            .collect();
        let line = serde_json::json!({
            "learner": self.labels.get(e.job / self.per).map_or("?", String::as_str),
            "series": e.series,
            "trial": e.trial,
            "iteration": e.iteration,
            "exploration": exploration_name(e.exploration),
            "total": e.total,
            "parts": parts,
            "policy_total": e.policy.total(),
        });
        let mut state = self.state.lock().unwrap_or_else(|p| p.into_inner());
        let buffer = state.open.entry(e.job).or_default();
        buffer.push_str(&line.to_string());
        buffer.push('\n');
    }

    fn job_done(&self, job: usize) {
        let mut state = self.state.lock().unwrap_or_else(|p| p.into_inner());
        let text = state.open.remove(&job).unwrap_or_default();
        state.done.insert(job, text);
        loop {
            let next = state.next;
            let Some(text) = state.done.remove(&next) else {
                break;
            };
            state.next += 1;
            if state.error.is_none()
                && let Err(e) = state.writer.write_all(text.as_bytes())
            {
                state.error = Some(e);
            }
        }
    }
}
