//! The SQLite store behind a session: its schema, its migrations and the row codecs.
//!
//! The database is the journal: every ask, tell and abandon is one `BEGIN IMMEDIATE`
//! transaction in WAL mode with `synchronous = FULL`, so a crash or a power cut leaves
//! either the whole step or none of it. Vectors are stored as little-endian f64 blobs
//! (exact, and fast to read back when a long session is opened); everything else is
//! columns or JSON text. The schema version is SQLite's `user_version`.

use direx_core::{CostPart, Exploration, Outcome, Params, Plan, Proposal, ProposalId, Signal};
use nalgebra::DMatrix;
use rusqlite::{Connection, OptionalExtension, Transaction, params};

/// The schema version this build writes; a database of a newer version is refused.
pub const SCHEMA_VERSION: i64 = 2;

/// The migrations, in order: entry v−1 takes a database from version v−1 to v.
pub(crate) const MIGRATIONS: [&str; 2] = [
    // 1: the session's description, the learner's state, proposals, trials, signals.
    "CREATE TABLE session (
         id INTEGER PRIMARY KEY CHECK (id = 1),
         spec TEXT NOT NULL
     );
     CREATE TABLE state (
         id INTEGER PRIMARY KEY CHECK (id = 1),
         revision INTEGER NOT NULL,
         learner TEXT NOT NULL
     );
     CREATE TABLE proposals (
         id INTEGER PRIMARY KEY,
         iteration INTEGER NOT NULL,
         slot INTEGER NOT NULL,
         attempt INTEGER NOT NULL,
         exploration TEXT NOT NULL,
         status TEXT NOT NULL CHECK (status IN ('pending', 'told', 'abandoned')),
         reason TEXT,
         theta BLOB NOT NULL,
         plan_time BLOB NOT NULL,
         plan_phase BLOB NOT NULL,
         plan_position BLOB NOT NULL,
         plan_velocity BLOB NOT NULL,
         plan_acceleration BLOB NOT NULL
     );
     CREATE INDEX proposals_iteration ON proposals (iteration);
     CREATE INDEX proposals_status ON proposals (status);
     CREATE TABLE trials (
         id INTEGER PRIMARY KEY REFERENCES proposals(id),
         iteration INTEGER NOT NULL,
         base BLOB NOT NULL,
         total REAL NOT NULL,
         costs BLOB NOT NULL,
         terminal REAL NOT NULL,
         phase BLOB NOT NULL,
         parts TEXT NOT NULL
     );
     CREATE TABLE signals (
         trial INTEGER NOT NULL REFERENCES trials(id),
         name TEXT NOT NULL,
         cols INTEGER NOT NULL,
         stamps BLOB NOT NULL,
         vals BLOB NOT NULL,
         PRIMARY KEY (trial, name)
     );",
    // 2: the noiseless evaluation of the policy after each trial (simulated tasks).
    "ALTER TABLE trials ADD COLUMN policy_cost REAL;",
];

/// Why the session store failed: SQLite itself, or a database that is not a well-formed
/// session (each case names what is wrong).
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum StoreError {
    /// SQLite refused or failed (busy past the timeout, not a database, corrupted,
    /// read-only, …).
    #[error("{}", sql_message(.0))]
    Sql(#[from] rusqlite::Error),
    /// A stored vector whose bytes are not whole f64s.
    #[error("the session database is corrupted: {what} holds {bytes} bytes, not whole f64s")]
    Blob {
        /// Which vector.
        what: &'static str,
        /// Its length in bytes.
        bytes: usize,
    },
    /// A stored matrix whose values do not fill its rows.
    #[error("the session database is corrupted: {what} has {values} values for {rows} rows")]
    Rows {
        /// Which matrix.
        what: &'static str,
        /// Values stored.
        values: usize,
        /// Rows it should have.
        rows: usize,
    },
    /// A stored signal whose values do not fill its stamps × columns.
    #[error(
        "the session database is corrupted: signal `{name}` of trial {trial} has {values} values for {stamps} stamps × {columns}"
    )]
    Signal {
        /// The signal's name.
        name: String,
        /// The trial.
        trial: i64,
        /// Values stored.
        values: usize,
        /// Stamps stored.
        stamps: usize,
        /// Columns stored.
        columns: i64,
    },
    /// An exploration kind this build does not know.
    #[error("the session database is corrupted: unknown exploration `{0}`")]
    Exploration(String),
    /// A stored JSON document that does not parse.
    #[error("the session database is corrupted: {what}: {source}")]
    Json {
        /// Which document.
        what: &'static str,
        /// Why it does not parse.
        #[source]
        source: serde_json::Error,
    },
    /// The database holds no learner state.
    #[error("the session database has no learner state")]
    NoState,
    /// Rows that contradict each other (written by hand or by a foreign tool): the
    /// session is refused rather than driven in circles.
    #[error("the session database is inconsistent: {0}")]
    Inconsistent(String),
    /// A file of the session directory could not be created or linked.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: std::path::PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
}

