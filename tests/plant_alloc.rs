//! The plants' `reset` and `step` run inside the 1 kHz loop and must not allocate: a counting
//! global allocator (counting only on the test's own thread) checks it.

use mlc::plant::Plant;
use mlc::sim::mixing_layer::{MixingLayer, MlConfig, SUBSTEPS};
use mlc::sim::{Gmfm, Lorenz};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};

struct Counting;
static COUNT: AtomicUsize = AtomicUsize::new(0);
thread_local! {
    static ON: Cell<bool> = const { Cell::new(false) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        if ON.with(|c| c.get()) {
            COUNT.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        if ON.with(|c| c.get()) {
            COUNT.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static A: Counting = Counting;

fn counted(f: impl FnOnce()) -> usize {
    let before = COUNT.load(Ordering::Relaxed);
    ON.with(|c| c.set(true));
    f();
    ON.with(|c| c.set(false));
    COUNT.load(Ordering::Relaxed) - before
}

#[test]
fn reset_and_step_allocate_nothing() {
    let mut ml = MixingLayer::new(MlConfig::ls200()).unwrap();
    let mut gm = Gmfm::new();
    let mut lo = Lorenz::new();
    let mut s = [0.0; 32];
    let mut aux = [0.0; 8];
    // The counter itself must see allocations, or the check below proves nothing.
    assert!(counted(|| drop(std::hint::black_box(vec![1u8; 16]))) >= 1);
    let n = counted(|| {
        for seed in 0..3 {
            ml.reset(seed, &mut s).unwrap();
            for t in 0..3000usize {
                let b = if (t / 7).is_multiple_of(3) { 1.0 } else { 0.0 };
                ml.step(&[b], &mut s).unwrap();
                ml.read_aux(&mut aux);
            }
            let frac = [0.25; SUBSTEPS];
            ml.step_fractions(&frac, &mut s);
            gm.reset(seed, &mut s).unwrap();
            lo.reset(seed, &mut s).unwrap();
            for t in 0..500 {
                gm.step(&[(t as f64 * 0.3).cos()], &mut s).unwrap();
                lo.step(&[0.0], &mut s).unwrap();
            }
            std::hint::black_box(ml.own_cost());
            std::hint::black_box(gm.own_cost());
        }
    });
    assert_eq!(n, 0, "allocations in reset/step");
}
