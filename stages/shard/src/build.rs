//! Building a shard set from a pinned store snapshot.
//!
//! 1. The transitions table is read by column (ids, split, source, frame ids, labels, the action's
//!    continuous values for its [`BinOffsets`], flags) and filtered; the kept transitions are sorted
//!    by id and each split is permuted by a ChaCha8 RNG seeded from `config.seed`, so the order
//!    depends only on the snapshot and the config. With `pick_grid = workspace` the pick labels
//!    and offsets are recomputed on the workspace's grid, placed from the training picks.
//! 2. The frames table is streamed file by file, reading only `frame_id`, `width`, `height`,
//!    `encoding` and `image`; each needed frame is decoded, resized to `input_size` and appended
//!    to a spill file, so memory holds one store file's images at a time whatever the store size.
//! 3. The shards are written in the shuffled order from the spill file (positional reads).
//!
//! The set is written in a temporary directory beside its final place and renamed into place
//! whole, so a crash never leaves a half-written set under the set's id.

use std::collections::{BTreeSet, HashMap, HashSet};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::ops::ControlFlow;
use std::os::unix::fs::FileExt;
use std::path::{Path, PathBuf};

use arrow::array::{Array, RecordBatch};
use arrow::datatypes::{Float32Type, Float64Type, UInt8Type, UInt16Type, UInt32Type};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use ropeline_schemas::action::{MAX_LENGTH_M, MIN_LENGTH_M};
use ropeline_schemas::tables::TRANSITION_QUALITY_FLAGS;
use ropeline_schemas::{
    Action, ActionGrid, BinOffsets, DiscreteAction, ImageSize, LengthBin, PickClass, PickRegion, PixelPoint, Source,
    Split, Table, ThetaBin, rows,
};
use ropeline_store::frames::scan_frames;
use ropeline_store::{FileEntry, ScanOptions, Snapshot};
use ropeline_vision::{RESIZE_METHOD, decode_frame, resize_rgb};

use crate::config::{PickGrid, ShardConfig};
use crate::error::{Result, ShardError, io};
use crate::format::{
    FORMAT_VERSION, FilterCounts, MAGIC, MANIFEST_FILE, ShardFileEntry, ShardHeader, ShardManifest, SkippedTransition,
    SplitIndex, image_bytes, label_bytes, shard_file_name,
};
use crate::set::{ShardSet, permutation};

/// The id of the set built from `snapshot` with `cfg`: the first 16 hex digits of the BLAKE3 of
/// (format version, snapshot, normalised config).
pub fn set_id(snapshot: u64, cfg: &ShardConfig) -> String {
    let key = serde_json::json!({
        "format_version": FORMAT_VERSION,
        "snapshot": snapshot,
        "config": cfg.normalized(),
    });
    let bytes = serde_json::to_vec(&key).expect("a config serialises");
    blake3::hash(&bytes).to_hex()[..16].to_string()
}

/// What [`build`] did.
#[derive(Debug)]
pub struct BuildOutcome {
    pub set: ShardSet,
    /// `false`: an identical set already existed and nothing was written.
    pub created: bool,
}

/// A transition that passed the filters.
struct Candidate {
    id: String,
    split: Split,
    source: Source,
    round: u32,
    before: String,
    after: String,
    /// Step of the action within its episode (0: the reset rope's first action).
    step: u32,
    image: ImageSize,
    action: Action,
    label: DiscreteAction,
    offsets: BinOffsets,
}

