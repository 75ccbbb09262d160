//! The evaluation's run journal: every finished run, appended as one JSON line the moment it
//! ends, so that an evaluation killed part way (the paper-scale one runs for hours), started
//! again, runs only the runs it has no line for.
//!
//! The first line says what the runs were made with (the caller's `made_with`: models, settings,
//! demonstrations); a journal made with anything else is not resumed. The summaries are always
//! computed from the runs as the journal gives them back ([`RunJournal::outcomes`]), whether they
//! ran now or before, so a resumed evaluation reports to the last bit what an uninterrupted one
//! does (JSON does not give every float back exactly).
//!
//! Images are kept as PNG (lossless; a simulated rope image compresses ~40×). This module does
//! not run anything and does not decide which runs there are ([`crate::evaluate::plan_runs`]).

use std::collections::HashMap;
use std::fs::{File, OpenOptions};
use std::io::{BufRead, BufReader, Read, Write};
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use base64::Engine;
use ropeline_schemas::{Action, ImageSize};
use ropeline_sim::RopeState;
use serde::{Deserialize, Serialize};

use crate::demonstrator::Demonstration;
use crate::evaluate::{RunOutcome, RunSpec};
use crate::imitate::ImitationRun;

/// The first line's tag: a file without it is not a journal.
const FORMAT: &str = "ropeline-eval-run-journal/1";

/// Longest line read back (a knot run's images are well under 1 MB); anything longer is damage.
const MAX_LINE_BYTES: usize = 64 << 20;

#[derive(Debug, thiserror::Error)]
pub enum JournalError {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path}, line {line}: {problem}; delete the file to run this world's evaluation afresh")]
    Damaged {
        path: PathBuf,
        line: usize,
        problem: String,
    },
    #[error("{path}: no run for demonstration {demo}, method {method}, repeat {repeat}")]
    Missing {
        path: PathBuf,
        demo: String,
        method: String,
        repeat: usize,
    },
    #[error("run (demonstration {demo}, method {method}, repeat {repeat}): {problem}")]
    Encode {
        demo: String,
        method: String,
        repeat: usize,
        problem: String,
    },
}

/// A run by the names that survive a restart (indices into today's lists may not).
#[derive(Debug, Clone, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct RunKey {
    pub demo: String,
    pub method: String,
    pub repeat: usize,
}

impl RunKey {
    pub fn of(spec: RunSpec, demos: &[Demonstration], methods: &[String]) -> Self {
        Self {
            demo: demos[spec.demo].id.clone(),
            method: methods[spec.method].clone(),
            repeat: spec.repeat,
        }
    }
}

#[derive(Serialize, Deserialize)]
struct Header {
    format: String,
    made_with: serde_json::Value,
}

#[derive(Serialize, Deserialize)]
struct Entry {
    #[serde(flatten)]
    key: RunKey,
    #[serde(flatten)]
    result: EntryResult,
}

#[derive(Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
enum EntryResult {
    Run(KeptRun),
    Failed(String),
}

/// An [`ImitationRun`] as the journal keeps it.
#[derive(Serialize, Deserialize)]
struct KeptRun {
    actions: Vec<Action>,
    snapped: Vec<bool>,
    /// Base64 PNG of each `rgb8` image.
    images_png: Vec<String>,
    /// `None` for a NaN (a distance that could not be measured): JSON has no NaN.
    distances_px: Vec<Option<f64>>,
    states: Vec<RopeState>,
}

impl KeptRun {
    fn keep(run: &ImitationRun, size: ImageSize) -> Result<Self, String> {
        let images_png = run
            .images
            .iter()
            .map(|rgb| {
                ropeline_vision::encode_png(size, rgb)
                    .map(|png| base64::engine::general_purpose::STANDARD.encode(png))
                    .map_err(|e| e.to_string())
            })
            .collect::<Result<_, _>>()?;
        Ok(Self {
            actions: run.actions.clone(),
            snapped: run.snapped.clone(),
            images_png,
            distances_px: run.distances_px.iter().map(|d| d.is_finite().then_some(*d)).collect(),
            states: run.states.clone(),
        })
    }

