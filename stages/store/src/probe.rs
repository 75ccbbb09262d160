//! The two object-store features the commit protocol stands on, checked on a server that may
//! lack them (an S3-compatible one) before the store is first written: a put that is refused when
//! the object exists (the manifest's creation, step 2 of the protocol) and a copy that is refused
//! when the target exists (the staged file's move, step 3). A server that silently overwrites
//! instead would let two racing writers both "win" a snapshot, and one that cannot copy would
//! leave every commit's moves pending; either is refused up front, before anything is committed.

use object_store::path::Path as ObjectPath;
use object_store::{CopyMode, CopyOptions, ObjectStore, ObjectStoreExt, PutMode, PutOptions, PutPayload};

/// The folder, under the staging area, of one probe's objects: `store gc` removes what a probe
/// killed half-way leaves there.
pub(crate) fn probe_dir() -> String {
    format!(
        "{}/probe-{}",
        crate::manifest::STAGING_DIR,
        uuid::Uuid::new_v4().simple()
    )
}

/// A request the server answered 501 Not Implemented. The S3 client's connector (see `root`)
/// turns that answer into this error, which object_store does not retry: no retry makes a server
/// implement a request.
#[derive(Debug, thiserror::Error)]
#[error("the server answered 501 Not Implemented to {request}")]
pub(crate) struct NotImplemented {
    /// The S3 operation, e.g. `UploadPartCopy`, or the method when it is not one of the commit's.
    pub(crate) request: String,
}

