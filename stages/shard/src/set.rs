//! An opened shard set and its streaming, data-parallel reader.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;

use crossbeam_channel::{Receiver, bounded};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use ropeline_schemas::Split;

use crate::error::{Result, ShardError, io};
use crate::format::{FORMAT_VERSION, MANIFEST_FILE, Sample, ShardFileEntry, ShardManifest, parse_shard};

/// A uniformly random permutation of `0..n` (Fisher–Yates over `rng`'s `u64`s, so it depends on
/// nothing but the generator's output).
pub(crate) fn permutation(n: usize, rng: &mut impl Rng) -> Vec<usize> {
    let mut p: Vec<usize> = (0..n).collect();
    for i in (1..n).rev() {
        let j = ((u128::from(rng.next_u64()) * (i as u128 + 1)) >> 64) as usize;
        p.swap(i, j);
    }
    p
}

/// A complete shard set on disk: its directory and manifest.
#[derive(Debug, Clone)]
pub struct ShardSet {
    dir: PathBuf,
    manifest: ShardManifest,
}

impl ShardSet {
    /// Opens the set in `dir`, checking its manifest and that every shard file it lists is there
    /// with the listed size (contents are hashed when a reader loads them).
    pub fn open(dir: &Path) -> Result<ShardSet> {
        let path = dir.join(MANIFEST_FILE);
        let text = std::fs::read(&path).map_err(io(&path))?;
        let bad = |reason: String| ShardError::BadManifest {
            path: path.clone(),
            reason,
        };
        let manifest: ShardManifest = serde_json::from_slice(&text).map_err(|e| bad(e.to_string()))?;
        if manifest.format_version != FORMAT_VERSION {
            return Err(bad(format!(
                "format version {}, this build reads {FORMAT_VERSION}",
                manifest.format_version
            )));
        }
        if manifest.input_size != manifest.config.input_size || manifest.input_size == 0 {
            return Err(bad("input_size disagrees with the config".into()));
        }
        for split in [Split::Train, Split::Val] {
            let index = manifest.split(split);
            let sum: u64 = index.shards.iter().map(|s| u64::from(s.samples)).sum();
            if sum != index.samples {
                return Err(bad(format!(
                    "{} shards hold {sum} samples, the index says {}",
                    split.as_str(),
                    index.samples
                )));
            }
            for s in &index.shards {
                if s.file.contains('/') || s.file.contains('\\') || s.file.starts_with('.') {
                    return Err(bad(format!("shard file name {:?} is not a plain name", s.file)));
                }
                let p = dir.join(&s.file);
                let len = std::fs::metadata(&p)
                    .map_err(|e| ShardError::CorruptShard {
                        path: p.clone(),
                        reason: format!("cannot stat it: {e}"),
                    })?
                    .len();
                if len != s.bytes {
                    return Err(ShardError::CorruptShard {
                        path: p,
                        reason: format!("{len} bytes, the manifest says {}", s.bytes),
                    });
                }
            }
        }
        Ok(ShardSet {
            dir: dir.to_path_buf(),
            manifest,
        })
    }