    fn give_back(self) -> Result<ImitationRun, String> {
        let images = self
            .images_png
            .iter()
            .map(|b64| {
                let png = base64::engine::general_purpose::STANDARD
                    .decode(b64)
                    .map_err(|e| format!("an image is not base64: {e}"))?;
                ropeline_vision::decode_png(&png)
                    .map(|(_, rgb)| rgb)
                    .map_err(|e| format!("an image is not a PNG: {e}"))
            })
            .collect::<Result<_, String>>()?;
        Ok(ImitationRun {
            actions: self.actions,
            snapped: self.snapped,
            images,
            distances_px: self.distances_px.into_iter().map(|d| d.unwrap_or(f64::NAN)).collect(),
            states: self.states,
        })
    }
}

/// The top-level keys in which two `made_with` values differ; a key that is null on one side and
/// absent on the other does not differ (a field added later, unset, names nothing the old runs
/// were made with). Values that are not objects differ as a whole (`made_with`).
fn differing_keys(a: &serde_json::Value, b: &serde_json::Value) -> Vec<String> {
    let (Some(a), Some(b)) = (a.as_object(), b.as_object()) else {
        return if without_nulls(a) == without_nulls(b) {
            Vec::new()
        } else {
            vec!["made_with".into()]
        };
    };
    let mut keys: Vec<&String> = a.keys().chain(b.keys()).collect();
    keys.sort();
    keys.dedup();
    let null = serde_json::Value::Null;
    keys.into_iter()
        .filter(|k| without_nulls(a.get(*k).unwrap_or(&null)) != without_nulls(b.get(*k).unwrap_or(&null)))
        .cloned()
        .collect()
}

/// The value with every null-valued object field removed, at any depth.
fn without_nulls(v: &serde_json::Value) -> serde_json::Value {
    match v {
        serde_json::Value::Object(map) => map
            .iter()
            .filter(|(_, v)| !v.is_null())
            .map(|(k, v)| (k.clone(), without_nulls(v)))
            .collect::<serde_json::Map<_, _>>()
            .into(),
        serde_json::Value::Array(items) => items.iter().map(without_nulls).collect(),
        other => other.clone(),
    }
}

/// Renames the journal at `path` to a free `<stem>.replaced-<n>.jsonl` beside it, and says where.
fn set_aside(path: &Path) -> std::io::Result<PathBuf> {
    let stem = path
        .file_stem()
        .map_or_else(|| "journal".into(), |s| s.to_string_lossy().into_owned());
    let dir = path.parent().unwrap_or(Path::new("."));
    let mut n = 1u32;
    loop {
        let candidate = dir.join(format!("{stem}.replaced-{n}.jsonl"));
        if !candidate.exists() {
            std::fs::rename(path, &candidate)?;
            return Ok(candidate);
        }
        n += 1;
    }
}

/// How [`RunJournal::open`] found the file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum JournalStart {
    /// No journal was there.
    New,
    /// A journal made with the same things: its finished runs are kept.
    Resumed { runs: usize },
    /// A journal made with something else (or not a journal): a new one is started, and the old
    /// file is kept beside it, renamed to `kept_as`, so that no finished run is lost to a change
    /// of settings.
    Replaced { reason: String, kept_as: PathBuf },
}

/// An open journal: the runs it holds, and the file new ones are appended to.
pub struct RunJournal {
    path: PathBuf,
    file: Mutex<File>,
    finished: std::collections::HashSet<RunKey>,
}