/// The [`NotImplemented`] answer anywhere in `e`'s chain of causes.
pub(crate) fn not_implemented(e: &object_store::Error) -> Option<&NotImplemented> {
    let mut cause: Option<&(dyn std::error::Error + 'static)> = Some(e);
    while let Some(err) = cause {
        if let Some(n) = err.downcast_ref::<NotImplemented>() {
            return Some(n);
        }
        cause = err.source();
    }
    None
}

const CONDITIONAL_PUTS: &str = "conditional puts";
const CONDITIONAL_COPIES: &str = "create-if-absent copies";

/// Which of the two features the store at `dir` lacks, each with what the server did (empty when
/// it has both). An error is a failure that says nothing about the features (an unreachable
/// server, refused credentials). The probe's objects under `dir` are deleted again.
pub(crate) async fn missing_features(os: &dyn ObjectStore, dir: &ObjectPath) -> object_store::Result<Vec<String>> {
    let original = dir.clone().join("object");
    let copy = dir.clone().join("copy");
    let found = probe(os, &original, &copy).await;
    for path in [&original, &copy] {
        match os.delete(path).await {
            Ok(()) | Err(object_store::Error::NotFound { .. }) => {}
            Err(e) => tracing::warn!(%path, error = %e, "could not delete a probe object; `store gc` removes it"),
        }
    }
    found
}

async fn probe(os: &dyn ObjectStore, original: &ObjectPath, copy: &ObjectPath) -> object_store::Result<Vec<String>> {
    let mut missing = Vec::new();
    let create = || PutOptions {
        mode: PutMode::Create,
        ..Default::default()
    };
    match os.put_opts(original, PutPayload::from_static(b"first"), create()).await {
        Ok(_) => match os.put_opts(original, PutPayload::from_static(b"second"), create()).await {
            Err(object_store::Error::AlreadyExists { .. }) => {}
            Ok(_) => missing.push(format!(
                "{CONDITIONAL_PUTS} (a PutObject with `If-None-Match: *` replaced an existing object instead of being refused)"
            )),
            Err(e) => missing.push(lacking(CONDITIONAL_PUTS, e)?),
        },
        Err(e) => {
            missing.push(lacking(CONDITIONAL_PUTS, e)?);
            // The copy's source, written plainly.
            os.put(original, PutPayload::from_static(b"first")).await?;
        }
    }
    let create = || CopyOptions {
        mode: CopyMode::Create,
        ..Default::default()
    };
    match os.copy_opts(original, copy, create()).await {
        Ok(()) => match os.copy_opts(original, copy, create()).await {
            Err(object_store::Error::AlreadyExists { .. }) => {}
            Ok(()) => missing.push(format!(
                "{CONDITIONAL_COPIES} (a copy completed with `If-None-Match: *` replaced an existing object instead of being refused)"
            )),
            Err(e) => missing.push(lacking(CONDITIONAL_COPIES, e)?),
        },
        Err(e) => missing.push(lacking(CONDITIONAL_COPIES, e)?),
    }
    Ok(missing)
}

/// What a refused request says of `feature`, or the error itself when it is no sign of a
/// missing feature.
fn lacking(feature: &str, e: object_store::Error) -> object_store::Result<String> {
    if let Some(n) = not_implemented(&e) {
        return Ok(format!("{feature} ({n})"));
    }
    match e {
        object_store::Error::NotSupported { source } => Ok(format!("{feature} ({source})")),
        object_store::Error::NotImplemented { operation, implementer } => {
            Ok(format!("{feature} ({implementer} does not implement {operation})"))
        }
        other => Err(other),
    }
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use futures::stream::BoxStream;
    use object_store::memory::InMemory;
    use object_store::{
        GetOptions, GetResult, ListResult, MultipartUpload, ObjectMeta, PutMultipartOptions, PutResult,
    };

    use super::*;

    /// An in-memory server that can lack the features, as some S3-compatible servers do.
    #[derive(Debug, Default)]
    struct Lacking {
        inner: InMemory,
        /// Conditional puts are plain puts.
        ignores_if_none_match: bool,
        /// Create-if-absent copies are answered 501.
        no_copy: bool,
    }

    impl std::fmt::Display for Lacking {
        fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            write!(f, "Lacking")
        }
    }

    #[async_trait::async_trait]
    impl ObjectStore for Lacking {
        async fn put_opts(
            &self,
            location: &ObjectPath,
            payload: PutPayload,
            opts: PutOptions,
        ) -> object_store::Result<PutResult> {
            let opts = if self.ignores_if_none_match {
                PutOptions::default()
            } else {
                opts
            };
            self.inner.put_opts(location, payload, opts).await
        }

        async fn put_multipart_opts(
            &self,
            location: &ObjectPath,
            opts: PutMultipartOptions,
        ) -> object_store::Result<Box<dyn MultipartUpload>> {
            self.inner.put_multipart_opts(location, opts).await
        }

        async fn get_opts(&self, location: &ObjectPath, options: GetOptions) -> object_store::Result<GetResult> {
            self.inner.get_opts(location, options).await
        }

        fn delete_stream(
            &self,
            locations: BoxStream<'static, object_store::Result<ObjectPath>>,
        ) -> BoxStream<'static, object_store::Result<ObjectPath>> {
            self.inner.delete_stream(locations)
        }

        fn list(&self, prefix: Option<&ObjectPath>) -> BoxStream<'static, object_store::Result<ObjectMeta>> {
            self.inner.list(prefix)
        }

        async fn list_with_delimiter(&self, prefix: Option<&ObjectPath>) -> object_store::Result<ListResult> {
            self.inner.list_with_delimiter(prefix).await
        }

        async fn copy_opts(
            &self,
            from: &ObjectPath,
            to: &ObjectPath,
            options: CopyOptions,
        ) -> object_store::Result<()> {
            if self.no_copy && matches!(options.mode, CopyMode::Create) {
                return Err(object_store::Error::Generic {
                    store: "Lacking",
                    source: Box::new(NotImplemented {
                        request: "UploadPartCopy".into(),
                    }),
                });
            }
            let options = if self.ignores_if_none_match {
                CopyOptions::default()
            } else {
                options
            };
            self.inner.copy_opts(from, to, options).await
        }
    }

    fn run(server: Lacking) -> (Vec<String>, Arc<Lacking>) {
        let server = Arc::new(server);
        let rt = tokio::runtime::Builder::new_current_thread().build().unwrap();
        let missing = rt
            .block_on(missing_features(server.as_ref(), &ObjectPath::from(probe_dir())))
            .unwrap();
        (missing, server)
    }

    fn objects(server: &Lacking) -> Vec<ObjectMeta> {
        let rt = tokio::runtime::Builder::new_current_thread().build().unwrap();
        rt.block_on(futures::TryStreamExt::try_collect(server.list(None)))
            .unwrap()
    }

    #[test]
    fn a_server_with_both_features_passes_and_keeps_no_probe_object() {
        let (missing, server) = run(Lacking::default());
        assert!(missing.is_empty(), "{missing:?}");
        assert!(objects(&server).is_empty(), "the probe's objects are deleted");
    }

    #[test]
    fn a_server_that_overwrites_is_found_lacking_both() {
        let (missing, server) = run(Lacking {
            ignores_if_none_match: true,
            ..Default::default()
        });
        assert_eq!(missing.len(), 2, "{missing:?}");
        assert!(
            missing[0].starts_with(CONDITIONAL_PUTS) && missing[0].contains("replaced"),
            "{missing:?}"
        );
        assert!(
            missing[1].starts_with(CONDITIONAL_COPIES) && missing[1].contains("replaced"),
            "{missing:?}"
        );
        assert!(objects(&server).is_empty(), "the probe's objects are deleted");
    }

    #[test]
    fn a_server_that_cannot_copy_is_found_lacking_copies_only() {
        let (missing, server) = run(Lacking {
            no_copy: true,
            ..Default::default()
        });
        assert_eq!(missing.len(), 1, "{missing:?}");
        assert!(
            missing[0].starts_with(CONDITIONAL_COPIES) && missing[0].contains("501 Not Implemented to UploadPartCopy"),
            "{missing:?}"
        );
        assert!(objects(&server).is_empty(), "the probe's objects are deleted");
    }
}
