//! `ingest --partition i/n`: part `i` of `n` of the raw files, chosen by content hash, so that `n`
//! processes (on one machine or many) ingest one set of logs into one store without overlapping,
//! and together write what one ingest of all the logs writes.
//!
//! By content, not by name: a log copied or renamed lands in the same part, where ingest's
//! same-content check sees it.

use std::fmt;
use std::str::FromStr;

/// Part `index` (0-based) of `count`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Partition {
    index: u32,
    count: u32,
}

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum PartitionError {
    #[error("partition `{0}` is not of the form i/n (for example 0/4: the first of four parts)")]
    Malformed(String),
    #[error("partition `{index}/{count}`: parts are numbered from 0, so i must be below n (0/{count} to {last}/{count})", last = count.saturating_sub(1))]
    IndexTooLarge { index: u32, count: u32 },
    #[error("partition `{0}/0`: there must be at least one part")]
    NoParts(u32),
}

impl Partition {
    pub fn new(index: u32, count: u32) -> Result<Self, PartitionError> {
        if count == 0 {
            return Err(PartitionError::NoParts(index));
        }
        if index >= count {
            return Err(PartitionError::IndexTooLarge { index, count });
        }
        Ok(Self { index, count })
    }

    pub fn index(self) -> u32 {
        self.index
    }

    pub fn count(self) -> u32 {
        self.count
    }

    /// Whether the file of this content hash (BLAKE3, hex, as [`crate::discover::hash_file`]
    /// gives it) belongs to this part: its first 64 bits modulo the count.
    pub fn contains(self, content_hash: &str) -> bool {
        let prefix = content_hash.get(..16).and_then(|h| u64::from_str_radix(h, 16).ok());
        let bits = prefix.unwrap_or_else(|| {
            let digest = blake3::hash(content_hash.as_bytes());
            u64::from_le_bytes(digest.as_bytes()[..8].try_into().unwrap_or([0; 8]))
        });
        bits % u64::from(self.count) == u64::from(self.index)
    }
}

impl FromStr for Partition {
    type Err = PartitionError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let malformed = || PartitionError::Malformed(s.to_owned());
        let (i, n) = s.split_once('/').ok_or_else(malformed)?;
        let index = i.trim().parse().map_err(|_| malformed())?;
        let count = n.trim().parse().map_err(|_| malformed())?;
        Self::new(index, count)
    }
}

impl fmt::Display for Partition {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parts_are_parsed_checked_and_printed() {
        assert_eq!("1/4".parse::<Partition>().unwrap(), Partition::new(1, 4).unwrap());
        assert_eq!(Partition::new(3, 4).unwrap().to_string(), "3/4");
        assert_eq!(
            "5/4".parse::<Partition>(),
            Err(PartitionError::IndexTooLarge { index: 5, count: 4 })
        );
        assert!(
            "5/4"
                .parse::<Partition>()
                .unwrap_err()
                .to_string()
                .contains("0/4 to 3/4")
        );
        assert_eq!("0/0".parse::<Partition>(), Err(PartitionError::NoParts(0)));
        for bad in ["", "1", "a/4", "1/b", "1/4/2", "-1/4"] {
            assert!(
                matches!(bad.parse::<Partition>(), Err(PartitionError::Malformed(_))),
                "{bad:?}"
            );
        }
    }

    #[test]
    fn every_hash_falls_in_exactly_one_part_and_the_parts_share_the_files() {
        let hashes: Vec<String> = (0..400u32)
            .map(|i| blake3::hash(&i.to_le_bytes()).to_hex().to_string())
            .collect();
        let parts: Vec<Partition> = (0..4).map(|i| Partition::new(i, 4).unwrap()).collect();
        let mut sizes = [0usize; 4];
        for h in &hashes {
            let owners: Vec<usize> = (0..4).filter(|&k| parts[k].contains(h)).collect();
            assert_eq!(owners.len(), 1, "{h} belongs to {owners:?}");
            sizes[owners[0]] += 1;
        }
        assert!(
            sizes.iter().all(|&s| (70..=130).contains(&s)),
            "parts of 400 hashes: {sizes:?}"
        );
        assert!(Partition::new(0, 1).unwrap().contains("not hex at all"));
    }
}
