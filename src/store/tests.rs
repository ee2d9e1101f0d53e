use super::*;

fn ind(hash: u64, g: u32) -> IndividualRow {
    IndividualRow {
        hash,
        lisp: format!("(+ S0 {hash})"),
        depth: 2,
        size: 3,
        parent_a: (hash > 1).then_some(hash - 1),
        parent_b: None,
        operation: "mutation:subtree".into(),
        first_generation: g,
    }
}

fn eval(hash: u64, g: u32, rep: u32, j: f64) -> EvaluationRow {
    EvaluationRow {
        individual: hash,
        generation: g,
        slot: (hash % 1000) as u32,
        repetition: rep,
        seed: hash.wrapping_mul(31) ^ u64::from(rep),
        cost: 1.0 / j,
        j,
        k: 2.0 * j,
        w: f64::NAN,
        c_mu: 0.25,
        duty: 0.5,
        dominant_hz: 21.0,
        bad: false,
        wall_ns: 1234,
        bad_reason: None,
    }
}

fn new_campaign(s: &Store) -> i64 {
    s.create_campaign(&NewCampaign {
        name: "t",
        config_json: r#"{"plant":"gmfm"}"#,
        seed: u64::MAX - 3,
        code_version: "abc",
    })
    .unwrap()
}

/// A campaign with two generations, a map and a trace.
fn fill(s: &mut Store, c: i64, order_flip: bool) {
    let r = ReferenceRow {
        seed: 7,
        j: 1.0,
        k: 3.5,
        w: 10.0,
    };
    let ol = OpenLoopRefRow {
        f: 21.0,
        dc: 0.5,
        measured: ReferenceRow {
            seed: 8,
            j: 0.5,
            k: 5.0,
            w: 20.0,
        },
    };
    let mut inds = vec![ind(1, 0), ind(2, 0), ind(u64::MAX, 0)];
    if order_flip {
        inds.reverse();
    }
    s.insert_individuals(c, &inds).unwrap();
    s.begin_generation(c, 0, &r, Some(&ol)).unwrap();
    let mut evs = vec![
        eval(1, 0, 0, 0.9),
        eval(2, 0, 0, 0.8),
        eval(u64::MAX, 0, 0, 0.3),
    ];
    if order_flip {
        evs.reverse();
        for e in &evs {
            s.insert_evaluations(c, std::slice::from_ref(e)).unwrap();
        }
    } else {
        s.insert_evaluations(c, &evs).unwrap();
    }
    s.complete_generation(c, 0, u64::MAX, 0.3, "{}").unwrap();
    s.put_open_loop_map(
        c,
        &[OpenLoopPointRow {
            f: 21.0,
            dc: 0.5,
            seed: 9,
            j: 0.5,
            j_k: 1.5,
            j_w: 2.0,
            k: 5.0,
            w: 20.0,
            c_mu: 0.25,
        }],
    )
    .unwrap();
    s.put_trace(
        c,
        &TraceRow {
            generation: 0,
            role: TraceRole::Best,
            seed: 1,
            dt: 1e-3,
            channels: vec!["b".into(), "S0".into()],
            n_samples: 3,
            data: vec![0.0, 1.0, 0.0, 0.1, -0.2, 0.3],
        },
    )
    .unwrap();
}

#[test]
fn migrates_fresh_database_and_reopens_without_remigrating() {
    let dir = tempdir();
    let path = dir.join("m.db");
    {
        let s = Store::open(&path, Durability::Normal).unwrap();
        assert_eq!(s.schema_version().unwrap(), Store::schema_version_known());
        new_campaign(&s);
    }
    let s = Store::open(&path, Durability::Full).unwrap();
    assert_eq!(s.schema_version().unwrap(), Store::schema_version_known());
    assert_eq!(s.campaigns().unwrap().len(), 1);
    let mode: String = s
        .conn
        .query_row("PRAGMA journal_mode", [], |r| r.get(0))
        .unwrap();
    assert_eq!(mode, "wal");
    let fk: i64 = s
        .conn
        .query_row("PRAGMA foreign_keys", [], |r| r.get(0))
        .unwrap();
    assert_eq!(fk, 1);
}

#[test]
fn refuses_a_newer_schema() {
    let dir = tempdir();
    let path = dir.join("new.db");
    {
        let s = Store::open(&path, Durability::Normal).unwrap();
        s.conn
            .execute("INSERT INTO schema_version (version) VALUES (999)", [])
            .unwrap();
    }
    match Store::open(&path, Durability::Normal) {
        Err(StoreError::TooNew { found: 999, .. }) => {}
        other => panic!("expected TooNew, got {:?}", other.err()),
    }
}

