//! SQLite persistence of campaigns: campaigns, individuals, every evaluation, generations with their
//! references, open-loop maps and stored traces. It knows rows, never GP, plants or the JIT: the
//! campaign layer turns its own types into the plain rows defined here.
//!
//! Crash safety: the database runs in WAL mode and every write method is one transaction, so a
//! `kill -9` loses at most the batch being written; SQL is parameterised only. `synchronous=NORMAL`
//! in WAL mode survives a killed process (the requirement); [`Durability::Full`] also
//! survives power loss at the price of an fsync per commit.

mod schema;

use std::io::Write;
use std::path::Path;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use rusqlite::{Connection, OptionalExtension, Row, params};
use serde::{Deserialize, Serialize};
use thiserror::Error;

pub use schema::MIGRATIONS;

/// Errors of the store. SQLite's own errors are wrapped; a row that cannot be read back as the
/// type it was written as is `Corrupt`.
#[derive(Debug, Error)]
pub enum StoreError {
    #[error("database error: {0}")]
    Sqlite(#[from] rusqlite::Error),
    #[error(
        "database schema version {found} is newer than this mlc understands ({known}); use a newer mlc"
    )]
    TooNew { found: i64, known: i64 },
    #[error("no campaign with id {0}")]
    NoCampaign(i64),
    #[error("corrupt row in {table}: {what}")]
    Corrupt { table: &'static str, what: String },
    #[error("JSON encoding failed: {0}")]
    Json(#[from] serde_json::Error),
    #[error("writing the export failed: {0}")]
    Io(#[from] std::io::Error),
}

pub type Result<T> = std::result::Result<T, StoreError>;

/// How hard a commit waits for the disk.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Durability {
    /// WAL + `synchronous=NORMAL`: a committed transaction survives the process being killed.
    #[default]
    Normal,
    /// WAL + `synchronous=FULL`: also survives power loss.
    Full,
}

/// Life cycle of a campaign.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CampaignStatus {
    Created,
    Running,
    Stopped,
    Finished,
    Failed,
}

impl CampaignStatus {
    pub fn as_str(self) -> &'static str {
        match self {
            CampaignStatus::Created => "created",
            CampaignStatus::Running => "running",
            CampaignStatus::Stopped => "stopped",
            CampaignStatus::Finished => "finished",
            CampaignStatus::Failed => "failed",
        }
    }

    pub fn parse(s: &str) -> Option<CampaignStatus> {
        [
            CampaignStatus::Created,
            CampaignStatus::Running,
            CampaignStatus::Stopped,
            CampaignStatus::Finished,
            CampaignStatus::Failed,
        ]
        .into_iter()
        .find(|c| c.as_str() == s)
    }
}

/// What the caller supplies to create a campaign.
#[derive(Clone, Debug)]
pub struct NewCampaign<'a> {
    pub name: &'a str,
    pub config_json: &'a str,
    pub seed: u64,
    /// Version of the code that computes results (independent of git), so a resume can refuse
    /// or warn when the code changed under a campaign.
    pub code_version: &'a str,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CampaignRow {
    pub id: i64,
    pub name: String,
    pub config_json: String,
    #[serde(with = "hex_u64")]
    pub seed: u64,
    pub status: CampaignStatus,
    pub created_ms: i64,
    pub updated_ms: i64,
    pub mlc_version: String,
    pub code_version: String,
    pub message: Option<String>,
}

/// One individual (a law) of a campaign, keyed by its hash.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct IndividualRow {
    #[serde(with = "hex_u64")]
    pub hash: u64,
    pub lisp: String,
    pub depth: u32,
    pub size: u32,
    #[serde(with = "hex_u64_opt")]
    pub parent_a: Option<u64>,
    #[serde(with = "hex_u64_opt")]
    pub parent_b: Option<u64>,
    /// How it was made: "random", "replication", "crossover", "mutation:...", "elitism", ...
    pub operation: String,
    pub first_generation: u32,
}

/// One evaluation of an individual. Metrics a plant does not define are NaN (stored as NULL).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct EvaluationRow {
    #[serde(with = "hex_u64")]
    pub individual: u64,
    pub generation: u32,
    /// Position (appearance) of the individual in the generation.
    pub slot: u32,
    /// 0 for the evaluation every appearance gets, 1, 2, ... for re-evaluations.
    pub repetition: u32,
    #[serde(with = "hex_u64")]
    pub seed: u64,
    /// The cost the optimiser was told (exactly, so a resume tells the same bits).
    pub cost: f64,
    /// The goal's figure of merit (normalised J, or the plant's own cost).
    pub j: f64,
    pub k: f64,
    pub w: f64,
    pub c_mu: f64,
    pub duty: f64,
    pub dominant_hz: f64,
    pub bad: bool,
    pub wall_ns: u64,
    /// Why the evaluation is a bad value, when its evaluator said (a plant program's timeout,
    /// crash, missing or malformed result); `None` otherwise.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub bad_reason: Option<String>,
}

/// A reference measurement (unforced or open-loop) of a generation.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct ReferenceRow {
    #[serde(with = "hex_u64")]
    pub seed: u64,
    pub j: f64,
    pub k: f64,
    pub w: f64,
}

