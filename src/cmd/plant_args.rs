//! Arguments shared by the commands that run a law against a plant (`loop`, `law`, `rig-sim`):
//! which simulated plant, which law inputs, and how a law text becomes a callable law. Only
//! argument handling lives here; the loop itself is `mlc::rt`.

use anyhow::{Context, Result, anyhow, bail};
use clap::{Args, ValueEnum};

use mlc::gp::{Expr, Interpreter};
use mlc::jit::Compiler;
use mlc::law::{InputLayout, Law};
use mlc::plant::{ActuatorKind, Plant};
use mlc::rt::InputConfig;
use mlc::rt::oscillator::Oscillator;
use mlc::sim::mixing_layer::{Flow, MixingLayer, MlConfig};
use mlc::sim::{Gmfm, Lorenz};

use super::eval::describe_parse_error;

/// The simulated plants a command can run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Model {
    /// The simulated mixing layer (see --flow, --x, --high-gain).
    Ml,
    /// The rt test plant: a noise-driven 20 Hz oscillator, 5 probes, on/off actuator.
    Osc,
    /// The generalized mean-field model (verification plant; S = states a1..a4).
    Gmfm,
    /// The forced Lorenz system (verification plant; S = x, y, z).
    Lorenz,
}

#[derive(Args, Debug, Clone)]
pub struct SimArgs {
    /// Simulated plant.
    #[arg(long, value_enum, default_value = "ml")]
    pub model: Model,
    #[command(flatten)]
    pub flow: FlowArgs,
}

/// The mixing layer's flow condition and station.
#[derive(Args, Debug, Clone)]
pub struct FlowArgs {
    /// Flow condition of the mixing layer: ls (low speed), hs (high speed) or a custom
    /// U1,U2,THETA_MM (m/s, m/s, trailing-edge boundary layer in mm; e.g. 6,1.5,0.8).
    #[arg(long, default_value = "ls")]
    pub flow: String,
    /// Rake station downstream of the trailing edge, in mm (> 0).
    #[arg(long, default_value_t = 200.0)]
    pub x: f64,
    /// High-gain PI and 25 mbar plenum set point instead of the nominal 15 mbar.
    #[arg(long)]
    pub high_gain: bool,
}

impl FlowArgs {
    pub fn mixing_layer(&self) -> Result<MixingLayer> {
        let flow = Flow::from_spec(&self.flow)?;
        if !(self.x.is_finite() && self.x > 0.0) {
            bail!(
                "--x = {} mm is out of range: the station must be > 0 mm downstream",
                self.x
            );
        }
        let mut cfg = MlConfig::new(flow, self.x / 1000.0);
        if self.high_gain {
            cfg = cfg.high_gain();
        }
        cfg.validate()?;
        Ok(MixingLayer::new(cfg)?)
    }
}

impl SimArgs {
    pub fn plant(&self) -> Result<Box<dyn Plant>> {
        Ok(match self.model {
            Model::Ml => Box::new(self.flow.mixing_layer()?),
            Model::Osc => Box::new(Oscillator::new(ActuatorKind::OnOff)),
            Model::Gmfm => Box::new(Gmfm::new()),
            Model::Lorenz => Box::new(Lorenz::new()),
        })
    }

    /// Plants whose laws read raw states rather than u'.
    pub fn reads_states(&self) -> bool {
        matches!(self.model, Model::Gmfm | Model::Lorenz)
    }
}

#[derive(Args, Debug, Clone)]
pub struct InputArgs {
    /// Frequencies (Hz) of harmonic inputs H0.., comma separated.
    #[arg(long, value_delimiter = ',')]
    pub harmonics: Vec<f64>,
    /// Give the law the previous actuation commands as B0...
    #[arg(long)]
    pub last: bool,
    /// Cut-off (Hz) of low-pass filtered sensor inputs F0...
    #[arg(long)]
    pub filtered: Option<f64>,
    /// Moving-mean window for u' (s).
    #[arg(long, default_value_t = mlc::analysis::costs::PAPER_TAU)]
    pub tau: f64,
    /// S = raw sensor values instead of u' (default for the verification plants).
    #[arg(long)]
    pub raw: bool,
}

impl InputArgs {
    pub fn config(&self, reads_states: bool) -> InputConfig {
        InputConfig {
            tau: self.tau,
            raw_sensors: self.raw || reads_states,
            harmonics_hz: self.harmonics.clone(),
            last_actuation: self.last,
            filtered_cutoff_hz: self.filtered,
        }
    }
}

/// Parse `text` against `layout` and build it as a JIT law (or the reference interpreter).
pub fn build_law(text: &str, layout: &InputLayout, interp: bool) -> Result<Box<dyn Law>> {
    let expr = Expr::parse_with_layout(text, layout)
        .map_err(|e| anyhow!("{}", describe_parse_error(text, &e)))?;
    if interp {
        return Ok(Box::new(Interpreter::new(&expr, layout)?));
    }
    let compiler = Compiler::new().context("building the JIT")?;
    Ok(Box::new(compiler.compile(&expr, layout)?))
}

/// A `--flow` text (`ls`, `hs` or `U1,U2,THETA_MM`) as a campaign config's flow condition,
/// checked by the plant's own parser first for its messages (field by position, unit).
pub fn campaign_flow(spec: &str) -> Result<mlc::campaign::config::FlowCondition> {
    use mlc::campaign::config::{CustomFlow, FlowCondition as Cfg};
    Flow::from_spec(spec)?;
    if spec.contains(',') {
        let v: Vec<f64> = spec
            .split(',')
            .map(|p| p.trim().parse::<f64>())
            .collect::<Result<_, _>>()?;
        return Ok(Cfg::Custom(CustomFlow {
            u1: v[0],
            u2: v[1],
            theta_mm: v[2],
        }));
    }
    Ok(if Flow::by_name(spec)? == Flow::hs() {
        Cfg::Hs
    } else {
        Cfg::Ls
    })
}