/// Builds (or finds) the shard set of `snap` with `cfg` under `shards_root/<set id>/`.
pub fn build(snap: &Snapshot<'_>, cfg: &ShardConfig, shards_root: &Path) -> Result<BuildOutcome> {
    cfg.validate()?;
    let cfg = cfg.normalized();
    let snapshot = snap.id().0;
    let id = set_id(snapshot, &cfg);
    let final_dir = shards_root.join(&id);
    if let Some(set) = existing(&final_dir, &id, snapshot, &cfg) {
        return Ok(BuildOutcome { set, created: false });
    }
    std::fs::create_dir_all(shards_root).map_err(io(shards_root))?;
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos())
        .unwrap_or(0);
    let tmp = TempDir(shards_root.join(format!(".tmp-{id}-{}-{nanos}", std::process::id())));
    std::fs::create_dir(&tmp.0).map_err(io(&tmp.0))?;

    let (mut candidates, mut skipped, mut filtered) = read_transitions(snap, &cfg)?;
    let pick_region = match cfg.pick_grid {
        PickGrid::Image => PickRegion::WHOLE_IMAGE,
        PickGrid::Workspace => {
            let region = workspace_region(&candidates)?;
            relabel_picks(&mut candidates, region);
            region
        }
    };
    keep_subset(&mut candidates, &cfg, &mut filtered);
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let mut order: [Vec<usize>; 2] = [Vec::new(), Vec::new()];
    for (i, c) in candidates.iter().enumerate() {
        order[usize::from(c.split == Split::Val)].push(i);
    }
    for o in &mut order {
        let perm = permutation(o.len(), &mut rng);
        *o = perm.into_iter().map(|k| o[k]).collect();
    }

    let spill_path = tmp.0.join("spill.bin");
    let frames = spill_frames(snap, &candidates, cfg.input_size, &spill_path)?;
    let spill = File::open(&spill_path).map_err(io(&spill_path))?;

    let img = image_bytes(cfg.input_size);
    let mut splits = [SplitIndex::default(), SplitIndex::default()];
    for (s, split) in [Split::Train, Split::Val].into_iter().enumerate() {
        let mut usable: Vec<(usize, u64, u64)> = Vec::new();
        for &i in &order[s] {
            let c = &candidates[i];
            match (
                frame_slot(&frames, &c.before, "before", snapshot),
                frame_slot(&frames, &c.after, "after", snapshot),
            ) {
                (Ok(b), Ok(a)) => usable.push((i, b, a)),
                (Err(reason), _) | (_, Err(reason)) => skipped.push(SkippedTransition {
                    transition_id: c.id.clone(),
                    reason,
                }),
            }
        }
        for (j, chunk) in usable.chunks(cfg.samples_per_shard as usize).enumerate() {
            let file = shard_file_name(split, j);
            let path = tmp.0.join(&file);
            let header = ShardHeader {
                format_version: FORMAT_VERSION,
                set_id: id.clone(),
                split,
                index: j as u32,
                input_size: cfg.input_size,
                transition_ids: chunk.iter().map(|&(i, _, _)| candidates[i].id.clone()).collect(),
            };
            let header = serde_json::to_vec(&header).expect("a header serialises");
            let mut w = HashWriter::create(&path)?;
            w.write(MAGIC)?;
            w.write(&(header.len() as u64).to_le_bytes())?;
            w.write(&header)?;
            let mut buf = vec![0u8; img];
            for &(i, b, a) in chunk {
                for slot in [b, a] {
                    spill
                        .read_exact_at(&mut buf, slot * img as u64)
                        .map_err(io(&spill_path))?;
                    w.write(&buf)?;
                }
                w.write(&label_bytes(&candidates[i].label, &candidates[i].offsets))?;
            }
            let (bytes, blake3) = w.finish()?;
            splits[s].shards.push(ShardFileEntry {
                file,
                samples: chunk.len() as u32,
                bytes,
                blake3,
            });
            splits[s].samples += chunk.len() as u64;
        }
    }
    drop(spill);
    std::fs::remove_file(&spill_path).map_err(io(&spill_path))?;
    skipped.sort_by(|a, b| a.transition_id.cmp(&b.transition_id));

    let [train, val] = splits;
    let manifest = ShardManifest {
        format_version: FORMAT_VERSION,
        set_id: id.clone(),
        snapshot,
        input_size: cfg.input_size,
        samples_per_shard: cfg.samples_per_shard,
        pick_region,
        config: cfg.clone(),
        resize: RESIZE_METHOD.into(),
        train,
        val,
        skipped,
        filtered,
        // Whole seconds: RFC 3339 prints as many fraction digits as are not zero, which made the
        // manifest's length (and a set's bytes) differ from one build of the same set to another.
        created_at: time::OffsetDateTime::now_utc()
            .replace_nanosecond(0)
            .unwrap_or_else(|_| time::OffsetDateTime::now_utc())
            .format(&time::format_description::well_known::Rfc3339)
            .unwrap_or_else(|_| "unknown".into()),
    };
    let mpath = tmp.0.join(MANIFEST_FILE);
    let text = serde_json::to_vec_pretty(&manifest).expect("a manifest serialises");
    let mut f = File::create(&mpath).map_err(io(&mpath))?;
    f.write_all(&text).and_then(|()| f.sync_all()).map_err(io(&mpath))?;
    drop(f);

    publish(&tmp.0, &final_dir, &id, snapshot, &cfg)?;
    tmp.disarm();
    if let Ok(d) = File::open(shards_root) {
        let _ = d.sync_all();
    }
    Ok(BuildOutcome {
        set: ShardSet::open(&final_dir)?,
        created: true,
    })
}

