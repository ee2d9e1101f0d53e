//! `mlc bench`: JIT vs reference interpreter on the same laws, measured side by side in one run
//! (call time, their ratio, compile time per law and per law in a batch). Laws come from a file
//! or from the seeded sampler per size class and operator set. Prints figures; asserts nothing.

use std::hint::black_box;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand, ValueEnum};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use mlc::gp::expr::Expr;
use mlc::gp::interp::Interpreter;
use mlc::gp::ops::{ARITH_OPS, Op, PAPER_OPS};
use mlc::jit::sample::LawSampler;
use mlc::jit::{CompiledLaw, Compiler, CompilerOptions, RegAlloc};
use mlc::law::{InputLayout, Law};

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum RegAllocArg {
    SinglePass,
    Backtracking,
}

#[derive(Args, Debug)]
#[command(args_conflicts_with_subcommands = true)]
pub struct BenchArgs {
    /// What to measure instead of the JIT (without one: JIT vs interpreter).
    #[command(subcommand)]
    pub mode: Option<BenchMode>,
    /// Laws to measure, one LISP law per line (blank lines and lines starting with '#' skipped).
    /// Without it: seeded random laws of ~10, ~30 and ~100 nodes for the arithmetic and the
    /// paper operator sets.
    #[arg(long)]
    pub laws: Option<PathBuf>,
    /// Print the rows as a JSON list.
    #[arg(long)]
    pub json: bool,
    /// Seed of the random laws and inputs.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Random laws per row.
    #[arg(long, default_value_t = 200, value_parser = clap::value_parser!(u64).range(1..=100_000))]
    pub per_row: u64,
    /// Law calls per timed pass (each side, each of the interleaved passes).
    #[arg(long, default_value_t = 200_000, value_parser = clap::value_parser!(u64).range(1..=1_000_000_000))]
    pub calls: u64,
    /// Register allocator of the JIT.
    #[arg(long, value_enum, default_value_t = RegAllocArg::SinglePass)]
    pub regalloc: RegAllocArg,
    /// How the JIT emits sin, cos, exp, log and tanh: calls to the `libm` crate's functions (the
    /// default) or their inline IR translation (same bits; compare the two).
    #[arg(long, value_enum, default_value_t = KernelsArg::Call)]
    pub kernels: KernelsArg,
    /// Measure every row twice in this run, kernels called and inline, one row after the other
    /// (`paper/call`, `paper/inline`): the two compared under the same load.
    #[arg(long)]
    pub both_kernels: bool,
    /// Cranelift's optimisation level for the laws: `none` (the default, as campaigns compile)
    /// or `speed` (Cranelift's e-graph rewrites on top of the lowering's own; compare the two).
    #[arg(long, value_enum, default_value_t = OptLevelArg::None)]
    pub opt_level: OptLevelArg,
    /// Measure every row twice in this run, at opt level speed and none, one row after the
    /// other (`paper/speed`, `paper/none`): compile and call times compared under the same load.
    #[arg(long, conflicts_with_all = ["both_kernels", "opt_level"])]
    pub both_opt_levels: bool,
    /// Write the paper-set laws of the `--nodes` row (`--per-row` of them, LISP, one a line)
    /// to this file and measure nothing: the same laws for a peer's benchmark
    /// (benches/deap_compare.py), measured back with `--laws`.
    #[arg(long)]
    pub write_laws: Option<PathBuf>,
    /// The size class `--write-laws` samples (the rows use 10, 30 and 100).
    #[arg(long, default_value_t = 30, value_parser = clap::value_parser!(u64).range(1..=10_000))]
    pub nodes: u64,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum OptLevelArg {
    Speed,
    None,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum KernelsArg {
    Inline,
    Call,
}

#[derive(Subcommand, Debug)]
pub enum BenchMode {
    /// GP breeding time for populations 100 and 1000 (and, with --recovery, how often the paper's
    /// budget recovers a known law).
    Gp(super::bench_gp::GpBenchArgs),
    /// A campaign alone and while 50 SSE clients follow it and 100 requests/s hit the API.
    Serve(super::bench_serve::ServeBenchArgs),
    /// Overhead per evaluation of the Slurm evaluator against in process (needs a cluster).
    Slurm(super::bench_slurm::SlurmBenchArgs),
}

/// One line of the table.
#[derive(Debug, Serialize)]
pub struct Row {
    pub set: String,
    /// Mean nodes per law.
    pub nodes: f64,
    pub laws: usize,
    /// Through [`Law::eval`] (slice checks included), like the interpreter.
    pub jit_ns: f64,
    /// Through the raw function pointer, as the 1 kHz loop calls it.
    pub jit_raw_ns: f64,
    pub interp_ns: f64,
    /// interp_ns / jit_ns.
    pub ratio: f64,
    /// One module per law ([`Compiler::compile`]).
    pub compile_p50_us: f64,
    pub compile_p99_us: f64,
    /// The same compiles in this thread's CPU time: not inflated while other processes hold the
    /// core, so it compares runs on a loaded machine.
    pub compile_cpu_p50_us: f64,
    /// The same laws in one module ([`Compiler::compile_batch`]), per law.
    pub batch_compile_us: f64,
    /// The same in this thread's CPU time (a batch is long enough to be preempted on a loaded
    /// machine; its wall time then says more about the load than about the compiler).
    pub batch_compile_cpu_us: f64,
    pub code_bytes: f64,
}

/// Interleaved timed passes per side; the best pass counts (noise only ever adds time).
const PASSES: usize = 9;
/// Input vectors each law is called on, cycled.
const INPUT_VECTORS: usize = 64;
const SENSORS: usize = 3;

/// This thread's CPU time.
fn thread_cpu() -> Duration {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime only writes the timespec it is given.
    unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    Duration::new(
        u64::try_from(ts.tv_sec).unwrap_or(0),
        u32::try_from(ts.tv_nsec).unwrap_or(0),
    )
}

fn percentile(sorted: &[Duration], p: f64) -> Duration {
    if sorted.is_empty() {
        return Duration::ZERO;
    }
    // Nearest rank: the smallest value with at least p of the sample at or below it.
    let rank = (p * sorted.len() as f64).ceil() as usize;
    sorted[rank.clamp(1, sorted.len()) - 1]
}

/// Time `rounds` sweeps of `call` over the input vectors.
fn time_sweeps(inputs: &[Vec<f64>], rounds: usize, mut call: impl FnMut(&[f64])) -> Duration {
    let start = Instant::now();
    for _ in 0..rounds {
        for x in inputs {
            call(black_box(x));
        }
    }
    start.elapsed()
}

/// Sum over laws of each law's best window: a window is short (~1 000 calls), so preemption by
/// other processes spoils single windows, which another pass then replaces.
fn total(best: &[Duration]) -> Duration {
    best.iter().sum()
}

fn measure(
    set: &str,
    exprs: &[Expr],
    layout: &InputLayout,
    compiler: &Compiler,
    seed: u64,
    calls: u64,
) -> Result<Row> {
    if exprs.is_empty() {
        bail!("no laws to measure for {set}");
    }
    // Warm up (page faults, the compiler's scratch contexts) so the first law is not an outlier.
    drop(compiler.compile(&exprs[0], layout)?);
    // Compile time, one module per law; the handles are dropped outside the timed region.
    let mut times = Vec::with_capacity(exprs.len());
    let mut cpu_times = Vec::with_capacity(exprs.len());
    let mut jits: Vec<CompiledLaw> = Vec::with_capacity(exprs.len());
    for e in exprs {
        let (t, c) = (Instant::now(), thread_cpu());
        let law = compiler.compile(e, layout)?;
        times.push(t.elapsed());
        cpu_times.push(thread_cpu().saturating_sub(c));
        jits.push(law);
    }
    times.sort();
    cpu_times.sort();
    let code_bytes =
        jits.iter().map(|l| l.stats().code_bytes).sum::<usize>() as f64 / jits.len() as f64;
    drop(jits);
    let (t, c) = (Instant::now(), thread_cpu());
    let jits = compiler.compile_batch(exprs, layout)?;
    let batch = t.elapsed();
    let batch_cpu = thread_cpu().saturating_sub(c);

    let interps = exprs
        .iter()
        .map(|e| Interpreter::new(e, layout))
        .collect::<Result<Vec<_>, _>>()?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x1b0b);
    let inputs: Vec<Vec<f64>> = (0..INPUT_VECTORS)
        .map(|_| {
            (0..layout.len())
                .map(|_| rng.random_range(-1.0..1.0))
                .collect()
        })
        .collect();
    let per_round = (exprs.len() * inputs.len()) as u64;
    let rounds = calls.div_ceil(per_round).max(1) as usize;
    let n_calls = (per_round as usize * rounds) as f64;
    let mut out = vec![0.0; exprs.iter().map(Expr::n_outputs).max().unwrap_or(1)];
    let n = exprs.len();
    let (mut jit_best, mut raw_best, mut interp_best) = (
        vec![Duration::MAX; n],
        vec![Duration::MAX; n],
        vec![Duration::MAX; n],
    );
    for _ in 0..PASSES {
        for (i, law) in jits.iter().enumerate() {
            let t = time_sweeps(&inputs, rounds, |x| {
                law.eval(x, &mut out);
                black_box(&out);
            });
            jit_best[i] = jit_best[i].min(t);
        }
        for (i, law) in jits.iter().enumerate() {
            let f = law.raw();
            let t = time_sweeps(&inputs, rounds, |x| {
                // SAFETY: every input vector has the layout's length, `out` holds the largest
                // output count, and `jits` keeps the code mapped.
                unsafe { f(x.as_ptr(), out.as_mut_ptr()) };
                black_box(&out);
            });
            raw_best[i] = raw_best[i].min(t);
        }
        for (i, law) in interps.iter().enumerate() {
            let t = time_sweeps(&inputs, rounds, |x| {
                law.eval(x, &mut out);
                black_box(&out);
            });
            interp_best[i] = interp_best[i].min(t);
        }
    }
    let (jit_best, raw_best, interp_best) =
        (total(&jit_best), total(&raw_best), total(&interp_best));
    let jit_ns = jit_best.as_nanos() as f64 / n_calls;
    let jit_raw_ns = raw_best.as_nanos() as f64 / n_calls;
    let interp_ns = interp_best.as_nanos() as f64 / n_calls;
    let us = |d: Duration| d.as_nanos() as f64 / 1e3;
    Ok(Row {
        set: set.to_string(),
        nodes: exprs.iter().map(Expr::size).sum::<usize>() as f64 / exprs.len() as f64,
        laws: exprs.len(),
        jit_ns,
        jit_raw_ns,
        interp_ns,
        ratio: interp_ns / jit_ns,
        compile_p50_us: us(percentile(&times, 0.50)),
        compile_p99_us: us(percentile(&times, 0.99)),
        compile_cpu_p50_us: us(percentile(&cpu_times, 0.50)),
        batch_compile_us: us(batch) / exprs.len() as f64,
        batch_compile_cpu_us: us(batch_cpu) / exprs.len() as f64,
        code_bytes,
    })
}

fn read_laws(path: &PathBuf) -> Result<Vec<Expr>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut laws = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let e = Expr::parse(line).map_err(|err| {
            anyhow::anyhow!(
                "{}:{}: {}",
                path.display(),
                i + 1,
                super::eval::describe_parse_error(line, &err)
            )
        })?;
        laws.push(e);
    }
    Ok(laws)
}

