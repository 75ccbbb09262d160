//! Where a bench run's figures come from: the commit of the tree that was built, the CPU it ran on,
//! the compiler that built it and when it ran. A value that cannot be found says "unknown" and
//! why, so a JSON never claims an origin it does not know.

use std::path::Path;
use std::process::Command;
use std::time::{SystemTime, UNIX_EPOCH};

/// The origin of one run's figures, as every bench JSON's `settings` records it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Provenance {
    /// `git rev-parse HEAD` of the workspace, with `-dirty` when tracked files had changes.
    pub commit: String,
    /// The model name of the first CPU in `/proc/cpuinfo`.
    pub cpu_model: String,
    /// `rustc --version` of the compiler that built the bench.
    pub rustc: String,
    /// When the run started, UTC, ISO 8601 (`2026-12-25T07:00:00Z`).
    pub date: String,
}

/// The origin of the figures of the run under way, built from the checkout at `checkout`.
pub fn provenance(checkout: &Path) -> Provenance {
    Provenance {
        commit: commit(checkout),
        cpu_model: std::fs::read_to_string("/proc/cpuinfo")
            .ok()
            .and_then(|info| cpu_model(&info))
            .unwrap_or_else(|| "unknown (no model name in /proc/cpuinfo)".to_owned()),
        rustc: env!("ROPELINE_BENCH_RUSTC").to_owned(),
        date: SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map_or_else(|_| "unknown (clock before 1970)".to_owned(), |d| iso_date(d.as_secs())),
    }
}

/// The commit checked out at `dir`, `-dirty` when tracked files differ from it.
fn commit(dir: &Path) -> String {
    let git = |args: &[&str]| {
        Command::new("git")
            .arg("-C")
            .arg(dir)
            .args(args)
            .output()
            .map_err(|e| format!("cannot run git: {e}"))
            .and_then(|out| {
                if out.status.success() {
                    Ok(String::from_utf8_lossy(&out.stdout).trim().to_owned())
                } else {
                    Err(String::from_utf8_lossy(&out.stderr).trim().to_owned())
                }
            })
    };
    match (
        git(&["rev-parse", "HEAD"]),
        git(&["status", "--porcelain", "--untracked-files=no"]),
    ) {
        (Ok(head), Ok(changes)) => with_dirty_mark(&head, !changes.is_empty()),
        (Err(why), _) | (_, Err(why)) => format!("unknown ({why})"),
    }
}

fn with_dirty_mark(head: &str, dirty: bool) -> String {
    if dirty {
        format!("{head}-dirty")
    } else {
        head.to_owned()
    }
}

/// The first `model name` of a `/proc/cpuinfo` text.
fn cpu_model(cpuinfo: &str) -> Option<String> {
    cpuinfo.lines().find_map(|line| {
        let (key, value) = line.split_once(':')?;
        (key.trim() == "model name" && !value.trim().is_empty()).then(|| value.trim().to_owned())
    })
}

/// Seconds since the Unix epoch as an ISO 8601 UTC timestamp.
fn iso_date(secs: u64) -> String {
    let days = secs / 86_400;
    let rest = secs % 86_400;
    let (year, month, day) = civil_from_days(days);
    format!(
        "{year:04}-{month:02}-{day:02}T{:02}:{:02}:{:02}Z",
        rest / 3600,
        rest % 3600 / 60,
        rest % 60
    )
}

/// The proleptic Gregorian date `days` after 1970-01-01 (Howard Hinnant's `civil_from_days`).
fn civil_from_days(days: u64) -> (u64, u64, u64) {
    let z = days + 719_468;
    let era = z / 146_097;
    let doe = z % 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + u64::from(month <= 2);
    (year, month, day)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dates_match_known_timestamps() {
        assert_eq!(iso_date(0), "1970-01-01T00:00:00Z");
        assert_eq!(iso_date(951_782_400), "2000-02-29T00:00:00Z");
        assert_eq!(iso_date(1_709_251_199), "2024-02-29T23:59:59Z");
        assert_eq!(iso_date(1_798_243_200), "2026-12-26T00:00:00Z");
    }

    #[test]
    fn the_first_model_name_is_the_cpu() {
        let info = "processor\t: 0\nvendor_id\t: AuthenticAMD\nmodel name\t: AMD EPYC 7B13\n\n\
                    processor\t: 1\nmodel name\t: other\n";
        assert_eq!(cpu_model(info).as_deref(), Some("AMD EPYC 7B13"));
        assert_eq!(cpu_model("processor\t: 0\nmodel name\t:\n"), None);
        assert_eq!(cpu_model(""), None);
    }

    #[test]
    fn a_changed_tree_is_marked_dirty() {
        assert_eq!(with_dirty_mark("abc", false), "abc");
        assert_eq!(with_dirty_mark("abc", true), "abc-dirty");
    }

    #[test]
    fn this_run_names_a_commit_and_a_compiler() {
        let origin = provenance(Path::new(env!("CARGO_MANIFEST_DIR")));
        let head = origin.commit.trim_end_matches("-dirty");
        assert!(
            head.len() == 40 && head.chars().all(|c| c.is_ascii_hexdigit()) || origin.commit.starts_with("unknown ("),
            "{origin:?}"
        );
        assert!(
            origin.rustc.starts_with("rustc ") || origin.rustc == "unknown",
            "{origin:?}"
        );
        assert!(origin.date.ends_with('Z') && origin.date.len() == 20, "{origin:?}");
    }
}