/// The set at `dir` if it is complete and was built from `snapshot` with `cfg`.
fn existing(dir: &Path, id: &str, snapshot: u64, cfg: &ShardConfig) -> Option<ShardSet> {
    if !dir.join(MANIFEST_FILE).is_file() {
        return None;
    }
    let set = ShardSet::open(dir).ok()?;
    let m = set.manifest();
    let same = m.set_id == id && m.snapshot == snapshot && &m.config == cfg;
    (same && set.verify().is_ok()).then_some(set)
}

/// Renames the finished `tmp` to `final_dir`. If another builder got there first with a valid set,
/// ours is dropped; an invalid leftover there is moved aside and deleted.
fn publish(tmp: &Path, final_dir: &Path, id: &str, snapshot: u64, cfg: &ShardConfig) -> Result<()> {
    if !final_dir.exists() {
        if std::fs::rename(tmp, final_dir).is_ok() {
            return Ok(());
        }
        if !final_dir.exists() {
            return std::fs::rename(tmp, final_dir).map_err(io(final_dir));
        }
    }
    if existing(final_dir, id, snapshot, cfg).is_some() {
        // A concurrent build of the same set won; the sets are identical.
        let _ = std::fs::remove_dir_all(tmp);
        return Ok(());
    }
    let stale = final_dir.with_file_name(format!(".stale-{id}-{}", std::process::id()));
    std::fs::rename(final_dir, &stale).map_err(io(final_dir))?;
    std::fs::remove_dir_all(&stale).map_err(io(&stale))?;
    std::fs::rename(tmp, final_dir).map_err(io(final_dir))
}

/// Removes the temporary set directory unless the build finished.
struct TempDir(PathBuf);

impl TempDir {
    fn disarm(self) {
        std::mem::forget(self);
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// A buffered file writer that hashes and counts what it writes.
struct HashWriter {
    path: PathBuf,
    out: BufWriter<File>,
    hasher: blake3::Hasher,
    bytes: u64,
}

impl HashWriter {
    fn create(path: &Path) -> Result<Self> {
        let f = File::create(path).map_err(io(path))?;
        Ok(HashWriter {
            path: path.to_path_buf(),
            out: BufWriter::with_capacity(1 << 20, f),
            hasher: blake3::Hasher::new(),
            bytes: 0,
        })
    }

    fn write(&mut self, data: &[u8]) -> Result<()> {
        self.hasher.update(data);
        self.bytes += data.len() as u64;
        self.out.write_all(data).map_err(io(&self.path))
    }

    fn finish(self) -> Result<(u64, String)> {
        let f = self.out.into_inner().map_err(|e| ShardError::Io {
            path: self.path.clone(),
            source: e.into_error(),
        })?;
        f.sync_all().map_err(io(&self.path))?;
        Ok((self.bytes, self.hasher.finalize().to_hex().to_string()))
    }
}

fn bad(column: &'static str, reason: impl Into<String>) -> ShardError {
    ShardError::BadColumn {
        column,
        reason: reason.into(),
    }
}

fn strings<'b>(b: &'b RecordBatch, column: &'static str) -> Result<&'b arrow::array::StringArray> {
    rows::column(b, column).map_err(|e| bad(column, e.to_string()))
}

fn prim<'b, T: arrow::datatypes::ArrowPrimitiveType>(
    b: &'b RecordBatch,
    column: &'static str,
) -> Result<&'b arrow::array::PrimitiveArray<T>> {
    rows::column(b, column).map_err(|e| bad(column, e.to_string()))
}