impl RunJournal {
    /// Opens the journal at `path`, made with `made_with`: resumed when its first line says the
    /// same, started anew otherwise. A torn last line (the process was killed while writing it)
    /// is cut off; damage anywhere else is an error.
    pub fn open(path: &Path, made_with: &serde_json::Value) -> Result<(Self, JournalStart), JournalError> {
        let io = |source| JournalError::Io {
            path: path.to_path_buf(),
            source,
        };
        let start = match File::open(path) {
            Ok(file) => Self::check(path, file, made_with)?,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => None,
            Err(e) => return Err(io(e)),
        };
        let (finished, start) = match start {
            Some(Found::Same { keys, keep_bytes }) => {
                // Cut a torn last line off, so the next entry starts on a line of its own.
                let file = OpenOptions::new().write(true).open(path).map_err(io)?;
                file.set_len(keep_bytes).map_err(io)?;
                let runs = keys.len();
                (keys, JournalStart::Resumed { runs })
            }
            Some(Found::Other(reason)) => {
                let kept_as = set_aside(path).map_err(io)?;
                (Default::default(), JournalStart::Replaced { reason, kept_as })
            }
            None => (Default::default(), JournalStart::New),
        };
        if !matches!(start, JournalStart::Resumed { .. }) {
            if let Some(dir) = path.parent() {
                std::fs::create_dir_all(dir).map_err(|source| JournalError::Io {
                    path: dir.to_path_buf(),
                    source,
                })?;
            }
            let header = Header {
                format: FORMAT.to_owned(),
                made_with: made_with.clone(),
            };
            let mut line = serde_json::to_vec(&header).expect("a JSON value serialises");
            line.push(b'\n');
            std::fs::write(path, line).map_err(io)?;
        }
        let file = OpenOptions::new().append(true).open(path).map_err(io)?;
        Ok((
            Self {
                path: path.to_path_buf(),
                file: Mutex::new(file),
                finished,
            },
            start,
        ))
    }

    fn check(path: &Path, file: File, made_with: &serde_json::Value) -> Result<Option<Found>, JournalError> {
        let mut lines = Lines::new(path, file);
        let Some((first, _)) = lines.next_line()? else {
            return Ok(Some(Found::Other("it was empty".into())));
        };
        let header: Header = match serde_json::from_slice(&first) {
            Ok(h) => h,
            Err(_) => return Ok(Some(Found::Other("its first line is not a journal header".into()))),
        };
        if header.format != FORMAT {
            return Ok(Some(Found::Other(format!("it is in format {}", header.format))));
        }
        let differing = differing_keys(&header.made_with, made_with);
        if !differing.is_empty() {
            return Ok(Some(Found::Other(format!(
                "its runs were made with other models, settings or demonstrations (it differs in {})",
                differing.join(", ")
            ))));
        }
        let mut keys = std::collections::HashSet::new();
        let mut keep_bytes = lines.offset;
        while let Some((line, complete)) = lines.next_line()? {
            if !complete {
                // The last line, without its newline: the write a kill interrupted.
                break;
            }
            let entry: Entry = serde_json::from_slice(&line).map_err(|e| lines.damaged(e.to_string()))?;
            // A failed run is run again on resuming (its failure may have been the kill itself:
            // a robot node stopping first); the later entry is the one that counts.
            if matches!(entry.result, EntryResult::Run(_)) && !keys.insert(entry.key.clone()) {
                return Err(lines.damaged(format!(
                    "demonstration {}, method {}, repeat {} is there twice",
                    entry.key.demo, entry.key.method, entry.key.repeat
                )));
            }
            keep_bytes = lines.offset;
        }
        Ok(Some(Found::Same { keys, keep_bytes }))
    }

    /// Where the journal is.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Whether the journal already holds this run, finished (a failed one is run again).
    pub fn has(&self, key: &RunKey) -> bool {
        self.finished.contains(key)
    }

    /// Appends a finished (or failed) run, whose images are `size`, in one write.
    pub fn append(
        &self,
        key: &RunKey,
        result: &Result<ImitationRun, String>,
        size: ImageSize,
    ) -> Result<(), JournalError> {
        let result = match result {
            Ok(run) => EntryResult::Run(KeptRun::keep(run, size).map_err(|problem| JournalError::Encode {
                demo: key.demo.clone(),
                method: key.method.clone(),
                repeat: key.repeat,
                problem,
            })?),
            Err(message) => EntryResult::Failed(message.clone()),
        };
        let entry = Entry {
            key: key.clone(),
            result,
        };
        let mut line = serde_json::to_vec(&entry).map_err(|e| JournalError::Encode {
            demo: key.demo.clone(),
            method: key.method.clone(),
            repeat: key.repeat,
            problem: e.to_string(),
        })?;
        line.push(b'\n');
        let mut file = self.file.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
        file.write_all(&line).map_err(|source| JournalError::Io {
            path: self.path.clone(),
            source,
        })
    }

