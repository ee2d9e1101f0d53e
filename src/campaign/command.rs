//! The external plant (`plant: "command"`, docs/external-plant.md): one run of the user's
//! program per evaluation, in a work directory of its own, with the request (the law as LISP, C
//! and Python, the seed, the timing and the input names) in `request.json`; the program writes
//! `result.json` (its own cost, or a time series the campaign scores with its cost code). A
//! timeout (the process group is killed), a non-zero exit, a missing or malformed result is a
//! [`Failure`] with its reason, never an error of the campaign. It never touches the store.

use std::io::Read as _;
use std::os::unix::process::CommandExt as _;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};

use crate::analysis::{CostSpec, costs_of_record, dominant_frequency, duty_cycle};
use crate::gp::Lang;
use crate::law::InputLayout;
use crate::rt::InputConfig;

use super::config::{CampaignConfig, CommandResult, CommandSettings};
use super::evaluate::Raw;
use super::request::{Failure, Request, RequestKey};

/// Version of the request/result files.
pub const PROTOCOL: u32 = 1;
pub const REQUEST_FILE: &str = "request.json";
pub const RESULT_FILE: &str = "result.json";

/// The law in the forms a plant program may use.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct LawText {
    pub lisp: String,
    /// One C expression per output, reading `x[i]`, calling the helpers of `c_prelude`.
    pub c: Vec<String>,
    pub c_prelude: String,
    pub python: Vec<String>,
    pub python_prelude: String,
    /// With `command.shared_object`: the law compiled, in the work directory.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub compiled: Option<CompiledLawFiles>,
}

/// The compiled law's files (names relative to the work directory) and its ABI.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct CompiledLawFiles {
    /// The relocatable object (`law.o`) for the program's own link line.
    pub object: String,
    /// The shared library (`law.so`) linked from it, for `dlopen`.
    pub shared_library: String,
    /// The exported function: `void law(const double *in, double *out)`.
    pub symbol: String,
    /// Doubles read from `in` (the `inputs`, in order) and written to `out`.
    pub n_inputs: usize,
    pub n_outputs: usize,
    /// Symbols the object leaves undefined, all from the C math library (`-lm`).
    pub imports: Vec<String>,
}

pub const OBJECT_FILE: &str = "law.o";
pub const SHARED_LIBRARY_FILE: &str = "law.so";

/// `request.json`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct CommandRequest {
    pub protocol: u32,
    pub key: RequestKey,
    pub seed: u64,
    pub attempt: u32,
    pub law: LawText,
    /// Names of the law's inputs in the order of `x` (`S0..`, then `H`, `B`, `F` when the
    /// campaign's `inputs` ask for them).
    pub inputs: Vec<String>,
    pub outputs: usize,
    pub sensors: usize,
    pub actuators: usize,
    pub dt: f64,
    /// Settle time, then evaluation time, in the plant's time unit.
    pub settle: f64,
    pub t: f64,
    pub result: CommandResult,
    /// The campaign's input settings, for programs built on the `mlc` library (whose loop
    /// builds the same input vector the campaign's would).
    pub input_config: InputConfig,
    /// Where the program writes its result (also `$MLC_RESULT`).
    pub result_file: String,
}

/// `result.json` with `result: "cost"`. A missing or null figure is NaN.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CostResult {
    pub cost: Option<f64>,
    #[serde(default)]
    pub k: Option<f64>,
    #[serde(default)]
    pub w: Option<f64>,
    #[serde(default)]
    pub c_mu: Option<f64>,
    #[serde(default)]
    pub duty: Option<f64>,
    #[serde(default)]
    pub dominant_hz: Option<f64>,
    /// The program's own verdict that the run is not valid (a diverged solver).
    #[serde(default)]
    pub bad: bool,
}

/// `result.json` with `result: "time_series"`: one row per control period from the start of
/// the run (settle included), `sensors` columns each.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SeriesResult {
    pub sensors: Vec<Vec<f64>>,
    #[serde(default)]
    pub actuation: Vec<Vec<f64>>,
    #[serde(default)]
    pub bad: bool,
}

