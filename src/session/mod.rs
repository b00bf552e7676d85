//! Robot sessions that never lose a trial: [`Learner::ask`]/[`Learner::tell`] across
//! processes over an SQLite store.
//!
//! A session is a directory holding `session.db`. It records the learner's whole
//! configuration (task and its resolved configuration, learner and settings, seed,
//! series), every proposal (id, θ, the plan), every told trial (per-step costs, terminal
//! cost, phase, measured signals, and the policy's noiseless cost after it when the task is
//! simulated) and the learner's state after each step (θ_i, the explorer's switch state,
//! the updater's state). Every [`ask`](Session::ask), [`tell`](Session::tell) and
//! [`abandon`](Session::abandon) is one transaction, so a crash at any point leaves the
//! session as it was before or after that step, never between.
//!
//! **Resume.** [`Session::open`] rebuilds the learner from its stored state (a [`Snapshot`]
//! without the trials) and the trial rows, so the next proposal is bit-identical to the one
//! an uninterrupted run would have given. A proposal asked but never told stays pending:
//! `ask` returns it again until it is told or [abandoned](Session::abandon) (recorded with
//! its reason; the next proposal then draws from a fresh stream).
//!
//! **Concurrency.** Each step that writes takes SQLite's write lock first (`BEGIN
//! IMMEDIATE`, 5 s busy timeout; `status` and `pending` only read) and, if another process
//! changed the session meanwhile, reloads the learner before acting, so two processes
//! telling at once are serialised, never interleaved.

mod store;

pub use direx_tasks::experiment::SignalNeed;
pub use direx_tasks::external::{External, ExternalConfig};
pub use store::{SCHEMA_VERSION, StoreError};

use direx_core::{
    Exploration, History, Learner, Outcome, PendingSlot, Proposal, ProposalId, Snapshot, Trial,
};
use direx_tasks::experiment::{Instance, LearnerKind, LearnerSettings, Registry, assemble};
use rusqlite::{Connection, OptionalExtension, TransactionBehavior};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The file a session directory holds.
pub const DATABASE: &str = "session.db";

/// Why a session step failed; nothing was written.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SessionError {
    /// The directory holds no session.
    #[error("{0}: not a direx session (no {DATABASE}; create one with `direx session new`)")]
    NotASession(PathBuf),
    /// The directory's session.db is an SQLite file without direx's schema (or an empty
    /// file); it was left unchanged.
    #[error("{}: not a direx session store (an SQLite file without direx's tables, or empty); left unchanged", .0.display())]
    ForeignStore(PathBuf),
    /// The directory already holds a session.
    #[error("{0}: a session already exists there")]
    Exists(PathBuf),
    /// The database was written by a newer direx.
    #[error(
        "the session database has schema version {found}, newer than this direx supports ({supported}); upgrade direx"
    )]
    NewerSchema {
        /// Its version.
        found: i64,
        /// The newest this build knows.
        supported: i64,
    },
    /// SQLite failed, or the database is not a well-formed session.
    #[error(transparent)]
    Store(#[from] StoreError),
    /// A proposal id this session never issued.
    #[error("unknown proposal id {0}: this session has not issued it")]
    UnknownId(u64),
    /// A proposal that is not the pending one (issued, but neither told nor abandoned,
    /// and not the one the session waits for).
    #[error("proposal {id} is not pending; {}", pending.map_or("none is (ask for one)".to_owned(), |p| format!("the pending one is {p}")))]
    NotPending {
        /// The id given.
        id: u64,
        /// The pending proposal's id, if one is pending.
        pending: Option<u64>,
    },
    /// A proposal told before.
    #[error("proposal {0} was already told")]
    AlreadyTold(u64),
    /// A proposal abandoned before.
    #[error("proposal {id} was abandoned ({reason}); ask for the pending one")]
    Abandoned {
        /// The id.
        id: u64,
        /// Why it was abandoned.
        reason: String,
    },
    /// An outcome that does not fit the proposal or the session.
    #[error("proposal {id}: {problem}")]
    BadOutcome {
        /// The id.
        id: u64,
        /// What is wrong.
        problem: String,
    },
    /// The task or learner could not be set up.
    #[error(transparent)]
    Experiment(#[from] direx_tasks::experiment::ExperimentError),
    /// The learner refused the step.
    #[error(transparent)]
    Core(#[from] direx_core::Error),
    /// A spec whose task or configuration is not the one of the task given with it.
    #[error(
        "the session's spec does not name the task `{task}` it was given, or not its configuration"
    )]
    Mismatch {
        /// The task given.
        task: &'static str,
    },
    /// A step the session's task cannot take, e.g. simulating a robot's trial.
    #[error("{0}")]
    Unsupported(&'static str),
}

/// The result type of sessions.
pub type Result<T, E = SessionError> = std::result::Result<T, E>;

fn store_err(e: rusqlite::Error) -> SessionError {
    SessionError::Store(StoreError::Sql(e))
}

/// Everything a session is created from; stored with it and never changed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SessionSpec {
    /// A registered task's name (`external` for the user's own DMP on the robot).
    pub task: String,
    /// The task's resolved configuration.
    pub config: serde_json::Value,
    /// Read from sessions created before the external task was registered, which kept its
    /// configuration here (and `null` in `config`); never written.
    #[serde(default, skip_serializing)]
    pub external: Option<ExternalConfig>,
    /// The learner.
    pub learner: LearnerKind,
    /// Its settings: the task's preset with the overrides applied.
    pub settings: LearnerSettings,
    /// Master seed.
    pub seed: u64,
    /// Monte Carlo series (a coordinate of every random stream).
    pub series: u64,
}