    /// Every run of `specs` as the journal gives it back, in `specs` order; a run it lacks is an
    /// error (the evaluation would be reported incomplete otherwise).
    pub fn outcomes(
        &self,
        specs: &[RunSpec],
        demos: &[Demonstration],
        methods: &[String],
    ) -> Result<Vec<RunOutcome>, JournalError> {
        let file = File::open(&self.path).map_err(|source| JournalError::Io {
            path: self.path.clone(),
            source,
        })?;
        let mut lines = Lines::new(&self.path, file);
        lines.next_line()?; // the header, checked when it was opened
        let mut kept: HashMap<RunKey, EntryResult> = HashMap::new();
        while let Some((line, complete)) = lines.next_line()? {
            let entry: Entry = serde_json::from_slice(&line)
                .map_err(|e| lines.damaged(if complete { e.to_string() } else { "a torn line".into() }))?;
            kept.insert(entry.key, entry.result);
        }
        specs
            .iter()
            .map(|&spec| {
                let key = RunKey::of(spec, demos, methods);
                let result = match kept.remove(&key) {
                    Some(EntryResult::Run(run)) => run.give_back().map_err(|problem| JournalError::Damaged {
                        path: self.path.clone(),
                        line: 0,
                        problem: format!(
                            "demonstration {}, method {}, repeat {}: {problem}",
                            key.demo, key.method, key.repeat
                        ),
                    })?,
                    Some(EntryResult::Failed(message)) => {
                        return Ok(RunOutcome {
                            spec,
                            result: Err(message),
                        });
                    }
                    None => {
                        return Err(JournalError::Missing {
                            path: self.path.clone(),
                            demo: key.demo,
                            method: key.method,
                            repeat: key.repeat,
                        });
                    }
                };
                Ok(RunOutcome {
                    spec,
                    result: Ok(result),
                })
            })
            .collect()
    }
}

enum Found {
    Same {
        keys: std::collections::HashSet<RunKey>,
        /// Bytes up to the end of the last whole line.
        keep_bytes: u64,
    },
    Other(String),
}

/// A journal's lines, with the line number and byte offset reached, bounded in length.
struct Lines<'a> {
    path: &'a Path,
    reader: BufReader<File>,
    line: usize,
    offset: u64,
}

impl<'a> Lines<'a> {
    fn new(path: &'a Path, file: File) -> Self {
        Self {
            path,
            reader: BufReader::new(file),
            line: 0,
            offset: 0,
        }
    }

    /// The next line without its newline, and whether it had one.
    fn next_line(&mut self) -> Result<Option<(Vec<u8>, bool)>, JournalError> {
        let mut buf = Vec::new();
        let read = (&mut self.reader)
            .take(MAX_LINE_BYTES as u64 + 1)
            .read_until(b'\n', &mut buf)
            .map_err(|source| JournalError::Io {
                path: self.path.to_path_buf(),
                source,
            })?;
        if read == 0 {
            return Ok(None);
        }
        self.line += 1;
        self.offset += read as u64;
        let complete = buf.last() == Some(&b'\n');
        if !complete && buf.len() > MAX_LINE_BYTES {
            return Err(self.damaged(format!("a line longer than {MAX_LINE_BYTES} bytes")));
        }
        if complete {
            buf.pop();
        }
        Ok(Some((buf, complete)))
    }

