//! Copying raw inputs (logs) from an object-store URL to local files, so that stages which stream
//! local files (ingest) also take `s3://…`, `memory://…` or `file://…` inputs.

use std::io::Write;
use std::path::{Path, PathBuf};

use futures::{StreamExt, TryStreamExt};
use object_store::ObjectStoreExt;

use crate::error::{Result, StoreError};
use crate::root::{self, CreateDir};

/// The local files behind `url`: for `file://` URLs the files themselves; for any other scheme
/// every object under the URL whose name ends in `suffix`, copied chunk by chunk (memory stays
/// bounded whatever the object size) into `spool`. Sorted by object name.
pub fn local_inputs(url: &str, suffix: &str, spool: &Path) -> Result<Vec<PathBuf>> {
    let bad = |reason: String| StoreError::BadRoot {
        root: url.into(),
        reason,
    };
    let parsed = url::Url::parse(url).map_err(|e| bad(format!("not a valid URL ({e})")))?;
    if parsed.scheme() == "file" {
        let path = parsed
            .to_file_path()
            .map_err(|_| bad("a file:// URL must hold an absolute path".into()))?;
        return Ok(vec![path]);
    }
    let resolved = root::resolve(url, CreateDir::No)?;
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|source| StoreError::Io {
            path: url.into(),
            source,
        })?;
    let os_err = |source| StoreError::ObjectStore {
        root: url.into(),
        source,
    };
    let prefix = (!resolved.prefix.as_ref().is_empty()).then_some(&resolved.prefix);
    let mut objects: Vec<object_store::ObjectMeta> =
        rt.block_on(resolved.store.list(prefix).try_collect()).map_err(os_err)?;
    if objects.is_empty() {
        // The URL may name one object rather than a folder.
        if let Ok(meta) = rt.block_on(resolved.store.head(&resolved.prefix)) {
            objects.push(meta);
        }
    }
    objects.retain(|o| o.location.as_ref().ends_with(suffix));
    objects.sort_by(|a, b| a.location.cmp(&b.location));
    std::fs::create_dir_all(spool).map_err(|source| StoreError::Io {
        path: spool.display().to_string(),
        source,
    })?;
    let mut out = Vec::with_capacity(objects.len());
    for (i, object) in objects.iter().enumerate() {
        let name = object.location.filename().unwrap_or("object");
        let local = spool.join(format!("{i:06}-{name}"));
        let io_err = |source| StoreError::Io {
            path: local.display().to_string(),
            source,
        };
        let mut file = std::fs::File::create(&local).map_err(io_err)?;
        rt.block_on(async {
            let mut stream = resolved.store.get(&object.location).await?.into_stream();
            while let Some(bytes) = stream.next().await {
                let bytes = bytes?;
                file.write_all(&bytes).map_err(|e| object_store::Error::Generic {
                    store: "local spool",
                    source: Box::new(e),
                })?;
            }
            Ok::<(), object_store::Error>(())
        })
        .map_err(os_err)?;
        file.sync_all().map_err(io_err)?;
        out.push(local);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use object_store::PutPayload;

    #[test]
    fn objects_under_a_memory_url_are_spooled_to_local_files() {
        let store = crate::Store::init("memory://fetch-test/store").unwrap();
        drop(store);
        let resolved = root::resolve("memory://fetch-test/logs", CreateDir::No).unwrap();
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap();
        for (name, body) in [
            ("logs/b.mcap", &b"bbb"[..]),
            ("logs/a.mcap", b"aa"),
            ("logs/notes.txt", b"x"),
        ] {
            rt.block_on(resolved.store.put(&name.into(), PutPayload::from(body.to_vec())))
                .unwrap();
        }
        let spool = tempfile::tempdir().unwrap();
        let files = local_inputs("memory://fetch-test/logs", ".mcap", spool.path()).unwrap();
        assert_eq!(files.len(), 2);
        assert_eq!(std::fs::read(&files[0]).unwrap(), b"aa");
        assert_eq!(std::fs::read(&files[1]).unwrap(), b"bbb");
        let one = local_inputs("memory://fetch-test/logs/b.mcap", ".mcap", spool.path()).unwrap();
        assert_eq!(std::fs::read(&one[0]).unwrap(), b"bbb");
        let local = local_inputs("file:///tmp/some/dir", ".mcap", spool.path()).unwrap();
        assert_eq!(local, vec![PathBuf::from("/tmp/some/dir")]);
    }
}