fn bools<'b>(b: &'b RecordBatch, column: &'static str) -> Result<&'b arrow::array::BooleanArray> {
    rows::column(b, column).map_err(|e| bad(column, e.to_string()))
}

const FLAGS: [&str; TRANSITION_QUALITY_FLAGS.len()] = TRANSITION_QUALITY_FLAGS;

/// The transitions passing the filters (sorted by id), those that cannot be samples, and counts.
/// Applies `random_subset` and `val_sources` to the filtered transitions (sorted by id).
fn keep_subset(candidates: &mut Vec<Candidate>, cfg: &ShardConfig, counts: &mut FilterCounts) {
    let in_subset: Option<HashSet<usize>> = cfg.random_subset.map(|n| {
        let mut random: Vec<(u64, usize)> = candidates
            .iter()
            .enumerate()
            .filter(|(_, c)| c.source == Source::Random)
            .map(|(i, c)| (subset_rank(cfg.seed, &c.id), i))
            .collect();
        random.sort_unstable();
        random.into_iter().take(n as usize).map(|(_, i)| i).collect()
    });
    let mut index = 0;
    candidates.retain(|c| {
        let i = index;
        index += 1;
        match c.split {
            Split::Val if !cfg.validates_on(c.source) => {
                counts.not_validated += 1;
                false
            }
            Split::Train if c.source == Source::Random && in_subset.as_ref().is_some_and(|s| !s.contains(&i)) => {
                counts.outside_subset += 1;
                false
            }
            _ => true,
        }
    });
    counts.kept -= counts.not_validated + counts.outside_subset;
}

/// A transition's place in the seeded order that nested random subsets are cut from (ties, which
/// a 64-bit hash all but never has, go to the earlier id: the candidates are sorted by id).
fn subset_rank(seed: u64, transition_id: &str) -> u64 {
    let mut h = blake3::Hasher::new();
    h.update(&seed.to_le_bytes());
    h.update(transition_id.as_bytes());
    let bytes = h.finalize();
    u64::from_le_bytes(bytes.as_bytes()[..8].try_into().expect("8 bytes"))
}