    fn damaged(&self, problem: String) -> JournalError {
        JournalError::Damaged {
            path: self.path.to_path_buf(),
            line: self.line,
            problem,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::demonstrator::Shape;
    use ropeline_schemas::PixelPoint;
    use ropeline_sim::SegmentPose;

    const SIZE: ImageSize = ImageSize::new(4, 3);

    fn demo(id: &str) -> Demonstration {
        Demonstration {
            id: id.into(),
            shape: Shape::L,
            seed: 1,
            image_size: SIZE,
            images: vec![vec![0; 36]; 2],
            states: Vec::new(),
            actions: Vec::new(),
            target: Vec::new(),
        }
    }

    fn run(distance: f64) -> ImitationRun {
        let action = Action::new(SIZE, PixelPoint::new(1.5, 2.0), 0.5, 0.05).unwrap();
        let image: Vec<u8> = (0..36).map(|i| (i * 7) as u8).collect();
        ImitationRun {
            actions: vec![action],
            snapped: vec![true],
            images: vec![image.clone(), image.iter().rev().copied().collect()],
            distances_px: vec![distance, f64::NAN],
            states: vec![RopeState {
                segments: vec![SegmentPose {
                    x: 0.1,
                    y: 1.0 / 3.0,
                    z: 0.0065,
                    orientation: None,
                }],
                radius_m: 0.0065,
                segment_length_m: 0.025,
            }],
        }
    }

    fn specs() -> (Vec<Demonstration>, Vec<String>, Vec<RunSpec>) {
        let demos = vec![demo("L-1"), demo("S-1")];
        let methods = vec!["tps_rpm".to_owned(), "replay".to_owned()];
        let specs = vec![
            RunSpec {
                demo: 0,
                method: 0,
                repeat: 0,
            },
            RunSpec {
                demo: 1,
                method: 1,
                repeat: 3,
            },
        ];
        (demos, methods, specs)
    }

    fn made_with(model: &str) -> serde_json::Value {
        serde_json::json!({ "models": [model], "repeats": 10 })
    }

    #[test]
    fn runs_come_back_as_kept_across_a_reopen_and_nothing_else_counts_as_done() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("journal").join("red-green.jsonl");
        let (demos, methods, specs) = specs();
        let (journal, start) = RunJournal::open(&path, &made_with("a")).unwrap();
        assert_eq!(start, JournalStart::New);
        let first = RunKey::of(specs[0], &demos, &methods);
        journal.append(&first, &Ok(run(2.5)), SIZE).unwrap();

        let (journal, start) = RunJournal::open(&path, &made_with("a")).unwrap();
        assert_eq!(start, JournalStart::Resumed { runs: 1 });
        assert!(journal.has(&first));
        let second = RunKey::of(specs[1], &demos, &methods);
        assert!(!journal.has(&second));
        assert!(matches!(
            journal.outcomes(&specs, &demos, &methods),
            Err(JournalError::Missing { repeat: 3, .. })
        ));
        journal
            .append(&second, &Err("the robot timed out".into()), SIZE)
            .unwrap();

        // A failed run is run again on resuming; the later entry counts.
        let (journal, start) = RunJournal::open(&path, &made_with("a")).unwrap();
        assert_eq!(start, JournalStart::Resumed { runs: 1 });
        assert!(!journal.has(&second));
        let outcomes = journal.outcomes(&specs, &demos, &methods).unwrap();
        assert_eq!(outcomes[1].result.as_ref().unwrap_err(), "the robot timed out");
        journal.append(&second, &Ok(run(7.0)), SIZE).unwrap();

        let outcomes = journal.outcomes(&specs, &demos, &methods).unwrap();
        let back = outcomes[0].result.as_ref().unwrap();
        let want = run(2.5);
        assert_eq!(back.images, want.images, "PNG must give the pixels back");
        assert_eq!(back.actions, want.actions);
        assert_eq!(back.snapped, want.snapped);
        assert_eq!(back.states, want.states);
        assert_eq!(back.distances_px[0], 2.5);
        assert!(back.distances_px[1].is_nan());
        assert_eq!(outcomes[1].spec, specs[1]);
        assert_eq!(outcomes[1].result.as_ref().unwrap().distances_px[0], 7.0);
        let (_, start) = RunJournal::open(&path, &made_with("a")).unwrap();
        assert_eq!(start, JournalStart::Resumed { runs: 2 });
    }

    /// A journal made with `made_with("a")` in a folder of its own, holding one run: the folder,
    /// the journal's path and the run's key.
    fn journal_with_one_run() -> (tempfile::TempDir, PathBuf, RunKey) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("w.jsonl");
        let (demos, methods, specs) = specs();
        let key = RunKey::of(specs[0], &demos, &methods);
        let (journal, _) = RunJournal::open(&path, &made_with("a")).unwrap();
        journal.append(&key, &Ok(run(1.0)), SIZE).unwrap();
        (dir, path, key)
    }