impl SessionSpec {
    /// A spec for `learner` on `experiment` with the task's preset settings, seed 1 and
    /// series 0 (set the fields to change them).
    pub fn new(experiment: &Instance, learner: LearnerKind) -> Self {
        Self {
            task: experiment.name().to_owned(),
            config: experiment.config_json(),
            external: None,
            learner,
            settings: experiment.preset(learner),
            seed: 1,
            series: 0,
        }
    }
}

/// What [`Session::status`] reports.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Status {
    /// The task.
    pub task: String,
    /// The learner.
    pub learner: String,
    /// Trials told so far.
    pub trials: usize,
    /// The iteration the next proposal belongs to (1-based).
    pub iteration: usize,
    /// The lowest total cost told so far, or null.
    pub best_cost: Option<f64>,
    /// The iteration of the switch from directed to random exploration, or null.
    pub switch_iteration: Option<usize>,
    /// The pending proposal's id, or null.
    pub pending: Option<u64>,
    /// Proposals abandoned so far.
    pub abandoned: usize,
    /// The noiseless cost of the current policy after the last trial (simulated tasks).
    pub policy_cost: Option<f64>,
    /// The signals `tell` takes for directed exploration, with their columns.
    pub signals: Vec<SignalNeed>,
}

/// What [`Session::tell`] reports.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Told {
    /// The proposal's id.
    pub id: u64,
    /// Its total cost C.
    pub total: f64,
    /// Whether it completed its iteration (θ_{i+1} is now current).
    pub iteration_done: bool,
    /// The noiseless cost of the policy after it (simulated tasks), or null.
    pub policy_cost: Option<f64>,
}

/// One told trial as the session recorded it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Record {
    /// Its proposal's id.
    pub id: u64,
    /// Its iteration.
    pub iteration: usize,
    /// How its θ was produced.
    pub exploration: Exploration,
    /// Its total cost C.
    pub total: f64,
    /// The noiseless cost of the policy after it (simulated tasks).
    pub policy_cost: Option<f64>,
}