/// The open-loop reference: a forcing (f, dc) and its measurement.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct OpenLoopRefRow {
    pub f: f64,
    pub dc: f64,
    pub measured: ReferenceRow,
}

/// How precise a generation's unforced reference is: the number of unforced runs its estimate
/// averages and the standard errors of that estimate's K and W (NaN when the scatter of single
/// runs is not known yet: one run so far).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct ReferenceUncertainty {
    pub runs: u32,
    pub k_se: f64,
    pub w_se: f64,
}

impl ReferenceUncertainty {
    /// One run whose scatter is unknown.
    pub const SINGLE: ReferenceUncertainty = ReferenceUncertainty {
        runs: 1,
        k_se: f64::NAN,
        w_se: f64::NAN,
    };
}

/// One unforced reference run on one flow condition.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct ReferenceRunRow {
    pub generation: u32,
    /// Index of the run within its generation's measurement.
    pub run: u32,
    /// Index of the flow condition.
    pub condition: u32,
    #[serde(with = "hex_u64")]
    pub seed: u64,
    pub k: f64,
    pub w: f64,
    /// The plant's own cost (verification plants), NaN otherwise.
    pub own: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct GenerationRow {
    pub generation: u32,
    /// The unforced reference this generation's J are normalised by (the estimate of the
    /// campaign's reference policy: one run, the mean of this generation's runs, or of every run
    /// so far).
    pub unforced: ReferenceRow,
    pub unforced_uncertainty: ReferenceUncertainty,
    pub open_loop: Option<OpenLoopRefRow>,
    #[serde(with = "hex_u64_opt")]
    pub best: Option<u64>,
    pub best_j: f64,
    pub statistics_json: Option<String>,
    pub complete: bool,
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct OpenLoopPointRow {
    pub f: f64,
    pub dc: f64,
    #[serde(with = "hex_u64")]
    pub seed: u64,
    /// The goal's J at this point.
    pub j: f64,
    pub j_k: f64,
    pub j_w: f64,
    pub k: f64,
    pub w: f64,
    pub c_mu: f64,
}

/// Which evaluation a stored trace belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TraceRole {
    Unforced,
    OpenLoop,
    Best,
}

impl TraceRole {
    pub fn as_str(self) -> &'static str {
        match self {
            TraceRole::Unforced => "unforced",
            TraceRole::OpenLoop => "open_loop",
            TraceRole::Best => "best",
        }
    }

    pub fn parse(s: &str) -> Option<TraceRole> {
        [TraceRole::Unforced, TraceRole::OpenLoop, TraceRole::Best]
            .into_iter()
            .find(|r| r.as_str() == s)
    }
}

/// Signals of one evaluation, channel-major: `data[c * n_samples + i]` is sample `i` of channel
/// `c`, so `data.len() == channels.len() * n_samples`.
#[derive(Clone, Debug, PartialEq)]
pub struct TraceRow {
    pub generation: u32,
    pub role: TraceRole,
    pub seed: u64,
    pub dt: f64,
    pub channels: Vec<String>,
    pub n_samples: usize,
    pub data: Vec<f32>,
}

/// An open SQLite database holding campaigns.
pub struct Store {
    conn: Connection,
}

impl Store {
    /// Open (or create) a database file, configure it and bring its schema up to date.
    pub fn open(path: impl AsRef<Path>, durability: Durability) -> Result<Store> {
        let conn = Connection::open(path)?;
        conn.pragma_update(None, "journal_mode", "WAL")?;
        let sync = match durability {
            Durability::Normal => "NORMAL",
            Durability::Full => "FULL",
        };
        conn.pragma_update(None, "synchronous", sync)?;
        Store::configure(conn)
    }

    /// A private in-memory database (tests, dry runs).
    pub fn open_in_memory() -> Result<Store> {
        Store::configure(Connection::open_in_memory()?)
    }

    fn configure(conn: Connection) -> Result<Store> {
        conn.pragma_update(None, "foreign_keys", true)?;
        // A second process (a server reading while a CLI run writes) waits instead of failing.
        conn.busy_timeout(Duration::from_secs(10))?;
        let mut store = Store { conn };
        store.migrate()?;
        Ok(store)
    }

    /// Schema version this build writes.
    pub fn schema_version_known() -> i64 {
        MIGRATIONS.len() as i64
    }

    /// Schema version of the open database.
    pub fn schema_version(&self) -> Result<i64> {
        Ok(self
            .conn
            .query_row("SELECT MAX(version) FROM schema_version", [], |r| {
                r.get::<_, Option<i64>>(0)
            })?
            .unwrap_or(0))
    }

    fn migrate(&mut self) -> Result<()> {
        self.conn.execute_batch(
            "CREATE TABLE IF NOT EXISTS schema_version (version INTEGER NOT NULL PRIMARY KEY)",
        )?;
        let found = self.schema_version()?;
        let known = Store::schema_version_known();
        if found > known {
            return Err(StoreError::TooNew { found, known });
        }
        for (i, sql) in MIGRATIONS.iter().enumerate().skip(found as usize) {
            // Immediate: two processes opening a fresh file must not both migrate it.
            let tx = self
                .conn
                .transaction_with_behavior(rusqlite::TransactionBehavior::Immediate)?;
            let now: Option<i64> =
                tx.query_row("SELECT MAX(version) FROM schema_version", [], |r| r.get(0))?;
            if now.unwrap_or(0) > i as i64 {
                continue;
            }
            tx.execute_batch(sql)?;
            tx.execute(
                "INSERT INTO schema_version (version) VALUES (?1)",
                params![i as i64 + 1],
            )?;
            tx.commit()?;
        }
        Ok(())
    }

