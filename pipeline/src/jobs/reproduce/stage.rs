//! A stage of the run: done once, its result kept in `<out>/stages/<name>.json` and read back on
//! every later run instead of doing it again.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::jobs::JobContext;

/// One finished stage as its marker file holds it.
#[derive(Debug, Clone, Serialize, serde::Deserialize)]
pub struct Marker<T> {
    pub stage: String,
    /// Wall time of the run that finished the stage.
    pub wall_s: f64,
    /// Seconds from the stage's first start to its end, across interrupted runs (and the time
    /// between them); absent for stages finished before it was recorded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub since_first_start_s: Option<f64>,
    /// Bytes the stage's outputs take on disk when it finished.
    pub bytes: u64,
    pub result: T,
}

/// Where the markers live.
pub struct Stages {
    dir: PathBuf,
    total: usize,
    done: usize,
    /// The stages run (or found finished) so far, in order.
    order: Vec<String>,
}

impl Stages {
    pub fn new(out: &Path, total: usize) -> Self {
        Self {
            dir: out.join("stages"),
            total,
            done: 0,
            order: Vec::new(),
        }
    }

    /// The stages run (or found finished) so far, in order.
    pub fn names(&self) -> &[String] {
        &self.order
    }

    fn marker_path(&self, name: &str) -> PathBuf {
        self.dir.join(format!("{name}.json"))
    }

    /// The finished stage `name`, if it is.
    pub fn finished<T: DeserializeOwned>(&self, name: &str) -> Result<Option<Marker<T>>> {
        let path = self.marker_path(name);
        match std::fs::read(&path) {
            Ok(bytes) => serde_json::from_slice(&bytes)
                .map(Some)
                .with_context(|| format!("reading {} (delete it to redo the stage)", path.display())),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
            Err(e) => Err(e).with_context(|| format!("reading {}", path.display())),
        }
    }

    /// Stage `name`'s result: read from its marker when it finished before, else computed by
    /// `work` and its marker written (atomically, last). `size` measures its outputs on disk.
    pub fn run<T: Serialize + DeserializeOwned>(
        &mut self,
        ctx: &JobContext,
        name: &str,
        work: impl FnOnce() -> Result<T>,
        size: impl FnOnce(&T) -> u64,
    ) -> Result<T> {
        self.done += 1;
        self.order.push(name.to_owned());
        let head = format!("stage {}/{} {name}", self.done, self.total);
        if let Some(marker) = self.finished::<T>(name)? {
            ctx.say(format!("{head}: done earlier in {:.0} s", marker.wall_s));
            return Ok(marker.result);
        }
        ctx.say(format!("{head}: starting"));
        let first_start = self.first_start(name)?;
        let started = Instant::now();
        let result = work().with_context(|| format!("stage {name}"))?;
        let marker = Marker {
            stage: name.to_owned(),
            wall_s: started.elapsed().as_secs_f64(),
            since_first_start_s: Some(unix_now() - first_start),
            bytes: size(&result),
            result,
        };
        std::fs::create_dir_all(&self.dir).with_context(|| format!("creating {}", self.dir.display()))?;
        let path = self.marker_path(name);
        let bytes = serde_json::to_vec_pretty(&marker)?;
        ropeline_store::fsutil::write_atomic(&path, &bytes).with_context(|| format!("writing {}", path.display()))?;
        // The result as a later run will read it: JSON does not give every float back to the last
        // bit, and the report must not depend on whether a stage ran now or before.
        let marker: Marker<T> =
            serde_json::from_slice(&bytes).with_context(|| format!("reading {}", path.display()))?;
        ctx.say(format!(
            "{head}: done in {:.0} s ({:.1} MB)",
            marker.wall_s,
            marker.bytes as f64 / 1e6
        ));
        Ok(marker.result)
    }
}

impl Stages {
    /// When stage `name` was first started (Unix seconds), recorded by the first attempt.
    fn first_start(&self, name: &str) -> Result<f64> {
        std::fs::create_dir_all(&self.dir).with_context(|| format!("creating {}", self.dir.display()))?;
        let path = self.dir.join(format!("{name}.first-start"));
        if let Some(t) = std::fs::read_to_string(&path).ok().and_then(|s| s.trim().parse().ok()) {
            return Ok(t);
        }
        let now = unix_now();
        ropeline_store::fsutil::write_atomic(&path, now.to_string().as_bytes())
            .with_context(|| format!("writing {}", path.display()))?;
        Ok(now)
    }
}

fn unix_now() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

/// Bytes of the files under `path` (0 when it does not exist).
pub fn disk_bytes(path: &Path) -> u64 {
    let Ok(meta) = std::fs::symlink_metadata(path) else {
        return 0;
    };
    if !meta.is_dir() {
        return meta.len();
    }
    std::fs::read_dir(path)
        .map(|entries| entries.flatten().map(|e| disk_bytes(&e.path())).sum())
        .unwrap_or(0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_stage_returns_what_a_later_run_reads_and_runs_once() {
        let dir = tempfile::tempdir().unwrap();
        let ctx = JobContext::detached();
        // 7/69: a ratio the validation accuracies hold, which JSON gives back one bit off.
        let value = 7.0_f64 / 69.0;
        let mut first = Stages::new(dir.path(), 1);
        let now: f64 = first.run(&ctx, "ratio", || Ok(value), |_| 0).unwrap();
        let mut second = Stages::new(dir.path(), 1);
        let later: f64 = second
            .run(&ctx, "ratio", || panic!("a finished stage must not run again"), |_| 0)
            .unwrap();
        assert_eq!(now.to_bits(), later.to_bits());
        assert_eq!(second.names(), ["ratio"]);
    }
}