/// A persistent ask/tell learner (see the [module](self) documentation).
pub struct Session {
    dir: PathBuf,
    conn: Connection,
    spec: SessionSpec,
    experiment: Instance,
    learner: Learner,
    /// The store's revision the in-memory learner reflects; −1 forces a reload.
    revision: i64,
    needs: std::sync::OnceLock<Vec<SignalNeed>>,
}

impl std::fmt::Debug for Session {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Session")
            .field("dir", &self.dir)
            .field("task", &self.spec.task)
            .field("learner", &self.learner)
            .finish_non_exhaustive()
    }
}

/// The task a spec names, built once. A spec stored before the external task was
/// registered (its configuration under `external`, `config` null) is read as that task's.
fn experiment_of(spec: &mut SessionSpec, registry: &Registry) -> Result<Instance> {
    if let Some(legacy) = spec.external.take()
        && spec.config.is_null()
    {
        spec.config = serde_json::to_value(legacy).map_err(|source| StoreError::Json {
            what: "its description",
            source,
        })?;
    }
    let entry = registry.get(&spec.task)?;
    Ok(entry.build(spec.config.clone())?)
}

/// The learner's stored state: its snapshot without the trials and the pending slots,
/// which live in their own rows.
fn state_json(learner: &Learner) -> String {
    serde_json::to_string(&learner.state()).unwrap_or_default()
}

/// The learner as the store holds it, and the revision it reflects.
fn load(conn: &Connection, experiment: &Instance, spec: &SessionSpec) -> Result<(Learner, i64)> {
    let (revision, json) = store::state(conn)?.ok_or(StoreError::NoState)?;
    if let Some(problem) = store::contradiction(conn).map_err(store_err)? {
        return Err(StoreError::Inconsistent(problem).into());
    }
    let mut snap: Snapshot = serde_json::from_str(&json).map_err(|source| StoreError::Json {
        what: "learner state",
        source,
    })?;
    let proposals = store::live_proposals(conn, snap.iteration, spec.series)?;
    let mut told: std::collections::BTreeMap<u64, Outcome> = Default::default();
    let mut history = History::new();
    for row in store::trials(conn)? {
        if row.iteration >= snap.iteration {
            told.insert(row.id, row.outcome);
            continue;
        }
        history.push(Trial {
            id: ProposalId {
                series: spec.series,
                index: row.id,
            },
            iteration: row.iteration,
            total: row.outcome.total(),
            theta: row.theta,
            base: row.base,
            exploration: row.exploration,
            outcome: row.outcome,
        });
    }
    snap.history = history;
    snap.pending = proposals
        .into_iter()
        .map(|proposal| PendingSlot {
            outcome: told.remove(&proposal.id.index),
            proposal,
        })
        .collect();
    Ok((restore(experiment, spec, snap)?, revision))
}

/// How old a staging database must be before `create` takes it for the remains of a
/// killed `session new` (which takes milliseconds) and removes it.
const STALE_STAGING: std::time::Duration = std::time::Duration::from_secs(600);

/// Removes the staging databases (and their journals) that a `session new` killed with
/// SIGKILL left in `dir`: those older than [`STALE_STAGING`]. A process that is creating
/// one now is never disturbed.
fn remove_stale_staging(dir: &Path) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for entry in entries.flatten() {
        let name = entry.file_name();
        let name = name.to_string_lossy();
        let staging = name.starts_with(".direx-")
            && [DATABASE, "-journal", "-wal", "-shm"]
                .iter()
                .any(|end| name.ends_with(end))
            && name.contains(DATABASE);
        let old = entry
            .metadata()
            .ok()
            .filter(std::fs::Metadata::is_file)
            .and_then(|m| m.modified().ok())
            .and_then(|t| t.elapsed().ok())
            .is_some_and(|age| age > STALE_STAGING);
        if staging && old {
            let _ = std::fs::remove_file(entry.path());
        }
    }
}

