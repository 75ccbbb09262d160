//! `ropeline eval`, `ropeline imitate`, `ropeline demo` and `ropeline report`: flags into the
//! jobs of `crate::jobs::{eval, imitate, demo}`.

use std::path::PathBuf;

use anyhow::Result;

use crate::config::Config;
use crate::jobs::demo::{DemoJob, parse_shape};
use crate::jobs::eval::EvalJob;
use crate::jobs::imitate::ImitateJob;
use crate::jobs::policies::{METHODS, SPATIAL_METHODS};

use crate::bus_args::KeySpaceArgs;
use crate::link_args::TlsArgs;
use ropeline_eval::{CEILINGS, DiscretisedOracle, DiscretisedReplay};
use ropeline_vision::PickDecoding;

#[derive(Debug, Clone, clap::Args)]
pub struct EvalArgs {
    /// Where the report, the demonstrations and the runs' MCAP logs go.
    #[arg(long, default_value = "data/generated/eval")]
    pub out: PathBuf,
    /// The trained model (default: `[train] model_dir`).
    #[arg(long)]
    pub model_dir: Option<PathBuf>,
    /// Repeats of each demonstration per method (the paper: 10).
    #[arg(long, default_value_t = 10)]
    pub repeats: usize,
    /// Demonstrations per shape, seeds 1..=N; seeds above 2 are held out and reported apart
    /// (the paper: 2).
    #[arg(long, default_value_t = 4)]
    pub demos_per_shape: usize,
    /// Knot-tying trials per method (the paper: 50); 0 skips the knot.
    #[arg(long, default_value_t = 50)]
    pub knot_trials: usize,
    /// Shapes to imitate (comma-separated: L, S, W).
    #[arg(long, value_delimiter = ',', default_value = "L,S,W")]
    pub shapes: Vec<String>,
    /// Methods to compare (comma-separated, from inverse_model, no_imitation, nearest_neighbour,
    /// tps_rpm, and the spatial family's spatial_model and spatial_no_imitation).
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "inverse_model,no_imitation,nearest_neighbour,tps_rpm"
    )]
    pub methods: Vec<String>,
    /// Ceilings measured beside the methods (comma-separated, from oracle, replay,
    /// discretised_replay, discretised_oracle, and the discretised replay's parts apart:
    /// discretised_pick, discretised_angle, discretised_length; any discretised one through other
    /// classes as NAME@CELLS/DIRECTIONS/LENGTHS, e.g. discretised_oracle@80/144/10; `none` for none).
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "oracle,replay,discretised_replay,discretised_oracle"
    )]
    pub ceilings: Vec<String>,
    /// How the model's pick class becomes a pick: `on_rope` (masked argmax over cells holding
    /// rope, the rope pixel nearest the cell's centre) or `argmax` (the cell's centre, snapped).
    #[arg(long, default_value = "on_rope")]
    pub decode: PickDecoding,
    /// Another inverse model compared as a method of its own, `NAME=DIR` (repeatable): with
    /// imitation, on the same demonstrations and starts (e.g. the active-versus-random experiment).
    #[arg(long = "extra-model", value_parser = parse_extra_model)]
    pub extra_models: Vec<(String, PathBuf)>,
    /// The spatial model of the spatial methods (default `[train.spatial] model_dir`).
    #[arg(long)]
    pub spatial_model_dir: Option<PathBuf>,
    /// Robot nodes (and worker threads) run side by side (default: the machine's cores).
    #[arg(long)]
    pub workers: Option<usize>,
    /// Largest start-state displacement between repeats, millimetres.
    #[arg(long, default_value_t = 5.0)]
    pub perturb_mm: f64,
    /// Repeats per demonstration on each generalisation condition (0 skips them).
    #[arg(long, default_value_t = 10)]
    pub generalisation_repeats: usize,
    /// Validation images embedded in the t-SNE figure.
    #[arg(long, default_value_t = 300)]
    pub tsne_images: usize,
    /// Run every run again, dropping those an earlier evaluation into OUT kept in its journal
    /// (by default an evaluation made with the same models and settings goes on from them).
    #[arg(long)]
    pub fresh: bool,
    /// Hide the progress bar.
    #[arg(long)]
    pub no_progress: bool,
}

#[derive(Debug, Clone, clap::Args)]
pub struct ImitateArgs {
    /// A demonstration: a folder of images (with `demo.json` from `ropeline demo`, the robot
    /// starts from its true first state), an MCAP file (`ropeline demo --mcap`, or a camera's
    /// recording: its RGB frames in order), or a scripted one by id, `sim-<shape>-<seed>`.
    #[arg(long)]
    pub demo: String,
    /// inverse_model, no_imitation, nearest_neighbour or tps_rpm.
    #[arg(long, default_value = "inverse_model")]
    pub policy: String,
    #[arg(long)]
    pub model_dir: Option<PathBuf>,
    /// Where the run's MCAP log and `run.json` go.
    #[arg(long, default_value = "data/generated/imitate")]
    pub out: PathBuf,
    /// A robot's Zenoh endpoint; without it the simulator's robot node is started on loopback.
    #[arg(long)]
    pub connect: Option<String>,
    /// Certificates for a robot behind TLS (--connect tls/HOST:PORT).
    #[command(flatten)]
    pub tls: TlsArgs,
    #[arg(long, default_value = ropeline_schemas::bus::DEFAULT_ROBOT)]
    pub robot: String,
    /// How the model's pick class becomes a pick: `on_rope` or `argmax` (see `ropeline eval`).
    #[arg(long, default_value = "on_rope")]
    pub decode: PickDecoding,
    /// The robot's key space (the simulator's node started without --connect speaks it too).
    #[command(flatten)]
    pub key_space: KeySpaceArgs,
}