    // ---------------------------------------------------------------- campaigns

    pub fn create_campaign(&self, c: &NewCampaign<'_>) -> Result<i64> {
        let now = now_ms();
        self.conn.execute(
            "INSERT INTO campaigns (name, config_json, seed, status, created_ms, updated_ms, \
             mlc_version, code_version) VALUES (?1, ?2, ?3, ?4, ?5, ?5, ?6, ?7)",
            params![
                c.name,
                c.config_json,
                c.seed as i64,
                CampaignStatus::Created.as_str(),
                now,
                env!("CARGO_PKG_VERSION"),
                c.code_version
            ],
        )?;
        Ok(self.conn.last_insert_rowid())
    }

    pub fn campaign(&self, id: i64) -> Result<Option<CampaignRow>> {
        self.conn
            .query_row(
                "SELECT id, name, config_json, seed, status, created_ms, updated_ms, mlc_version, \
                 code_version, message FROM campaigns WHERE id = ?1",
                params![id],
                campaign_from_row,
            )
            .optional()?
            .transpose()
    }

    /// Every campaign, newest first.
    pub fn campaigns(&self) -> Result<Vec<CampaignRow>> {
        let mut st = self.conn.prepare(
            "SELECT id, name, config_json, seed, status, created_ms, updated_ms, mlc_version, \
             code_version, message FROM campaigns ORDER BY id DESC",
        )?;
        let rows = st.query_map([], campaign_from_row)?;
        rows.map(|r| r?).collect()
    }

    /// Campaigns that were running when their process died (to resume them).
    pub fn interrupted_campaigns(&self) -> Result<Vec<i64>> {
        let mut st = self
            .conn
            .prepare("SELECT id FROM campaigns WHERE status = 'running' ORDER BY id")?;
        let rows = st.query_map([], |r| r.get(0))?;
        Ok(rows.collect::<rusqlite::Result<Vec<i64>>>()?)
    }

    pub fn set_status(&self, id: i64, status: CampaignStatus, message: Option<&str>) -> Result<()> {
        let n = self.conn.execute(
            "UPDATE campaigns SET status = ?2, message = ?3, updated_ms = ?4 WHERE id = ?1",
            params![id, status.as_str(), message, now_ms()],
        )?;
        if n == 0 {
            return Err(StoreError::NoCampaign(id));
        }
        Ok(())
    }

    /// Delete a campaign and everything that belongs to it.
    pub fn delete_campaign(&self, id: i64) -> Result<()> {
        let n = self
            .conn
            .execute("DELETE FROM campaigns WHERE id = ?1", params![id])?;
        if n == 0 {
            return Err(StoreError::NoCampaign(id));
        }
        Ok(())
    }

    // ---------------------------------------------------------------- individuals

    /// Insert the individuals not yet known (by hash) in one transaction; known ones are kept
    /// as first recorded (their first generation and genealogy do not change).
    pub fn insert_individuals(&mut self, campaign: i64, rows: &[IndividualRow]) -> Result<()> {
        let tx = self.conn.transaction()?;
        {
            let mut st = tx.prepare_cached(
                "INSERT INTO individuals (campaign_id, hash, lisp, depth, size, parent_a, parent_b, \
                 operation, first_generation) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9) \
                 ON CONFLICT (campaign_id, hash) DO NOTHING",
            )?;
            for r in rows {
                st.execute(params![
                    campaign,
                    r.hash as i64,
                    r.lisp,
                    r.depth,
                    r.size,
                    r.parent_a.map(|h| h as i64),
                    r.parent_b.map(|h| h as i64),
                    r.operation,
                    r.first_generation
                ])?;
            }
        }
        tx.commit()?;
        Ok(())
    }

    pub fn individual(&self, campaign: i64, hash: u64) -> Result<Option<IndividualRow>> {
        self.conn
            .query_row(
                "SELECT hash, lisp, depth, size, parent_a, parent_b, operation, first_generation \
                 FROM individuals WHERE campaign_id = ?1 AND hash = ?2",
                params![campaign, hash as i64],
                individual_from_row,
            )
            .optional()?
            .transpose()
    }

    /// Every individual of a campaign in the order first recorded.
    pub fn individuals(&self, campaign: i64) -> Result<Vec<IndividualRow>> {
        let mut st = self.conn.prepare(
            "SELECT hash, lisp, depth, size, parent_a, parent_b, operation, first_generation \
             FROM individuals WHERE campaign_id = ?1 ORDER BY id",
        )?;
        let rows = st.query_map(params![campaign], individual_from_row)?;
        rows.map(|r| r?).collect()
    }

    // ---------------------------------------------------------------- evaluations