/// The session's learner assembled afresh from its spec and set to `snapshot`.
fn restore(experiment: &Instance, spec: &SessionSpec, snapshot: Snapshot) -> Result<Learner> {
    let fresh = assemble(
        experiment,
        spec.learner,
        &spec.settings,
        spec.seed,
        spec.series,
    )?;
    Ok(fresh.restored(snapshot)?)
}

/// [`begin_step`] on a session's own fields: `begin!(self)` for a step that writes (the
/// write lock first), `begin!(self, read)` for one that only reads.
macro_rules! begin {
    ($s:ident) => {
        begin!($s, TransactionBehavior::Immediate)
    };
    ($s:ident, read) => {
        begin!($s, TransactionBehavior::Deferred)
    };
    ($s:ident, $behavior:expr) => {
        begin_step(
            &mut $s.conn,
            &mut $s.learner,
            &mut $s.revision,
            &$s.experiment,
            &$s.spec,
            $behavior,
        )
    };
}

impl Session {
    /// Creates a session in `dir` (created if missing) for a task of the built-in registry.
    pub fn create(dir: &Path, spec: SessionSpec) -> Result<Session> {
        Self::create_with(dir, spec, &Registry::builtin())
    }

    /// [`create`](Self::create) with the tasks of `registry`.
    pub fn create_with(dir: &Path, mut spec: SessionSpec, registry: &Registry) -> Result<Session> {
        let experiment = experiment_of(&mut spec, registry)?;
        Self::create_from(dir, spec, experiment)
    }

    /// [`create`](Self::create) on a task already built from the spec's task and
    /// configuration (so it is built once); a spec that names another task or
    /// configuration is refused.
    pub fn create_from(dir: &Path, spec: SessionSpec, experiment: Instance) -> Result<Session> {
        if spec.task != experiment.name() || spec.config != experiment.config_json() {
            return Err(SessionError::Mismatch {
                task: experiment.name(),
            });
        }
        let learner = assemble(
            &experiment,
            spec.learner,
            &spec.settings,
            spec.seed,
            spec.series,
        )?;
        std::fs::create_dir_all(dir).map_err(|source| StoreError::Io {
            path: dir.to_owned(),
            source,
        })?;
        let path = dir.join(DATABASE);
        if path.exists() {
            return Err(SessionError::Exists(dir.to_owned()));
        }
        // Built under a temporary name and linked into place complete, so a crash during
        // creation leaves no half-made session, and of two processes creating the same
        // session one gets `Exists` (a hard link, unlike a rename, never replaces a file).
        remove_stale_staging(dir);
        // An empty file created exclusively under an unpredictable name (SQLite builds the
        // database in it); removed below, or by the command line's signal handler.
        let temp = crate::io::staging_file(dir, DATABASE).map_err(|source| StoreError::Io {
            path: path.clone(),
            source,
        })?;
        let result = (|| -> Result<()> {
            let mut conn = store::connect(&temp, true).map_err(store_err)?;
            store::migrate(&mut conn, SCHEMA_VERSION).map_err(store_err)?;
            let tx = conn
                .transaction_with_behavior(TransactionBehavior::Immediate)
                .map_err(store_err)?;
            let text = serde_json::to_string(&spec).map_err(|source| StoreError::Json {
                what: "its description",
                source,
            })?;
            tx.execute("INSERT INTO session (id, spec) VALUES (1, ?1)", [text])
                .map_err(store_err)?;
            store::write_state(&tx, 0, &state_json(&learner)).map_err(store_err)?;
            tx.commit().map_err(store_err)?;
            // Back to a single file before the rename: the WAL must not be left behind.
            conn.pragma_update(None, "journal_mode", "DELETE")
                .map_err(store_err)?;
            drop(conn);
            std::fs::hard_link(&temp, &path).map_err(|e| {
                if e.kind() == std::io::ErrorKind::AlreadyExists {
                    SessionError::Exists(dir.to_owned())
                } else {
                    SessionError::Store(StoreError::Io {
                        path: path.clone(),
                        source: e,
                    })
                }
            })?;
            // The new directory entry itself must survive a power cut.
            if let Ok(d) = std::fs::File::open(dir) {
                let _ = d.sync_all();
            }
            Ok(())
        })();
        crate::io::forget_staging_file(&temp);
        drop(temp);
        result?;
        let conn = store::connect(&path, false).map_err(store_err)?;
        // The learner just written is the stored one: no reload.
        Ok(Self::assembled(dir, conn, spec, experiment, learner, 0))
    }

