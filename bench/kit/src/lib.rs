//! What every `make bench` program shares, so that each one only times its own work:
//!
//! - [`Results`]: the bench's figures, each beside the baseline measured in the same run, written
//!   to `bench/results/<bench>.json` (the files `docs/benchmarks.md` links to), or under
//!   `$ROPELINE_BENCH_DIR` when set;
//! - [`reference_python`] and [`run_reference`]: the venv that `bench/setup.sh` makes (numpy,
//!   FAISS, pinned in `bench/requirements.txt`) and a reference script run in it;
//! - [`allocate_like_the_binary`]: the allocator settings the `ropeline` binary runs with;
//! - [`provenance`]: where a run's figures come from (commit, CPU model, compiler, date), which
//!   every JSON's `settings` records.
//!
//! It is not a timing harness and holds no figures of its own; a bench that cannot reach its
//! reference says why and still writes its own figures.

use std::ffi::OsStr;
use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::{Map, Value, json};

mod provenance;
pub use provenance::{Provenance, provenance};

/// The workspace's `bench/` folder.
pub fn bench_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("the kit sits in bench/kit")
        .to_path_buf()
}

/// Where a bench's JSON goes: `$ROPELINE_BENCH_DIR/<bench>.json`, else `bench/results/<bench>.json`.
pub fn results_path(bench: &str) -> PathBuf {
    std::env::var_os("ROPELINE_BENCH_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| bench_dir().join("results"))
        .join(format!("{bench}.json"))
}

/// One bench's figures: rows of measurements, each naming its baseline from the same run, and
/// the settings they were measured under.
#[derive(Debug)]
pub struct Results {
    bench: String,
    settings: Map<String, Value>,
    rows: Vec<Value>,
}

impl Results {
    pub fn new(bench: &str) -> Self {
        let mut settings = Map::new();
        settings.insert(
            "profile".into(),
            json!(if cfg!(debug_assertions) { "dev" } else { "release" }),
        );
        settings.insert(
            "cpus".into(),
            json!(std::thread::available_parallelism().map_or(1, |n| n.get())),
        );
        let origin = provenance(&bench_dir());
        settings.insert("commit".into(), json!(origin.commit));
        settings.insert("cpu_model".into(), json!(origin.cpu_model));
        settings.insert("rustc".into(), json!(origin.rustc));
        settings.insert("date".into(), json!(origin.date));
        Self {
            bench: bench.to_owned(),
            settings,
            rows: Vec::new(),
        }
    }

    /// Records how the figures were measured (sizes, schedules, the SIMD path chosen).
    pub fn setting(&mut self, key: &str, value: Value) -> &mut Self {
        self.settings.insert(key.to_owned(), value);
        self
    }

    /// Records one measurement (a JSON object: the figure, its baseline, their ratio).
    pub fn row(&mut self, row: Value) -> &mut Self {
        self.rows.push(row);
        self
    }

    /// Writes the JSON and says where; a file that cannot be written is reported, not fatal, so
    /// the figures already printed stand.
    pub fn write(&self) {
        let path = results_path(&self.bench);
        let report = json!({
            "bench": self.bench,
            "settings": self.settings,
            "rows": self.rows,
        });
        let written = path
            .parent()
            .map_or(Ok(()), std::fs::create_dir_all)
            .and_then(|()| std::fs::write(&path, format!("{report:#}\n")));
        match written {
            Ok(()) => println!("{}: figures written to {}", self.bench, path.display()),
            Err(e) => println!("{}: could not write {}: {e}", self.bench, path.display()),
        }
    }
}

/// The reference venv's python, made (or found up to date) by `bench/setup.sh`; the error says
/// why it could not be set up (no python3, no venv module, no package registry).
pub fn reference_python() -> Result<PathBuf, String> {
    let setup = Command::new("bash")
        .arg(bench_dir().join("setup.sh"))
        .output()
        .map_err(|e| format!("cannot run bench/setup.sh: {e}"))?;
    if !setup.status.success() {
        return Err(format!(
            "bench/setup.sh failed: {}",
            String::from_utf8_lossy(&setup.stderr).trim()
        ));
    }
    Ok(PathBuf::from(String::from_utf8_lossy(&setup.stdout).trim()))
}

/// Runs `bench/<script>` with `args` in the reference venv; its standard output parsed as JSON.
pub fn run_reference<S: AsRef<OsStr>>(script: &str, args: &[S]) -> Result<Value, String> {
    let python = reference_python()?;
    let out = Command::new(&python)
        .arg(bench_dir().join(script))
        .args(args)
        .output()
        .map_err(|e| format!("cannot run {}: {e}", python.display()))?;
    if !out.status.success() {
        return Err(format!(
            "bench/{script} failed: {}",
            String::from_utf8_lossy(&out.stderr).trim()
        ));
    }
    serde_json::from_slice(&out.stdout).map_err(|e| format!("unreadable output of bench/{script}: {e}"))
}

/// `v` as a printable figure, or "n/a" where the reference could not be measured.
pub fn shown(v: Option<f64>, unit: &str) -> String {
    v.map_or("n/a".to_owned(), |v| format!("{v:.1}{unit}"))
}

/// The allocator settings the `ropeline` binary starts with (`keep_large_allocations` in
/// `pipeline/src/main.rs`: large buffers served from the heap and kept, not returned to the
/// kernel and faulted in again on every training step), so that a bench measures what a user
/// gets. Call it first in `main`.
pub fn allocate_like_the_binary() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only sets allocator parameters, here before any other thread exists.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 512 << 20);
        libc::mallopt(libc::M_TRIM_THRESHOLD, 1 << 30);
    }
}