/// Everything the command plant needs per evaluation, built once per campaign run.
#[derive(Clone, Debug)]
pub struct CommandPlant {
    settings: CommandSettings,
    layout: InputLayout,
    input_names: Vec<String>,
    input_config: InputConfig,
    dt: f64,
    settle: f64,
    t: f64,
    tau: f64,
    root: PathBuf,
}

impl CommandPlant {
    /// Fails when `command.shared_object` is on and `command.linker` is not an executable (a
    /// path, or a name in PATH): every evaluation would fail, so the campaign does not start.
    pub fn new(cfg: &CampaignConfig) -> Result<CommandPlant, String> {
        if cfg.command.shared_object && find_program(&cfg.command.linker).is_none() {
            return Err(format!(
                "command.linker: {:?} is not an executable path or a program in PATH; install a \
                 C compiler, set command.linker to one, or turn command.shared_object off",
                cfg.command.linker
            ));
        }
        let layout = cfg.gp_config().inputs;
        use crate::law::InputKind;
        let input_names = [
            InputKind::Sensor,
            InputKind::Harmonic,
            InputKind::LastActuation,
            InputKind::Filtered,
        ]
        .into_iter()
        .flat_map(|k| (0..layout.count(k)).map(move |i| format!("{}{i}", k.letter())))
        .collect();
        let root = cfg
            .command
            .work_dir
            .as_ref()
            .map_or_else(|| std::env::temp_dir().join("mlc-command"), PathBuf::from);
        Ok(CommandPlant {
            settings: cfg.command.clone(),
            layout,
            input_names,
            input_config: cfg.inputs.clone(),
            dt: cfg.dt(),
            settle: cfg.settle_time(),
            t: cfg.t_eval(),
            tau: cfg.inputs.tau,
            root,
        })
    }

    /// The request file's contents for `r`.
    pub fn request(&self, r: &Request, result_file: &Path) -> CommandRequest {
        CommandRequest {
            protocol: PROTOCOL,
            key: r.key,
            seed: r.seed,
            attempt: r.attempt,
            law: LawText {
                lisp: r.lisp.clone(),
                c: r.expr.to_code(&self.layout),
                c_prelude: crate::gp::expr::code_prelude(Lang::C),
                python: r.expr.to_code(&self.layout),
                python_prelude: crate::gp::expr::code_prelude(Lang::Python),
                compiled: None,
            },
            inputs: self.input_names.clone(),
            outputs: r.expr.outputs().len(),
            sensors: self.settings.sensors,
            actuators: self.settings.actuators,
            dt: self.dt,
            settle: self.settle,
            t: self.t,
            result: self.settings.result,
            input_config: self.input_config.clone(),
            result_file: result_file.display().to_string(),
        }
    }

    fn work_dir(&self, r: &Request) -> PathBuf {
        let key = match r.key {
            RequestKey::Law(id) => format!("g{}-s{}-r{}", id.generation, id.slot, id.repetition),
            RequestKey::Reference { generation, run } => format!("g{generation}-ref{run}"),
        };
        self.root
            .join(format!("mlc-{}-{key}-a{}", std::process::id(), r.attempt))
    }