    /// Hashes every shard file and checks it against the manifest (reads the whole set).
    pub fn verify(&self) -> Result<()> {
        for split in [Split::Train, Split::Val] {
            for s in &self.manifest.split(split).shards {
                let p = self.dir.join(&s.file);
                let mut hasher = blake3::Hasher::new();
                hasher
                    .update_reader(std::fs::File::open(&p).map_err(io(&p))?)
                    .map_err(io(&p))?;
                let hash = hasher.finalize().to_hex().to_string();
                if hash != s.blake3 {
                    return Err(ShardError::CorruptShard {
                        path: p,
                        reason: format!("BLAKE3 {hash} differs from the manifest's {}", s.blake3),
                    });
                }
            }
        }
        Ok(())
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    pub fn manifest(&self) -> &ShardManifest {
        &self.manifest
    }

    /// The set id (16 hex digits).
    pub fn id(&self) -> &str {
        &self.manifest.set_id
    }

    /// Samples in `split`.
    pub fn samples(&self, split: Split) -> u64 {
        self.manifest.split(split).samples
    }

    /// Side of the square images, pixels.
    pub fn input_size(&self) -> u32 {
        self.manifest.input_size
    }

    /// A reader of this rank's part of `split`: shard `j` goes to rank `j % world_size`.
    pub fn reader(&self, split: Split, opts: &ReadOptions) -> Result<ShardReader> {
        if opts.world_size == 0 || opts.rank >= opts.world_size {
            return Err(ShardError::BadReadOptions(format!(
                "rank {} of world size {}: need world_size >= 1 and rank < world_size",
                opts.rank, opts.world_size
            )));
        }
        let mut shards: Vec<ShardFileEntry> = self
            .manifest
            .split(split)
            .shards
            .iter()
            .enumerate()
            .filter(|(j, _)| j % opts.world_size == opts.rank)
            .map(|(_, s)| s.clone())
            .collect();
        let mut plan: Vec<(ShardFileEntry, Option<Vec<usize>>)> = Vec::with_capacity(shards.len());
        match opts.epoch_shuffle {
            Some(seed) => {
                let mut rng = ChaCha8Rng::seed_from_u64(seed);
                let order = permutation(shards.len(), &mut rng);
                let mut taken: Vec<Option<ShardFileEntry>> = shards.drain(..).map(Some).collect();
                for k in order {
                    let s = taken[k].take().expect("a permutation");
                    let perm = permutation(s.samples as usize, &mut rng);
                    plan.push((s, Some(perm)));
                }
            }
            None => plan.extend(shards.into_iter().map(|s| (s, None))),
        }
        let len = plan.iter().map(|(s, _)| u64::from(s.samples)).sum();
        let (tx, rx) = bounded(opts.prefetch_shards);
        let stop = Arc::new(AtomicBool::new(false));
        let (dir, size, stop2) = (self.dir.clone(), self.manifest.input_size, stop.clone());
        let handle = std::thread::Builder::new()
            .name("shard-prefetch".into())
            .spawn(move || {
                for (entry, perm) in plan {
                    if stop2.load(Ordering::Relaxed) {
                        return;
                    }
                    let r = load(&dir, &entry, size).map(|samples| match perm {
                        Some(p) => {
                            let mut slots: Vec<Option<Sample>> = samples.into_iter().map(Some).collect();
                            p.into_iter().map(|k| slots[k].take().expect("a permutation")).collect()
                        }
                        None => samples,
                    });
                    let failed = r.is_err();
                    if tx.send(r).is_err() || failed {
                        return;
                    }
                }
            })
            .map_err(io(&self.dir))?;
        Ok(ShardReader {
            rx: Some(rx),
            handle: Some(handle),
            stop,
            current: Vec::new().into_iter(),
            len,
        })
    }
}

fn load(dir: &Path, entry: &ShardFileEntry, input_size: u32) -> Result<Vec<Sample>> {
    let path = dir.join(&entry.file);
    let data = std::fs::read(&path).map_err(|e| ShardError::CorruptShard {
        path: path.clone(),
        reason: format!("cannot read it: {e}"),
    })?;
    parse_shard(&path, &data, entry, input_size)
}

/// How a reader walks a split.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ReadOptions {
    /// This process's rank, `0..world_size`.
    pub rank: usize,
    /// Data-parallel processes; each reads a disjoint part of the shards.
    pub world_size: usize,
    /// `Some(seed)`: permute this rank's shards and the samples within each shard by a generator
    /// seeded from `seed` (pass a different seed each epoch). `None`: the stored order.
    pub epoch_shuffle: Option<u64>,
    /// Shards loaded ahead by the background thread, at most (memory: about this many shards plus
    /// two).
    pub prefetch_shards: usize,
}

impl Default for ReadOptions {
    fn default() -> Self {
        ReadOptions {
            rank: 0,
            world_size: 1,
            epoch_shuffle: None,
            prefetch_shards: 2,
        }
    }
}

/// Streams one rank's samples of a split, shard by shard, with bounded prefetch. After an error
/// (a missing or corrupt shard file) it yields nothing more. Dropping it stops the background
/// thread.
pub struct ShardReader {
    rx: Option<Receiver<Result<Vec<Sample>>>>,
    handle: Option<JoinHandle<()>>,
    stop: Arc<AtomicBool>,
    current: std::vec::IntoIter<Sample>,
    len: u64,
}

impl std::fmt::Debug for ShardReader {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ShardReader")
            .field("len", &self.len)
            .finish_non_exhaustive()
    }
}

impl ShardReader {
    /// Samples this rank yields in the whole pass.
    pub fn len(&self) -> u64 {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    fn finish(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        self.rx = None;
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

impl Iterator for ShardReader {
    type Item = Result<Sample>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            if let Some(s) = self.current.next() {
                return Some(Ok(s));
            }
            let msg = self.rx.as_ref()?.recv();
            match msg {
                Ok(Ok(samples)) => self.current = samples.into_iter(),
                Ok(Err(e)) => {
                    self.finish();
                    return Some(Err(e));
                }
                Err(_) => {
                    self.finish();
                    return None;
                }
            }
        }
    }
}

impl Drop for ShardReader {
    fn drop(&mut self) {
        self.finish();
    }
}