    /// Opens the session in `dir` (built-in registry) and rebuilds its learner.
    pub fn open(dir: &Path) -> Result<Session> {
        Self::open_with(dir, &Registry::builtin())
    }

    /// [`open`](Self::open) with the tasks of `registry`.
    pub fn open_with(dir: &Path, registry: &Registry) -> Result<Session> {
        let path = dir.join(DATABASE);
        if !path.is_file() {
            return Err(SessionError::NotASession(dir.to_owned()));
        }
        remove_stale_staging(dir);
        let raw = store::open_raw(&path, false).map_err(store_err)?;
        let found = store::version(&raw).map_err(store_err)?;
        if found > SCHEMA_VERSION {
            return Err(SessionError::NewerSchema {
                found,
                supported: SCHEMA_VERSION,
            });
        }
        if !store::is_direx(&raw).map_err(store_err)? {
            return Err(SessionError::ForeignStore(path));
        }
        let mut conn = store::configure(raw).map_err(store_err)?;
        store::migrate(&mut conn, SCHEMA_VERSION).map_err(store_err)?;
        let text: String = conn
            .query_row("SELECT spec FROM session WHERE id = 1", [], |r| r.get(0))
            .map_err(store_err)?;
        let mut spec: SessionSpec =
            serde_json::from_str(&text).map_err(|source| StoreError::Json {
                what: "its description",
                source,
            })?;
        let experiment = experiment_of(&mut spec, registry)?;
        Self::attach(dir, conn, spec, experiment)
    }

    /// The session over the connection `conn` to its database, its learner loaded.
    fn attach(
        dir: &Path,
        mut conn: Connection,
        spec: SessionSpec,
        experiment: Instance,
    ) -> Result<Session> {
        let (learner, revision) = {
            let tx = conn.transaction().map_err(store_err)?;
            let loaded = load(&tx, &experiment, &spec)?;
            tx.commit().map_err(store_err)?;
            loaded
        };
        Ok(Self::assembled(
            dir, conn, spec, experiment, learner, revision,
        ))
    }

    /// The session of its parts, its learner as of store revision `revision`.
    fn assembled(
        dir: &Path,
        conn: Connection,
        spec: SessionSpec,
        experiment: Instance,
        learner: Learner,
        revision: i64,
    ) -> Session {
        Session {
            dir: dir.to_owned(),
            conn,
            spec,
            experiment,
            learner,
            revision,
            needs: Default::default(),
        }
    }

    /// What the session was created from.
    pub fn spec(&self) -> &SessionSpec {
        &self.spec
    }

    /// The learner as of the last step this process saw.
    pub fn learner(&self) -> &Learner {
        &self.learner
    }

    /// The store revision this handle's learner reflects: 0 when created, one more for
    /// every committed step (ask, tell, abandon, by any process); −1 after a step that
    /// failed, so that the next step reloads the learner from the store. A handle whose
    /// revision differs from the store's reloads before its next step.
    pub fn revision(&self) -> i64 {
        self.revision
    }

    /// The session's directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The pending proposal, if any, as of the store now (nothing is written).
    pub fn pending(&mut self) -> Result<Option<Proposal>> {
        let (tx, _) = begin!(self, read)?;
        drop(tx);
        Ok(self.learner.pending().first().map(|p| (*p).clone()))
    }

