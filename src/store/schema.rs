//! The SQLite schema as an ordered list of migrations. Migration `i` (1-based) moves the database
//! from version `i - 1` to `i`; the applied version lives in `schema_version`. Never edit a
//! migration that has shipped: add a new one.

/// Migrations in order. Hashes and seeds are `u64` stored bit-for-bit as SQLite INTEGER (i64).
pub const MIGRATIONS: &[&str] = &[
    // 1: the first schema.
    r#"
CREATE TABLE campaigns (
    id            INTEGER PRIMARY KEY,
    name          TEXT    NOT NULL,
    config_json   TEXT    NOT NULL,
    seed          INTEGER NOT NULL,
    status        TEXT    NOT NULL
        CHECK (status IN ('created', 'running', 'stopped', 'finished', 'failed')),
    created_ms    INTEGER NOT NULL,
    updated_ms    INTEGER NOT NULL,
    mlc_version   TEXT    NOT NULL,
    code_version  TEXT    NOT NULL,
    message       TEXT
);

CREATE TABLE individuals (
    id               INTEGER PRIMARY KEY,
    campaign_id      INTEGER NOT NULL REFERENCES campaigns(id) ON DELETE CASCADE,
    hash             INTEGER NOT NULL,
    lisp             TEXT    NOT NULL,
    depth            INTEGER NOT NULL,
    size             INTEGER NOT NULL,
    parent_a         INTEGER,
    parent_b         INTEGER,
    operation        TEXT    NOT NULL,
    first_generation INTEGER NOT NULL,
    UNIQUE (campaign_id, hash)
);

CREATE TABLE evaluations (
    id            INTEGER PRIMARY KEY,
    campaign_id   INTEGER NOT NULL REFERENCES campaigns(id) ON DELETE CASCADE,
    individual_id INTEGER NOT NULL REFERENCES individuals(id) ON DELETE CASCADE,
    generation    INTEGER NOT NULL,
    slot          INTEGER NOT NULL,
    repetition    INTEGER NOT NULL,
    seed          INTEGER NOT NULL,
    cost          REAL,
    j             REAL,
    k             REAL,
    w             REAL,
    c_mu          REAL,
    duty          REAL,
    dominant_hz   REAL,
    bad           INTEGER NOT NULL CHECK (bad IN (0, 1)),
    wall_ns       INTEGER NOT NULL,
    UNIQUE (campaign_id, generation, slot, repetition)
);
CREATE INDEX evaluations_by_individual ON evaluations (individual_id);

CREATE TABLE generations (
    campaign_id        INTEGER NOT NULL REFERENCES campaigns(id) ON DELETE CASCADE,
    generation         INTEGER NOT NULL,
    unforced_seed      INTEGER NOT NULL,
    unforced_j         REAL,
    unforced_k         REAL,
    unforced_w         REAL,
    open_loop_seed     INTEGER,
    open_loop_f        REAL,
    open_loop_dc       REAL,
    open_loop_j        REAL,
    open_loop_k        REAL,
    open_loop_w        REAL,
    best_individual_id INTEGER REFERENCES individuals(id),
    best_j             REAL,
    statistics_json    TEXT,
    complete           INTEGER NOT NULL DEFAULT 0 CHECK (complete IN (0, 1)),
    PRIMARY KEY (campaign_id, generation)
);

CREATE TABLE open_loop_points (
    campaign_id INTEGER NOT NULL REFERENCES campaigns(id) ON DELETE CASCADE,
    f           REAL    NOT NULL,
    dc          REAL    NOT NULL,
    seed        INTEGER NOT NULL,
    j           REAL,
    j_k         REAL,
    j_w         REAL,
    k           REAL,
    w           REAL,
    c_mu        REAL,
    PRIMARY KEY (campaign_id, f, dc)
);

CREATE TABLE traces (
    id          INTEGER PRIMARY KEY,
    campaign_id INTEGER NOT NULL REFERENCES campaigns(id) ON DELETE CASCADE,
    generation  INTEGER NOT NULL,
    role        TEXT    NOT NULL CHECK (role IN ('unforced', 'open_loop', 'best')),
    seed        INTEGER NOT NULL,
    dt          REAL    NOT NULL,
    channels    TEXT    NOT NULL,
    n_samples   INTEGER NOT NULL,
    data        BLOB    NOT NULL,
    UNIQUE (campaign_id, generation, role)
);
"#,
    // 2: reference policies. Each unforced reference run is kept (per flow condition), and a
    // generation records how many runs its unforced estimate averages and their standard errors.
    r#"
ALTER TABLE generations ADD COLUMN unforced_runs INTEGER NOT NULL DEFAULT 1;
ALTER TABLE generations ADD COLUMN unforced_k_se REAL;
ALTER TABLE generations ADD COLUMN unforced_w_se REAL;

CREATE TABLE reference_runs (
    campaign_id INTEGER NOT NULL REFERENCES campaigns(id) ON DELETE CASCADE,
    generation  INTEGER NOT NULL,
    run         INTEGER NOT NULL,
    condition   INTEGER NOT NULL,
    seed        INTEGER NOT NULL,
    k           REAL,
    w           REAL,
    own         REAL,
    PRIMARY KEY (campaign_id, generation, run, condition)
);
"#,
    // 3: why an evaluation is a bad value when its evaluator could say (a plant program that
    // timed out, crashed or wrote no result); NULL for every other evaluation.
    r#"
ALTER TABLE evaluations ADD COLUMN bad_reason TEXT;
"#,
];
