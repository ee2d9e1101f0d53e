//! An external plant program for `plant: "command"` (docs/external-plant.md): the generalized
//! mean-field model as a program of its own. It reads the request the campaign wrote
//! (`$MLC_REQUEST`, `request.json` in its work directory), runs the law on the model for
//! settle + t with the request's seed, and writes `{"cost": J, ...}` to `$MLC_RESULT`.
//!
//! It uses the `mlc` library for the LISP parser, the control loop and the model, so its J is
//! the built-in `gmfm` plant's to the bit (tests/external_plant.rs checks it). Your own solver
//! replaces all of `run`: read `law.c` / `law.python` (or the LISP), call it with your sensors
//! each control period, integrate, and write your cost.
//!
//! With `command.shared_object` it calls the compiled `law.so` of its work directory instead
//! of interpreting the LISP (the campaign is the same to the bit either way).
//!
//! Build: `cargo build --release --example gmfm_plant`; config:
//! `"plant": "command", "command": {"program": "target/release/examples/gmfm_plant",
//! "sensors": 4, "dt": 0.0314159..., "result": "cost"}, "goal": "plant_cost"`.

use std::process::ExitCode;

use mlc::analysis::dominant_frequency;
use mlc::campaign::command::{CommandRequest, CompiledLawFiles, CostResult};
use mlc::gp::{Expr, Interpreter};
use mlc::law::Law;
use mlc::plant::Plant;
use mlc::rt::{EpisodeConfig, EpisodeRunner, Pacing};
use mlc::sim::Gmfm;

/// `law.so` from the work directory (`command.shared_object`), called as a [`Law`]: what a C or
/// Fortran solver does with `dlopen`, here from Rust.
struct SharedLaw {
    f: unsafe extern "C" fn(*const f64, *mut f64),
    n_inputs: usize,
    n_outputs: usize,
    _lib: libloading::Library,
}

impl SharedLaw {
    fn load(c: &CompiledLawFiles) -> Result<SharedLaw, String> {
        // SAFETY: the library is the one the campaign linked for this request; its `symbol`
        // has the documented signature `void law(const double *in, double *out)`.
        unsafe {
            let lib = libloading::Library::new(std::path::Path::new(".").join(&c.shared_library))
                .map_err(|e| format!("loading {}: {e}", c.shared_library))?;
            let f = *lib
                .get::<unsafe extern "C" fn(*const f64, *mut f64)>(c.symbol.as_bytes())
                .map_err(|e| format!("{} in {}: {e}", c.symbol, c.shared_library))?;
            Ok(SharedLaw {
                f,
                n_inputs: c.n_inputs,
                n_outputs: c.n_outputs,
                _lib: lib,
            })
        }
    }
}

impl Law for SharedLaw {
    fn n_inputs(&self) -> usize {
        self.n_inputs
    }

    fn n_outputs(&self) -> usize {
        self.n_outputs
    }

    fn eval(&self, inputs: &[f64], outputs: &mut [f64]) {
        assert!(inputs.len() >= self.n_inputs && outputs.len() >= self.n_outputs);
        // SAFETY: lengths checked; the library lives as long as `self`.
        unsafe { (self.f)(inputs.as_ptr(), outputs.as_mut_ptr()) }
    }
}

fn run(req: &CommandRequest) -> Result<CostResult, String> {
    let layout = req.input_config.layout(req.sensors, req.outputs);
    let law: Box<dyn Law> = match &req.law.compiled {
        Some(c) => Box::new(SharedLaw::load(c)?),
        None => {
            let expr =
                Expr::parse_with_layout(&req.law.lisp, &layout).map_err(|e| e.to_string())?;
            Box::new(Interpreter::new(&expr, &layout).map_err(|e| e.to_string())?)
        }
    };
    let mut plant = Gmfm::new();
    if (plant.dt() - req.dt).abs() > 1e-15 {
        return Err(format!(
            "the model runs at dt = {}, the request says {}",
            plant.dt(),
            req.dt
        ));
    }
    let cfg = EpisodeConfig {
        settle: req.settle,
        duration: req.t,
        inputs: req.input_config.clone(),
        probe_costs: plant.own_cost_steps().is_none(),
        traces: false,
        pacing: Pacing::AsFastAsPossible,
        ..EpisodeConfig::default()
    };
    let mut runner = EpisodeRunner::new(&plant, cfg).map_err(|e| e.to_string())?;
    let ep = runner
        .run(law.as_ref(), &mut plant, req.seed)
        .map_err(|e| e.to_string())?;
    Ok(CostResult {
        cost: ep.own_cost,
        k: ep.costs.as_ref().map(|c| c.k),
        w: ep.costs.as_ref().map(|c| c.w),
        c_mu: None,
        duty: ep.duty_cycle.first().copied(),
        dominant_hz: dominant_frequency(&ep.actuation, plant.dt()),
        bad: !ep.valid || ep.counters.nonfinite > 0,
    })
}

fn main() -> ExitCode {
    let Ok(path) = std::env::var("MLC_REQUEST") else {
        eprintln!("gmfm_plant: MLC_REQUEST is not set (run me from an mlc campaign)");
        return ExitCode::from(2);
    };
    let result = std::fs::read(&path)
        .map_err(|e| format!("reading {path}: {e}"))
        .and_then(|t| serde_json::from_slice::<CommandRequest>(&t).map_err(|e| e.to_string()))
        .and_then(|req| {
            let out = run(&req)?;
            let text = serde_json::to_vec(&out).map_err(|e| e.to_string())?;
            // Written next to the result and renamed, so the campaign never reads half a file.
            let tmp = format!("{}.tmp", req.result_file);
            std::fs::write(&tmp, text).map_err(|e| e.to_string())?;
            std::fs::rename(&tmp, &req.result_file).map_err(|e| e.to_string())
        });
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("gmfm_plant: {e}");
            ExitCode::FAILURE
        }
    }
}