    /// Proposal `id` if it is the pending one, else why not: already told, abandoned,
    /// never issued, or not pending (naming the pending one). Nothing is written.
    pub fn pending_for(&mut self, id: u64) -> Result<Proposal> {
        let (tx, _) = begin!(self, read)?;
        still_pending(&tx, id)?;
        drop(tx);
        pending_proposal(&self.learner, id)
    }

    /// The pending proposal, or a new one: one transaction.
    pub fn ask(&mut self) -> Result<Proposal> {
        let (tx, revision) = begin!(self)?;
        if let Some(p) = self.learner.pending().first() {
            return Ok((*p).clone());
        }
        let proposal = self.learner.ask()?;
        let written = store::insert_proposal(&tx, &proposal)
            .and_then(|()| store::write_state(&tx, revision + 1, &state_json(&self.learner)))
            .and_then(|()| tx.commit());
        self.settle(written, revision)?;
        Ok(proposal)
    }

    /// After a step's writes: the new revision, or a reload forced on the next step.
    fn settle(&mut self, written: rusqlite::Result<()>, revision: i64) -> Result<()> {
        match written {
            Ok(()) => {
                self.revision = revision + 1;
                Ok(())
            }
            Err(e) => {
                self.revision = -1;
                Err(store_err(e))
            }
        }
    }

    /// The signals `tell` takes, with their columns, as the task declares them.
    pub fn signals(&self) -> &[SignalNeed] {
        self.needs.get_or_init(|| self.experiment.signals())
    }

    /// The path a robot trial's signed error is measured against, when the task tracks one
    /// (an external session learning the shape: θ₁'s plan, the user's DMP as fitted).
    pub fn reference(&self) -> Option<direx_core::Plan> {
        self.experiment.reference()
    }

    /// The task the session learns on, built once when the session was opened.
    pub fn experiment(&self) -> &Instance {
        &self.experiment
    }

    /// Records what executing proposal `id` produced: one transaction. An unknown,
    /// abandoned or already told id, or an outcome that does not fit, is an error and
    /// writes nothing.
    pub fn tell(&mut self, id: u64, outcome: Outcome) -> Result<Told> {
        let needs = self.signals().to_vec();
        let (tx, revision) = begin!(self)?;
        still_pending(&tx, id)?;
        let proposal = pending_proposal(&self.learner, id)?;
        let outcome = prepare(self.experiment.on_robot(), &needs, &proposal, outcome)?;
        let base = self.learner.theta().clone();
        let told = match self.learner.tell(proposal.id, outcome.clone()) {
            Ok(told) => told,
            Err(e) => {
                self.revision = -1;
                return Err(e.into());
            }
        };
        // The learner's next step must be able to use what was told (the ILC error a
        // directed explorer needs, a phase stamp per cost step for PI²): make the next
        // proposal and discard it before anything is written, so a tell that would wedge
        // the session is refused.
        if let Err(e) = self.learner.check_next_ask() {
            self.revision = -1;
            return Err(SessionError::BadOutcome {
                id,
                problem: format!("the learner could not use it: {e}"),
            });
        }
        let policy_cost = if self.experiment.on_robot() {
            None
        } else {
            match self.learner.evaluate() {
                Ok(o) => Some(o.total()),
                Err(e) => {
                    self.revision = -1;
                    return Err(e.into());
                }
            }
        };
        let written =
            store::insert_trial(&tx, id, proposal.iteration, &base, &outcome, policy_cost)
                .and_then(|()| store::write_state(&tx, revision + 1, &state_json(&self.learner)))
                .and_then(|()| tx.commit());
        self.settle(written, revision)?;
        Ok(Told {
            id,
            total: told.total,
            iteration_done: told.iteration_done,
            policy_cost,
        })
    }