#[test]
fn rows_round_trip() {
    let mut s = Store::open_in_memory().unwrap();
    let c = new_campaign(&s);
    fill(&mut s, c, false);
    let row = s.campaign(c).unwrap().unwrap();
    assert_eq!(row.seed, u64::MAX - 3);
    assert_eq!(row.status, CampaignStatus::Created);
    assert_eq!(row.code_version, "abc");
    s.set_status(c, CampaignStatus::Running, None).unwrap();
    assert_eq!(s.interrupted_campaigns().unwrap(), vec![c]);

    assert_eq!(
        s.individual(c, u64::MAX).unwrap().unwrap(),
        ind(u64::MAX, 0)
    );
    let evs = s.evaluations_in_generation(c, 0).unwrap();
    assert_eq!(evs.len(), 3);
    // NaN round-trips as NaN (stored as NULL); PartialEq on NaN fails, so compare fields.
    assert!(evs.iter().all(|e| e.w.is_nan()));
    let e = evs.iter().find(|e| e.individual == 2).unwrap();
    assert_eq!((e.j, e.k, e.seed, e.wall_ns), (0.8, 1.6, 62, 1234));
    assert_eq!(s.evaluations_of(c, 1).unwrap().len(), 1);
    assert!(s.evaluations_in_generation(c, 1).unwrap().is_empty());

    let g = s.generation(c, 0).unwrap().unwrap();
    assert!(g.complete);
    assert_eq!(g.best, Some(u64::MAX));
    assert_eq!(g.open_loop.unwrap().f, 21.0);
    assert_eq!(g.unforced.k, 3.5);
    assert!(s.generation(c, 1).unwrap().is_none());

    let t = s.trace(c, 0, TraceRole::Best).unwrap().unwrap();
    assert_eq!(t.data, vec![0.0, 1.0, 0.0, 0.1, -0.2, 0.3]);
    assert_eq!(t.channels, vec!["b", "S0"]);
    assert!(s.trace(c, 0, TraceRole::Unforced).unwrap().is_none());
    assert_eq!(s.open_loop_map(c).unwrap().len(), 1);
}

#[test]
fn duplicate_evaluation_is_rejected_and_batch_rolls_back() {
    let mut s = Store::open_in_memory().unwrap();
    let c = new_campaign(&s);
    fill(&mut s, c, false);
    let before = s.evaluation_count(c).unwrap();
    // A new evaluation and a duplicate in one batch: nothing of the batch is stored.
    let err = s.insert_evaluations(c, &[eval(1, 0, 1, 0.7), eval(2, 0, 0, 0.8)]);
    assert!(err.is_err());
    assert_eq!(s.evaluation_count(c).unwrap(), before);
    // An evaluation of an unknown individual fails (NOT NULL individual_id).
    assert!(s.insert_evaluations(c, &[eval(42, 0, 0, 0.1)]).is_err());
}

#[test]
fn content_hash_ignores_insertion_order_and_timing_but_sees_results() {
    let mut a = Store::open_in_memory().unwrap();
    let ca = new_campaign(&a);
    fill(&mut a, ca, false);
    let mut b = Store::open_in_memory().unwrap();
    // A second campaign first, so row ids differ.
    let other = new_campaign(&b);
    b.set_status(other, CampaignStatus::Failed, Some("x"))
        .unwrap();
    let cb = new_campaign(&b);
    fill(&mut b, cb, true);
    b.set_status(cb, CampaignStatus::Finished, None).unwrap();
    assert_eq!(a.content_hash(ca).unwrap(), b.content_hash(cb).unwrap());

    // One evaluation more changes it.
    let h = b.content_hash(cb).unwrap();
    b.insert_evaluations(cb, &[eval(1, 0, 1, 0.9)]).unwrap();
    assert_ne!(h, b.content_hash(cb).unwrap());
    // Empty campaign differs from a filled one.
    assert_ne!(b.content_hash(other).unwrap(), h);
}

#[test]
fn export_json_and_csv() {
    let mut s = Store::open_in_memory().unwrap();
    let c = new_campaign(&s);
    fill(&mut s, c, false);
    let v = s.export_json(c).unwrap();
    assert_eq!(v["evaluations"].as_array().unwrap().len(), 3);
    assert_eq!(v["individuals"][2]["hash"], "ffffffffffffffff");
    assert_eq!(v["config"]["plant"], "gmfm");
    assert!(v["evaluations"][0]["w"].is_null());
    let mut out = Vec::new();
    s.export_csv(c, &mut out).unwrap();
    let text = String::from_utf8(out).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 4);
    assert!(lines[0].starts_with("generation,slot,repetition,individual,"));
    // The LISP has a space but no comma: unquoted; the NaN w is an empty field.
    let one = lines
        .iter()
        .find(|l| l.starts_with("0,1,0,0000000000000001,"))
        .unwrap();
    // The last field is the bad value's reason, empty when there is none.
    assert!(one.ends_with(",(+ S0 1),"), "{one}");
    assert!(one.contains(",1.8,,0.25,"), "{one}");
    assert_eq!(csv_quote("a,\"b\""), "\"a,\"\"b\"\"\"");
    assert!(matches!(s.export_json(99), Err(StoreError::NoCampaign(99))));
}