/// Why SQLite failed, in the words a user at the robot needs.
pub(crate) fn sql_message(e: &rusqlite::Error) -> String {
    use rusqlite::ErrorCode;
    match e.sqlite_error_code() {
        Some(ErrorCode::DatabaseBusy) | Some(ErrorCode::DatabaseLocked) => {
            "the session is busy: another process kept it locked past the 5 s busy timeout".into()
        }
        Some(ErrorCode::NotADatabase) => "the session database is not an SQLite database".into(),
        Some(ErrorCode::DatabaseCorrupt) => {
            "the session database is corrupted (truncated or overwritten)".into()
        }
        Some(ErrorCode::ReadOnly) => "the session database is read-only".into(),
        Some(ErrorCode::CannotOpen) => "the session database cannot be opened".into(),
        _ => format!("session database: {e}"),
    }
}

/// Opens the connection with the session's pragmas: WAL, full sync, a busy timeout.
pub(crate) fn connect(path: &std::path::Path, create: bool) -> rusqlite::Result<Connection> {
    configure(open_raw(path, create)?)
}

/// A connection to the database at `path` (created if `create`) with nothing changed in it.
pub(crate) fn open_raw(path: &std::path::Path, create: bool) -> rusqlite::Result<Connection> {
    use rusqlite::OpenFlags;
    let mut flags = OpenFlags::SQLITE_OPEN_READ_WRITE | OpenFlags::SQLITE_OPEN_NO_MUTEX;
    if create {
        flags |= OpenFlags::SQLITE_OPEN_CREATE;
    }
    let conn = Connection::open_with_flags(path, flags)?;
    conn.busy_timeout(std::time::Duration::from_secs(5))?;
    Ok(conn)
}

/// Whether the database is a direx store (a schema version and the `session` table),
/// read without writing anything: a foreign or empty file is refused as it is.
pub(crate) fn is_direx(conn: &Connection) -> rusqlite::Result<bool> {
    let tables: i64 = conn.query_row(
        "SELECT count(*) FROM sqlite_master WHERE type = 'table' AND name = 'session'",
        [],
        |r| r.get(0),
    )?;
    Ok(tables == 1 && version(conn)? >= 1)
}

/// Sets the store's modes (WAL, full sync, foreign keys) on a connection to a direx store.
pub(crate) fn configure(conn: Connection) -> rusqlite::Result<Connection> {
    conn.pragma_update(None, "journal_mode", "WAL")?;
    conn.pragma_update(None, "synchronous", "FULL")?;
    conn.pragma_update(None, "foreign_keys", "ON")?;
    Ok(conn)
}

/// The first contradiction between the proposals and the trials, if any: a proposal
/// marked told without its trial row, or a trial of a proposal not marked told.
pub(crate) fn contradiction(conn: &Connection) -> rusqlite::Result<Option<String>> {
    let told_without_trial: Option<i64> = conn
        .query_row(
            "SELECT p.id FROM proposals p LEFT JOIN trials t ON t.id = p.id
             WHERE p.status = 'told' AND t.id IS NULL ORDER BY p.id LIMIT 1",
            [],
            |r| r.get(0),
        )
        .optional()?;
    if let Some(id) = told_without_trial {
        return Ok(Some(format!(
            "proposal {id} is marked told but has no trial row"
        )));
    }
    let trial_not_told: Option<i64> = conn
        .query_row(
            "SELECT t.id FROM trials t JOIN proposals p ON p.id = t.id
             WHERE p.status != 'told' ORDER BY t.id LIMIT 1",
            [],
            |r| r.get(0),
        )
        .optional()?;
    Ok(trial_not_told.map(|id| format!("trial {id} belongs to a proposal not marked told")))
}