fn read_transitions(
    snap: &Snapshot<'_>,
    cfg: &ShardConfig,
) -> Result<(Vec<Candidate>, Vec<SkippedTransition>, FilterCounts)> {
    let mut columns: Vec<String> = [
        "transition_id",
        "step",
        "round",
        "source",
        "split",
        "before_frame_id",
        "after_frame_id",
        "pick_class",
        "theta_bin",
        "length_bin",
        "image_width",
        "image_height",
        "pick_px_x",
        "pick_px_y",
        "theta_rad",
        "length_m",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    columns.extend(FLAGS.iter().map(|s| s.to_string()));
    let opts = ScanOptions {
        columns: Some(columns),
        batch_size: 8192,
    };
    let (mut out, mut skipped, mut counts) = (Vec::new(), Vec::new(), FilterCounts::default());
    for batches in snap.scan(Table::Transitions, &opts) {
        for b in batches? {
            let (tid, src, split) = (
                strings(&b, "transition_id")?,
                strings(&b, "source")?,
                strings(&b, "split")?,
            );
            let (before, after) = (strings(&b, "before_frame_id")?, strings(&b, "after_frame_id")?);
            let round = prim::<UInt32Type>(&b, "round")?;
            let step = prim::<UInt32Type>(&b, "step")?;
            let pick = prim::<UInt16Type>(&b, "pick_class")?;
            let (theta, length) = (
                prim::<UInt8Type>(&b, "theta_bin")?,
                prim::<UInt8Type>(&b, "length_bin")?,
            );
            let continuous = ContinuousColumns::of(&b)?;
            let flags = FLAGS.iter().map(|f| bools(&b, f)).collect::<Result<Vec<_>>>()?;
            for i in 0..b.num_rows() {
                counts.transitions += 1;
                let source = Source::parse(src.value(i)).ok_or_else(|| bad("source", src.value(i)))?;
                if !cfg.sources.contains(&source) {
                    counts.other_source += 1;
                    continue;
                }
                if cfg.exclude_flagged && flags.iter().any(|f| f.is_valid(i) && f.value(i)) {
                    counts.flagged += 1;
                    continue;
                }
                counts.kept += 1;
                let id = tid.value(i).to_string();
                let label = (|| {
                    Ok::<_, ropeline_schemas::ActionError>(DiscreteAction {
                        pick: PickClass::new(u32::from(pick.value(i)))?,
                        theta: ThetaBin::new(u32::from(theta.value(i)))?,
                        length: LengthBin::new(u32::from(length.value(i)))?,
                    })
                })();
                let label = match label {
                    Ok(l) => l,
                    Err(e) => {
                        skipped.push(SkippedTransition {
                            transition_id: id,
                            reason: format!("labels out of range: {e}"),
                        });
                        continue;
                    }
                };
                let action = match continuous.action(i) {
                    Ok(a) => a,
                    Err(e) => {
                        skipped.push(SkippedTransition {
                            transition_id: id,
                            reason: format!("action out of range: {e}"),
                        });
                        continue;
                    }
                };
                let image = continuous.image(i);
                out.push(Candidate {
                    id,
                    split: Split::parse(split.value(i)).ok_or_else(|| bad("split", split.value(i)))?,
                    source,
                    round: round.value(i),
                    before: before.value(i).into(),
                    after: after.value(i).into(),
                    step: step.value(i),
                    image,
                    offsets: ActionGrid::new(image).offsets(&action, &label),
                    action,
                    label,
                });
            }
        }
    }
    out.sort_by(|a, b| a.id.cmp(&b.id));
    let mut seen = HashSet::new();
    out.retain(|c| {
        let first = seen.insert(c.id.clone());
        if !first {
            skipped.push(SkippedTransition {
                transition_id: c.id.clone(),
                reason: "duplicate transition id in the snapshot; only its first row is used".into(),
            });
        }
        first
    });
    Ok((out, skipped, counts))
}

/// The transitions table's continuous action columns, for the samples' [`BinOffsets`].
struct ContinuousColumns<'b> {
    width: &'b arrow::array::PrimitiveArray<UInt32Type>,
    height: &'b arrow::array::PrimitiveArray<UInt32Type>,
    pick_x: &'b arrow::array::PrimitiveArray<Float32Type>,
    pick_y: &'b arrow::array::PrimitiveArray<Float32Type>,
    theta: &'b arrow::array::PrimitiveArray<Float64Type>,
    length: &'b arrow::array::PrimitiveArray<Float64Type>,
}

impl<'b> ContinuousColumns<'b> {
    fn of(b: &'b RecordBatch) -> Result<Self> {
        Ok(Self {
            width: prim(b, "image_width")?,
            height: prim(b, "image_height")?,
            pick_x: prim(b, "pick_px_x")?,
            pick_y: prim(b, "pick_px_y")?,
            theta: prim(b, "theta_rad")?,
            length: prim(b, "length_m")?,
        })
    }