    /// Commit a batch of evaluations in one transaction. The individuals must have been
    /// inserted; an evaluation already stored (same generation, individual, repetition) is an
    /// error, because recomputing a committed evaluation must never happen silently.
    pub fn insert_evaluations(&mut self, campaign: i64, rows: &[EvaluationRow]) -> Result<()> {
        let tx = self.conn.transaction()?;
        {
            let mut st = tx.prepare_cached(
                "INSERT INTO evaluations (campaign_id, individual_id, generation, slot, repetition, \
                 seed, cost, j, k, w, c_mu, duty, dominant_hz, bad, wall_ns, bad_reason) VALUES (?1, \
                 (SELECT id FROM individuals WHERE campaign_id = ?1 AND hash = ?2), \
                 ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13, ?14, ?15, ?16)",
            )?;
            for r in rows {
                st.execute(params![
                    campaign,
                    r.individual as i64,
                    r.generation,
                    r.slot,
                    r.repetition,
                    r.seed as i64,
                    null_nan(r.cost),
                    null_nan(r.j),
                    null_nan(r.k),
                    null_nan(r.w),
                    null_nan(r.c_mu),
                    null_nan(r.duty),
                    null_nan(r.dominant_hz),
                    r.bad,
                    r.wall_ns.min(i64::MAX as u64) as i64,
                    r.bad_reason
                ])?;
            }
        }
        tx.commit()?;
        Ok(())
    }

    /// The committed evaluations of generation `g` (what a resume must not recompute).
    pub fn evaluations_in_generation(&self, campaign: i64, g: u32) -> Result<Vec<EvaluationRow>> {
        self.query_evaluations(
            "WHERE e.campaign_id = ?1 AND e.generation = ?2 ORDER BY e.slot, e.repetition",
            params![campaign, g],
        )
    }

    /// Every evaluation of one individual across generations, in the order committed.
    pub fn evaluations_of(&self, campaign: i64, hash: u64) -> Result<Vec<EvaluationRow>> {
        self.query_evaluations(
            "WHERE e.campaign_id = ?1 AND i.hash = ?2 ORDER BY e.generation, e.slot, e.repetition",
            params![campaign, hash as i64],
        )
    }

    /// Every evaluation of a campaign, in a deterministic order.
    pub fn evaluations(&self, campaign: i64) -> Result<Vec<EvaluationRow>> {
        self.query_evaluations(
            "WHERE e.campaign_id = ?1 ORDER BY e.generation, e.slot, e.repetition",
            params![campaign],
        )
    }

    /// Every evaluation of a campaign in the order of [`Store::evaluations`], handed to `f` one
    /// row at a time so a reader (an export stream) never holds the whole campaign in memory.
    /// An error from `f` stops the walk and is returned.
    pub fn for_each_evaluation(
        &self,
        campaign: i64,
        f: &mut dyn FnMut(&EvaluationRow) -> Result<()>,
    ) -> Result<()> {
        let mut st = self.conn.prepare_cached(
            "SELECT i.hash, e.generation, e.slot, e.repetition, e.seed, e.cost, e.j, e.k, e.w, \
             e.c_mu, e.duty, e.dominant_hz, e.bad, e.wall_ns, e.bad_reason FROM evaluations e JOIN individuals i \
             ON i.id = e.individual_id WHERE e.campaign_id = ?1 \
             ORDER BY e.generation, e.slot, e.repetition",
        )?;
        let mut rows = st.query(params![campaign])?;
        while let Some(r) = rows.next()? {
            f(&evaluation_from_row(r)?)?;
        }
        Ok(())
    }

    pub fn evaluation_count(&self, campaign: i64) -> Result<u64> {
        let n: i64 = self.conn.query_row(
            "SELECT COUNT(*) FROM evaluations WHERE campaign_id = ?1",
            params![campaign],
            |r| r.get(0),
        )?;
        Ok(n as u64)
    }

    fn query_evaluations(
        &self,
        tail: &str,
        p: impl rusqlite::Params,
    ) -> Result<Vec<EvaluationRow>> {
        let sql = format!(
            "SELECT i.hash, e.generation, e.slot, e.repetition, e.seed, e.cost, e.j, e.k, e.w, \
             e.c_mu, e.duty, e.dominant_hz, e.bad, e.wall_ns, e.bad_reason FROM evaluations e JOIN individuals i \
             ON i.id = e.individual_id {tail}"
        );
        let mut st = self.conn.prepare_cached(&sql)?;
        let rows = st.query_map(p, evaluation_from_row)?;
        Ok(rows.collect::<rusqlite::Result<Vec<_>>>()?)
    }

    // ---------------------------------------------------------------- generations

    /// Record the references measured at the start of generation `g` (committed before any of
    /// the generation's evaluations, so a resume reuses them instead of re-measuring): an
    /// unforced reference of one run of unknown scatter.
    pub fn begin_generation(
        &self,
        campaign: i64,
        g: u32,
        unforced: &ReferenceRow,
        open_loop: Option<&OpenLoopRefRow>,
    ) -> Result<()> {
        self.begin_generation_with_runs(
            campaign,
            g,
            unforced,
            &ReferenceUncertainty::SINGLE,
            &[],
            open_loop,
        )
    }

