//! Store roots: a local path (the default) or an object-store URL.

use std::sync::Arc;

use object_store::ObjectStore;
use object_store::local::LocalFileSystem;
use object_store::memory::InMemory;
use object_store::path::Path as ObjectPath;

use crate::error::{Result, StoreError};

/// Where a store lives, resolved to an object store and a prefix inside it.
pub struct ResolvedRoot {
    pub display: String,
    pub store: Arc<dyn ObjectStore>,
    pub prefix: ObjectPath,
}

/// Whether to create a missing local directory.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CreateDir {
    Yes,
    No,
}

pub fn resolve(root: &str, create: CreateDir) -> Result<ResolvedRoot> {
    if root.contains("://") {
        return resolve_url(root, create);
    }
    resolve_local(std::path::Path::new(root), root, create)
}

fn resolve_url(root: &str, create: CreateDir) -> Result<ResolvedRoot> {
    let bad = |reason: String| StoreError::BadRoot {
        root: root.into(),
        reason,
    };
    let url = url::Url::parse(root).map_err(|e| bad(format!("not a valid URL ({e})")))?;
    match url.scheme() {
        "file" => {
            let path = url
                .to_file_path()
                .map_err(|_| bad("a file:// URL must hold an absolute path".into()))?;
            resolve_local(&path, root, create)
        }
        // In-memory stores live as long as the process: for tests and trying things out.
        "memory" => Ok(ResolvedRoot {
            display: root.into(),
            store: memory_store(url.host_str().unwrap_or_default()),
            prefix: ObjectPath::from(url.path().trim_matches('/')),
        }),
        _ => {
            let (store, prefix) = object_store::parse_url(&url).map_err(|e| {
                bad(format!(
                    "object-store scheme `{}` is not available in this build ({e}); build ropeline with `--features cloud`",
                    url.scheme()
                ))
            })?;
            Ok(ResolvedRoot {
                display: root.into(),
                store: Arc::from(store),
                prefix,
            })
        }
    }
}

fn resolve_local(path: &std::path::Path, display: &str, create: CreateDir) -> Result<ResolvedRoot> {
    if path.is_file() {
        return Err(StoreError::RootIsAFile { root: display.into() });
    }
    if !path.exists() {
        match create {
            CreateDir::No => return Err(StoreError::NotAStore { root: display.into() }),
            CreateDir::Yes => std::fs::create_dir_all(path).map_err(|source| StoreError::Io {
                path: display.into(),
                source,
            })?,
        }
    }
    let fs = LocalFileSystem::new_with_prefix(path)
        .map_err(|source| StoreError::ObjectStore {
            root: display.into(),
            source,
        })?
        .with_fsync(true)
        .with_automatic_cleanup(true);
    Ok(ResolvedRoot {
        display: display.into(),
        store: Arc::new(fs),
        prefix: ObjectPath::default(),
    })
}

/// One in-memory store per `memory://<name>` for the life of the process.
fn memory_store(name: &str) -> Arc<dyn ObjectStore> {
    use std::collections::HashMap;
    use std::sync::{Mutex, OnceLock};
    static STORES: OnceLock<Mutex<HashMap<String, Arc<InMemory>>>> = OnceLock::new();
    let mut map = STORES
        .get_or_init(Default::default)
        .lock()
        .unwrap_or_else(|p| p.into_inner());
    map.entry(name.to_string())
        .or_insert_with(|| Arc::new(InMemory::new()))
        .clone()
}
