//! `campaign::open_loop_reference::map_points`, the open-loop map as the server's map route runs it, is
//! exactly the map a campaign measures and stores for its reference (same points, same bits).

use mlc::campaign::config::OpenLoopSource;
use mlc::campaign::{self, RunOptions, open_loop_reference, presets};
use mlc::store::Store;

#[test]
fn map_points_is_the_map_a_campaign_stores() {
    let cfg = presets::get("maxw-ls-200-small").unwrap();
    let OpenLoopSource::Map(grid) = &cfg.references.open_loop else {
        panic!("the preset maps its open-loop reference");
    };
    let mut store = Store::open_in_memory().unwrap();
    let id = campaign::create(&store, &cfg).unwrap();
    campaign::run(&mut store, id, &RunOptions::default(), &mut |_| {}).unwrap();
    let stored = store.open_loop_map(id).unwrap();
    let points =
        open_loop_reference::map_points(&cfg, grid, open_loop_reference::map_seed(&cfg)).unwrap();
    assert_eq!(
        points.len(),
        grid.frequency_list().len() * grid.duty_cycles.len()
    );
    assert_eq!(points.len(), stored.len());
    for (p, s) in points.iter().zip(&stored) {
        let bits = |r: &mlc::store::OpenLoopPointRow| {
            [r.f, r.dc, r.j, r.j_k, r.j_w, r.k, r.w, r.c_mu].map(f64::to_bits)
        };
        assert_eq!((bits(p), p.seed), (bits(s), s.seed));
    }
    // A goal without K or W has no map.
    let gmfm = presets::get("gmfm").unwrap();
    assert!(open_loop_reference::map_points(&gmfm, grid, 1).is_err());
}