    /// Run the program for `r`: one raw measurement (one condition), or why not.
    pub fn run(&self, r: &Request) -> Result<Vec<Raw>, Failure> {
        let dir = self.work_dir(r);
        let fail = |reason: String, retryable: bool| Failure { reason, retryable };
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir)
            .map_err(|e| fail(format!("cannot create {}: {e}", dir.display()), true))?;
        let result_file = dir.join(RESULT_FILE);
        let request_file = dir.join(REQUEST_FILE);
        let mut request = self.request(r, &result_file);
        if self.settings.shared_object {
            request.law.compiled = Some(self.compile_law(r, &dir)?);
        }
        let text = serde_json::to_vec_pretty(&request)
            .map_err(|e| fail(format!("encoding the request: {e}"), false))?;
        std::fs::write(&request_file, text).map_err(|e| {
            fail(
                format!("cannot write {}: {e}", request_file.display()),
                true,
            )
        })?;
        let out = self.execute(&dir, &request_file, &result_file);
        if out.is_ok() && !self.settings.keep_work_dirs {
            let _ = std::fs::remove_dir_all(&dir);
        }
        out
    }

    /// `law.o` and `law.so` in `dir`. A failure is not retried: the same law fails again.
    fn compile_law(&self, r: &Request, dir: &Path) -> Result<CompiledLawFiles, Failure> {
        let fail = |reason: String| Failure {
            reason,
            retryable: false,
        };
        let object = crate::jit::emit_object(&r.expr, &self.layout)
            .map_err(|e| fail(format!("compiling the law to an object: {e}")))?;
        std::fs::write(dir.join(OBJECT_FILE), &object.bytes)
            .map_err(|e| fail(format!("cannot write {OBJECT_FILE}: {e}")))?;
        link_shared_library(&self.settings.linker, dir, OBJECT_FILE, SHARED_LIBRARY_FILE)
            .map_err(fail)?;
        Ok(CompiledLawFiles {
            object: OBJECT_FILE.to_string(),
            shared_library: SHARED_LIBRARY_FILE.to_string(),
            symbol: crate::jit::LAW_SYMBOL.to_string(),
            n_inputs: self.layout.len(),
            n_outputs: r.expr.outputs().len(),
            imports: object.imports,
        })
    }

    fn execute(&self, dir: &Path, request: &Path, result: &Path) -> Result<Vec<Raw>, Failure> {
        let s = &self.settings;
        let fail = |reason: String, retryable: bool| Failure { reason, retryable };
        let stderr_path = dir.join("stderr.txt");
        let stdout = std::fs::File::create(dir.join("stdout.txt"))
            .map_err(|e| fail(format!("cannot create stdout.txt: {e}"), true))?;
        let stderr = std::fs::File::create(&stderr_path)
            .map_err(|e| fail(format!("cannot create stderr.txt: {e}"), true))?;
        let mut child = Command::new(&s.program)
            .args(&s.args)
            .current_dir(dir)
            .env("MLC_REQUEST", request)
            .env("MLC_RESULT", result)
            .stdin(Stdio::null())
            .stdout(stdout)
            .stderr(stderr)
            // Its own process group, so a timeout kills what it started too.
            .process_group(0)
            .spawn()
            .map_err(|e| fail(format!("cannot start {}: {e}", s.program), false))?;
        let timeout = Duration::from_secs_f64(s.timeout_s);
        let start = Instant::now();
        let mut nap = Duration::from_micros(200);
        let status = loop {
            match child.try_wait() {
                Ok(Some(status)) => break status,
                Ok(None) => {}
                Err(e) => return Err(fail(format!("waiting for the program: {e}"), true)),
            }
            if start.elapsed() >= timeout {
                // SAFETY: kill(2) on the group we created; no memory is touched.
                unsafe {
                    libc::kill(-(child.id() as i32), libc::SIGKILL);
                }
                let _ = child.wait();
                return Err(fail(
                    format!("timed out after {} s (process group killed)", s.timeout_s),
                    true,
                ));
            }
            std::thread::sleep(nap);
            nap = (nap * 2).min(Duration::from_millis(20));
        };
        if !status.success() {
            let tail = tail_of(&stderr_path, 300);
            let what = match status.code() {
                Some(c) => format!("exit status {c}"),
                None => {
                    use std::os::unix::process::ExitStatusExt as _;
                    format!("killed by signal {}", status.signal().unwrap_or(0))
                }
            };
            let reason = if tail.is_empty() {
                what
            } else {
                format!("{what}; stderr: {tail}")
            };
            return Err(fail(reason, true));
        }
        let text = match std::fs::read(result) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                return Err(fail(
                    format!("the program exited 0 but wrote no {RESULT_FILE}"),
                    true,
                ));
            }
            Err(e) => return Err(fail(format!("reading {RESULT_FILE}: {e}"), true)),
        };
        self.parse_result(&text)
            .map_err(|e| fail(format!("malformed {RESULT_FILE}: {e}"), false))
    }

    /// A result file's contents as one condition's raw numbers.
    pub fn parse_result(&self, text: &[u8]) -> Result<Vec<Raw>, String> {
        let nan = |x: Option<f64>| x.unwrap_or(f64::NAN);
        match self.settings.result {
            CommandResult::Cost => {
                let r: CostResult = serde_json::from_slice(text).map_err(|e| e.to_string())?;
                let cost = r.cost.ok_or("no \"cost\"")?;
                Ok(vec![Raw {
                    k: nan(r.k),
                    w: nan(r.w),
                    own: cost,
                    c_mu: nan(r.c_mu),
                    duty: nan(r.duty),
                    dominant_hz: nan(r.dominant_hz),
                    bad: r.bad,
                }])
            }
            CommandResult::TimeSeries => {
                let r: SeriesResult = serde_json::from_slice(text).map_err(|e| e.to_string())?;
                self.score(&r).map(|raw| vec![raw])
            }
        }
    }

    fn score(&self, r: &SeriesResult) -> Result<Raw, String> {
        let n = self.settings.sensors;
        if let Some((i, row)) = r.sensors.iter().enumerate().find(|(_, row)| row.len() != n) {
            return Err(format!(
                "sensors[{i}] has {} values; the config says {n} sensors",
                row.len()
            ));
        }
        let spec = CostSpec {
            dt: self.dt,
            tau: self.tau,
            settle: self.settle,
            t_eval: self.t,
        };
        if r.sensors.len() < spec.total_ticks() {
            return Err(format!(
                "{} rows of sensors; settle + t need {}",
                r.sensors.len(),
                spec.total_ticks()
            ));
        }
        let flat: Vec<f64> = r.sensors.iter().flatten().copied().collect();
        let costs = costs_of_record(&flat, n, spec).map_err(|e| e.to_string())?;
        let b: Vec<f64> = r
            .actuation
            .iter()
            .skip(spec.settle_ticks())
            .filter_map(|row| row.first().copied())
            .collect();
        Ok(Raw {
            k: costs.k,
            w: costs.w,
            own: f64::NAN,
            c_mu: f64::NAN,
            duty: if b.is_empty() {
                f64::NAN
            } else {
                duty_cycle(&b)
            },
            dominant_hz: dominant_frequency(&b, self.dt).unwrap_or(f64::NAN),
            bad: r.bad,
        })
    }
}

