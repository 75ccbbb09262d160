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
        #[cfg(feature = "s3")]
        "s3" | "s3a" => resolve_s3(root, &url),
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

/// Where credentials may come from. With none of these set, the S3 client would ask the cloud's
/// instance-metadata address on its own; that happens only when the user names it.
#[cfg(feature = "s3")]
const S3_CREDENTIAL_SOURCES: &[&str] = &[
    "AWS_ACCESS_KEY_ID",
    "AWS_WEB_IDENTITY_TOKEN_FILE",
    "AWS_CONTAINER_CREDENTIALS_RELATIVE_URI",
    "AWS_CONTAINER_CREDENTIALS_FULL_URI",
    "AWS_SKIP_SIGNATURE",
    "AWS_EC2_METADATA_ENDPOINT",
];

/// An S3 (or S3-compatible) bucket, configured from the usual `AWS_*` environment variables:
/// `AWS_ACCESS_KEY_ID`, `AWS_SECRET_ACCESS_KEY`, `AWS_REGION`/`AWS_DEFAULT_REGION`, and for a
/// server other than AWS `AWS_ENDPOINT` (with `AWS_ALLOW_HTTP=true` for plain HTTP). Commits need
/// conditional writes (`If-None-Match: *`, on AWS since 2024, MinIO, R2, moto), which object_store
/// uses for creating a manifest and, through multipart uploads, for moving a staged file.
#[cfg(feature = "s3")]
fn resolve_s3(root: &str, url: &url::Url) -> Result<ResolvedRoot> {
    use object_store::aws::{AmazonS3Builder, S3CopyIfNotExists};
    let bad = |reason: String| StoreError::BadRoot {
        root: root.into(),
        reason,
    };
    if !S3_CREDENTIAL_SOURCES.iter().any(|v| std::env::var_os(v).is_some()) {
        return Err(bad(format!(
            "no S3 credentials in the environment; set AWS_ACCESS_KEY_ID and AWS_SECRET_ACCESS_KEY (or \
             AWS_WEB_IDENTITY_TOKEN_FILE, AWS_CONTAINER_CREDENTIALS_FULL_URI); on an EC2 instance, \
             AWS_EC2_METADATA_ENDPOINT=http://169.254.169.254 uses its role. Looked for: {}",
            S3_CREDENTIAL_SOURCES.join(", ")
        )));
    }
    let mut builder = AmazonS3Builder::from_env().with_url(url.as_str());
    if std::env::var_os("AWS_COPY_IF_NOT_EXISTS").is_none() {
        builder = builder.with_copy_if_not_exists(S3CopyIfNotExists::Multipart);
    }
    let store = builder.build().map_err(|e| {
        bad(format!(
            "{e}; set AWS_ACCESS_KEY_ID, AWS_SECRET_ACCESS_KEY, AWS_REGION (and AWS_ENDPOINT for a server other than AWS)"
        ))
    })?;
    Ok(ResolvedRoot {
        display: root.into(),
        store: Arc::new(store),
        prefix: ObjectPath::from(url.path().trim_matches('/')),
    })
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