    /// [`Store::begin_generation`] with the unforced estimate's uncertainty and the reference
    /// runs measured for it, all in one transaction.
    pub fn begin_generation_with_runs(
        &self,
        campaign: i64,
        g: u32,
        unforced: &ReferenceRow,
        uncertainty: &ReferenceUncertainty,
        runs: &[ReferenceRunRow],
        open_loop: Option<&OpenLoopRefRow>,
    ) -> Result<()> {
        let tx = self.conn.unchecked_transaction()?;
        tx.execute(
            "INSERT INTO generations (campaign_id, generation, unforced_seed, unforced_j, \
             unforced_k, unforced_w, open_loop_seed, open_loop_f, open_loop_dc, open_loop_j, \
             open_loop_k, open_loop_w, unforced_runs, unforced_k_se, unforced_w_se) \
             VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13, ?14, ?15)",
            params![
                campaign,
                g,
                unforced.seed as i64,
                null_nan(unforced.j),
                null_nan(unforced.k),
                null_nan(unforced.w),
                open_loop.map(|o| o.measured.seed as i64),
                open_loop.map(|o| null_nan(o.f)),
                open_loop.map(|o| null_nan(o.dc)),
                open_loop.map(|o| null_nan(o.measured.j)),
                open_loop.map(|o| null_nan(o.measured.k)),
                open_loop.map(|o| null_nan(o.measured.w)),
                uncertainty.runs,
                null_nan(uncertainty.k_se),
                null_nan(uncertainty.w_se),
            ],
        )?;
        {
            let mut st = tx.prepare_cached(
                "INSERT INTO reference_runs (campaign_id, generation, run, condition, seed, k, w, \
                 own) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8)",
            )?;
            for r in runs {
                st.execute(params![
                    campaign,
                    r.generation,
                    r.run,
                    r.condition,
                    r.seed as i64,
                    null_nan(r.k),
                    null_nan(r.w),
                    null_nan(r.own),
                ])?;
            }
        }
        tx.commit()?;
        Ok(())
    }

    /// Every unforced reference run of a campaign, by generation, run and condition.
    pub fn reference_runs(&self, campaign: i64) -> Result<Vec<ReferenceRunRow>> {
        let mut st = self.conn.prepare_cached(
            "SELECT generation, run, condition, seed, k, w, own FROM reference_runs \
             WHERE campaign_id = ?1 ORDER BY generation, run, condition",
        )?;
        let rows = st.query_map(params![campaign], |r| {
            Ok(ReferenceRunRow {
                generation: r.get(0)?,
                run: r.get(1)?,
                condition: r.get(2)?,
                seed: r.get::<_, i64>(3)? as u64,
                k: nan_null(r, 4)?,
                w: nan_null(r, 5)?,
                own: nan_null(r, 6)?,
            })
        })?;
        Ok(rows.collect::<rusqlite::Result<Vec<_>>>()?)
    }

    /// Mark generation `g` complete with its best individual and statistics.
    pub fn complete_generation(
        &self,
        campaign: i64,
        g: u32,
        best: u64,
        best_j: f64,
        statistics_json: &str,
    ) -> Result<()> {
        let n = self.conn.execute(
            "UPDATE generations SET best_individual_id = \
             (SELECT id FROM individuals WHERE campaign_id = ?1 AND hash = ?3), \
             best_j = ?4, statistics_json = ?5, complete = 1 \
             WHERE campaign_id = ?1 AND generation = ?2",
            params![campaign, g, best as i64, null_nan(best_j), statistics_json],
        )?;
        if n == 0 {
            return Err(StoreError::Corrupt {
                table: "generations",
                what: format!("generation {g} of campaign {campaign} was never begun"),
            });
        }
        Ok(())
    }

    pub fn generation(&self, campaign: i64, g: u32) -> Result<Option<GenerationRow>> {
        Ok(self
            .query_generations("AND g.generation = ?2", params![campaign, g])?
            .pop())
    }

    /// Every generation begun, in order.
    pub fn generations(&self, campaign: i64) -> Result<Vec<GenerationRow>> {
        self.query_generations("", params![campaign])
    }

    fn query_generations(&self, and: &str, p: impl rusqlite::Params) -> Result<Vec<GenerationRow>> {
        let sql = format!(
            "SELECT g.generation, g.unforced_seed, g.unforced_j, g.unforced_k, g.unforced_w, \
             g.open_loop_seed, g.open_loop_f, g.open_loop_dc, g.open_loop_j, g.open_loop_k, \
             g.open_loop_w, i.hash, g.best_j, g.statistics_json, g.complete, \
             g.unforced_runs, g.unforced_k_se, g.unforced_w_se \
             FROM generations g LEFT JOIN individuals i ON i.id = g.best_individual_id \
             WHERE g.campaign_id = ?1 {and} ORDER BY g.generation"
        );
        let mut st = self.conn.prepare_cached(&sql)?;
        let rows = st.query_map(p, |r| {
            let open_seed: Option<i64> = r.get(5)?;
            let open_loop = match open_seed {
                Some(seed) => Some(OpenLoopRefRow {
                    f: nan_null(r, 6)?,
                    dc: nan_null(r, 7)?,
                    measured: ReferenceRow {
                        seed: seed as u64,
                        j: nan_null(r, 8)?,
                        k: nan_null(r, 9)?,
                        w: nan_null(r, 10)?,
                    },
                }),
                None => None,
            };
            Ok(GenerationRow {
                generation: r.get(0)?,
                unforced: ReferenceRow {
                    seed: r.get::<_, i64>(1)? as u64,
                    j: nan_null(r, 2)?,
                    k: nan_null(r, 3)?,
                    w: nan_null(r, 4)?,
                },
                unforced_uncertainty: ReferenceUncertainty {
                    runs: r.get(15)?,
                    k_se: nan_null(r, 16)?,
                    w_se: nan_null(r, 17)?,
                },
                open_loop,
                best: r.get::<_, Option<i64>>(11)?.map(|h| h as u64),
                best_j: nan_null(r, 12)?,
                statistics_json: r.get(13)?,
                complete: r.get(14)?,
            })
        })?;
        Ok(rows.collect::<rusqlite::Result<Vec<_>>>()?)
    }

