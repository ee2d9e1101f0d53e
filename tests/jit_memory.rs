//! Compiling and dropping many laws keeps resident memory flat: each law's module is unmapped
//! (`free_memory`) when its last handle goes. A leak of one 4 kB code page per law would add
//! ~70 MB over the 18 000 laws measured here; the bound below is a fraction of that.
//! Alone in its own test binary so no other test's allocations move the figure.

use mlc::gp::ops::PAPER_OPS;
use mlc::jit::Compiler;
use mlc::jit::sample::LawSampler;
use mlc::law::Law;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

const LAWS: usize = 20_000;
const WARM_UP: usize = 2_000;
/// Allowed growth between law 2 000 and law 20 000: 16 MB, against ~70 MB for a 4 kB/law leak.
const MAX_GROWTH_BYTES: u64 = 16 << 20;

fn resident_bytes() -> u64 {
    let statm = std::fs::read_to_string("/proc/self/statm").expect("Linux /proc/self/statm");
    let pages: u64 = statm
        .split_whitespace()
        .nth(1)
        .and_then(|f| f.parse().ok())
        .expect("resident field of statm");
    // SAFETY: sysconf has no preconditions.
    let page = unsafe { libc::sysconf(libc::_SC_PAGESIZE) };
    pages * u64::try_from(page).unwrap_or(4096)
}

#[test]
fn compiling_and_dropping_20k_laws_keeps_memory_flat() {
    let compiler = Compiler::new().unwrap();
    let sampler = LawSampler::new(&PAPER_OPS, 2);
    let mut rng = ChaCha8Rng::seed_from_u64(20_000);
    let mut out = [0.0];
    let mut finite = 0usize;
    let mut after_warm_up = 0;
    for i in 0..LAWS {
        let expr = sampler.expr(&mut rng, 15, 1);
        let law = compiler.compile(&expr, &sampler.layout).unwrap();
        law.eval(&[0.3, -0.7], &mut out);
        if out[0].is_finite() {
            finite += 1;
        }
        drop(law);
        if i + 1 == WARM_UP {
            after_warm_up = resident_bytes();
        }
    }
    let end = resident_bytes();
    let growth = end.saturating_sub(after_warm_up);
    eprintln!(
        "RSS after {WARM_UP} laws {} kB, after {LAWS} laws {} kB (+{} kB); {finite} finite outputs",
        after_warm_up >> 10,
        end >> 10,
        growth >> 10
    );
    assert!(
        growth <= MAX_GROWTH_BYTES,
        "resident memory grew by {} kB over {} laws ({} bytes per law)",
        growth >> 10,
        LAWS - WARM_UP,
        growth / (LAWS - WARM_UP) as u64
    );
}
