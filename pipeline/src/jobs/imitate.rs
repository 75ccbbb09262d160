//! The imitate job: follow one demonstration step by step with one policy on a robot (the
//! simulator's node unless an endpoint is given), recorded as `run.json` and MCAP.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, anyhow, bail};
use ropeline_collect::RecorderConfig;
use ropeline_collect::RobotClient;
use ropeline_eval::DemoConfig;
use ropeline_eval::demonstrate;
use ropeline_eval::evaluate::MethodActor;
use ropeline_eval::imitate::Actor;
use ropeline_schemas::bus::{KeySpace, RobotKeys};
use ropeline_schemas::link::{LinkConfig, TlsFiles};
use ropeline_sim::SimConfig;
use ropeline_vision::PickDecoding;

use crate::Outcome;
use crate::config::Config;
use crate::jobs::demo::parse_shape;
use crate::jobs::eval::figures::model_identity;
use crate::jobs::policies::Learned;
use crate::jobs::{JobContext, JobReport};
use crate::simnode::{self, SimNodeSpec};

/// One imitation run.
#[derive(Debug, Clone, PartialEq)]
pub struct ImitateJob {
    /// A folder of images, an MCAP file, or a scripted demonstration's id (`sim-<shape>-<seed>`).
    pub demo: String,
    /// inverse_model, no_imitation, nearest_neighbour or tps_rpm.
    pub policy: String,
    pub model_dir: PathBuf,
    /// Where the run's folder `<demo id>-<policy>/` goes.
    pub out: PathBuf,
    /// A robot's Zenoh endpoint; `None` starts the simulator's node on loopback.
    pub connect: Option<String>,
    /// This client's certificates, for a robot behind TLS.
    pub tls: Option<TlsFiles>,
    pub robot: String,
    /// How the model's pick classes become pick points.
    pub decoding: PickDecoding,
    /// The key space the robot speaks (and the simulator's node, when one is started).
    pub key_space: KeySpace,
}

/// The run's folder and its per-step distances.
#[derive(Debug, Clone, PartialEq)]
pub struct Imitated {
    pub run_dir: PathBuf,
    pub distances_px: Vec<f64>,
    pub snapped: Vec<bool>,
}

impl JobReport for Imitated {
    fn outcome(&self) -> Outcome {
        Outcome::Success
    }
}

pub fn run(job: &ImitateJob, config: &Config, ctx: &JobContext) -> Result<Imitated> {
    let (images, start, id) = load_demo(&job.demo)?;
    let (_node, endpoint) = match &job.connect {
        Some(e) => (None, e.clone()),
        None => {
            let spec = SimNodeSpec {
                key_space: job.key_space,
                ..SimNodeSpec::new(&job.robot, 0)
            };
            let node = simnode::spawn(&spec)?;
            let e = node.endpoint.clone();
            (Some(node), e)
        }
    };
    let run_dir = job.out.join(format!("{id}-{}", job.policy));
    let link = LinkConfig {
        tls: job.tls.clone(),
        ..LinkConfig::plain(&[], &[endpoint])
    };
    let mut robot = RobotClient::open_keys(&link, RobotKeys::in_space(&job.robot, job.key_space)?)?;
    robot.record_to(RecorderConfig::new(&run_dir, "imitate"), 0)?;
    let info = robot.info()?;
    let segment = robot.segment_config()?;
    let learned = Learned::load(config, &job.model_dir, &[], std::slice::from_ref(&job.policy), None)?;
    let policies = learned.in_world(segment, info.calibration.clone(), &SimConfig::default(), job.decoding);
    let method = policies.method(&job.policy)?;
    let MethodActor::Policy(policy) = method.actor else {
        bail!(
            "{} is a ceiling of the evaluation (it needs a simulated demonstration's actions or true state); \
             run it with `ropeline eval`",
            job.policy
        );
    };
    let cfg = ropeline_eval::ImitateConfig {
        goal: method.goal,
        ..Default::default()
    };
    let run = ropeline_eval::imitate(&mut robot, &images, start.as_ref(), Actor::Policy(policy), &cfg)?;
    let files = robot.finish_recording()?;
    let record = serde_json::json!({
        "demo": id,
        "policy": job.policy,
        "model": model_identity(&job.model_dir, &learned.model),
        "actions": run.actions,
        "snapped": run.snapped,
        "distances_px": run.distances_px,
        "mcap": files,
    });
    let path = run_dir.join("run.json");
    std::fs::write(&path, serde_json::to_vec_pretty(&record)?)
        .with_context(|| format!("writing {}", path.display()))?;
    for (t, d) in run.distances_px.iter().enumerate() {
        let snapped = if run.snapped[t] {
            " (pick snapped onto the rope)"
        } else {
            ""
        };
        ctx.say(format!("step {}: distance {d:.2} px{snapped}", t + 1));
    }
    ctx.say(format!("run recorded in {}", run_dir.display()));
    Ok(Imitated {
        run_dir,
        distances_px: run.distances_px,
        snapped: run.snapped,
    })
}

