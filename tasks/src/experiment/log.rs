//! The trial log: one JSON line per trial, in job order whatever thread ran which job.

use direx_core::{Observer, TrialEvent};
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
            }),
        }
    }

    /// Writes the finished jobs that are next in job order.
    fn write_ready(state: &mut LogState) -> std::io::Result<()> {
        while let Some(text) = state.done.remove(&state.next) {
            state.next += 1;
            state.writer.write_all(text.as_bytes())?;
        }
        Ok(())
    }
}

/// A failed write of the log, as the run reports it.
fn log_error(e: std::io::Error) -> direx_core::Error {
    direx_core::Error::component(
        direx_core::Component::Observer,
        std::io::Error::new(e.kind(), format!("trial log: {e}")),
    )
}

impl Observer for TrialLog {
    fn trial(&self, e: &TrialEvent<'_>) -> direx_core::Result<()> {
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
            "exploration": e.exploration.name(),
            "total": e.total,
            "parts": parts,
            "policy_total": e.policy.total(),
        });
        let mut state = self.state.lock().unwrap_or_else(|p| p.into_inner());
        let buffer = state.open.entry(e.job).or_default();
        buffer.push_str(&line.to_string());
        buffer.push('\n');
        Ok(())
    }

    /// Hands the job's lines to the writer once every earlier job's are written; a write
    /// error stops the run.
    fn job_done(&self, job: usize) -> direx_core::Result<()> {
        let mut state = self.state.lock().unwrap_or_else(|p| p.into_inner());
        let text = state.open.remove(&job).unwrap_or_default();
        state.done.insert(job, text);
        Self::write_ready(&mut state).map_err(log_error)
    }

    /// Writes what is left and flushes; a write error is the run's error.
    fn finish(&self) -> direx_core::Result<()> {
        let mut state = self.state.lock().unwrap_or_else(|p| p.into_inner());
        let rest: Vec<String> = std::mem::take(&mut state.done).into_values().collect();
        for text in rest {
            state.writer.write_all(text.as_bytes()).map_err(log_error)?;
        }
        state.writer.flush().map_err(log_error)
    }
}