fn union_layout(exprs: &[Expr]) -> InputLayout {
    exprs.iter().fold(InputLayout::default(), |acc, e| {
        let l = e.required_layout();
        InputLayout {
            sensors: acc.sensors.max(l.sensors),
            harmonics: acc.harmonics.max(l.harmonics),
            last_actuation: acc.last_actuation.max(l.last_actuation),
            filtered: acc.filtered.max(l.filtered),
        }
    })
}

/// The seeded random laws of one row: `--per-row` laws of ~`nodes` nodes over `ops`.
fn sampled_laws(ops: &[Op], nodes: usize, args: &BenchArgs) -> (Vec<Expr>, InputLayout) {
    let sampler = LawSampler::new(ops, SENSORS);
    let mut rng = ChaCha8Rng::seed_from_u64(args.seed.wrapping_add(nodes as u64));
    let exprs = (0..args.per_row)
        .map(|_| sampler.expr(&mut rng, nodes, 1))
        .collect();
    (exprs, sampler.layout)
}

pub fn run(args: BenchArgs) -> Result<()> {
    match args.mode {
        Some(BenchMode::Serve(a)) => return super::bench_serve::run(a),
        Some(BenchMode::Gp(gp)) => return super::bench_gp::run(gp),
        Some(BenchMode::Slurm(a)) => return super::bench_slurm::run(a),
        None => {}
    }
    if let Some(path) = &args.write_laws {
        let text: String = sampled_laws(&PAPER_OPS, args.nodes as usize, &args)
            .0
            .iter()
            .map(|e| format!("{e}\n"))
            .collect();
        std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))?;
        println!("{}", path.display());
        return Ok(());
    }
    let compiler_for = |inline_kernels, opt_level: OptLevelArg| {
        Compiler::with_options(CompilerOptions {
            regalloc: match args.regalloc {
                RegAllocArg::SinglePass => RegAlloc::SinglePass,
                RegAllocArg::Backtracking => RegAlloc::Backtracking,
            },
            inline_kernels,
            optimize: opt_level == OptLevelArg::Speed,
            ..CompilerOptions::default()
        })
    };
    let inline = args.kernels == KernelsArg::Inline;
    let compilers: Vec<(&str, Compiler)> = if args.both_kernels {
        vec![
            ("/call", compiler_for(false, args.opt_level)?),
            ("/inline", compiler_for(true, args.opt_level)?),
        ]
    } else if args.both_opt_levels {
        vec![
            ("/speed", compiler_for(inline, OptLevelArg::Speed)?),
            ("/none", compiler_for(inline, OptLevelArg::None)?),
        ]
    } else {
        vec![("", compiler_for(inline, args.opt_level)?)]
    };
    let mut rows = Vec::new();
    // One row per compiler for the same laws.
    let mut measure_all = |name: &str, exprs: &[Expr], layout: &InputLayout| -> Result<()> {
        for (suffix, compiler) in &compilers {
            let set = format!("{name}{suffix}");
            rows.push(measure(
                &set, exprs, layout, compiler, args.seed, args.calls,
            )?);
        }
        Ok(())
    };
    if let Some(path) = &args.laws {
        let exprs = read_laws(path)?;
        let layout = union_layout(&exprs);
        let name = path
            .file_name()
            .map_or_else(|| "file".to_string(), |n| n.to_string_lossy().into_owned());
        measure_all(&name, &exprs, &layout)?;
    } else {
        let sets: [(&str, &[Op]); 2] = [("arith", &ARITH_OPS), ("paper", &PAPER_OPS)];
        for (set, ops) in sets {
            for nodes in [10usize, 30, 100] {
                let (exprs, layout) = sampled_laws(ops, nodes, &args);
                measure_all(set, &exprs, &layout)?;
            }
        }
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&rows)?);
    } else {
        println!(
            "{:<14} {:>6} {:>8} {:>8} {:>10} {:>7} {:>12} {:>12} {:>12} {:>12} {:>12} {:>7}",
            "set",
            "nodes",
            "jit_ns",
            "raw_ns",
            "interp_ns",
            "ratio",
            "compile_p50",
            "compile_p99",
            "cpu_p50",
            "batch/law",
            "batch_cpu",
            "code_B"
        );
        for r in &rows {
            println!(
                "{:<14} {:>6.1} {:>8.2} {:>8.2} {:>10.2} {:>6.1}x {:>10.1}us {:>10.1}us {:>10.1}us {:>10.1}us {:>10.1}us {:>7.0}",
                r.set,
                r.nodes,
                r.jit_ns,
                r.jit_raw_ns,
                r.interp_ns,
                r.ratio,
                r.compile_p50_us,
                r.compile_p99_us,
                r.compile_cpu_p50_us,
                r.batch_compile_us,
                r.batch_compile_cpu_us,
                r.code_bytes
            );
        }
        println!(
            "({} laws per row, {} calls per side: per law the best of {PASSES} interleaved windows, regalloc {:?}, kernels {}, opt level {}, inputs uniform in [-1, 1]; load average {})",
            rows.first().map_or(0, |r| r.laws),
            args.calls,
            args.regalloc,
            if args.both_kernels {
                "both".to_string()
            } else {
                format!("{:?}", args.kernels)
            },
            if args.both_opt_levels {
                "both".to_string()
            } else {
                format!("{:?}", args.opt_level)
            },
            super::load_average()
        );
    }
    Ok(())
}