type DemoImages = Vec<(ropeline_schemas::ImageSize, Vec<u8>)>;

/// A demonstration recorded as MCAP. With reset and action results in it (`ropeline demo --mcap`,
/// or any ropeline recording), the images are the frames after the first reset and after each
/// action; a camera's bare recording gives every `rgb8` frame in log order. The first reset
/// request carrying a true rope state (a simulator recording) gives the start.
fn load_mcap_demo(path: &Path) -> Result<(DemoImages, Option<serde_json::Value>)> {
    use ropeline_schemas::bus::{
        ActionResult, CameraImage, JsonMessage, McapTopic, PixelEncoding, ResetRequest, ResetResult,
    };
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    let log = ropeline_collect::read_log(&bytes)
        .with_context(|| format!("reading the MCAP demonstration {}", path.display()))?;
    let bad = |n: usize, what: &str| format!("{}: message {n} is not {what}", path.display());
    let mut frames: Vec<(u32, (ropeline_schemas::ImageSize, Vec<u8>))> = Vec::new();
    let mut shown: Vec<u64> = Vec::new();
    let mut start = None;
    for (n, m) in log.messages.iter().enumerate() {
        match m.topic {
            Some(McapTopic::Rgb) => {
                let image = CameraImage::from_cdr(&m.data).with_context(|| bad(n, "a camera image"))?;
                if image.encoding == PixelEncoding::Rgb8 {
                    frames.push((m.sequence, (image.size, image.data)));
                }
            }
            Some(McapTopic::ResetRequest) if start.is_none() => {
                start = ResetRequest::from_json(&m.data)
                    .with_context(|| bad(n, "a reset request"))?
                    .rope_state;
            }
            Some(McapTopic::ResetResult) if shown.is_empty() => {
                shown.push(
                    ResetResult::from_json(&m.data)
                        .with_context(|| bad(n, "a reset result"))?
                        .frame_after,
                );
            }
            Some(McapTopic::ActionResult) => {
                shown.push(
                    ActionResult::from_json(&m.data)
                        .with_context(|| bad(n, "an action result"))?
                        .frame_after,
                );
            }
            _ => {}
        }
    }
    if let Some(why) = &log.truncated {
        eprintln!("warning: {} ends early ({why}); using what is complete", path.display());
    }
    if shown.is_empty() {
        return Ok((frames.into_iter().map(|(_, f)| f).collect(), start));
    }
    let images = shown
        .iter()
        .map(|&id| {
            frames
                .iter()
                .find(|(seq, _)| u64::from(*seq) == id)
                .map(|(_, f)| f.clone())
                .ok_or_else(|| {
                    anyhow!(
                        "{}: frame {id}, shown after a reset or action, is not in the log",
                        path.display()
                    )
                })
        })
        .collect::<Result<Vec<_>>>()?;
    Ok((images, start))
}

/// A demonstration's images, its true start state when known, and its id.
fn load_demo(demo: &str) -> Result<(DemoImages, Option<serde_json::Value>, String)> {
    let path = Path::new(demo);
    if path.is_file() && path.extension().is_some_and(|e| e == "mcap") {
        let (images, start) = load_mcap_demo(path)?;
        let id = path
            .file_stem()
            .map_or_else(|| demo.to_owned(), |n| n.to_string_lossy().into_owned());
        return Ok((images, start, id));
    }
    if path.is_dir() {
        let images =
            ropeline_eval::load_image_folder(path).with_context(|| format!("reading the demonstration {demo}"))?;
        let record = path.join("demo.json");
        let start = if record.is_file() {
            let bytes = std::fs::read(&record).with_context(|| format!("reading {}", record.display()))?;
            let r: ropeline_eval::folders::DemoRecord = serde_json::from_slice(&bytes)
                .with_context(|| format!("{} is not a demonstration record", record.display()))?;
            r.states.first().map(serde_json::to_value).transpose()?
        } else {
            None
        };
        let id = path
            .file_name()
            .map_or_else(|| demo.to_owned(), |n| n.to_string_lossy().into_owned());
        return Ok((images, start, id));
    }
    let parts: Vec<&str> = demo.splitn(3, '-').collect();
    let [prefix, shape, seed] = parts[..] else {
        bail!("--demo {demo:?} is neither a folder nor a scripted id like sim-L-1");
    };
    if prefix != "sim" {
        bail!("--demo {demo:?} is neither a folder nor a scripted id like sim-L-1");
    }
    let seed: u64 = seed.parse().with_context(|| format!("the seed of --demo {demo:?}"))?;
    let d = demonstrate(parse_shape(shape)?, seed, &DemoConfig::default())?;
    let start = serde_json::to_value(&d.states[0])?;
    let images = d.images.iter().map(|rgb| (d.image_size, rgb.clone())).collect();
    Ok((images, Some(start), d.id))
}