/// The database's schema version.
pub(crate) fn version(conn: &Connection) -> rusqlite::Result<i64> {
    conn.pragma_query_value(None, "user_version", |r| r.get(0))
}

/// Applies the migrations from the database's version up to `target`, each with its
/// version bump in one transaction.
pub(crate) fn migrate(conn: &mut Connection, target: i64) -> rusqlite::Result<()> {
    let mut v = version(conn)?;
    while v < target {
        let tx = conn.transaction_with_behavior(rusqlite::TransactionBehavior::Immediate)?;
        // Another process may have migrated meanwhile.
        let now = version(&tx)?;
        if now == v {
            tx.execute_batch(MIGRATIONS[v as usize])?;
            tx.pragma_update(None, "user_version", v + 1)?;
        }
        tx.commit()?;
        v = version(conn)?;
    }
    Ok(())
}

/// f64s as little-endian bytes.
pub(crate) fn blob(values: &[f64]) -> Vec<u8> {
    let mut out = Vec::with_capacity(values.len() * 8);
    for v in values {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out
}

/// Little-endian bytes as f64s, or why they are not.
pub(crate) fn floats(bytes: &[u8], what: &'static str) -> Result<Vec<f64>, StoreError> {
    if !bytes.len().is_multiple_of(8) {
        return Err(StoreError::Blob {
            what,
            bytes: bytes.len(),
        });
    }
    Ok(bytes
        .chunks_exact(8)
        .map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes")))
        .collect())
}

/// A samples × columns matrix from its column-major blob.
fn matrix(bytes: &[u8], rows: usize, what: &'static str) -> Result<DMatrix<f64>, StoreError> {
    let v = floats(bytes, what)?;
    if rows == 0 || !v.len().is_multiple_of(rows) {
        if v.is_empty() {
            return Ok(DMatrix::zeros(rows, 0));
        }
        return Err(StoreError::Rows {
            what,
            values: v.len(),
            rows,
        });
    }
    Ok(DMatrix::from_vec(rows, v.len() / rows, v))
}

fn exploration_of(name: &str) -> Result<Exploration, StoreError> {
    [
        Exploration::Directed,
        Exploration::Random,
        Exploration::Exploit,
    ]
    .into_iter()
    .find(|e| e.name() == name)
    .ok_or_else(|| StoreError::Exploration(name.to_owned()))
}

pub(crate) fn insert_proposal(
    tx: &Transaction<'_>,
    p: &direx_core::Proposal,
) -> rusqlite::Result<()> {
    tx.execute(
        "INSERT INTO proposals (id, iteration, slot, attempt, exploration, theta, plan_time,
             plan_phase, plan_position, plan_velocity, plan_acceleration, status)
         VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, 'pending')",
        params![
            p.id.index as i64,
            p.iteration as i64,
            p.slot as i64,
            p.attempt as i64,
            p.exploration.name(),
            blob(p.theta.as_slice()),
            blob(&p.plan.time),
            blob(&p.plan.phase),
            blob(p.plan.position.as_slice()),
            blob(p.plan.velocity.as_slice()),
            blob(p.plan.acceleration.as_slice()),
        ],
    )?;
    Ok(())
}