    /// Gives up the pending proposal `id` for good, recording `reason`; the next `ask`
    /// proposes afresh. One transaction.
    pub fn abandon(&mut self, id: u64, reason: &str) -> Result<()> {
        let (tx, revision) = begin!(self)?;
        still_pending(&tx, id)?;
        self.learner.abandon(ProposalId {
            series: self.spec.series,
            index: id,
        })?;
        let written = tx
            .execute(
                "UPDATE proposals SET status = 'abandoned', reason = ?2 WHERE id = ?1",
                rusqlite::params![id as i64, reason],
            )
            .map(|_| ())
            .and_then(|()| store::write_state(&tx, revision + 1, &state_json(&self.learner)))
            .and_then(|()| tx.commit());
        self.settle(written, revision)
    }

    /// Where the session stands, as of the store now.
    pub fn status(&mut self) -> Result<Status> {
        let (tx, _) = begin!(self, read)?;
        let abandoned: i64 = tx
            .query_row(
                "SELECT count(*) FROM proposals WHERE status = 'abandoned'",
                [],
                |r| r.get(0),
            )
            .map_err(store_err)?;
        let policy_cost: Option<f64> = tx
            .query_row(
                "SELECT policy_cost FROM trials ORDER BY id DESC LIMIT 1",
                [],
                |r| r.get(0),
            )
            .optional()
            .map_err(store_err)?
            .flatten();
        drop(tx);
        // The history, and the told slots of the current iteration that have not entered it.
        let history = self.learner.history();
        let snapshot_told: Vec<f64> = self
            .learner
            .told_pending()
            .iter()
            .map(|o| o.total())
            .collect();
        let told = history.len() + snapshot_told.len();
        let best = history
            .best_total()
            .into_iter()
            .chain(snapshot_told)
            .min_by(f64::total_cmp);
        Ok(Status {
            task: self.spec.task.clone(),
            learner: self.spec.learner.name().into(),
            trials: told,
            iteration: self.learner.iteration(),
            best_cost: best,
            switch_iteration: self.learner.history().switch_iteration(),
            pending: self.learner.pending().first().map(|p| p.id.index),
            abandoned: abandoned as usize,
            policy_cost,
            signals: self.signals().to_vec(),
        })
    }

    /// Every told trial, in the order told.
    pub fn records(&self) -> Result<Vec<Record>> {
        Ok(store::records(&self.conn)?)
    }

    /// Drives the simulated task through the store for `trials` more trials, each an ask
    /// (the pending proposal first, if any), a rollout and a tell, committed as it goes;
    /// `each` sees every tell. A proposal another process told first is not counted. An
    /// external session has no simulation and is refused.
    pub fn run(&mut self, trials: usize, mut each: impl FnMut(&Told)) -> Result<()> {
        if self.experiment.on_robot() {
            return Err(SessionError::Unsupported(
                "this session's trials run on the user's robot: use ask and tell",
            ));
        }
        let task = self.experiment.task();
        let mut done = 0;
        while done < trials {
            let proposal = self.ask()?;
            let mut rng = self.learner.task_rng(&proposal);
            let outcome = task.run(&proposal.plan, &proposal.theta, &mut rng)?;
            match self.tell(proposal.id.index, outcome) {
                Ok(told) => {
                    each(&told);
                    done += 1;
                }
                Err(e) if told_first_elsewhere(&e, proposal.id.index) => {}
                Err(e) => return Err(e),
            }
        }
        Ok(())
    }
}

/// Whether telling proposal `id` failed because another process driving the same session
/// told it first: [`Session::run`] then goes on from where the store now stands.
fn told_first_elsewhere(e: &SessionError, id: u64) -> bool {
    matches!(e, SessionError::AlreadyTold(told) if *told == id)
}