    /// Row `i`'s continuous action. The pick is stored as `f32`, whose rounding can put a pick at
    /// the image's far edge: such values are brought back inside by at most that rounding;
    /// anything else out of range is an error.
    fn action(&self, i: usize) -> std::result::Result<Action, ropeline_schemas::ActionError> {
        let image = self.image(i);
        let inside = |v: f32, extent: u32| {
            let v = f64::from(v);
            let edge = f64::from(extent);
            if (edge..edge + 1e-3).contains(&v) {
                edge.next_down()
            } else {
                v
            }
        };
        let pick = PixelPoint::new(
            inside(self.pick_x.value(i), image.width),
            inside(self.pick_y.value(i), image.height),
        );
        let length = self.length.value(i);
        let length = if ((MIN_LENGTH_M - 1e-9)..=(MAX_LENGTH_M + 1e-9)).contains(&length) {
            length.clamp(MIN_LENGTH_M, MAX_LENGTH_M)
        } else {
            length
        };
        Action::new(image, pick, self.theta.value(i), length)
    }

    fn image(&self, i: usize) -> ImageSize {
        ImageSize::new(self.width.value(i), self.height.value(i))
    }
}

/// Share of the training picks cut at each end of each axis by [`PickGrid::Workspace`].
const WORKSPACE_TAIL: f64 = 0.005;

/// [`PickGrid::Workspace`]'s region for `candidates`, from their training-split picks in
/// fractions of the image.
fn workspace_region(candidates: &[Candidate]) -> Result<PickRegion> {
    let fractions = |c: &Candidate| {
        let (w, h) = (f64::from(c.image.width), f64::from(c.image.height));
        (c.action.pick().x / w, c.action.pick().y / h)
    };
    let train: Vec<&Candidate> = candidates.iter().filter(|c| c.split == Split::Train).collect();
    let mut xs: Vec<f64> = train.iter().map(|c| fractions(c).0).collect();
    let mut ys: Vec<f64> = train.iter().map(|c| fractions(c).1).collect();
    let mut reset_ys: Vec<f64> = train.iter().filter(|c| c.step == 0).map(|c| fractions(c).1).collect();
    let no_region =
        |why: &str| ShardError::BadConfig(format!("pick_grid = \"workspace\": {why}; use pick_grid = \"image\""));
    if xs.len() < 100 {
        return Err(no_region(&format!(
            "{} training picks are too few to place a workspace (100 at least)",
            xs.len()
        )));
    }
    let (x0, x1) = (
        quantile(&mut xs, WORKSPACE_TAIL),
        quantile(&mut xs, 1.0 - WORKSPACE_TAIL),
    );
    let (mut y0, mut y1) = (
        quantile(&mut ys, WORKSPACE_TAIL),
        quantile(&mut ys, 1.0 - WORKSPACE_TAIL),
    );
    if !reset_ys.is_empty() {
        // Shift the rows so that the reset rope's row runs through a cell's centre: a straight rope
        // on a boundary splits its picks' labels between two rows at random.
        let reset_y = quantile(&mut reset_ys, 0.5);
        let cell = (y1 - y0) / f64::from(ropeline_schemas::action::PICK_GRID);
        let within = ((reset_y - y0) / cell).rem_euclid(1.0);
        let shift = (within - 0.5) * cell;
        let shift = shift.clamp(-y0, 1.0 - y1);
        (y0, y1) = (y0 + shift, y1 + shift);
    }
    PickRegion::new(x0, y0, x1, y1).map_err(|e| no_region(&e.to_string()))
}

/// The `q` quantile of `values` (nearest rank; sorts them).
fn quantile(values: &mut [f64], q: f64) -> f64 {
    values.sort_by(f64::total_cmp);
    let rank = ((values.len() - 1) as f64 * q).round() as usize;
    values[rank.min(values.len() - 1)]
}

/// Recomputes every candidate's pick class and offsets on the grid over `region` (θ and the
/// length keep the table's bins).
fn relabel_picks(candidates: &mut [Candidate], region: PickRegion) {
    for c in candidates {
        let grid = ActionGrid::new(c.image).with_region(region);
        // The action was validated inside its image, so its pick has a class on every region.
        if let Ok(pick) = grid.pick_class(c.action.pick()) {
            c.label.pick = pick;
        }
        c.offsets = grid.offsets(&c.action, &c.label);
    }
}

