//! `ropeline ingest <files|folders>...`: flags into an [`IngestJob`] (`crate::jobs::ingest`).
//!
//! Exit status:
//! - 0: every file was ingested cleanly or skipped (already in the store).
//! - 3: some files were damaged (truncated, corrupt chunks, bad messages, ...) or unreadable;
//!   everything recoverable was ingested and committed, and the report lists each problem with
//!   its file and byte offset.
//! - 1: an error stopped the run (bad arguments, unusable store, failed commit); nothing of the
//!   group being ingested was committed, and a rerun resumes.
//! - 2: usage error.

use std::path::PathBuf;

use crate::jobs::ingest::{IngestJob, Ros2Overrides};

#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// MCAP log files, folders searched recursively for `*.mcap`, or object-store URLs of a log
    /// or of a prefix holding logs (`file:///…`, `memory://…`; cloud schemes in a cloud build).
    #[arg(required = true)]
    pub inputs: Vec<String>,
    /// Re-ingest sources already in the store, replacing their rows.
    #[arg(long)]
    pub force: bool,
    /// Write the machine-readable JSON report of the run here.
    #[arg(long)]
    pub report: Option<PathBuf>,
    /// Hide the progress bar.
    #[arg(long)]
    pub no_progress: bool,
    /// Ingest only part I of N of the logs (0-based, by content hash), so that N processes, on
    /// one machine or many, ingest into one store side by side: `--partition 0/4` … `3/4`.
    #[arg(long, value_name = "I/N")]
    pub partition: Option<ropeline_ingest::Partition>,
    /// rosbag2 recordings: the colour image topic ([ingest.ros2] rgb_topic; see docs/ros2.md).
    #[arg(long, value_name = "TOPIC")]
    pub ros2_rgb_topic: Option<String>,
    /// rosbag2: the depth image topic aligned to the colour camera ([ingest.ros2] depth_topic).
    #[arg(long, value_name = "TOPIC")]
    pub ros2_depth_topic: Option<String>,
    /// rosbag2: the colour camera's CameraInfo topic ([ingest.ros2] camera_info_topic).
    #[arg(long, value_name = "TOPIC")]
    pub ros2_camera_info_topic: Option<String>,
    /// rosbag2: the action topic ([ingest.ros2] action_topic).
    #[arg(long, value_name = "TOPIC")]
    pub ros2_action_topic: Option<String>,
    /// rosbag2: the table-to-image homography, nine numbers row by row ([ingest.ros2] table_to_image).
    #[arg(long, value_name = "H11,H12,...,H33", value_parser = parse_homography)]
    pub ros2_table_to_image: Option<[[f64; 3]; 3]>,
    /// rosbag2: seconds after an action is done before its after frame ([ingest.ros2] settle_s).
    #[arg(long, value_name = "SECONDS")]
    pub ros2_settle_s: Option<f64>,
}

/// Nine comma-separated numbers, row by row.
fn parse_homography(s: &str) -> Result<[[f64; 3]; 3], String> {
    let values: Vec<f64> = s
        .split(',')
        .map(|v| {
            v.trim()
                .parse::<f64>()
                .map_err(|e| format!("{v:?} is not a number: {e}"))
        })
        .collect::<Result<_, _>>()?;
    if values.len() != 9 {
        return Err(format!("a homography is 9 numbers, row by row; got {}", values.len()));
    }
    Ok([
        [values[0], values[1], values[2]],
        [values[3], values[4], values[5]],
        [values[6], values[7], values[8]],
    ])
}

impl Args {
    pub fn job(&self) -> IngestJob {
        IngestJob {
            inputs: self.inputs.clone(),
            force: self.force,
            report: self.report.clone(),
            progress: !self.no_progress,
            partition: self.partition,
            ros2: Ros2Overrides {
                rgb_topic: self.ros2_rgb_topic.clone(),
                depth_topic: self.ros2_depth_topic.clone(),
                camera_info_topic: self.ros2_camera_info_topic.clone(),
                action_topic: self.ros2_action_topic.clone(),
                table_to_image: self.ros2_table_to_image,
                settle_s: self.ros2_settle_s,
            },
        }
    }
}