/// `<linker> -shared -o <library> <object> -lm` in `dir`; the linker's stderr on failure.
pub fn link_shared_library(
    linker: &str,
    dir: &Path,
    object: &str,
    library: &str,
) -> Result<(), String> {
    let out = Command::new(linker)
        .args(["-shared", "-o", library, object, "-lm"])
        .current_dir(dir)
        .stdin(Stdio::null())
        .output()
        .map_err(|e| format!("cannot start the linker {linker:?} (command.linker): {e}"))?;
    if out.status.success() {
        return Ok(());
    }
    let err = String::from_utf8_lossy(&out.stderr);
    let tail: String = err
        .chars()
        .rev()
        .take(300)
        .collect::<Vec<_>>()
        .into_iter()
        .rev()
        .collect();
    Err(format!(
        "linking {library} with {linker:?} failed ({}): {}",
        out.status,
        tail.split_whitespace().collect::<Vec<_>>().join(" ")
    ))
}

/// `program` as an executable file: a path (with a `/`) that exists, or a name in `PATH`.
pub fn find_program(program: &str) -> Option<PathBuf> {
    use std::os::unix::fs::PermissionsExt as _;
    let executable = |p: &Path| {
        p.metadata()
            .is_ok_and(|m| m.is_file() && m.permissions().mode() & 0o111 != 0)
    };
    if program.contains('/') {
        let p = PathBuf::from(program);
        return executable(&p).then_some(p);
    }
    std::env::split_paths(&std::env::var_os("PATH")?)
        .map(|d| d.join(program))
        .find(|p| executable(p))
}

/// The last `n` bytes of a file as one line of text.
fn tail_of(path: &Path, n: usize) -> String {
    let mut buf = Vec::new();
    if let Ok(mut f) = std::fs::File::open(path) {
        let _ = f.read_to_end(&mut buf);
    }
    let from = buf.len().saturating_sub(n);
    String::from_utf8_lossy(&buf[from..])
        .split_whitespace()
        .collect::<Vec<_>>()
        .join(" ")
}