/// A needed frame: not found yet, spilled at a slot, or failed to decode.
enum FrameState {
    Wanted,
    Spilled(u64),
    Failed(String),
}

fn frame_slot(
    frames: &HashMap<String, FrameState>,
    id: &str,
    which: &str,
    snapshot: u64,
) -> std::result::Result<u64, String> {
    match frames.get(id) {
        Some(FrameState::Spilled(s)) => Ok(*s),
        Some(FrameState::Failed(reason)) => Err(format!("{which} frame {id} cannot be decoded: {reason}")),
        Some(FrameState::Wanted) | None => Err(format!("{which} frame {id} is not in snapshot {snapshot}")),
    }
}

/// Decodes and resizes every frame the candidates need into the spill file at `path`, one image
/// per slot, in the order the frames are met in the store.
fn spill_frames(
    snap: &Snapshot<'_>,
    candidates: &[Candidate],
    input_size: u32,
    path: &Path,
) -> Result<HashMap<String, FrameState>> {
    let mut frames: HashMap<String, FrameState> = HashMap::new();
    let mut rounds = BTreeSet::new();
    for c in candidates {
        frames.insert(c.before.clone(), FrameState::Wanted);
        frames.insert(c.after.clone(), FrameState::Wanted);
        rounds.insert(c.round.to_string());
    }
    let file = File::create(path).map_err(io(path))?;
    let mut out = BufWriter::with_capacity(1 << 20, file);
    let mut next_slot = 0u64;
    let mut wanted = frames.len();
    // Frames live in their episode's round: read those files first, the others only if needed.
    let all: Vec<&FileEntry> = snap.manifest().files_of(Table::Frames).collect();
    let in_round = |f: &FileEntry| f.partition.get("round").is_some_and(|r| rounds.contains(r));
    let (first, rest): (Vec<&FileEntry>, Vec<&FileEntry>) = all.into_iter().partition(|f| in_round(f));
    if wanted > 0 {
        scan_frames(snap, first.into_iter().chain(rest), |_, b| -> Result<ControlFlow<()>> {
            let mut todo = Vec::new();
            let mut in_batch = HashSet::new();
            for i in 0..b.len() {
                let id = b.id(i);
                if matches!(frames.get(id), Some(FrameState::Wanted)) && in_batch.insert(id) {
                    todo.push(i);
                }
            }
            let done: Vec<(usize, Result<Vec<u8>>)> = todo
                .par_iter()
                .map(|&i| {
                    let size = b.size(i);
                    let r = match b.image(i) {
                        None => Err(ShardError::Decode {
                            encoding: b.encoding(i).into(),
                            reason: "the image is null".into(),
                        }),
                        Some(bytes) => decode_frame(b.encoding(i), size, bytes)
                            .map(|rgb| resize_rgb(&rgb, size, input_size))
                            .map_err(|e| ShardError::Decode {
                                encoding: b.encoding(i).into(),
                                reason: e.to_string(),
                            }),
                    };
                    (i, r)
                })
                .collect();
            for (i, r) in done {
                let state = match r {
                    Ok(px) => {
                        out.write_all(&px).map_err(io(path))?;
                        next_slot += 1;
                        FrameState::Spilled(next_slot - 1)
                    }
                    Err(e) => FrameState::Failed(e.to_string()),
                };
                frames.insert(b.id(i).to_string(), state);
                wanted -= 1;
            }
            Ok(if wanted == 0 {
                ControlFlow::Break(())
            } else {
                ControlFlow::Continue(())
            })
        })?;
    }
    // A temporary file: flushed, not synced.
    out.into_inner().map_err(|e| ShardError::Io {
        path: path.to_path_buf(),
        source: e.into_error(),
    })?;
    Ok(frames)
}
