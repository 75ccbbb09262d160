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
    /// Whether the server may lack the conditional writes the commit needs (an S3-compatible
    /// server), so a writer probes for them first (see `probe`).
    pub probe_commit_support: bool,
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
            probe_commit_support: false,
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
            // S3-compatible servers are the ones that differ in the conditional writes they
            // implement; GCS and Azure are each one service.
            Ok(ResolvedRoot {
                display: root.into(),
                store: Arc::from(store),
                prefix,
                probe_commit_support: false,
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
/// conditional writes (`If-None-Match: *`, on AWS since 2024, MinIO, Ceph RGW, R2, moto), which
/// object_store uses for creating a manifest and, through multipart copies (UploadPartCopy), for
/// moving a staged file; a writer probes the server for both before its first write (`probe`).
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
    let mut builder = AmazonS3Builder::from_env()
        .with_url(url.as_str())
        .with_http_connector(NotImplementedIsFinal);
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
        probe_commit_support: true,
    })
}

/// The S3 client's HTTP connector: reqwest's, except that a 501 Not Implemented answer becomes an
/// error object_store does not retry. object_store retries every 5xx answer (ten times, with
/// backoff, by default), which for a request the server does not implement only delays the
/// failure by minutes; the store turns the error into one naming the missing feature.
#[cfg(feature = "s3")]
#[derive(Debug)]
struct NotImplementedIsFinal;

#[cfg(feature = "s3")]
impl object_store::client::HttpConnector for NotImplementedIsFinal {
    fn connect(&self, options: &object_store::ClientOptions) -> object_store::Result<object_store::client::HttpClient> {
        use object_store::client::{HttpClient, HttpConnector, ReqwestConnector};
        let inner = HttpConnector::connect(&ReqwestConnector::default(), options)?;
        Ok(HttpClient::new(FinalNotImplemented(inner)))
    }
}

#[cfg(feature = "s3")]
#[derive(Debug)]
struct FinalNotImplemented(object_store::client::HttpClient);

#[cfg(feature = "s3")]
#[async_trait::async_trait]
impl object_store::client::HttpService for FinalNotImplemented {
    async fn call(
        &self,
        request: object_store::client::HttpRequest,
    ) -> Result<object_store::client::HttpResponse, object_store::client::HttpError> {
        use object_store::client::{HttpError, HttpErrorKind};
        let operation = s3_operation(&request);
        let response = self.0.execute(request).await?;
        if response.status().as_u16() == 501 {
            // `Unknown` is the kind object_store never retries.
            return Err(HttpError::new(
                HttpErrorKind::Unknown,
                crate::probe::NotImplemented { request: operation },
            ));
        }
        Ok(response)
    }
}

/// The S3 operation of a request, as far as the store's writes go (for the error's wording).
#[cfg(feature = "s3")]
fn s3_operation(request: &object_store::client::HttpRequest) -> String {
    let method = request.method().as_str();
    let query = request.uri().query().unwrap_or_default();
    let has_query = |key: &str| {
        query
            .split('&')
            .any(|kv| kv == key || kv.starts_with(&format!("{key}=")))
    };
    let headers = request.headers();
    let operation = match method {
        "PUT" if has_query("partNumber") && headers.contains_key("x-amz-copy-source") => "UploadPartCopy",
        "PUT" if has_query("partNumber") => "UploadPart",
        "PUT" if headers.contains_key("x-amz-copy-source") => "CopyObject",
        "PUT" if headers.contains_key("if-none-match") => "PutObject with `If-None-Match: *`",
        "PUT" => "PutObject",
        "POST" if has_query("uploads") => "CreateMultipartUpload",
        "POST" if has_query("uploadId") => "CompleteMultipartUpload",
        "DELETE" if has_query("uploadId") => "AbortMultipartUpload",
        _ => return format!("a {method} request"),
    };
    operation.to_string()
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
        probe_commit_support: false,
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