    // ---------------------------------------------------------------- open-loop map

    /// Store (or replace) a campaign's open-loop map in one transaction.
    pub fn put_open_loop_map(&mut self, campaign: i64, points: &[OpenLoopPointRow]) -> Result<()> {
        let tx = self.conn.transaction()?;
        tx.execute(
            "DELETE FROM open_loop_points WHERE campaign_id = ?1",
            params![campaign],
        )?;
        {
            let mut st = tx.prepare_cached(
                "INSERT INTO open_loop_points (campaign_id, f, dc, seed, j, j_k, j_w, k, w, c_mu) \
                 VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10)",
            )?;
            for p in points {
                st.execute(params![
                    campaign,
                    p.f,
                    p.dc,
                    p.seed as i64,
                    null_nan(p.j),
                    null_nan(p.j_k),
                    null_nan(p.j_w),
                    null_nan(p.k),
                    null_nan(p.w),
                    null_nan(p.c_mu)
                ])?;
            }
        }
        tx.commit()?;
        Ok(())
    }

    pub fn open_loop_map(&self, campaign: i64) -> Result<Vec<OpenLoopPointRow>> {
        let mut st = self.conn.prepare_cached(
            "SELECT f, dc, seed, j, j_k, j_w, k, w, c_mu FROM open_loop_points \
             WHERE campaign_id = ?1 ORDER BY dc, f",
        )?;
        let rows = st.query_map(params![campaign], |r| {
            Ok(OpenLoopPointRow {
                f: r.get(0)?,
                dc: r.get(1)?,
                seed: r.get::<_, i64>(2)? as u64,
                j: nan_null(r, 3)?,
                j_k: nan_null(r, 4)?,
                j_w: nan_null(r, 5)?,
                k: nan_null(r, 6)?,
                w: nan_null(r, 7)?,
                c_mu: nan_null(r, 8)?,
            })
        })?;
        Ok(rows.collect::<rusqlite::Result<Vec<_>>>()?)
    }

    // ---------------------------------------------------------------- traces

    /// Store (or replace) the trace of a generation's reference or best evaluation.
    pub fn put_trace(&self, campaign: i64, t: &TraceRow) -> Result<()> {
        if t.data.len() != t.channels.len() * t.n_samples {
            return Err(StoreError::Corrupt {
                table: "traces",
                what: format!(
                    "{} values for {} channels x {} samples",
                    t.data.len(),
                    t.channels.len(),
                    t.n_samples
                ),
            });
        }
        let blob: Vec<u8> = t.data.iter().flat_map(|x| x.to_le_bytes()).collect();
        self.conn.execute(
            "INSERT INTO traces (campaign_id, generation, role, seed, dt, channels, n_samples, data) \
             VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8) \
             ON CONFLICT (campaign_id, generation, role) DO UPDATE SET seed = excluded.seed, \
             dt = excluded.dt, channels = excluded.channels, n_samples = excluded.n_samples, \
             data = excluded.data",
            params![
                campaign,
                t.generation,
                t.role.as_str(),
                t.seed as i64,
                t.dt,
                serde_json::to_string(&t.channels)?,
                t.n_samples as i64,
                blob
            ],
        )?;
        Ok(())
    }

    pub fn trace(&self, campaign: i64, g: u32, role: TraceRole) -> Result<Option<TraceRow>> {
        let raw = self
            .conn
            .query_row(
                "SELECT seed, dt, channels, n_samples, data FROM traces \
                 WHERE campaign_id = ?1 AND generation = ?2 AND role = ?3",
                params![campaign, g, role.as_str()],
                |r| {
                    Ok((
                        r.get::<_, i64>(0)?,
                        r.get::<_, f64>(1)?,
                        r.get::<_, String>(2)?,
                        r.get::<_, i64>(3)?,
                        r.get::<_, Vec<u8>>(4)?,
                    ))
                },
            )
            .optional()?;
        let Some((seed, dt, channels, n_samples, blob)) = raw else {
            return Ok(None);
        };
        let channels: Vec<String> = serde_json::from_str(&channels)?;
        let data: Vec<f32> = blob
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        let n_samples = usize::try_from(n_samples).map_err(|_| StoreError::Corrupt {
            table: "traces",
            what: format!("negative sample count {n_samples}"),
        })?;
        if blob.len() % 4 != 0 || data.len() != channels.len() * n_samples {
            return Err(StoreError::Corrupt {
                table: "traces",
                what: format!(
                    "{} bytes for {} x {n_samples} f32",
                    blob.len(),
                    channels.len()
                ),
            });
        }
        Ok(Some(TraceRow {
            generation: g,
            role,
            seed: seed as u64,
            dt,
            channels,
            n_samples,
            data,
        }))
    }

    // ---------------------------------------------------------------- export and hashing