/// The proposals of `iteration` that are not abandoned, in id order, as series `series`
/// issued them.
pub(crate) fn live_proposals(
    conn: &Connection,
    iteration: usize,
    series: u64,
) -> Result<Vec<Proposal>, StoreError> {
    let mut stmt = conn.prepare_cached(
        "SELECT id, iteration, slot, attempt, exploration, theta, plan_time, plan_phase,
                 plan_position, plan_velocity, plan_acceleration
             FROM proposals WHERE iteration = ?1 AND status != 'abandoned' ORDER BY id",
    )?;
    let rows = stmt.query_map([iteration as i64], |r| {
        Ok((
            r.get::<_, i64>(0)?,
            r.get::<_, i64>(1)?,
            r.get::<_, i64>(2)?,
            r.get::<_, i64>(3)?,
            r.get::<_, String>(4)?,
            r.get::<_, Vec<u8>>(5)?,
            r.get::<_, Vec<u8>>(6)?,
            r.get::<_, Vec<u8>>(7)?,
            r.get::<_, Vec<u8>>(8)?,
            r.get::<_, Vec<u8>>(9)?,
            r.get::<_, Vec<u8>>(10)?,
        ))
    })?;
    let mut out = Vec::new();
    for row in rows {
        let (id, it, slot, attempt, expl, theta, time, phase, pos, vel, acc) = row?;
        let time = floats(&time, "plan time")?;
        let n = time.len();
        out.push(Proposal {
            id: ProposalId {
                series,
                index: id as u64,
            },
            iteration: it as usize,
            slot: slot as usize,
            attempt: attempt as u64,
            exploration: exploration_of(&expl)?,
            theta: Params::from_vec(floats(&theta, "theta")?),
            plan: Plan {
                phase: floats(&phase, "plan phase")?,
                position: matrix(&pos, n, "plan positions")?,
                velocity: matrix(&vel, n, "plan velocities")?,
                acceleration: matrix(&acc, n, "plan accelerations")?,
                time,
            },
        });
    }
    Ok(out)
}

/// A told trial as stored.
#[derive(Debug, Clone)]
pub(crate) struct TrialRow {
    pub id: u64,
    pub iteration: usize,
    pub theta: Params,
    pub exploration: Exploration,
    pub base: Params,
    pub outcome: Outcome,
}

pub(crate) fn insert_trial(
    tx: &Transaction<'_>,
    id: u64,
    iteration: usize,
    base: &Params,
    outcome: &Outcome,
    policy_cost: Option<f64>,
) -> rusqlite::Result<()> {
    let parts = serde_json::to_string(&outcome.parts).unwrap_or_else(|_| "[]".into());
    tx.execute(
        "INSERT INTO trials (id, iteration, base, total, costs, terminal, phase, parts, policy_cost)
         VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9)",
        params![
            id as i64,
            iteration as i64,
            blob(base.as_slice()),
            outcome.total(),
            blob(&outcome.costs),
            outcome.terminal,
            blob(&outcome.phase),
            parts,
            policy_cost,
        ],
    )?;
    let mut stmt = tx.prepare_cached(
        "INSERT INTO signals (trial, name, cols, stamps, vals) VALUES (?1, ?2, ?3, ?4, ?5)",
    )?;
    for (name, s) in &outcome.signals {
        stmt.execute(params![
            id as i64,
            name,
            s.values.ncols() as i64,
            blob(&s.stamps),
            blob(s.values.as_slice()),
        ])?;
    }
    tx.execute(
        "UPDATE proposals SET status = 'told' WHERE id = ?1",
        [id as i64],
    )?;
    Ok(())
}