#[derive(Debug, Clone, clap::Args)]
pub struct DemoArgs {
    /// Shapes (comma-separated: L, S, W, overhand_knot, and the extra hand_arranged_knot).
    #[arg(long, value_delimiter = ',', default_value = "L,S,W,overhand_knot")]
    pub shapes: Vec<String>,
    /// Demonstrations per shape, seeds 1..=N.
    #[arg(long, default_value_t = 2)]
    pub count: u64,
    #[arg(long, default_value = "red")]
    pub rope: String,
    #[arg(long, default_value = "green")]
    pub table: String,
    #[arg(long, default_value = "data/generated/demos")]
    pub out: PathBuf,
    /// Also record each demonstration that has actions as `<out>/<id>.mcap`, by replaying it on
    /// the simulator's robot node (source `demo`; `ropeline ingest` takes it into the store).
    #[arg(long)]
    pub mcap: bool,
}

#[derive(Debug, Clone, clap::Args)]
pub struct ReportArgs {
    /// A finished evaluation's folder (what `ropeline eval --out` wrote).
    #[arg(default_value = "data/generated/eval")]
    pub eval_dir: PathBuf,
    /// Write the report here instead of into the evaluation's folder.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

fn parse_extra_model(arg: &str) -> Result<(String, PathBuf), String> {
    match arg.split_once('=') {
        Some((name, dir))
            if !name.is_empty() && !dir.is_empty() && !METHODS.contains(&name) && !SPATIAL_METHODS.contains(&name) =>
        {
            Ok((name.to_owned(), PathBuf::from(dir)))
        }
        _ => Err(format!(
            "{arg:?}: use NAME=DIR, with a NAME other than {}, {}",
            METHODS.join(", "),
            SPATIAL_METHODS.join(", ")
        )),
    }
}

fn parse_ceilings(names: &[String]) -> Result<Vec<String>> {
    let names: Vec<String> = names
        .iter()
        .map(|n| n.trim().to_owned())
        .filter(|n| n != "none" && !n.is_empty())
        .collect();
    let known = |n: &str| {
        CEILINGS.contains(&n)
            || (n.contains('@')
                && (DiscretisedReplay::parse(n, PickDecoding::OnRope).is_some()
                    || DiscretisedOracle::classes_of(n).is_some()))
    };
    if let Some(bad) = names.iter().find(|n| !known(n)) {
        anyhow::bail!(
            "unknown ceiling {bad:?}; use {} or none (a discretised one through other classes as NAME@CELLS/DIRECTIONS/LENGTHS, \
             e.g. discretised_replay@40/72/10 or discretised_oracle@80/144/10)",
            CEILINGS.join(", ")
        );
    }
    Ok(names)
}

fn model_dir(explicit: &Option<PathBuf>, config: &Config) -> PathBuf {
    explicit
        .clone()
        .unwrap_or_else(|| PathBuf::from(&config.train.model_dir))
}

impl EvalArgs {
    pub fn job(&self, config: &Config) -> Result<EvalJob> {
        Ok(EvalJob {
            out: self.out.clone(),
            model_dir: model_dir(&self.model_dir, config),
            repeats: self.repeats,
            demos_per_shape: self.demos_per_shape,
            knot_trials: self.knot_trials,
            shapes: self.shapes.iter().map(|s| parse_shape(s)).collect::<Result<_>>()?,
            methods: self.methods.clone(),
            ceilings: parse_ceilings(&self.ceilings)?,
            decoding: self.decode,
            extra_models: self.extra_models.clone(),
            spatial_model_dir: self.spatial_model_dir.clone(),
            workers: self.workers,
            perturb_mm: self.perturb_mm,
            generalisation_repeats: self.generalisation_repeats,
            tsne_images: self.tsne_images,
            fresh: self.fresh,
            progress: !self.no_progress,
        })
    }
}

impl ImitateArgs {
    pub fn job(&self, config: &Config) -> Result<ImitateJob> {
        Ok(ImitateJob {
            demo: self.demo.clone(),
            policy: self.policy.clone(),
            model_dir: model_dir(&self.model_dir, config),
            out: self.out.clone(),
            connect: self.connect.clone(),
            tls: self.tls.files()?,
            robot: self.robot.clone(),
            decoding: self.decode,
            key_space: self.key_space.key_space(&config.robot)?,
        })
    }
}

impl DemoArgs {
    pub fn job(&self) -> Result<DemoJob> {
        Ok(DemoJob {
            shapes: self.shapes.iter().map(|s| parse_shape(s)).collect::<Result<_>>()?,
            count: self.count,
            rope: self.rope.clone(),
            table: self.table.clone(),
            out: self.out.clone(),
            mcap: self.mcap,
        })
    }
}