    #[test]
    fn a_journal_made_with_other_models_is_replaced_not_resumed() {
        let (dir, path, first) = journal_with_one_run();
        let old = std::fs::read(&path).unwrap();
        let (journal, start) = RunJournal::open(&path, &made_with("b")).unwrap();
        let JournalStart::Replaced { reason, kept_as } = start else {
            panic!("{start:?}")
        };
        assert!(
            reason.contains("other models") && reason.contains("differs in models"),
            "{reason}"
        );
        assert!(!journal.has(&first));
        // The old runs are kept beside the new journal, byte for byte.
        assert_eq!(kept_as, dir.path().join("w.replaced-1.jsonl"));
        assert_eq!(std::fs::read(&kept_as).unwrap(), old);
        std::fs::write(&path, b"not json\n").unwrap();
        let (_, start) = RunJournal::open(&path, &made_with("b")).unwrap();
        assert!(
            matches!(&start, JournalStart::Replaced { reason, kept_as } if reason.contains("header") && kept_as.ends_with("w.replaced-2.jsonl")),
            "{start:?}"
        );
    }

    #[test]
    fn a_field_added_unset_does_not_stop_a_journal_from_resuming() {
        let (_dir, path, first) = journal_with_one_run();
        let mut later = made_with("a");
        later["spatial"] = serde_json::Value::Null;
        let (journal, start) = RunJournal::open(&path, &later).unwrap();
        assert_eq!(start, JournalStart::Resumed { runs: 1 });
        assert!(journal.has(&first));
        later["spatial"] = serde_json::json!("s");
        let (_, start) = RunJournal::open(&path, &later).unwrap();
        assert!(matches!(start, JournalStart::Replaced { reason, .. } if reason.contains("differs in spatial)")));
    }

    #[test]
    fn a_torn_last_line_is_cut_off_and_damage_before_it_is_an_error_naming_the_line() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("w.jsonl");
        let (demos, methods, specs) = specs();
        let (journal, _) = RunJournal::open(&path, &made_with("a")).unwrap();
        let first = RunKey::of(specs[0], &demos, &methods);
        journal.append(&first, &Ok(run(1.0)), SIZE).unwrap();
        let whole = std::fs::read(&path).unwrap();
        // A kill in the middle of the second entry's write.
        let mut torn = whole.clone();
        torn.extend_from_slice(br#"{"demo":"S-1","method":"replay","rep"#);
        std::fs::write(&path, &torn).unwrap();
        let (journal, start) = RunJournal::open(&path, &made_with("a")).unwrap();
        assert_eq!(start, JournalStart::Resumed { runs: 1 });
        assert_eq!(std::fs::read(&path).unwrap(), whole, "the torn line is cut off");
        let second = RunKey::of(specs[1], &demos, &methods);
        journal.append(&second, &Ok(run(4.0)), SIZE).unwrap();
        assert_eq!(journal.outcomes(&specs, &demos, &methods).unwrap().len(), 2);

        // A damaged line that is not the last one.
        let text = String::from_utf8(std::fs::read(&path).unwrap()).unwrap();
        let mut lines: Vec<&str> = text.lines().collect();
        lines[1] = "{\"demo\": 7}";
        std::fs::write(&path, lines.join("\n") + "\n").unwrap();
        let err = RunJournal::open(&path, &made_with("a")).err().unwrap();
        assert!(matches!(&err, JournalError::Damaged { line: 2, .. }), "{err}");
        assert!(err.to_string().contains("w.jsonl, line 2"), "{err}");
    }
}