/// Every told trial, in id order, with its signals.
pub(crate) fn trials(conn: &Connection) -> Result<Vec<TrialRow>, StoreError> {
    let mut signals: std::collections::BTreeMap<u64, Vec<(String, Signal)>> = Default::default();
    {
        let mut stmt = conn.prepare_cached(
            "SELECT trial, name, cols, stamps, vals FROM signals ORDER BY trial, name",
        )?;
        let rows = stmt.query_map([], |r| {
            Ok((
                r.get::<_, i64>(0)?,
                r.get::<_, String>(1)?,
                r.get::<_, i64>(2)?,
                r.get::<_, Vec<u8>>(3)?,
                r.get::<_, Vec<u8>>(4)?,
            ))
        })?;
        for row in rows {
            let (trial, name, cols, stamps, vals) = row?;
            let stamps = floats(&stamps, "signal stamps")?;
            let v = floats(&vals, "signal values")?;
            if cols <= 0 || v.len() != stamps.len() * cols as usize {
                return Err(StoreError::Signal {
                    name,
                    trial,
                    values: v.len(),
                    stamps: stamps.len(),
                    columns: cols,
                });
            }
            let values = DMatrix::from_vec(stamps.len(), cols as usize, v);
            signals
                .entry(trial as u64)
                .or_default()
                .push((name, Signal::new(stamps, values)));
        }
    }
    let mut stmt = conn.prepare_cached(
        "SELECT t.id, t.iteration, t.base, t.costs, t.terminal, t.phase, t.parts, p.theta,
                 p.exploration
             FROM trials t JOIN proposals p ON p.id = t.id ORDER BY t.id",
    )?;
    let rows = stmt.query_map([], |r| {
        Ok((
            r.get::<_, i64>(0)?,
            r.get::<_, i64>(1)?,
            r.get::<_, Vec<u8>>(2)?,
            r.get::<_, Vec<u8>>(3)?,
            r.get::<_, f64>(4)?,
            r.get::<_, Vec<u8>>(5)?,
            r.get::<_, String>(6)?,
            r.get::<_, Vec<u8>>(7)?,
            r.get::<_, String>(8)?,
        ))
    })?;
    let mut out = Vec::new();
    for row in rows {
        let (id, iteration, base, costs, terminal, phase, parts, theta, exploration) = row?;
        let parts: Vec<CostPart> =
            serde_json::from_str(&parts).map_err(|source| StoreError::Json {
                what: "a trial's cost parts",
                source,
            })?;
        let mut outcome = Outcome {
            costs: floats(&costs, "costs")?,
            terminal,
            phase: floats(&phase, "phase")?,
            parts,
            signals: Default::default(),
        };
        for (name, s) in signals.remove(&(id as u64)).unwrap_or_default() {
            outcome.signals.insert(name, s);
        }
        out.push(TrialRow {
            id: id as u64,
            iteration: iteration as usize,
            theta: Params::from_vec(floats(&theta, "theta")?),
            exploration: exploration_of(&exploration)?,
            base: Params::from_vec(floats(&base, "base theta")?),
            outcome,
        });
    }
    Ok(out)
}

/// The stored state row: its revision and the learner's state JSON.
pub(crate) fn state(conn: &Connection) -> Result<Option<(i64, String)>, StoreError> {
    Ok(conn
        .query_row(
            "SELECT revision, learner FROM state WHERE id = 1",
            [],
            |r| Ok((r.get(0)?, r.get(1)?)),
        )
        .optional()?)
}

/// The stored revision alone.
pub(crate) fn revision(conn: &Connection) -> Result<i64, StoreError> {
    Ok(conn.query_row("SELECT revision FROM state WHERE id = 1", [], |r| r.get(0))?)
}

pub(crate) fn write_state(
    tx: &Transaction<'_>,
    revision: i64,
    learner: &str,
) -> rusqlite::Result<()> {
    tx.execute(
        "INSERT INTO state (id, revision, learner) VALUES (1, ?1, ?2)
         ON CONFLICT(id) DO UPDATE SET revision = excluded.revision, learner = excluded.learner",
        params![revision, learner],
    )?;
    Ok(())
}

/// The status of proposal `id` and an abandon's reason, if the proposal exists.
pub(crate) fn proposal_status(
    conn: &Connection,
    id: u64,
) -> Result<Option<(String, Option<String>)>, StoreError> {
    Ok(conn
        .query_row(
            "SELECT status, reason FROM proposals WHERE id = ?1",
            [id as i64],
            |r| Ok((r.get(0)?, r.get(1)?)),
        )
        .optional()?)
}

/// Every told trial's id, iteration, exploration, total and policy cost, in id order.
pub(crate) fn records(conn: &Connection) -> Result<Vec<crate::session::Record>, StoreError> {
    let mut stmt = conn.prepare_cached(
        "SELECT t.id, t.iteration, p.exploration, t.total, t.policy_cost
             FROM trials t JOIN proposals p ON p.id = t.id ORDER BY t.id",
    )?;
    let rows = stmt.query_map([], |r| {
        Ok((
            r.get::<_, i64>(0)?,
            r.get::<_, i64>(1)?,
            r.get::<_, String>(2)?,
            r.get::<_, f64>(3)?,
            r.get::<_, Option<f64>>(4)?,
        ))
    })?;
    let mut out = Vec::new();
    for row in rows {
        let (id, iteration, exploration, total, policy_cost) = row?;
        out.push(crate::session::Record {
            id: id as u64,
            iteration: iteration as usize,
            exploration: exploration_of(&exploration)?,
            total,
            policy_cost,
        });
    }
    Ok(out)
}