#[test]
fn delete_cascades() {
    let mut s = Store::open_in_memory().unwrap();
    let c = new_campaign(&s);
    fill(&mut s, c, false);
    s.delete_campaign(c).unwrap();
    let n: i64 = s
        .conn
        .query_row(
            "SELECT (SELECT COUNT(*) FROM evaluations) + (SELECT COUNT(*) FROM individuals) \
             + (SELECT COUNT(*) FROM generations) + (SELECT COUNT(*) FROM traces) \
             + (SELECT COUNT(*) FROM open_loop_points)",
            [],
            |r| r.get(0),
        )
        .unwrap();
    assert_eq!(n, 0);
    assert!(matches!(
        s.delete_campaign(c),
        Err(StoreError::NoCampaign(_))
    ));
}

#[test]
fn trace_shape_is_checked() {
    let s = Store::open_in_memory().unwrap();
    let c = new_campaign(&s);
    let bad = TraceRow {
        generation: 0,
        role: TraceRole::Unforced,
        seed: 1,
        dt: 1e-3,
        channels: vec!["a".into()],
        n_samples: 2,
        data: vec![1.0],
    };
    assert!(matches!(
        s.put_trace(c, &bad),
        Err(StoreError::Corrupt { .. })
    ));
}

#[test]
fn committed_rows_survive_a_second_connection() {
    // What a restarted process sees: a fresh connection on the same file.
    let dir = tempdir();
    let path = dir.join("two.db");
    let mut a = Store::open(&path, Durability::Normal).unwrap();
    let c = new_campaign(&a);
    fill(&mut a, c, false);
    let b = Store::open(&path, Durability::Normal).unwrap();
    assert_eq!(b.evaluations_in_generation(c, 0).unwrap().len(), 3);
    assert_eq!(a.content_hash(c).unwrap(), b.content_hash(c).unwrap());
}

/// A fresh directory under the system temp dir, removed on drop.
struct TempDir(std::path::PathBuf);

impl TempDir {
    fn join(&self, name: &str) -> std::path::PathBuf {
        self.0.join(name)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn tempdir() -> TempDir {
    use std::sync::atomic::{AtomicU32, Ordering};
    static N: AtomicU32 = AtomicU32::new(0);
    let d = std::env::temp_dir().join(format!(
        "mlc-store-{}-{}",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    ));
    std::fs::create_dir_all(&d).unwrap();
    TempDir(d)
}

#[test]
fn a_version_1_database_migrates_and_keeps_its_generations() {
    let dir = tempdir();
    let path = dir.join("v1.db");
    {
        // A database as the first schema wrote it: one campaign, one generation.
        let conn = rusqlite::Connection::open(&path).unwrap();
        conn.execute_batch(MIGRATIONS[0]).unwrap();
        conn.execute_batch(
            "CREATE TABLE schema_version (version INTEGER NOT NULL PRIMARY KEY); \
             INSERT INTO schema_version VALUES (1); \
             INSERT INTO campaigns (id, name, config_json, seed, status, created_ms, updated_ms, \
             mlc_version, code_version) VALUES (1, 'old', '{}', 3, 'stopped', 0, 0, '0', 'x'); \
             INSERT INTO generations (campaign_id, generation, unforced_seed, unforced_j, \
             unforced_k, unforced_w) VALUES (1, 1, 7, 1.0, 3.5, 10.0);",
        )
        .unwrap();
    }
    let s = Store::open(&path, Durability::Normal).unwrap();
    assert_eq!(s.schema_version().unwrap(), Store::schema_version_known());
    let g = s.generation(1, 1).unwrap().unwrap();
    assert_eq!((g.unforced.seed, g.unforced.w), (7, 10.0));
    assert_eq!(g.unforced_uncertainty.runs, 1);
    assert!(g.unforced_uncertainty.w_se.is_nan() && g.unforced_uncertainty.k_se.is_nan());
    assert!(s.reference_runs(1).unwrap().is_empty());

    // The new generation carries its runs and uncertainty, in one transaction.
    let runs = [0, 1].map(|run| ReferenceRunRow {
        generation: 2,
        run,
        condition: 0,
        seed: 40 + u64::from(run),
        k: 3.0 + f64::from(run),
        w: 9.0 + f64::from(run),
        own: f64::NAN,
    });
    let u = ReferenceUncertainty {
        runs: 2,
        k_se: 0.5,
        w_se: 0.5,
    };
    let row = ReferenceRow {
        seed: 40,
        j: 1.0,
        k: 3.5,
        w: 9.5,
    };
    s.begin_generation_with_runs(1, 2, &row, &u, &runs, None)
        .unwrap();
    let g = s.generation(1, 2).unwrap().unwrap();
    assert_eq!((g.unforced, g.unforced_uncertainty), (row, u));
    let back = s.reference_runs(1).unwrap();
    assert_eq!(back.len(), 2);
    assert_eq!((back[1].seed, back[1].w, back[1].run), (41, 10.0, 1));
    assert!(back[0].own.is_nan());
    // All or nothing: a run that cannot be stored (the same run twice) leaves no generation.
    let twice = [runs[0], runs[0]].map(|r| ReferenceRunRow { generation: 3, ..r });
    assert!(
        s.begin_generation_with_runs(1, 3, &row, &u, &twice, None)
            .is_err()
    );
    assert!(s.generation(1, 3).unwrap().is_none());
    assert_eq!(s.reference_runs(1).unwrap().len(), 2);
}