/// Checks an outcome told for `proposal` against the session, filling the phase
/// stamps from the plan when there is one cost per plan sample and none were given.
fn prepare(
    on_robot: bool,
    needs: &[SignalNeed],
    proposal: &Proposal,
    mut outcome: Outcome,
) -> Result<Outcome> {
    let id = proposal.id.index;
    let bad = |problem: String| SessionError::BadOutcome { id, problem };
    let samples = proposal.plan.len();
    if on_robot && outcome.costs.len() != samples {
        return Err(bad(format!(
            "{} costs for a plan of {samples} samples (give one per sample)",
            outcome.costs.len()
        )));
    }
    if outcome.phase.is_empty() && outcome.costs.len() == samples {
        outcome.phase = proposal.plan.phase.clone();
    }
    for (name, s) in &outcome.signals {
        let Some(need) = needs.iter().find(|n| &n.name == name) else {
            let known: Vec<&str> = needs.iter().map(|n| n.name.as_str()).collect();
            return Err(bad(format!(
                "unknown signal `{name}` (this session takes: {})",
                if known.is_empty() {
                    "none".to_owned()
                } else {
                    known.join(", ")
                }
            )));
        };
        if s.dim() != need.columns {
            return Err(bad(format!(
                "signal `{name}` has {} columns, expected {}",
                s.dim(),
                need.columns
            )));
        }
        if on_robot && s.len() != samples {
            return Err(bad(format!(
                "signal `{name}` has {} rows for a plan of {samples} samples",
                s.len()
            )));
        }
    }
    outcome.check().map_err(|p| bad(p.to_string()))?;
    // The next directed proposal is computed from this trial's signals: a directed trial
    // told without them would leave ILC nothing to learn from.
    if proposal.exploration == Exploration::Directed
        && let Some(need) = needs
            .iter()
            .find(|n| !outcome.signals.contains_key(&n.name))
    {
        return Err(bad(format!(
            "a directed trial needs signal `{}` ({} column(s): {}); tell it with --signal {}=FILE",
            need.name, need.columns, need.meaning, need.name
        )));
    }
    Ok(outcome)
}

/// The learner's pending proposal `id`, or `NotPending` naming the one that is pending.
fn pending_proposal(learner: &Learner, id: u64) -> Result<Proposal> {
    let pending = learner.pending();
    pending
        .iter()
        .find(|p| p.id.index == id)
        .map(|p| (*p).clone())
        .ok_or_else(|| SessionError::NotPending {
            id,
            pending: pending.first().map(|p| p.id.index),
        })
}

/// That proposal `id` exists and is neither told nor abandoned.
fn still_pending(conn: &Connection, id: u64) -> Result<()> {
    match store::proposal_status(conn, id)? {
        None => Err(SessionError::UnknownId(id)),
        Some((status, _)) if status == "told" => Err(SessionError::AlreadyTold(id)),
        Some((status, reason)) if status == "abandoned" => Err(SessionError::Abandoned {
            id,
            reason: direx_policies::limits::echo(&reason.unwrap_or_default())
                .escape_debug()
                .to_string(),
        }),
        Some(_) => Ok(()),
    }
}

/// Starts a step: a transaction (`Immediate` takes the write lock at once, for steps that
/// write), and the learner brought up to date with the store if another process changed
/// it (split borrows, so the transaction and the learner can be used side by side).
fn begin_step<'c>(
    conn: &'c mut Connection,
    learner: &mut Learner,
    current: &mut i64,
    experiment: &Instance,
    spec: &SessionSpec,
    behavior: TransactionBehavior,
) -> Result<(rusqlite::Transaction<'c>, i64)> {
    let tx = conn
        .transaction_with_behavior(behavior)
        .map_err(store_err)?;
    let revision = store::revision(&tx)?;
    if revision != *current {
        let (fresh, revision) = load(&tx, experiment, spec)?;
        *learner = fresh;
        *current = revision;
    }
    Ok((tx, revision))
}

#[cfg(test)]
mod tests {
    use super::{SessionError, told_first_elsewhere};

    #[test]
    fn only_the_same_proposal_told_first_elsewhere_lets_run_go_on() {
        assert!(told_first_elsewhere(&SessionError::AlreadyTold(3), 3));
        assert!(!told_first_elsewhere(&SessionError::AlreadyTold(2), 3));
        assert!(!told_first_elsewhere(&SessionError::UnknownId(3), 3));
    }
}