    /// Everything of a campaign but the trace samples, as one JSON document.
    pub fn export_json(&self, campaign: i64) -> Result<serde_json::Value> {
        let c = self
            .campaign(campaign)?
            .ok_or(StoreError::NoCampaign(campaign))?;
        let config: serde_json::Value =
            serde_json::from_str(&c.config_json).unwrap_or(serde_json::Value::Null);
        Ok(serde_json::json!({
            "campaign": c,
            "config": config,
            "individuals": self.individuals(campaign)?,
            "evaluations": self.evaluations(campaign)?,
            "generations": self.generations(campaign)?,
            "reference_runs": self.reference_runs(campaign)?,
            "open_loop_map": self.open_loop_map(campaign)?,
        }))
    }

    /// Every evaluation of a campaign as CSV (one header line, one line per evaluation).
    pub fn export_csv(&self, campaign: i64, out: &mut dyn Write) -> Result<()> {
        if self.campaign(campaign)?.is_none() {
            return Err(StoreError::NoCampaign(campaign));
        }
        let lisp: std::collections::HashMap<u64, String> = self
            .individuals(campaign)?
            .into_iter()
            .map(|i| (i.hash, i.lisp))
            .collect();
        writeln!(
            out,
            "generation,slot,repetition,individual,seed,cost,j,k,w,c_mu,duty,dominant_hz,bad,wall_ns,lisp,bad_reason"
        )?;
        self.for_each_evaluation(campaign, &mut |e| {
            let law = lisp.get(&e.individual).map(String::as_str).unwrap_or("");
            writeln!(
                out,
                "{},{},{},{:016x},{:016x},{},{},{},{},{},{},{},{},{},{},{}",
                e.generation,
                e.slot,
                e.repetition,
                e.individual,
                e.seed,
                csv_num(e.cost),
                csv_num(e.j),
                csv_num(e.k),
                csv_num(e.w),
                csv_num(e.c_mu),
                csv_num(e.duty),
                csv_num(e.dominant_hz),
                u8::from(e.bad),
                e.wall_ns,
                csv_quote(law),
                e.bad_reason.as_deref().map(csv_quote).unwrap_or_default()
            )?;
            Ok(())
        })
    }

    /// A hash of a campaign's results: config, seed, individuals, evaluations, generations,
    /// open-loop map and traces, in a deterministic order and without row ids, timestamps,
    /// status or wall times. Two runs of the same config and seed give the same hash.
    pub fn content_hash(&self, campaign: i64) -> Result<u64> {
        self.hash_of(campaign, true)
    }

    /// [`Store::content_hash`] without the config: what two campaigns that differ only in where
    /// or how their evaluations ran (another evaluator, a plant behind a program instead of in
    /// the process) must agree on.
    pub fn results_hash(&self, campaign: i64) -> Result<u64> {
        self.hash_of(campaign, false)
    }

    fn hash_of(&self, campaign: i64, with_config: bool) -> Result<u64> {
        let c = self
            .campaign(campaign)?
            .ok_or(StoreError::NoCampaign(campaign))?;
        let mut h = Fnv::new();
        if with_config {
            h.str(&c.config_json);
        }
        h.u64(c.seed);
        let mut inds = self.individuals(campaign)?;
        inds.sort_by_key(|i| i.hash);
        for i in &inds {
            h.u64(i.hash);
            h.str(&i.lisp);
            h.u64(u64::from(i.depth));
            h.u64(u64::from(i.size));
            h.u64(i.parent_a.unwrap_or(0));
            h.u64(i.parent_b.unwrap_or(0));
            h.str(&i.operation);
            h.u64(u64::from(i.first_generation));
        }
        for e in self.evaluations(campaign)? {
            h.u64(e.individual);
            h.u64(u64::from(e.generation));
            h.u64(u64::from(e.slot));
            h.u64(u64::from(e.repetition));
            h.u64(e.seed);
            for x in [e.cost, e.j, e.k, e.w, e.c_mu, e.duty, e.dominant_hz] {
                h.f64(x);
            }
            h.u64(u64::from(e.bad));
            // Only when there is one, so campaigns without reasons keep their hash.
            if let Some(why) = &e.bad_reason {
                h.str(why);
            }
        }
        for g in self.generations(campaign)? {
            h.u64(u64::from(g.generation));
            h.u64(g.unforced.seed);
            for x in [g.unforced.j, g.unforced.k, g.unforced.w] {
                h.f64(x);
            }
            if let Some(o) = g.open_loop {
                h.u64(o.measured.seed);
                for x in [o.f, o.dc, o.measured.j, o.measured.k, o.measured.w] {
                    h.f64(x);
                }
            }
            let u = g.unforced_uncertainty;
            h.u64(u64::from(u.runs));
            h.f64(u.k_se);
            h.f64(u.w_se);
            h.u64(g.best.unwrap_or(0));
            h.f64(g.best_j);
            h.str(g.statistics_json.as_deref().unwrap_or(""));
            h.u64(u64::from(g.complete));
        }
        for r in self.reference_runs(campaign)? {
            h.u64(u64::from(r.generation));
            h.u64(u64::from(r.run));
            h.u64(u64::from(r.condition));
            h.u64(r.seed);
            for x in [r.k, r.w, r.own] {
                h.f64(x);
            }
        }
        for p in self.open_loop_map(campaign)? {
            h.u64(p.seed);
            for x in [p.f, p.dc, p.j, p.j_k, p.j_w, p.k, p.w, p.c_mu] {
                h.f64(x);
            }
        }
        let mut st = self.conn.prepare_cached(
            "SELECT generation, role, seed, dt, channels, n_samples, data FROM traces \
             WHERE campaign_id = ?1 ORDER BY generation, role",
        )?;
        let mut rows = st.query(params![campaign])?;
        while let Some(r) = rows.next()? {
            h.u64(r.get::<_, i64>(0)? as u64);
            h.str(&r.get::<_, String>(1)?);
            h.u64(r.get::<_, i64>(2)? as u64);
            h.f64(r.get(3)?);
            h.str(&r.get::<_, String>(4)?);
            h.u64(r.get::<_, i64>(5)? as u64);
            h.bytes(&r.get::<_, Vec<u8>>(6)?);
        }
        Ok(h.finish())
    }
}

fn campaign_from_row(r: &Row<'_>) -> rusqlite::Result<Result<CampaignRow>> {
    let status: String = r.get(4)?;
    let Some(status) = CampaignStatus::parse(&status) else {
        return Ok(Err(StoreError::Corrupt {
            table: "campaigns",
            what: format!("unknown status {status:?}"),
        }));
    };
    Ok(Ok(CampaignRow {
        id: r.get(0)?,
        name: r.get(1)?,
        config_json: r.get(2)?,
        seed: r.get::<_, i64>(3)? as u64,
        status,
        created_ms: r.get(5)?,
        updated_ms: r.get(6)?,
        mlc_version: r.get(7)?,
        code_version: r.get(8)?,
        message: r.get(9)?,
    }))
}

fn evaluation_from_row(r: &Row<'_>) -> rusqlite::Result<EvaluationRow> {
    Ok(EvaluationRow {
        individual: r.get::<_, i64>(0)? as u64,
        generation: r.get(1)?,
        slot: r.get(2)?,
        repetition: r.get(3)?,
        seed: r.get::<_, i64>(4)? as u64,
        cost: nan_null(r, 5)?,
        j: nan_null(r, 6)?,
        k: nan_null(r, 7)?,
        w: nan_null(r, 8)?,
        c_mu: nan_null(r, 9)?,
        duty: nan_null(r, 10)?,
        dominant_hz: nan_null(r, 11)?,
        bad: r.get(12)?,
        wall_ns: r.get::<_, i64>(13)?.max(0) as u64,
        bad_reason: r.get(14)?,
    })
}

fn individual_from_row(r: &Row<'_>) -> rusqlite::Result<Result<IndividualRow>> {
    Ok(Ok(IndividualRow {
        hash: r.get::<_, i64>(0)? as u64,
        lisp: r.get(1)?,
        depth: r.get(2)?,
        size: r.get(3)?,
        parent_a: r.get::<_, Option<i64>>(4)?.map(|h| h as u64),
        parent_b: r.get::<_, Option<i64>>(5)?.map(|h| h as u64),
        operation: r.get(6)?,
        first_generation: r.get(7)?,
    }))
}

/// NaN (a metric the plant does not define, or a failed evaluation) is stored as NULL.
fn null_nan(x: f64) -> Option<f64> {
    (!x.is_nan()).then_some(x)
}

fn nan_null(r: &Row<'_>, i: usize) -> rusqlite::Result<f64> {
    Ok(r.get::<_, Option<f64>>(i)?.unwrap_or(f64::NAN))
}

fn now_ms() -> i64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_millis() as i64)
        .unwrap_or(0)
}

fn csv_num(x: f64) -> String {
    if x.is_nan() {
        String::new()
    } else {
        x.to_string()
    }
}

fn csv_quote(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// FNV-1a, 64 bit: stable across Rust versions and platforms (std's hasher is not), which is
/// all a content fingerprint needs; this is not a cryptographic hash.
struct Fnv(u64);

impl Fnv {
    fn new() -> Fnv {
        Fnv(0xcbf2_9ce4_8422_2325)
    }
    fn bytes(&mut self, b: &[u8]) {
        self.u64(b.len() as u64);
        for &x in b {
            self.0 = (self.0 ^ u64::from(x)).wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
    fn u64(&mut self, x: u64) {
        for byte in x.to_le_bytes() {
            self.0 = (self.0 ^ u64::from(byte)).wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
    /// All NaNs hash alike (they are stored as NULL anyway).
    fn f64(&mut self, x: f64) {
        self.u64(if x.is_nan() { u64::MAX } else { x.to_bits() });
    }
    fn str(&mut self, s: &str) {
        self.bytes(s.as_bytes());
    }
    fn finish(&self) -> u64 {
        self.0
    }
}

/// u64 hashes and seeds as 16 hex digits in JSON (JavaScript numbers lose bits above 2^53).
pub mod hex_u64 {
    pub fn serialize<S: serde::Serializer>(x: &u64, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&format!("{x:016x}"))
    }
}

mod hex_u64_opt {
    pub fn serialize<S: serde::Serializer>(x: &Option<u64>, s: S) -> Result<S::Ok, S::Error> {
        match x {
            Some(x) => s.serialize_str(&format!("{x:016x}")),
            None => s.serialize_none(),
        }
    }
}

#[cfg(test)]
mod tests;
